# The paper's experimental setup (paper-3-agents.yaml) flown by PX4 autopilots: every agent
# pinned to `autopilot: px4` (the bundled SITL gives it PX4's personality; a real vehicle whose
# HEARTBEAT says otherwise is refused at preflight).
#
# Flown over ArduPilot's SITL default location (CMAC, Canberra):
# `swarmctl sim --mission missions/paper-3-agents-px4.yaml`.
name: paper-3-agents-px4

map:
  origin: {lat: -35.363261, lon: 149.165230, alt: 584.0}   # WGS84 of the map's (0,0) corner (south-west)
  size_m: [300.0, 300.0]                                  # east, north

task:
  comm_range: 0.25          # normalized: 75 m on this map
  step: 0.05                # normalized: 15 m per decision
  episode_steps: 100
  decision_period_s: 5.0    # a diagonal step (21 m) at ArduCopter's default WPNAV_SPEED (5 m/s), with acceleration
  target_separation: [0.5, 0.7]

agents:                      # the paper's base stations, one flight layer each
  - {sysid: 1, link: sim, base: [0.1, 0.42], altitude_m: 20, autopilot: px4}
  - {sysid: 2, link: sim, base: [0.1, 0.52], altitude_m: 25, autopilot: px4}
  - {sysid: 3, link: sim, base: [0.1, 0.62], altitude_m: 30, autopilot: px4}

targets:
  nodes:                     # T1, T2: ground radios, simulated here
    - {sysid: 101, link: sim}
    - {sysid: 102, link: sim}
  motion: {kind: random-walk}
  seed: 0

policy: heuristic
fallback: heuristic

geofence:
  min: [0.0, 0.0]
  max: [1.0, 1.0]
  min_altitude_m: 10
  max_altitude_m: 60

end_action: rtl
