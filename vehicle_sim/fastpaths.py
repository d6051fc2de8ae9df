"""The one switch of the simulator's fast paths: ``ENABLED``, read once at import.

The simulator's fast paths are the struct decoder of the common uplink messages
(``vehicle_sim.mavdecode.decode_single``, chosen in ``SimVehicle.receive``) and the frame encoder
that packs telemetry without pymavlink's message objects (``vehicle_sim.mavframe.FrameEncoder``);
pymavlink is the reference of both. ``ECG_FAST_PATHS=0`` in the environment turns both off, as
``gcs.common.fastpaths`` does for the ground side (the same variable, read separately:
``vehicle_sim`` never imports ``gcs``).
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
