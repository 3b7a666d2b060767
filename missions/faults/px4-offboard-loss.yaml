# Faults for `swarmctl sim --faults missions/faults/px4-offboard-loss.yaml` on
# missions/paper-3-agents-px4.yaml: PX4's offboard loss against a pilot's switch. Times are
# simulated seconds from the start of the SITL (the agents are in the air from about 50 s).
#
# Agent 2's link is cut for 2 s: shorter than the controller's lost timeout (3 s), so the
# controller never sees it silent, but long enough that no setpoint reaches it for
# COM_OF_LOSS_T (1 s): PX4 leaves OFFBOARD for COM_OBL_RC_ACT's action (without RC,
# NAV_RCL_ACT's: AUTO.RTL) and reports CRITICAL in its HEARTBEAT. The controller must call that
# a failsafe. Agent 1's pilot flips to LOITER (AUTO.LOITER) with the link up: a pilot's switch,
# never fought.
faults:
  mode_changes:
    - {vehicle: 1, at_s: 70, mode: LOITER}
  cuts:
    - {vehicles: [2], at_s: 100, restore_s: 102}
