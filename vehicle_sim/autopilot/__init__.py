"""The autopilot personality of a simulated vehicle: what ArduCopter or PX4 firmware decides.

- `personality`: the firmware tables (HEARTBEAT id, custom modes, base_mode flags, parameter names,
  refusal results, default streams) as data; `FlightMode`; the MAV_RESULT codes.
- `machine`: `Autopilot`, the mode/arm state machine (requests -> MAV_RESULT; per physics step
  `update(now_s, dyn)` -> the `physics.dynamics.Command` to fly).
- `failsafe`: `Failsafes`, the checks run once per physics step with the time and the vehicle state
  (battery today; the home of GCS-loss, fence and timer failsafes to come).
- `commands`: the MAVLink handlers that turn commands, setpoints and parameter requests into
  `Autopilot` requests (dispatch tables `COMMANDS`, `MESSAGES`).
It imports `vehicle_sim.physics`, `params`, `protocol`, `geo` and the MAVLink dialect, never the vehicle,
the telemetry, the runner, sockets, asyncio or clocks; every time is handed in.
"""
