# A short sweep for the README (gcs experiment sweep config/sweep-demo.yaml --out runs/sweep-demo):
# config/demo-3.yaml (2 vehicles cover, 1 waits docked, shrunk packs) for 90 mission seconds; the
# paper's energy-aware law against Lloyd's, on perfect links and on links that lose 10 % or 30 %
# of their datagrams, 3 seeds per cell (the seeds draw the losses: on perfect links the 3 runs
# of a cell are the same run).
base: demo-3.yaml
set:
  mission.duration_s: 90
axes:
  control.law: [paper, lloyd]
  fault: [none, loss10, loss30]
  sim.seed: {range: 3}
replicates: [sim.seed]
