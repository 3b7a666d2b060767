# Three hundred simulated copters bridging the paper's two ground radios over 2 km x 2 km.
#
# A large two-target mission that `swarmctl sim` flies today: 300 agents declared by two
# `grid:` generators on two MAVLink networks (150 system ids each; `sim` serves one link per
# network), two altitude bands shared by agents that stay horizontally apart, and the
# two-target heuristic. `swarmctl mission check missions/swarm-300.yaml` shows what the
# generators expand to. The heuristic's exact assignment is O(n^3): at 300 agents a decision
# takes about 0.2 s in the dev build, so fly it at a modest speedup (the decision deadline is
# half a period of the run's clock), e.g. `swarmctl sim --mission missions/swarm-300.yaml
# --speedup 4 --serve 127.0.0.1:8080`.
name: swarm-300

map:
  origin: {lat: -35.363261, lon: 149.165230, alt: 584.0}   # WGS84 of the map's (0,0) corner (south-west)
  size_m: [2000.0, 2000.0]                                # east, north

task:
  comm_range: 0.06            # normalized: 120 m on this map
  step: 0.0075                # normalized: 15 m per decision
  episode_steps: 100
  decision_period_s: 5.0
  target_separation: [0.4, 0.7]

# Two grids of 15 x 10 pads, 100 m x 60 m apart, 6 m from each other: each grid flies in its
# own band.
agents:
  - grid: {count: 150, columns: 15, first_base: [0.10, 0.20], spacing: [0.05, 0.03], link: sim, first_network: 0}
  - grid: {count: 150, columns: 15, first_base: [0.103, 0.20], spacing: [0.05, 0.03], link: sim, first_network: 1}

bands:
  altitudes_m: [30, 45]
  min_horizontal_separation_m: 10

targets:
  nodes:
    - {sysid: 201, link: sim}
    - {sysid: 202, link: sim}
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
