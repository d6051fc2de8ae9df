"""The mission state machine, pure: one ``VehicleMission`` per vehicle (``vehicle``: phases, step
programs, what a failed action means) under the fleet scheduler ``MissionPlanner`` (``planner``: staggered launch,
standby release, hand-over, the end), and their value types (``types``: phases, actions,
observations, events). Observations in, actions and events out, time passed in; each vehicle's
launch program is handed in (its autopilot profile), so no firmware is named here. Imports
``gcs.common``, ``gcs.battery`` and ``gcs.config.schema``; no MAVLink, I/O, clocks or asyncio."""
