# The paper's task with five agents: more relays than the two that targets 0.5-0.7 apart
# need at range 0.25, so the chain has slack to absorb the targets' moves.
name: paper-5-agents

map:
  origin: {lat: -35.363261, lon: 149.165230, alt: 584.0}
  size_m: [300.0, 300.0]

task:
  comm_range: 0.25
  step: 0.05
  episode_steps: 100
  decision_period_s: 5.0

agents:                      # the default column for five: x = 0.1, y from 0.32 to 0.72
  - {sysid: 1, link: sim, base: [0.1, 0.32], altitude_m: 20}
  - {sysid: 2, link: sim, base: [0.1, 0.42], altitude_m: 24}
  - {sysid: 3, link: sim, base: [0.1, 0.52], altitude_m: 28}
  - {sysid: 4, link: sim, base: [0.1, 0.62], altitude_m: 32}
  - {sysid: 5, link: sim, base: [0.1, 0.72], altitude_m: 36}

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
