# A thousand simulated copters joining twenty ground radios over a 4 km x 4 km area.
#
# Issue 10's scale mission: 1000 agents declared by four `grid:` generators (one per MAVLink
# network, 250 system ids each), 20 simulated targets on a fifth network (1020 vehicles do
# not fit in four networks of 254 system ids), and four altitude bands shared by agents that
# stay horizontally apart. `swarmctl mission check missions/swarm-1000.yaml` shows what the
# generators expand to and how the bands hold the agents; `swarmctl eval --agents 1000
# --targets 20` runs the task model at this size; `swarmctl sim --mission
# missions/swarm-1000.yaml` flies it against the bundled SITL (BENCHMARKS.md says how fast).
name: swarm-1000

map:
  origin: {lat: -35.363261, lon: 149.165230, alt: 584.0}   # WGS84 of the map's (0,0) corner (south-west)
  size_m: [4000.0, 4000.0]                                # east, north

task:
  comm_range: 0.05            # normalized: 200 m on this map
  step: 0.005                 # normalized: 20 m per decision
  episode_steps: 100
  decision_period_s: 5.0      # 20 m (28 m diagonally) in 5 s
  target_separation: [0.08, 0.3]   # no two radios closer than 320 m; each within 1.2 km of the one before it

# The four grids cover the map with 25 x 10 pads, 160 m x 400 m apart. The grids sit 3 m
# apart from each other (9 m from the first to the last), so no two agents of a pad can share
# a band (10 m): each grid gets its own band, as `mission check` shows.
agents:
  - grid: {count: 250, columns: 25, first_base: [0.020, 0.05], spacing: [0.04, 0.1], link: sim, first_network: 0}
  - grid: {count: 250, columns: 25, first_base: [0.02075, 0.05], spacing: [0.04, 0.1], link: sim, first_network: 1}
  - grid: {count: 250, columns: 25, first_base: [0.0215, 0.05], spacing: [0.04, 0.1], link: sim, first_network: 2}
  - grid: {count: 250, columns: 25, first_base: [0.02225, 0.05], spacing: [0.04, 0.1], link: sim, first_network: 3}

bands:
  altitudes_m: [30, 40, 50, 60]
  min_horizontal_separation_m: 10

targets:
  nodes:
    - {sysid: 1, network: 4, link: sim}
    - {sysid: 2, network: 4, link: sim}
    - {sysid: 3, network: 4, link: sim}
    - {sysid: 4, network: 4, link: sim}
    - {sysid: 5, network: 4, link: sim}
    - {sysid: 6, network: 4, link: sim}
    - {sysid: 7, network: 4, link: sim}
    - {sysid: 8, network: 4, link: sim}
    - {sysid: 9, network: 4, link: sim}
    - {sysid: 10, network: 4, link: sim}
    - {sysid: 11, network: 4, link: sim}
    - {sysid: 12, network: 4, link: sim}
    - {sysid: 13, network: 4, link: sim}
    - {sysid: 14, network: 4, link: sim}
    - {sysid: 15, network: 4, link: sim}
    - {sysid: 16, network: 4, link: sim}
    - {sysid: 17, network: 4, link: sim}
    - {sysid: 18, network: 4, link: sim}
    - {sysid: 19, network: 4, link: sim}
    - {sysid: 20, network: 4, link: sim}
  motion: {kind: random-walk}
  seed: 0

policy: heuristic-tree
fallback: hold

geofence:
  min: [0.0, 0.0]
  max: [1.0, 1.0]
  min_altitude_m: 10
  max_altitude_m: 80

end_action: rtl
