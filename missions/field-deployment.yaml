# A field deployment: real aircraft over real links. Edit before flying!
#
# Check it with `swarmctl mission check missions/field-deployment.yaml`, then fly it with
# `swarmctl fly --mission missions/field-deployment.yaml`. Every field is shown; the ones
# marked "default" may be left out.
name: field-deployment

map:
  # The south-west corner of the operating area (WGS84, altitude AMSL in metres). The map's
  # x axis points east, y north; the task's normalized [0,1]^2 is stretched over size_m.
  origin: {lat: 50.7235, lon: 7.0740, alt: 160.0}
  size_m: [500.0, 400.0]           # east, north

task:
  comm_range: 0.25                 # default; normalized units of the map (here 125 m east)
  step: 0.05                       # default; 25 m east / 20 m north per decision
  episode_steps: 100               # default
  decision_period_s: 6.0           # allow 25 m at 5 m/s plus settling
  target_separation: [0.5, 0.7]    # default; only used by simulated targets
  diagonal: per-axis               # default; or `normalized`

agents:
  # Telemetry radio on a USB serial port (SiK radios default to 57600 baud).
  - sysid: 11
    link: serial:/dev/ttyUSB0:57600
    base: [0.05, 0.40]
    altitude_m: 30
  # Companion computer forwarding MAVLink to this ground station over Wi-Fi (mavlink-router
  # or MAVProxy `--out udp:GCS_IP:14551`): listen on 14551.
  - sysid: 12
    link: udpin:0.0.0.0:14551
    base: [0.05, 0.50]
    altitude_m: 35
  # A vehicle that listens itself (ArduPilot `SERIALn_PROTOCOL=2` over an IP radio): send to it.
  - sysid: 13
    link: udpout:192.168.10.13:14550
    base: [0.05, 0.60]
    altitude_m: 40
  # A simulated wingman in the same swarm (Live-Virtual-Constructive, as in the paper) is
  # an agent with `link: sim`; such a mission is flown with `swarmctl sim --mission FILE`,
  # which starts the bundled SITL for it and opens the real links as `fly` does:
  # - sysid: 14
  #   link: sim
  #   base: [0.05, 0.70]
  #   altitude_m: 45

targets:
  nodes:
    # The two ground radios report their GPS positions as MAVLink vehicles (e.g. a rover
    # autopilot or a MAVLink-speaking tracker), each on its own link.
    - {sysid: 201, link: "udpin:0.0.0.0:14601"}
    - {sysid: 202, link: "tcp:192.168.10.50:5760"}
  motion: {kind: random-walk}      # default; used only for targets with `link: sim`
  seed: 0                          # default

policy: heuristic                  # or a bundle: policies/dgn
fallback: heuristic                # takes over for an agent whose policy output is unusable

geofence:
  min: [0.0, 0.0]                  # default
  max: [1.0, 1.0]                  # default
  min_altitude_m: 15
  max_altitude_m: 80
  layer_separation_m: 5            # agents' altitudes must differ by at least this

end_action: rtl                    # or land; sent to every vehicle whenever swarmctl stops

gcs:                               # default: MAVProxy's 255/190
  sysid: 255                       # set MAV_GCS_SYSID (SYSID_MYGCS before 4.7) on every vehicle to this
  compid: 190

supervision:
  on_failsafe: release             # default; `resume` takes back an agent that a failsafe sent
                                   # home during a link outage, if it is still airborne
  min_agents: 2                    # fewer agents than this in the swarm: everyone gets end_action
  gcs_failsafe_check: refuse       # default warn; refuse to fly when a vehicle's GCS failsafe
                                   # (FS_GCS_ENABLE, MAV_GCS_SYSID) would not see this controller
