# Faults for `swarmctl sim --faults missions/faults/px4-link-loss.yaml` on
# missions/paper-3-agents-px4.yaml: PX4's data-link loss with the GCS failsafe on
# (`swarmctl sim` sets NAV_DLL_ACT = 2, Return, as it sets ArduPilot's FS_GCS_ENABLE = 1).
# Times are simulated seconds from the start of the SITL (the agents fly from about 50 s).
#
# Agent 2's link is cut for 30 s in OFFBOARD: its setpoints stop, PX4 returns after
# COM_OF_LOSS_T (1 s), and the data-link loss after COM_DL_LOSS_T (10 s) keeps that return.
# The controller, hearing it again at 130 s in AUTO.RTL, records a failsafe during an outage.
# Agent 1's pilot flips to LOITER (AUTO.LOITER) at 70 s, not fought; its link is cut at
# 100 s: no setpoint stream to lose there, so only NAV_DLL_ACT brings it home (PX4's
# default, 0, would leave it hovering).
faults:
  mode_changes:
    - {vehicle: 1, at_s: 70, mode: LOITER}
  cuts:
    - {vehicles: [1, 2], at_s: 100, restore_s: 130}
