# demo-3's geometry flown by three ArduCopter SITL instances (README "Flying real SITL"):
#   gcs sitl up --config config/sitl-3.yaml --binary ARDUPILOT/build/sitl/bin/arducopter   # terminal 1
#   gcs run --config config/sitl-3.yaml                                                    # terminal 2
# The instances' packs hold whatever voltage SIM_BATT_VOLTAGE says (12.0 V at boot): nothing drains,
# so a return needs a voltage forced through the bench link (tests/sitl do it); the mission covers
# until its duration and brings everyone home.
mission:
  duration_s: 300
  cycles: null
  control_rate_hz: 10
  launch_interval_s: 10
  swap_s: 5
  field_count: 2
  charged_voltage_v: 12.0
  shutdown: return
region:
  vertices_ned_m: [[0.0, 0.0], [0.0, 4.854], [3.236, 4.854], [3.236, 0.0]]
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 0.0}
density: {kind: uniform}
control:
  law: lloyd
  gamma: 1.0
  kappa: 1.0
  gamma_alpha: 10.0
  eps: 1.0e-3
  v_s_v: 11.0
  v_empty_v: 9.9
  margin_s: 30.0
  sensor_radius_m: 1.0
  arrive_radius_m: 0.1
link:
  connection: "udpin:127.0.0.1:14550"
  gcs_system_id: 255
  heartbeat_timeout_s: 3.0
  telemetry_rate_hz: 10
battery_model: battery/lipo3s-hover.yaml
vehicles:
  - {system_id: 1, access_ned_m: [0.0, 1.618], base_ned_m: [-1.0, 1.618], altitude_m: 2.0, speed_limit_m_s: 1.0, autopilot: arducopter}
  - {system_id: 2, access_ned_m: [1.618, 4.854], base_ned_m: [1.618, 5.854], altitude_m: 2.0, speed_limit_m_s: 1.0, autopilot: arducopter}
  - {system_id: 3, access_ned_m: [3.236, 2.427], base_ned_m: [4.236, 2.427], altitude_m: 2.0, speed_limit_m_s: 1.0, autopilot: arducopter}
