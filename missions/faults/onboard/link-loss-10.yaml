# `swarmctl sim --faults missions/faults/onboard/link-loss-10.yaml`: the ground station's
# links lose 10 % of frames both ways: the GCS-computed mode's counterpart of mesh-loss-10
# (BENCHMARKS.md, onboard table).
faults:
  links:
    - {vehicles: all, loss_pct: 10}
