# `swarmctl sim --faults missions/faults/onboard/gcs-link-cut.yaml`: every vehicle's link to the
# ground station is cut for the whole flight. The GCS-computed mode cannot fly at all; the
# onboard mode has no ground-station link to cut (BENCHMARKS.md, onboard table).
faults:
  cuts:
    - {vehicles: all, at_s: 0}
