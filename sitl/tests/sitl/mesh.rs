//! The mesh radio: delivery by range from the simulated positions, the mesh faults, the
//! ground radios' beacons, over real loopback sockets in stepped mode.

use bridging::Point;
use std::net::UdpSocket;
use std::time::Duration;
use swarm_mesh::{MeshMessage, TargetPosition};
use swarm_sitl::fault::{LinkCut, LinkFault, Selector};
use swarm_sitl::mesh::{MeshAir, MeshSpec};
use swarm_sitl::{FaultConfig, Sitl, SitlConfig, VehicleId, CMAC};

fn id(sysid: u8) -> VehicleId {
    VehicleId { network: 0, sysid }
}

/// Three listening radios on a line, 0.2 apart, and a ground radio next to the first.
fn line() -> Vec<Option<Point>> {
    vec![Some(Point::new(0.1, 0.5)), Some(Point::new(0.3, 0.5)), Some(Point::new(0.5, 0.5)), Some(Point::new(0.04, 0.5))]
}

fn air(faults: &FaultConfig) -> MeshAir {
    let radios = [Some((id(1), true)), Some((id(2), true)), Some((id(3), true)), Some((id(4), false))];
    MeshAir::new(0.25, &radios, &[(3, 0)], 1_000_000, faults, 7)
}

#[test]
fn a_broadcast_reaches_only_the_radios_in_range_of_the_sender() {
    let mut a = air(&FaultConfig::default());
    a.transmit(0, 1, b"from the middle", &line());
    assert_eq!(a.take_due(0, 0), vec![b"from the middle".to_vec()]);
    assert_eq!(a.take_due(0, 2), vec![b"from the middle".to_vec()]);
    assert!(a.take_due(0, 1).is_empty(), "a radio does not hear itself");
    a.transmit(0, 0, b"from the end", &line());
    assert_eq!(a.take_due(0, 1).len(), 1);
    assert!(a.take_due(0, 2).is_empty(), "0.4 away: out of range");
    // The ground radio only transmits.
    a.transmit(0, 0, b"x", &line());
    assert!(a.take_due(0, 3).is_empty());
    assert_eq!((a.stats.sent[0], a.stats.sent_bytes[1]), (2, 15));
}

#[test]
fn ground_radios_beacon_their_position_once_per_period() {
    let mut a = air(&FaultConfig::default());
    let geo = [(0, 0, 0), (0, 0, 0), (0, 0, 0), (-353_600_000, 1_491_600_000, 584_000)];
    a.beacon(0, &geo, &line());
    a.beacon(500_000, &geo, &line());
    a.beacon(1_000_000, &geo, &line());
    let got = a.take_due(1_000_000, 0);
    assert_eq!(got.len(), 2, "beacons at 0 s and 1 s");
    let mut rejected = [0; 6];
    let msgs = swarm_mesh::decode(&got[0], &mut rejected);
    assert_eq!(msgs.len(), 1);
    assert_eq!(msgs[0].0.system_id, 4);
    assert_eq!(msgs[0].1, MeshMessage::Target(TargetPosition { age_ms: 0, lat: -353_600_000, lon: 1_491_600_000, alt: 584_000, target: 0, hops: 0 }));
    assert!(a.take_due(1_000_000, 1).is_empty(), "0.26 away from the ground radio: out of range");
}

#[test]
fn mesh_faults_lose_delay_and_cut_per_receiver() {
    let faults = FaultConfig {
        mesh: vec![LinkFault { vehicles: Selector::Some(vec![swarm_sitl::fault::VehicleRef(id(1))]), loss_pct: 100.0, ..Default::default() }, LinkFault { vehicles: Selector::Some(vec![swarm_sitl::fault::VehicleRef(id(3))]), latency_ms: 200.0, ..Default::default() }],
        mesh_cuts: vec![LinkCut { vehicles: Selector::Some(vec![swarm_sitl::fault::VehicleRef(id(2))]), at_s: 1.0, restore_s: Some(2.0) }],
        ..Default::default()
    };
    faults.validate().unwrap();
    let mut a = air(&faults);
    a.transmit(0, 1, b"m", &line());
    assert!(a.take_due(10_000_000, 0).is_empty(), "vehicle 1 loses everything");
    assert_eq!(a.stats.dropped[0], 1);
    assert!(a.take_due(199_999, 2).is_empty(), "vehicle 3 hears it 200 ms later");
    assert_eq!(a.take_due(200_000, 2).len(), 1);
    a.transmit(1_500_000, 0, b"cut", &line());
    a.transmit(2_000_000, 0, b"back", &line());
    assert_eq!(a.take_due(2_000_000, 1), vec![b"back".to_vec()], "vehicle 2's radio is out from 1 s to 2 s");
}

