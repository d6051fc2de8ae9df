"""The mission state machine, pure: one ``VehicleMission`` per vehicle (``vehicle``: phases, step
programs, retries) under the fleet scheduler ``MissionPlanner`` (``planner``: staggered launch,
standby release, hand-over, the end), and their value types (``types``: phases, actions,
observations, events). Observations in, actions and events out, time passed in. Imports
``gcs.common``, ``gcs.battery`` and ``gcs.config.schema``; no MAVLink, I/O, clocks or asyncio."""
