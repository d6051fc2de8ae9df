"""The velocity setpoint each streaming vehicle gets on a tick: the coverage/docking law's where it
is active, else the bounded go-to law toward the vehicle's goal; and the altitude hold.

- horizontal: ``on_law`` -> the control step's velocity; else ``sat((kappa / 2)(goal - pos),
  speed_limit)`` (``goto_velocity``: the docking law toward any goal);
- vertical: ``up = clip(ALTITUDE_GAIN_1_S (target - altitude), -MAX_CLIMB_M_S, MAX_CLIMB_M_S)``,
  sent as ``down = -up`` (NED).

What is unknown is NaN, and the NaN policy is:

- unknown position (either coordinate NaN): hold, ``HOLD_VEL_NE_M_S``, even where a law is active
  (the law saw a stand-in position);
- a goal coordinate that is NaN: that coordinate is held (the goal takes the position's value);
- unknown altitude: no climb, ``HOLD_CLIMB_M_S``.

A loop over plain floats: the ground station streams to a handful to a hundred vehicles, where
numpy's cost per call (about 1 us) is more than the whole law per vehicle; the arrays become
lists once, at the top.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gcs.control.laws import goto_velocity_scalar

ALTITUDE_GAIN_1_S = 1.0
"""Proportional gain of the altitude hold: climb rate (m/s) per metre of altitude error."""
MAX_CLIMB_M_S = 0.5
"""Bound on the commanded climb and descent rate (m/s)."""
HOLD_VEL_NE_M_S = (0.0, 0.0)
"""Horizontal setpoint of a vehicle whose position is unknown (north, east; m/s)."""
HOLD_CLIMB_M_S = 0.0
"""Climb rate of a vehicle whose altitude is unknown (m/s)."""

VelNed = tuple[float, float, float]


def setpoint_velocities(
    rows: Sequence[int], positions_ned_m: NDArray[np.float64], altitudes_m: NDArray[np.float64],
    on_law: NDArray[np.bool_], law_velocities_ned_m_s: NDArray[np.float64], goals_ned_m: NDArray[np.float64],
    target_altitudes_m: NDArray[np.float64], speed_limits_m_s: NDArray[np.float64], kappa: float,
) -> list[VelNed]:
    """The setpoint ``(north, east, down)`` m/s of each vehicle in ``rows``, in that order.

    rows : indices into the (N, ...) arrays. positions_ned_m (N, 2), NaN unknown; altitudes_m (N,)
    above home, NaN unknown; on_law (N,) bool, where the control step's velocity applies;
    law_velocities_ned_m_s (N, 2); goals_ned_m (N, 2), NaN where none; target_altitudes_m (N,);
    speed_limits_m_s (N,); kappa > 0 the docking gain (1/s).
    """
    positions, alts = positions_ned_m.tolist(), altitudes_m.tolist()
    laws, law_vels = on_law.tolist(), law_velocities_ned_m_s.tolist()
    goals, targets, limits = goals_ned_m.tolist(), target_altitudes_m.tolist(), speed_limits_m_s.tolist()
    isfinite = math.isfinite
    out: list[VelNed] = []
    for i in rows:
        p_n, p_e = positions[i]
        if not (isfinite(p_n) and isfinite(p_e)):
            north, east = HOLD_VEL_NE_M_S
        elif laws[i]:
            north, east = law_vels[i]
        else:
            g_n, g_e = goals[i]
            north, east = goto_velocity_scalar((p_n, p_e), (g_n if isfinite(g_n) else p_n,
                                               g_e if isfinite(g_e) else p_e), kappa, limits[i])
        alt = alts[i]
        if isfinite(alt):
            up = min(max(ALTITUDE_GAIN_1_S * (targets[i] - alt), -MAX_CLIMB_M_S), MAX_CLIMB_M_S)
        else:
            up = HOLD_CLIMB_M_S
        out.append((north, east, -up))
    return out