#[test]
fn mesh_faults_are_checked_like_link_faults() {
    let bad = FaultConfig { mesh: vec![LinkFault { loss_pct: 120.0, ..Default::default() }], ..Default::default() };
    assert!(bad.validate().unwrap_err().to_string().contains("mesh[0].loss_pct"));
    let f = FaultConfig::from_yaml("faults:\n  mesh:\n    - loss_pct: 30\n  mesh_cuts:\n    - at_s: 5\n").unwrap();
    assert_eq!((f.mesh[0].loss_pct, f.mesh_cuts[0].at_s), (30.0, 5.0));
    assert_eq!(f.summary(), "1 mesh fault, 1 mesh cut");
}

/// The mesh of `t`'s map and ground radios, beaconing every simulated second or not at all.
fn spec(t: &swarm_sitl::TargetsSpec, range: f64, sitl_beacons: bool) -> MeshSpec {
    MeshSpec { range, map_origin: t.map_origin, map_size_m: t.map_size_m, ground_radios: t.nodes.iter().map(|&(slot, id)| (slot as u8, id)).collect(), beacon_period_s: 1.0, sitl_beacons }
}

#[test]
fn the_sitl_carries_the_mesh_on_loopback_sockets_by_range() {
    let mut cfg = SitlConfig::swarm(3, true, CMAC, 0);
    cfg.endpoints = swarm_sitl::Endpoints::loopback_any();
    let t = cfg.targets.as_ref().unwrap();
    let map = t.map();
    let places: Vec<Point> = cfg.vehicles.iter().map(|v| map.geo_to_map(v.home)).collect();
    // A range that includes agent 1 but not agent 2, seen from agent 0.
    let (d1, d2) = (places[0].dist(places[1]), places[0].dist(places[2]));
    assert!(d1 < d2, "the paper's layout: {places:?}");
    cfg.mesh = Some(spec(t, (d1 + d2) / 2.0, true));
    let mut sitl = Sitl::bind(cfg).unwrap();
    let (radios, ground): (Vec<&swarm_sitl::mesh::MeshEndpoint>, Vec<_>) = sitl.mesh_endpoints().iter().partition(|r| !r.ground);
    assert_eq!(radios.len(), 3, "one radio per copter");
    assert_eq!(ground.iter().map(|r| r.id.sysid).collect::<Vec<_>>(), [4, 5], "and one per target's ground radio");
    let companions: Vec<UdpSocket> = radios
        .iter()
        .map(|r| {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            s.connect(r.addr).unwrap();
            s
        })
        .collect();
    // Each companion says hello, so its radio knows where to deliver.
    for (i, c) in companions.iter().enumerate() {
        c.send(&[b'a' + i as u8]).unwrap();
    }
    sitl.step(Duration::from_millis(10));
    let mut buf = [0u8; 2048];
    let drain = |c: &UdpSocket, buf: &mut [u8]| {
        c.set_nonblocking(true).unwrap();
        let mut got = Vec::new();
        while let Ok(n) = c.recv(buf) {
            got.push(buf[..n].to_vec());
        }
        c.set_nonblocking(false).unwrap();
        got
    };
    let heard0 = drain(&companions[0], &mut buf);
    let heard2 = drain(&companions[2], &mut buf);
    assert!(heard0.contains(&b"b".to_vec()), "agent 0 hears agent 1: {heard0:?}");
    assert!(!heard0.contains(&b"c".to_vec()) && !heard2.contains(&b"a".to_vec()), "agents 0 and 2 are out of range");
    // The ground radios beaconed at t = 0 s: whoever is in range of a target got its position.
    let stats = sitl.mesh_stats().unwrap();
    assert_eq!(stats.sent[..3], [1, 1, 1]);
    assert!(stats.sent[3] == 1 && stats.sent[4] == 1, "each ground radio beaconed once: {stats:?}");
}

