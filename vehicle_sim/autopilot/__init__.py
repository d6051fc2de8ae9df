"""The autopilot personality of a simulated vehicle: what ArduCopter or PX4 firmware decides.

- `personality`: the firmware tables (HEARTBEAT id, custom modes, base_mode flags, parameter names
  and the firmware defaults of the failsafe and fence ones, refusal results, default streams) as
  data; `FlightMode`; the MAV_RESULT codes.
- `machine`: `Autopilot`, the mode/arm state machine (requests -> MAV_RESULT; per physics step
  `update(now_s, dyn)` -> the `physics.dynamics.Command` to fly; auto-disarm timers; the actions a
  failsafe takes, `enter_failsafe`).
- `failsafe`: `Failsafes`, the checks run once per physics step with the time and the vehicle state:
  battery (with ArduCopter's latch), GCS loss, geofence breach; the pre-arm checks they imply.
- `fence`: fence plan geometry and each firmware's breach bookkeeping (pure).
- `mission_protocol`: the MAVLink mission protocol for the mission, fence and rally plans.
- `commands`: the MAVLink handlers that turn commands, setpoints and parameter requests into
  `Autopilot` requests (dispatch tables `COMMANDS`, `MESSAGES`).
It imports `vehicle_sim.physics`, `params`, `protocol`, `geo` and the MAVLink dialect, never the vehicle,
the telemetry, the runner, sockets, asyncio or clocks; every time is handed in.
"""
