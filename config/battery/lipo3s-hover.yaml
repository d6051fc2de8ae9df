# Battery voltage model F(t): pack voltage (V) against runtime (s), for gcs.
# F(t) = sum_k coefficients[k] * s**k, s = (2 t - t0 - t1) / (t1 - t0), on window_s.
kind: polynomial
degree: 9
variable: s = (2 t - t0 - t1) / (t1 - t0)
window_s:
- 0.0
- 1056.0
coefficients:
- 11.528973232984205
- -0.39972021582142386
- -0.24642391901317873
- -0.18586579250550292
- -0.32985477819966724
- -0.6099057045654289
- 0.5251181677116582
- 0.603921772571653
- -0.38540935574568685
- -0.6827099907025348
fit:
  rmse_v: 0.0008257989028911712
  max_abs_error_v: 0.006723416714091712
  monotone: true
  n_samples: 1057
reference_times_s:
  12.0: 67.497
  11.5: 564.613
  11.0: 880.354
  10.5: 989.29
  10.0: 1042.467
  9.9: 1050.169
source:
  file: lipo3s-hover-discharge.csv
  sha256: 07d29a383eac28c54f9266fbfbc4d760dabdeab42cc0ba6da1e7e00f4c8732b7
  note: 'Default 3S LiPo hover model: fit of the bundled Tremblay-Dessaint hover discharge
    (gcs/data/README.md), trimmed below 9.8 V so that v_empty = 9.9 V is inside the
    window (degree-9 least-squares fit of columns ''t_s'', ''V_pack'', made by `gcs
    battery fit gcs/data/lipo3s-hover-discharge.csv --out config/battery/lipo3s-hover.yaml
    --v-min 9.8`)'
