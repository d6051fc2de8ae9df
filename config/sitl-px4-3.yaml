# demo-3's geometry flown by 3 PX4 v1.14.3 SIH instances (the real-firmware suite, README "Real
# SITL"): 2 vehicles cover, 1 waits docked, 3 cycles each (launch, cover, low-voltage return,
# dock, relaunch). Start the instances with
#   gcs sitl up --config config/sitl-px4-3.yaml --firmware px4 --source PX4_TREE [--speedup N]
# and fly them with `gcs run --config config/sitl-px4-3.yaml [--speedup N]` (the same N).
# The pack is SIH's simulated one (3S, BAT1_V_CHARGED = charged_voltage_v / 3, BAT1_V_EMPTY =
# v_empty_v / 3, linear over SIM_BAT_DRAIN armed seconds, refilled on disarm: the swap).
mission:
  duration_s: null
  cycles: 3
  control_rate_hz: 10
  launch_interval_s: 10
  swap_s: 5
  field_count: 2
  charged_voltage_v: 12.0
  shutdown: return
  swap_radius_m: 1.5             # PX4's (SIH lands ~1 m off), not 5 x arrive_radius_m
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
  # PX4 SIH's position (EKF2 on simulated GPS) wanders 0.13-0.28 m (std) around a vehicle held
  # still, correlated over ~3 s: an access point is reached within 0.1 m by chance only
  arrive_radius_m: 0.4
link:
  connection: "udpin:127.0.0.1:14550"
  gcs_system_id: 255
  heartbeat_timeout_s: 3.0
  telemetry_rate_hz: 10
battery_model: battery/lipo3s-hover.yaml
vehicles:
  - {system_id: 1, access_ned_m: [0.0, 1.618], base_ned_m: [-1.0, 1.618], altitude_m: 2.0, speed_limit_m_s: 1.0, autopilot: px4}
  - {system_id: 2, access_ned_m: [1.618, 4.854], base_ned_m: [1.618, 5.854], altitude_m: 2.0, speed_limit_m_s: 1.0, autopilot: px4}
  - {system_id: 3, access_ned_m: [3.236, 2.427], base_ned_m: [4.236, 2.427], altitude_m: 2.0, speed_limit_m_s: 1.0, autopilot: px4}
