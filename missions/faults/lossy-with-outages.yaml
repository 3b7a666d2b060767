# Faults for `swarmctl sim --faults missions/faults/lossy-with-outages.yaml` on the paper's
# 3-agent mission: a lossy radio for everyone, agent 2 out of contact for 30 s mid-flight and
# back again, and target T2's radio link dropping for 20 s. Times are simulated seconds from
# the start of the SITL (takeoff ends about 12 s in; decisions follow every 5 s).
faults:
  links:
    - {vehicles: all, loss_pct: 10, latency_ms: 20, jitter_ms: 10}
  cuts:
    - {vehicles: [2], at_s: 100, restore_s: 130}
    - {vehicles: [102], at_s: 160, restore_s: 180}
