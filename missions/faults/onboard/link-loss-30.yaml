# `swarmctl sim --faults missions/faults/onboard/link-loss-30.yaml`: the ground station's
# links lose 30 % of frames both ways: the GCS-computed mode's counterpart of mesh-loss-30
# (BENCHMARKS.md, onboard table).
faults:
  links:
    - {vehicles: all, loss_pct: 30}
