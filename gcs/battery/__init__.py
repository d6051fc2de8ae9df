"""The battery on the ground side (SPEC §4-5): the fitted voltage model F(t) and its inverse
(``model``), travel-time budgets and the critical voltage of eq 24 (``budget``), the dv/dt
estimate (``slope``), pack health and the scaled fail-safe budget (``health``), the filter every
voltage sample passes (``voltage_filter``), and model files (``files``, the one module here that
reads or writes a file). Imports ``gcs.common``, numpy and scipy; never MAVLink, sockets, clocks
or asyncio; yaml only in ``files``."""
