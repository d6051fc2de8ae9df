# Three simulated vehicles, both personalities, on the default 3:2 region (4.854 m x 3.236 m).
# Homes (= base stations) sit 1 m south of the region, spread along its southern edge.
# Run: vehicle-sim --fleet config/fleet-3.yaml --gcs 127.0.0.1:14550
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 0.0}
seed: 1
defaults:
  personality: arducopter
  battery: {capacity_scale: 1.0, voltage_bias_v: 0.0}
vehicles:
  - system_id: 1
    personality: arducopter
    home: {ned_m: [-1.0, 0.8]}
  - system_id: 2
    personality: px4
    home: {ned_m: [-1.0, 2.427]}
  - system_id: 3
    personality: arducopter
    home: {ned_m: [-1.0, 4.054]}
    battery: {capacity_scale: 0.9}   # a slightly worn pack
