"""The one switch of the ground side's fast paths: ``ENABLED``, read once at import.

A fast path is a second implementation of something that has a reference implementation,
kept for speed and tested to give the reference's result: the battery model's and the fleet
budget's plain-float paths (``gcs.battery``), the plain-Python cell builder for few generators
and the go-to law on floats (``gcs.control``), the one-point lat/lon projection
(``gcs.common.geo``), the codec's struct decoders and frame encoder (``gcs.mavlink.codec``) and
the invariant monitor's header peek (``gcs.station.invariants``). Each is taken only while
``ENABLED`` is true; each reads it where it chooses (at construction or per call), so a test may
also set it for one object. ``ECG_FAST_PATHS=0`` in the environment turns every one of them off
(``vehicle_sim.fastpaths`` reads the same variable for the simulator's), which is how
``tests/e2e/test_fast_paths.py`` flies one mission both ways. The one module of the pure
packages that reads the environment (``tests/test_layers.py`` allows exactly this one).
"""

from __future__ import annotations

import os

ENV_VAR = "ECG_FAST_PATHS"
"""``0``: every fast path off; ``1`` or unset: on. Any other value is refused at import."""


def parse_switch(value: str | None) -> bool:
    """True for None (unset), ``""`` or ``"1"``, False for ``"0"``; ValueError for anything else."""
    if value is None or value.strip() in ("", "1"):
        return True
    if value.strip() == "0":
        return False
    raise ValueError(f"{ENV_VAR}={value!r}: must be 0 (fast paths off) or 1 (on)")


ENABLED: bool = parse_switch(os.environ.get(ENV_VAR))
