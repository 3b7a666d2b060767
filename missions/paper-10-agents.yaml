# The paper's setup with ten agents: the default column of swarmctl eval --agents 10
# (x = 0.1, y from 0.07 to 0.97 every 0.1), one flight layer each (20 to 56 m), two moving
# targets, the 300 m x 300 m map of paper-3-agents. `swarmctl sim --episodes N --mission
# missions/paper-10-agents.yaml` flies the scenarios `swarmctl eval --agents 10` scores.
name: paper-10-agents

map:
  origin: {lat: -35.363261, lon: 149.165230, alt: 584.0}
  size_m: [300.0, 300.0]

task:
  comm_range: 0.25
  step: 0.05
  episode_steps: 100
  decision_period_s: 5.0

agents:                      # the default column for ten: x = 0.1, y from 0.07 to 0.97
  - {sysid: 1, link: sim, base: [0.1, 0.07], altitude_m: 20}
  - {sysid: 2, link: sim, base: [0.1, 0.17], altitude_m: 24}
  - {sysid: 3, link: sim, base: [0.1, 0.27], altitude_m: 28}
  - {sysid: 4, link: sim, base: [0.1, 0.37], altitude_m: 32}
  - {sysid: 5, link: sim, base: [0.1, 0.47], altitude_m: 36}
  - {sysid: 6, link: sim, base: [0.1, 0.57], altitude_m: 40}
  - {sysid: 7, link: sim, base: [0.1, 0.67], altitude_m: 44}
  - {sysid: 8, link: sim, base: [0.1, 0.77], altitude_m: 48}
  - {sysid: 9, link: sim, base: [0.1, 0.87], altitude_m: 52}
  - {sysid: 10, link: sim, base: [0.1, 0.97], altitude_m: 56}

targets:
  nodes:
    - {sysid: 101, link: sim}
    - {sysid: 102, link: sim}
  motion: {kind: random-walk}
  seed: 0

policy: heuristic
fallback: heuristic

geofence:
  max_altitude_m: 60

end_action: rtl
