# Faults for `swarmctl sim --faults missions/faults/supervision-drill.yaml` on the paper's
# 3-agent mission: each vehicle-side event a supervising controller must notice from what the
# vehicles report. Times are simulated seconds from the start of the SITL; the EKF needs about
# 40 s after boot before the agents can arm (SIM_EKF_READY_S), so they are in the air from
# about 50 s. See sitl/README.md for what each fault does.
faults:
  mode_changes:               # a pilot flips agent 1's RC mode switch to LOITER
    - {vehicle: 1, at_s: 70, mode: LOITER}
  telemetry_stops:            # agent 2 stops streaming (HEARTBEAT goes on) until re-requested
    - {vehicle: 2, at_s: 80}
  battery:                    # agent 3's battery failsafe: BATT_FS_LOW_ACT (RTL by default)
    - {vehicle: 3, at_s: 100, level: low}
  reboots:                    # agent 2's autopilot reboots in the air: it falls, boots on the ground
    - {vehicle: 2, at_s: 120, down_s: 2}
