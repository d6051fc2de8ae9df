"""Pure numpy control core: region, densities, partition, Jacobians, energy terms, laws, quality,
and the per-vehicle velocity setpoints (``setpoints``: go-to law, altitude hold, the NaN policy).

Imports ``gcs.common``, numpy and scipy only: no I/O, clocks, sockets or MAVLink here;
everything is a function of the arrays it is handed.
"""

from gcs.control.density import GaussianMixtureDensity, GridDensity, UniformDensity
from gcs.control.energy import alpha, alpha_prime
from gcs.control.jacobians import CentroidJacobians, centroid_jacobians
from gcs.control.laws import (
    LAWS,
    ControlInputs,
    ControlParams,
    ControlStep,
    compute_step,
    goto_velocity,
    goto_velocity_scalar,
    saturate,
)
from gcs.control.partition import Partition, compute_partition
from gcs.control.quality import coverage_quality
from gcs.control.region import ConvexRegion

__all__ = [
    "LAWS",
    "CentroidJacobians",
    "ControlInputs",
    "ControlParams",
    "ControlStep",
    "ConvexRegion",
    "GaussianMixtureDensity",
    "GridDensity",
    "Partition",
    "UniformDensity",
    "alpha",
    "alpha_prime",
    "centroid_jacobians",
    "compute_partition",
    "compute_step",
    "coverage_quality",
    "goto_velocity",
    "goto_velocity_scalar",
    "saturate",
]