/// As in the field: the SITL's ground radios beacon nothing themselves; what a beacon process
/// writes to a ground radio's socket is transmitted from the target's position.
#[test]
fn with_external_beacons_a_ground_radio_transmits_what_is_written_to_it() {
    let mut cfg = SitlConfig::swarm(3, true, CMAC, 0);
    cfg.endpoints = swarm_sitl::Endpoints::loopback_any();
    let t = cfg.targets.as_ref().unwrap();
    cfg.mesh = Some(spec(t, 2.0, false));
    let mut sitl = Sitl::bind(cfg).unwrap();
    let open = |addr| {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.connect(addr).unwrap();
        s.set_nonblocking(true).unwrap();
        s
    };
    let (copters, ground): (Vec<swarm_sitl::mesh::MeshEndpoint>, Vec<_>) = sitl.mesh_endpoints().iter().copied().partition(|r| !r.ground);
    let companions: Vec<UdpSocket> = copters.iter().map(|r| open(r.addr)).collect();
    for c in &companions {
        c.send(b"hello").unwrap();
    }
    let beacon = open(ground[0].addr);
    sitl.step(Duration::from_millis(10));
    let stats = sitl.mesh_stats().unwrap().clone();
    assert_eq!(stats.sent[ground[0].place] + stats.sent[ground[1].place], 0, "no beacon of the SITL's own: {stats:?}");
    for c in &companions {
        let mut buf = [0u8; 64];
        while c.recv(&mut buf).is_ok() {}
    }
    beacon.send(b"where the target is").unwrap();
    sitl.step(Duration::from_millis(10));
    for (i, c) in companions.iter().enumerate() {
        let mut buf = [0u8; 64];
        let mut got = Vec::new();
        while let Ok(n) = c.recv(&mut buf) {
            got.push(buf[..n].to_vec());
        }
        assert!(got.contains(&b"where the target is".to_vec()), "copter {i} hears the ground radio: {got:?}");
    }
    assert_eq!(sitl.mesh_stats().unwrap().sent[ground[0].place], 1);
}

/// `swarm-sitl --mesh`: each vehicle's line gives its radio's address; the flags refuse what
/// they cannot do.
#[test]
fn swarm_sitl_prints_each_vehicles_mesh_radio_and_refuses_a_mesh_without_a_mission() {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    let mission = concat!(env!("CARGO_MANIFEST_DIR"), "/../missions/paper-3-agents.yaml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_swarm-sitl"))
        .args(["--mission", mission, "--mesh", "--external-beacons", "--no-tcp", "--udp-base", "0", "--duration", "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("swarm-sitl runs");
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            let ready = line == "READY";
            let _ = tx.send(line);
            if ready {
                break;
            }
        }
    });
    let mut lines = Vec::new();
    loop {
        let line = rx.recv_timeout(Duration::from_secs(30)).expect("swarm-sitl prints its endpoints and READY within 30 s");
        if line == "READY" {
            break;
        }
        lines.push(serde_json::from_str::<serde_json::Value>(&line).unwrap());
    }
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(lines.len(), 5, "three copters and two targets: {lines:?}");
    for l in &lines {
        let mesh = l["mesh"].as_str().unwrap_or_else(|| panic!("no mesh radio: {l}"));
        assert!(mesh.parse::<std::net::SocketAddr>().is_ok_and(|a| a.port() != 0), "{l}");
    }
    let refused = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_swarm-sitl")).args(args).output().unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (code, err) = refused(&["--mesh", "--duration", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--mesh needs --mission"), "{err}");
    let (code, err) = refused(&["--external-beacons", "--duration", "0"]);
    assert_eq!(code, Some(2), "{err}");
}
