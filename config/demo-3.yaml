# A short 3-vehicle mission for tests and demos: 2 vehicles cover, 1 waits docked; the simulated
# packs are shrunk (capacity_scale) so a low-voltage return, a swap and a redeploy all happen within
# a few minutes. Vehicles 1-2 fly the ArduPilot personality, vehicle 3 PX4 (OFFBOARD).
# Mission frame: local NED, points are [north_m, east_m]; bases 1 m outside Q along the edge normal.
mission:
  duration_s: 420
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
  - {system_id: 3, access_ned_m: [3.236, 2.427], base_ned_m: [4.236, 2.427], altitude_m: 2.0, speed_limit_m_s: 1.0, autopilot: px4}
sim:
  speedup: 10.0
  seed: 3
  vehicles:
    1: {capacity_scale: 0.2, voltage_bias_v: 0.0}
    2: {capacity_scale: 0.25, voltage_bias_v: 0.0}
    3: {capacity_scale: 0.3, voltage_bias_v: 0.0}
