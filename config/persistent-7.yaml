# The paper's persistent-surveillance experiment (SPEC §6; Derenick, Michael, Kumar, IROS 2011).
# 7 vehicles, unit-disc sensors, a 3:2 rectangle of area 5 pi (4.854 m east x 3.236 m north);
# 6 enter one every 120 s, the 7th waits docked; each returning vehicle that reaches its access
# point releases a docked one with a fresh pack; swap 25 s; 12 cycles each (84 dockings).
# Mission frame: local NED, points are [north_m, east_m]. Access points x_E spread around the
# perimeter; each base station x_B sits 1 m outside Q along its edge's outward normal, so the
# x_B -> x_E lanes are short, orthogonal to the boundary and never cross.
mission:
  cycles: 12
  duration_s: null
  # 5 Hz: the laws' time constant is 2 / kappa = 2 s, so 10 steps per time constant. Measured
  # on the full experiment (lloyd, predictive): 10 Hz control and telemetry give the same mean
  # coverage to 3 digits (0.9509 vs 0.9507), 84/84 dockings both, at twice the CPU and twice
  # the radio traffic (benchmarks/mission.py: 170 s vs 79 s for the 4 hours).
  control_rate_hz: 5
  launch_interval_s: 120
  swap_s: 25
  field_count: 6
  charged_voltage_v: 12.0
  shutdown: return
  # predictive: release the standby vehicle from the battery model so that it enters as the
  # returning one leaves (mean coverage 0.951 vs 0.936 with the paper's reactive release; see
  # docs/results). `gcs experiment persistent --handover both` runs the two side by side.
  handover: predictive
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
  connection: "udpin:0.0.0.0:14550"
  gcs_system_id: 255
  heartbeat_timeout_s: 3.0
  telemetry_rate_hz: 5  # positions as often as the controller uses them
battery_model: battery/lipo3s-hover.yaml
vehicles:
  # south edge (north = 0): bases 1 m south
  - {system_id: 1, access_ned_m: [0.0, 0.800], base_ned_m: [-1.0, 0.800], altitude_m: 2.0, speed_limit_m_s: 1.0}
  - {system_id: 2, access_ned_m: [0.0, 2.427], base_ned_m: [-1.0, 2.427], altitude_m: 2.0, speed_limit_m_s: 1.0}
  - {system_id: 3, access_ned_m: [0.0, 4.054], base_ned_m: [-1.0, 4.054], altitude_m: 2.0, speed_limit_m_s: 1.0}
  # east edge (east = 4.854): base 1 m east
  - {system_id: 4, access_ned_m: [1.618, 4.854], base_ned_m: [1.618, 5.854], altitude_m: 2.0, speed_limit_m_s: 1.0}
  # north edge (north = 3.236): bases 1 m north
  - {system_id: 5, access_ned_m: [3.236, 3.236], base_ned_m: [4.236, 3.236], altitude_m: 2.0, speed_limit_m_s: 1.0}
  - {system_id: 6, access_ned_m: [3.236, 1.618], base_ned_m: [4.236, 1.618], altitude_m: 2.0, speed_limit_m_s: 1.0}
  # west edge (east = 0): base 1 m west
  - {system_id: 7, access_ned_m: [1.618, 0.0], base_ned_m: [1.618, -1.0], altitude_m: 2.0, speed_limit_m_s: 1.0}
sim:
  speedup: 1.0
  seed: 7
