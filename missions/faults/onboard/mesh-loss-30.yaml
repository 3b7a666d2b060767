# `swarmctl sim --onboard --faults missions/faults/onboard/mesh-loss-30.yaml`: every agent's
# mesh radio loses 30 % of what reaches it (each datagram, independently, per receiver).
faults:
  mesh:
    - {vehicles: all, loss_pct: 30}
