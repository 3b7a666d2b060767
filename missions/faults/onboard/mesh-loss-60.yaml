# `swarmctl sim --onboard --faults missions/faults/onboard/mesh-loss-60.yaml`: every agent's
# mesh radio loses 60 % of what reaches it (each datagram, independently, per receiver). Each
# round's message goes three times, so a member's phase-1 message is missed about 0.6^3 = 22 %
# of the time: where a policy that reads message ages keeps the members it missed.
faults:
  mesh:
    - {vehicles: all, loss_pct: 60}
