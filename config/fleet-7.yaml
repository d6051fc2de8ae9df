# The paper's persistent-surveillance fleet (SPEC §6): 7 identical quadrotors, 6 covering and one
# waiting docked. Homes (= base stations, where packs are swapped) are 1 m south of the 3:2 region
# (4.854 m x 3.236 m), spaced 0.7 m along its southern edge.
# Run: vehicle-sim --fleet config/fleet-7.yaml --gcs 127.0.0.1:14550 [--shared-port 14560]
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 0.0}
seed: 7
defaults:
  personality: arducopter
  battery: {capacity_scale: 1.0, voltage_bias_v: 0.0}
vehicles:
  - {system_id: 1, home: {ned_m: [-1.0, 0.327]}}
  - {system_id: 2, home: {ned_m: [-1.0, 1.027]}}
  - {system_id: 3, home: {ned_m: [-1.0, 1.727]}}
  - {system_id: 4, home: {ned_m: [-1.0, 2.427]}}
  - {system_id: 5, home: {ned_m: [-1.0, 3.127]}}
  - {system_id: 6, home: {ned_m: [-1.0, 3.827]}}
  - {system_id: 7, home: {ned_m: [-1.0, 4.527]}}
