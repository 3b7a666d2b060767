# Six agents joining three moving ground radios: the smallest mission past the paper's two
# targets, flown by `swarmctl sim --mission missions/three-targets-6-agents.yaml`.
#
# The paper's map, range and step; the targets walk as in the paper, no two closer than 90 m
# and each within 150 m of the one before it. The six agents share one altitude band at
# 20 m, 18 m apart at their bases: the controller holds back any waypoint that would bring two
# of them closer than 15 m (`waypoints_held_back` in the report); a second band at 30 m takes
# what the first cannot. Coverage counts the decisions at which all three targets are joined;
# the report adds the share of target pairs connected.
name: three-targets-6-agents

map:
  origin: {lat: -35.363261, lon: 149.165230, alt: 584.0}   # WGS84 of the map's (0,0) corner (south-west)
  size_m: [300.0, 300.0]                                  # east, north

task:
  comm_range: 0.25          # normalized: 75 m on this map
  step: 0.05                # normalized: 15 m per decision
  episode_steps: 100
  decision_period_s: 5.0
  target_separation: [0.3, 0.5]

agents:
  - {sysid: 1, link: sim, base: [0.1, 0.37]}
  - {sysid: 2, link: sim, base: [0.1, 0.43]}
  - {sysid: 3, link: sim, base: [0.1, 0.49]}
  - {sysid: 4, link: sim, base: [0.1, 0.55]}
  - {sysid: 5, link: sim, base: [0.1, 0.61]}
  - {sysid: 6, link: sim, base: [0.1, 0.67]}

bands:
  altitudes_m: [20, 30]
  min_horizontal_separation_m: 15

targets:
  nodes:                     # T1, T2, T3: ground radios, simulated here
    - {sysid: 101, link: sim}
    - {sysid: 102, link: sim}
    - {sysid: 103, link: sim}
  motion: {kind: random-walk}
  seed: 0

policy: heuristic-tree
fallback: hold

geofence:
  min: [0.0, 0.0]
  max: [1.0, 1.0]
  min_altitude_m: 10
  max_altitude_m: 60

end_action: rtl
