//! The onboard mode, one binary. Modules:
//!
//! * `parity`: with a perfect mesh, an agent's onboard DGN decision equals the ground
//!   station's per-agent DGN decision on the same positions, tick by tick; and what the int8
//!   latents of the mesh change.
//! * `construction`: an agent's decisions use nothing but its FC link and the mesh.
//! * `e2e`: `swarmctl sim --onboard` flies the 3-agent mission to its end.
//! * `field`: the field arrangement as processes: one `swarmctl agent` per UAV and one
//!   `swarmctl beacon` per ground radio, each with only its own links, against the SITL.

mod common;

use bridging::{Action, Env, Graph, Point, Policy, TaskConfig, World, ACTION_COUNT};
use std::path::Path;
use swarm_mesh::{NodeState, Phase, QuantizedLatent};
use swarmctl::agent::dgn::{self, Geometry, HeardAgent, Memory, Round};
use swarm_mission::MapFrame;

fn bundle() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/policies/dgn"))
}

/// A map point as a flight controller reports it: degE7, degE7, MSL mm.
fn report(frame: &MapFrame, p: Point, up: f64) -> [i32; 3] {
    let g = frame.map_to_geo(p, up);
    [(g.lat * 1e7).round() as i32, (g.lon * 1e7).round() as i32, (g.alt * 1e3).round() as i32]
}

mod parity {
    use super::*;

    /// One tick seen both ways: the ground station's world (positions as it maps the
    /// reports) and every agent's perfect-mesh view of it.
    struct Tick {
        world: World,
        graph: Graph,
        reports: Vec<[i32; 3]>,
    }

    fn tick(frame: &MapFrame, env_world: &World, range: f64) -> Tick {
        let n = env_world.agents.len();
        let mut reports = Vec::new();
        for (i, p) in env_world.agents.iter().enumerate() {
            reports.push(report(frame, *p, 20.0 + 5.0 * i as f64));
        }
        for t in env_world.targets.iter() {
            reports.push(report(frame, *t, 0.0));
        }
        let at: Vec<Point> = reports.iter().map(|r| dgn::to_map(frame, *r)).collect();
        let world = World { agents: at[..n].to_vec(), last_actions: env_world.last_actions.clone(), active: env_world.active.clone(), targets: vec![at[n], at[n + 1]], t: env_world.t };
        let graph = world.graph(range);
        Tick { world, graph, reports }
    }

    fn state(t: &Tick, i: usize, n: usize) -> NodeState {
        let r = t.reports[i];
        NodeState {
            decision: t.world.t as u32,
            lat: r[0],
            lon: r[1],
            alt: r[2],
            targets: [t.reports[n], t.reports[n + 1]],
            phase: Phase::Features,
            last_action: t.world.last_actions[i].index() as u8,
            degree: t.graph.neighbors(i).len() as u8,
            latent: QuantizedLatent { scale: 0.0, values: Vec::new() },
        }
    }

    /// Whether every agent in range of each target in `i`'s neighbourhood is also in range of
    /// `i` (then the agent's own computation of those targets' latents is the ground
    /// station's: module docs of `swarmctl::agent::dgn`).
    fn proxies_exact(t: &Tick, i: usize, n: usize) -> bool {
        t.graph.neighbors(i).iter().map(|&u| u as usize).filter(|&u| u >= n).all(|target| {
            t.graph.neighbors(target).iter().map(|&u| u as usize).all(|a| a == i || t.graph.neighbors(i).iter().any(|&v| v as usize == a))
        })
    }

    /// Runs `scenarios` episodes of the paper's task with the ground station's DGN deciding
    /// (and the environment moving by its actions); at every tick every agent also decides
    /// onboard from a perfect mesh (it hears exactly its graph neighbours). Returns
    /// `(decisions, equal, decisions with exact target proxies, equal among those)`.
    fn compare(scenarios: u64, quantized: bool) -> (usize, usize, usize, usize) {
        let m = common::paper_mission();
        let cfg = TaskConfig::paper(3);
        let n = 3;
        let mut gcs = dgn_runtime::DgnPolicy::load_for_task(bundle(), &cfg).unwrap();
        let agents: Vec<dgn_runtime::DgnPolicy> = (0..n).map(|_| dgn_runtime::DgnPolicy::load_for_task(bundle(), &cfg).unwrap()).collect();
        let geometry = Geometry { frame: m.frame.clone(), n_agents: n, range: cfg.comm_range, k: gcs.neighborhood_size(), observation: gcs.observation() };
        let (mut total, mut equal, mut exact, mut equal_exact) = (0, 0, 0, 0);
        for seed in 0..scenarios {
            let mut env = Env::new(cfg.clone(), seed).unwrap();
            gcs.reset(seed);
            let mut memories: Vec<Memory> = agents.iter().map(Memory::zeros).collect();
            while !env.is_done() {
                let t = tick(&m.frame, env.world(), cfg.comm_range);
                let mut out = vec![Ok(Action::HOLD); n];
                gcs.decide(&cfg, &t.world, &t.graph, &mut out);
                let ground: Vec<Action> = out.iter().map(|d| d.clone().unwrap()).collect();
                // Phase 1 on a perfect mesh: each agent hears its graph neighbours.
                let states: Vec<NodeState> = (0..n).map(|i| state(&t, i, n)).collect();
                let mut rounds = Vec::new();
                for i in 0..n {
                    let heard: Vec<HeardAgent> = t.graph.neighbors(i).iter().map(|&u| u as usize).filter(|&u| u < n).map(|u| HeardAgent { node: u, state: states[u].clone(), age: 0 }).collect();
                    let targets_heard: Vec<(usize, [i32; 3])> = t.graph.neighbors(i).iter().map(|&u| u as usize).filter(|&u| u >= n).map(|u| (u - n, t.reports[u])).collect();
                    let round = Round { geometry: &geometry, me: i, own: &states[i], heard: &heard, targets_heard: &targets_heard, targets_known: [t.reports[n], t.reports[n + 1]] };
                    rounds.push(round.latent(&agents[i]).unwrap());
                }
                // Phase 2: each agent's latent reaches its neighbours (int8 on the wire, or exact).
                for i in 0..n {
                    let latents: Vec<(usize, Vec<f32>)> = t
                        .graph
                        .neighbors(i)
                        .iter()
                        .map(|&u| u as usize)
                        .filter(|&u| u < n)
                        .map(|u| {
                            let l = &rounds[u].own_latent;
                            (u, if quantized { QuantizedLatent::quantize(l).dequantize() } else { l.clone() })
                        })
                        .collect();
                    let d = dgn::decide(&agents[i], &rounds[i], i, &latents, &mut memories[i]).unwrap();
                    assert!(d.dropped.is_empty(), "a perfect mesh drops no neighbour");
                    total += 1;
                    let same = d.action == ground[i];
                    equal += same as usize;
                    if proxies_exact(&t, i, n) {
                        exact += 1;
                        equal_exact += same as usize;
                        if !quantized {
                            // Not only the argmax: the very Q-values.
                            let q: [f32; ACTION_COUNT] = gcs.last_q_values()[i].unwrap();
                            assert_eq!(d.q, q, "seed {seed} tick {} agent {i}: onboard Q-values differ from the ground station's", t.world.t);
                        }
                    }
                }
                env.step(&ground);
            }
        }
        (total, equal, exact, equal_exact)
    }

    #[test]
    fn with_a_perfect_mesh_onboard_decisions_equal_the_ground_stations_tick_by_tick() {
        let (total, equal, exact, equal_exact) = compare(10, false);
        eprintln!("parity, exact latents: {equal}/{total} decisions equal; {equal_exact}/{exact} where every target's neighbours are heard");
        assert_eq!(total, 10 * 100 * 3);
        assert_eq!(equal_exact, exact, "where the target proxies are exact, every decision is the ground station's");
        assert!(exact * 10 >= total * 9, "the target proxies are exact for most decisions on the paper's task: {exact}/{total}");
    }

    #[test]
    fn int8_latents_on_the_mesh_change_few_decisions() {
        let (total, equal, exact, equal_exact) = compare(10, true);
        eprintln!("parity, int8 latents: {equal}/{total} decisions equal; {equal_exact}/{exact} where the target proxies are exact");
        assert!(equal_exact * 100 >= exact * 95, "int8 latents with a per-message scale keep at least 95 % of decisions: {equal_exact}/{exact}");
    }
}

mod construction {
    //! The mesh task's inputs are its arguments and nothing else: the mission's geometry, the
    //! policy, its mesh socket, its own position (from its FC link) and what its controller
    //! says of it (last action, relaying). The test holds every one of them: it plays the
    //! whole mesh on a loopback socket and the FC on a channel, and the decision the task
    //! publishes is exactly the pure computation over those inputs, Q-values and all; with
    //! nothing on the mesh it decides nothing (the local fallback flies). Paused clock: the
    //! phases fire at their simulated instants; datagrams are in the socket before the clock
    //! moves on (loopback).
    use super::*;
    use std::sync::{Arc, Mutex};
    use std::time::Duration;
    use swarm_mesh::{Header, MeshMessage, TargetPosition, MESH_COMPONENT};
    use swarmctl::agent::mesh_link::MeshSocket;
    use swarmctl::agent::runtime::{decide_at, latent_at, run_mesh, MeshConfig, Shared, COPIES};
    use tokio::time::Instant;

    const PERIOD: Duration = Duration::from_secs(5);

    /// Decision 1's `t0` plus `offset` plus `ms` (the rounds fall at the runtime's
    /// `latent_at` and `decide_at`).
    fn in_decision_1(offset: Duration, ms: u64) -> Duration {
        PERIOD + offset + Duration::from_millis(ms)
    }

    struct Mesh {
        test: tokio::net::UdpSocket,
        agent: std::net::SocketAddr,
        shared: Arc<Mutex<Shared>>,
        position: tokio::sync::watch::Sender<Option<[i32; 3]>>,
        stop: tokio::sync::oneshot::Sender<()>,
        task: tokio::task::JoinHandle<swarmctl::agent::runtime::MeshReport>,
        epoch: Instant,
    }

    async fn start(geometry: Geometry, sysids: Vec<u8>) -> Mesh {
        start_briefed(geometry, sysids, Vec::new()).await
    }

    /// With the mission's briefing of where the targets stand (`last_known`).
    async fn start_briefed(geometry: Geometry, sysids: Vec<u8>, briefed: Vec<Option<[i32; 3]>>) -> Mesh {
        let test = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let agent = socket.local_addr().unwrap();
        let mesh = MeshSocket { socket, dest: test.local_addr().unwrap(), counts: Default::default() };
        let shared = Arc::new(Mutex::new(Shared::default()));
        let (position, rx) = tokio::sync::watch::channel(None);
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let epoch = Instant::now();
        let cfg = MeshConfig { geometry, sysids, me: 0, period: PERIOD, time_scale: 1.0, epoch, index_offset: 0, signing: None, briefed, step: 0.05, target_separation: (0.5, 0.7) };
        let policy = dgn_runtime::DgnPolicy::load_for_task(bundle(), &TaskConfig::paper(3)).unwrap();
        let task = tokio::spawn(run_mesh(cfg, policy, mesh, rx, shared.clone(), async move {
            let _ = stop_rx.await;
        }));
        Mesh { test, agent, shared, position, stop, task, epoch }
    }

    impl Mesh {
        async fn send(&self, sysid: u8, msg: MeshMessage) {
            let bytes = msg.encode(Header { sequence: 0, system_id: sysid, component_id: MESH_COMPONENT });
            self.test.send_to(&bytes, self.agent).await.unwrap();
        }
        /// What the controller tells the task at each of its decisions: relaying, last action hold.
        fn controller_asks(&self) {
            let mut s = self.shared.lock().unwrap();
            s.own.relaying = true;
            s.own.last_action = 4;
            s.own.asked = Some(Instant::now());
        }
        async fn at(&self, t: Duration) {
            tokio::time::sleep_until(self.epoch + t).await;
            // Let the task take what is in its socket.
            for _ in 0..10 {
                tokio::task::yield_now().await;
            }
        }
        /// Every node message the agent broadcast so far.
        fn broadcasts(&self) -> Vec<NodeState> {
            let mut buf = [0u8; 2048];
            let mut out = Vec::new();
            while let Ok((n, _)) = self.test.try_recv_from(&mut buf) {
                let mut rejected = [0; 6];
                for (_, m) in swarm_mesh::decode(&buf[..n], &mut rejected) {
                    if let MeshMessage::Node(s) = m {
                        out.push(s);
                    }
                }
            }
            out
        }
    }

    fn geometry() -> Geometry {
        let m = common::paper_mission();
        // K and the observation layout are the shipped bundle's, whichever it is.
        let policy = dgn_runtime::DgnPolicy::load_for_task(bundle(), &TaskConfig::paper(3)).unwrap();
        Geometry { frame: m.frame.clone(), n_agents: 3, range: 0.25, k: policy.neighborhood_size(), observation: policy.observation() }
    }

    #[tokio::test(flavor = "current_thread", start_paused = true)]
    async fn an_agent_decides_from_its_fc_position_and_the_mesh_and_nothing_else() {
        let g = geometry();
        let f = &g.frame;
        let (me, other) = (report(f, Point::new(0.3, 0.5), 20.0), report(f, Point::new(0.45, 0.5), 25.0));
        let (t1, t2) = (report(f, Point::new(0.1, 0.5), 0.0), report(f, Point::new(0.7, 0.5), 0.0));
        let mesh = start(g.clone(), vec![1, 2, 3]).await;
        mesh.position.send(Some(me)).unwrap();
        mesh.controller_asks();
        // Before decision 1 (t0 = 5 s): T1's ground radio is heard first-hand; T2's position
        // arrives relayed by agent 2 (one hop).
        mesh.at(Duration::from_secs(4)).await;
        mesh.send(101, MeshMessage::Target(TargetPosition { age_ms: 0, lat: t1[0], lon: t1[1], alt: t1[2], target: 0, hops: 0 })).await;
        mesh.send(2, MeshMessage::Target(TargetPosition { age_ms: 300, lat: t2[0], lon: t2[1], alt: t2[2], target: 1, hops: 1 })).await;
        // Phase 1 of decision 1: agent 2's features.
        mesh.at(Duration::from_millis(5_100)).await;
        let agent2 = NodeState { decision: 1, lat: other[0], lon: other[1], alt: other[2], targets: [t1, t2], phase: Phase::Features, last_action: 7, degree: 2, latent: QuantizedLatent { scale: 0.0, values: vec![] } };
        mesh.send(2, MeshMessage::Node(agent2.clone())).await;
        // Phase 2: agent 2's latent (any latent: the agent must use the one it heard).
        mesh.at(in_decision_1((latent_at(PERIOD) + decide_at(PERIOD)) / 2, 0)).await;
        let h = dgn_runtime::DgnPolicy::load_for_task(bundle(), &TaskConfig::paper(3)).unwrap().latent_size();
        let l2: Vec<f32> = (0..h).map(|i| ((i * 7 % 11) as f32 - 5.0) / 3.0).collect();
        let q2 = QuantizedLatent::quantize(&l2);
        mesh.send(2, MeshMessage::Node(NodeState { phase: Phase::Latent, latent: q2.clone(), ..agent2.clone() })).await;
        mesh.at(in_decision_1(decide_at(PERIOD), 100)).await;
        // The pure computation over exactly those inputs.
        let policy = dgn_runtime::DgnPolicy::load_for_task(bundle(), &TaskConfig::paper(3)).unwrap();
        let own = NodeState { decision: 1, lat: me[0], lon: me[1], alt: me[2], targets: [t1, t2], phase: Phase::Features, last_action: 4, degree: 0, latent: QuantizedLatent { scale: 0.0, values: vec![] } };
        let heard = [HeardAgent { node: 1, state: agent2.clone(), age: 0 }];
        let round = Round { geometry: &g, me: 0, own: &own, heard: &heard, targets_heard: &[(0, t1)], targets_known: [t1, t2] };
        let nb = round.latent(&policy).unwrap();
        assert_eq!(nb.members, vec![0, 1, 3], "itself, agent 2, and T1 (heard first-hand); T2 is out of range");
        let expected = dgn::decide(&policy, &nb, 0, &[(1, q2.dequantize())], &mut Memory::zeros(&policy)).unwrap();
        let published = mesh.shared.lock().unwrap().published.clone().expect("decision 1 published");
        assert_eq!(published.decision, 1);
        assert_eq!(published.action, Ok(expected.action));
        // What it broadcast: its features, then the latent it computed, int8; each COPIES
        // times within its round.
        let sent = mesh.broadcasts();
        let c = COPIES as usize;
        assert!(c >= 2);
        assert_eq!(sent.len(), 2 * c, "{sent:?}");
        assert_eq!((sent[0].phase, sent[0].lat, sent[0].targets), (Phase::Features, me[0], [t1, t2]));
        assert!(sent[1..c].iter().all(|m| *m == sent[0]), "phase 1 again, within its round: {sent:?}");
        assert_eq!(sent[c].latent, QuantizedLatent::quantize(&nb.own_latent));
        assert!(sent[c + 1..].iter().all(|m| *m == sent[c]), "phase 2 again: {sent:?}");
        let _ = mesh.stop.send(());
        let report = mesh.task.await.unwrap();
        assert_eq!((report.dgn_decisions, report.dropped_members, report.late), (1, 0, 0));
    }

    #[tokio::test(flavor = "current_thread", start_paused = true)]
    async fn with_a_silent_mesh_an_agent_takes_no_dgn_decision() {
        let g = geometry();
        let me = report(&g.frame, Point::new(0.3, 0.5), 20.0);
        let mesh = start(g, vec![1, 2, 3]).await;
        mesh.position.send(Some(me)).unwrap();
        for k in 1..4u64 {
            mesh.controller_asks();
            mesh.at(PERIOD * k as u32 + decide_at(PERIOD) + Duration::from_millis(100)).await;
            let p = mesh.shared.lock().unwrap().published.clone().unwrap();
            assert!(p.action.is_err(), "decision {k}: no target known, no DGN decision: {:?}", p.action);
            assert_eq!((p.me.is_some(), p.heard.len(), p.targets), (true, 0, [None, None]), "the fallback's view: its own position only");
        }
        assert!(mesh.broadcasts().is_empty(), "an agent that knows no target does not broadcast features");
        let _ = mesh.stop.send(());
        let report = mesh.task.await.unwrap();
        assert_eq!(report.dgn_decisions, 0);
    }

    #[tokio::test(flavor = "current_thread", start_paused = true)]
    async fn a_briefed_agent_decides_by_dgn_from_its_first_period_and_a_beacon_replaces_the_briefing() {
        let g = geometry();
        let f = &g.frame;
        let me = report(f, Point::new(0.3, 0.5), 20.0);
        let (t1, t2) = (report(f, Point::new(0.1, 0.5), 0.0), report(f, Point::new(0.7, 0.5), 0.0));
        let mesh = start_briefed(g.clone(), vec![1, 2, 3], vec![Some(t1), Some(t2)]).await;
        mesh.position.send(Some(me)).unwrap();
        mesh.controller_asks();
        mesh.at(in_decision_1(decide_at(PERIOD), 100)).await;
        let p = mesh.shared.lock().unwrap().published.clone().expect("decision 1 published");
        assert!(p.action.is_ok(), "both targets briefed: a DGN decision with nothing heard: {:?}", p.action);
        let to_map = |at: [i32; 3]| dgn::to_map(f, at);
        assert_eq!(p.targets, [Some(to_map(t1)), Some(to_map(t2))], "the fallback's view holds the briefing");
        let sent = mesh.broadcasts();
        assert_eq!((sent[0].phase, sent[0].targets), (Phase::Features, [t1, t2]), "its features carry the briefed targets");
        // Decision 2: T2's radio is heard somewhere else; the beacon wins over the briefing.
        let t2_now = report(f, Point::new(0.65, 0.55), 0.0);
        mesh.at(PERIOD * 2 - Duration::from_millis(500)).await;
        mesh.send(2, MeshMessage::Target(TargetPosition { age_ms: 200, lat: t2_now[0], lon: t2_now[1], alt: t2_now[2], target: 1, hops: 1 })).await;
        mesh.controller_asks();
        mesh.at(PERIOD * 2 + Duration::from_millis(100)).await;
        let sent = mesh.broadcasts();
        let features: Vec<_> = sent.iter().filter(|s| s.decision == 2 && s.phase == Phase::Features).collect();
        assert_eq!(features.first().map(|s| s.targets), Some([t1, t2_now]), "{sent:?}");
        let _ = mesh.stop.send(());
        let report = mesh.task.await.unwrap();
        assert_eq!(report.relayed, 1, "the beacon is relayed once; the briefing never is");
    }

    #[tokio::test(flavor = "current_thread", start_paused = true)]
    async fn a_neighbour_whose_latent_arrives_late_is_dropped_and_counted() {
        let g = geometry();
        let f = &g.frame;
        let (me, other) = (report(f, Point::new(0.3, 0.5), 20.0), report(f, Point::new(0.45, 0.5), 25.0));
        let (t1, t2) = (report(f, Point::new(0.1, 0.5), 0.0), report(f, Point::new(0.7, 0.5), 0.0));
        let h = dgn_runtime::DgnPolicy::load_for_task(bundle(), &TaskConfig::paper(3)).unwrap().latent_size();
        let mesh = start(g, vec![1, 2, 3]).await;
        mesh.position.send(Some(me)).unwrap();
        mesh.controller_asks();
        mesh.at(Duration::from_secs(4)).await;
        mesh.send(101, MeshMessage::Target(TargetPosition { age_ms: 0, lat: t1[0], lon: t1[1], alt: t1[2], target: 0, hops: 0 })).await;
        mesh.send(2, MeshMessage::Target(TargetPosition { age_ms: 0, lat: t2[0], lon: t2[1], alt: t2[2], target: 1, hops: 1 })).await;
        mesh.at(Duration::from_millis(5_100)).await;
        let agent2 = NodeState { decision: 1, lat: other[0], lon: other[1], alt: other[2], targets: [t1, t2], phase: Phase::Features, last_action: 4, degree: 2, latent: QuantizedLatent { scale: 0.0, values: vec![] } };
        mesh.send(2, MeshMessage::Node(agent2.clone())).await;
        // Its latent comes after the decision (`decide_at` into the period).
        mesh.at(in_decision_1(decide_at(PERIOD), 100)).await;
        mesh.send(2, MeshMessage::Node(NodeState { phase: Phase::Latent, latent: QuantizedLatent::quantize(&vec![1.0; h]), ..agent2 })).await;
        mesh.at(in_decision_1(decide_at(PERIOD), 200)).await;
        let p = mesh.shared.lock().unwrap().published.clone().unwrap();
        assert!(p.action.is_ok(), "it still decides, without that neighbour");
        let _ = mesh.stop.send(());
        let report = mesh.task.await.unwrap();
        assert_eq!((report.dgn_decisions, report.dropped_members, report.late), (1, 1, 1));
    }
}

/// The shipped bundle reads message ages (manifest `message_age`): what an agent kept from
/// an earlier decision gives the encoder.
mod ages {
    use super::*;

    fn aged_bundle() -> dgn_runtime::DgnPolicy {
        dgn_runtime::DgnPolicy::load_for_task(bundle(), &TaskConfig::paper(3)).unwrap()
    }

    fn state(frame: &MapFrame, at: Point, targets: [[i32; 3]; 2]) -> NodeState {
        let r = report(frame, at, 20.0);
        NodeState { decision: 7, lat: r[0], lon: r[1], alt: r[2], targets, phase: Phase::Features, last_action: 4, degree: 1, latent: QuantizedLatent { scale: 0.0, values: vec![] } }
    }

    #[test]
    fn a_member_kept_from_an_earlier_decision_enters_the_encoder_with_its_age_while_in_range() {
        let policy = aged_bundle();
        assert!(policy.message_age() >= 1);
        let m = common::paper_mission();
        let g = Geometry { frame: m.frame.clone(), n_agents: 3, range: 0.25, k: policy.neighborhood_size(), observation: policy.observation() };
        let f = &g.frame;
        let targets = [report(f, Point::new(0.1, 0.5), 0.0), report(f, Point::new(0.7, 0.5), 0.0)];
        let own = state(f, Point::new(0.3, 0.5), targets);
        let near = state(f, Point::new(0.4, 0.5), targets);
        let far = state(f, Point::new(0.6, 0.5), targets);
        let latent = |heard: &[HeardAgent]| {
            let round = Round { geometry: &g, me: 0, own: &own, heard, targets_heard: &[], targets_known: targets };
            round.latent(&policy).unwrap()
        };
        let fresh = latent(&[HeardAgent { node: 1, state: near.clone(), age: 0 }]);
        let kept = latent(&[HeardAgent { node: 1, state: near.clone(), age: 2 }]);
        assert_eq!((fresh.members.clone(), kept.members.clone()), (vec![0, 1], vec![0, 1]));
        assert_ne!(fresh.own_latent, kept.own_latent, "the encoder reads the member's age");
        // Last heard out of radio range of where this agent is now: no longer a member.
        let gone = latent(&[HeardAgent { node: 1, state: near, age: 0 }, HeardAgent { node: 2, state: far, age: 1 }]);
        assert_eq!(gone.members, vec![0, 1]);
        assert_eq!(gone.own_latent, fresh.own_latent);
    }
}

mod e2e {
    //! `swarmctl sim --onboard --lockstep`, the binary, on the paper's 3-agent mission: three
    //! agents each with its own FC link and mesh radio, on the SITL's virtual clock.
    use crate::common::{swarmctl, PAPER_MISSION};

    fn sim(args: &[&str]) -> (std::process::Output, String) {
        let out = swarmctl(args);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "exit {:?}: {stderr}", out.status.code());
        (out, stderr)
    }

    /// The report less its wall-clock figures (the policy's compute time per decision).
    fn without_wall_clock(mut r: serde_json::Value) -> serde_json::Value {
        for a in r["agents"].as_array_mut().unwrap() {
            a["mesh"]["compute_ms"] = serde_json::Value::Null;
        }
        r
    }

    #[test]
    fn sim_onboard_flies_the_three_agent_mission_from_the_mesh_and_replays_exactly_in_lockstep() {
        let args = ["sim", "--onboard", "--lockstep", "--mission", PAPER_MISSION, "--policy", "dgn", "--seed", "1", "--json", "--quiet"];
        let (out, _) = sim(&args);
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the JSON report");
        let agents = r["agents"].as_array().unwrap();
        assert_eq!(agents.len(), 3);
        for a in agents {
            assert_eq!(a["end_reason"], "episode complete", "{a}");
            assert_eq!(a["landed"], true, "each agent's controller sent its end action and saw it land: {a}");
            assert_eq!(a["flight_decisions"], 100, "every agent flew its episode's decisions: {a}");
            assert!(a["mesh"]["bytes_sent"].as_u64().unwrap() > 0 && a["mesh"]["bytes_received"].as_u64().unwrap() > 0, "{a}");
        }
        let dgn: u64 = agents.iter().map(|a| a["mesh"]["dgn_decisions"].as_u64().unwrap()).sum();
        assert!(dgn > 0, "some decisions were the DGN's, from what the agents heard: {r}");
        assert!(r["samples"].as_u64().unwrap() >= 90, "coverage from the SITL's ground truth, one sample per period with every agent relaying: {r}");
        assert!(r["mesh_datagrams"].as_u64().unwrap() > 0);
        assert_eq!(r["lockstep"]["datagrams_lost_to_sitl"], 0, "{r}");
        assert_eq!(r["lockstep"]["datagrams_lost_to_controller"], 0, "{r}");
        // The same flight again: every figure but the wall clock's is the same.
        let (again, _) = sim(&args);
        let r2: serde_json::Value = serde_json::from_slice(&again.stdout).expect("the JSON report");
        assert_eq!(without_wall_clock(r), without_wall_clock(r2), "two lockstep runs of one seed differ");
    }

    /// PX4's OFFBOARD setpoint stream runs from before the switch to OFFBOARD with a hold
    /// setpoint; the SITL's parked targets must not take it for the swarm's first decision (it
    /// once set them off at the agents' preflight, 10 s early, and seed 0 scored 38.6 % on
    /// PX4 against 77.2 % on ArduPilot). The same seed flown onboard by PX4 agents and by
    /// ArduPilot agents covers within a few points.
    #[test]
    fn px4_agents_onboard_cover_as_the_ardupilot_ones_do_on_the_same_seed() {
        let coverage = |mission: &str| {
            let (out, _) = sim(&["sim", "--onboard", "--lockstep", "--mission", mission, "--policy", "dgn", "--seed", "0", "--json", "--quiet"]);
            let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the JSON report");
            for a in r["agents"].as_array().unwrap() {
                assert_eq!(a["landed"], true, "{mission}: {a}");
                assert_eq!(a["flight_decisions"], 100, "{mission}: {a}");
            }
            assert!(r["samples"].as_u64().unwrap() >= 90, "{mission}: {r}");
            r["coverage_pct"].as_f64().unwrap()
        };
        let ardupilot = coverage(PAPER_MISSION);
        let px4 = coverage("missions/paper-3-agents-px4.yaml");
        assert!((px4 - ardupilot).abs() <= 5.0, "seed 0 onboard: PX4 {px4:.1} %, ArduPilot {ardupilot:.1} %");
    }

    #[test]
    fn sim_onboard_episodes_score_the_ground_truth_against_the_task_model() {
        let dir = std::env::temp_dir().join(format!("swarmctl-onboard-episodes-{}", std::process::id()));
        let (out, _) = sim(&["sim", "--onboard", "--episodes", "2", "--seed", "3", "--jobs", "2", "--mission", PAPER_MISSION, "--policy", "dgn", "--json", "--run-dir", dir.to_str().unwrap()]);
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the JSON report");
        assert_eq!(r["onboard"], true);
        let p = &r["results"][0];
        assert_eq!(p["policy"], "dgn (onboard)");
        let eps = p["episodes"].as_array().unwrap();
        assert_eq!(eps.iter().map(|e| e["seed"].as_u64().unwrap()).collect::<Vec<_>>(), [3, 4]);
        for e in eps {
            assert!(e["flown"].is_null(), "no ground station scores an onboard flight: {e}");
            let (truth, model, gap) = (e["truth"].as_f64().unwrap(), e["model"].as_f64().unwrap(), e["gap"].as_f64().unwrap());
            assert!((gap - (truth - model)).abs() < 1e-9, "{e}");
            assert_eq!(e["landed"], 3, "{e}");
            assert!(e["failure"].is_null(), "{e}");
            assert!(std::path::Path::new(e["run_dir"].as_str().unwrap()).join("report.json").is_file(), "{e}");
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}

mod field {
    //! The field arrangement, each part its own process as on the aircraft and the ground
    //! radios: the SITL (in this test's process, standing in for the hardware: the flight
    //! controllers, the targets' GPS and the mesh radio between them), one `swarmctl agent`
    //! per UAV with `--fc` to its flight controller and `--mesh` to its radio, one `swarmctl
    //! beacon` per target reading the target's GPS over MAVLink and writing its beacons to the
    //! target's ground radio, and a `swarmctl monitor` on the vehicles' telemetry. The SITL's
    //! ground radios beacon nothing themselves, so whatever an agent knows of a target came
    //! from a beacon process through the air, and its DGN decisions are taken from the mesh.
    //! The mesh is signed (`--mesh-signing-key`), and a stranger's unsigned beacons are refused.
    use std::net::SocketAddr;
    use std::path::PathBuf;
    use std::process::{Child, Command, Stdio};
    use std::time::{Duration, Instant};
    use swarm_mission::Mission;

    const SPEEDUP: &str = "20";
    const MISSION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/missions/paper-3-agents.yaml");

    fn swarmctl(args: &[String], out: Stdio) -> Child {
        crate::common::swarmctl_command()
            .args(args)
            .stdout(out)
            .stderr(Stdio::piped())
            .spawn()
            .expect("swarmctl runs")
    }

    fn strings(args: &[&str]) -> Vec<String> {
        args.iter().map(|a| a.to_string()).collect()
    }

    /// Waits for `child` until `deadline`; kills it and fails past it.
    fn finish(name: &str, mut child: Child, deadline: Instant) -> (i32, String, String) {
        loop {
            match child.try_wait().expect("wait") {
                Some(_) => break,
                None if Instant::now() > deadline => {
                    let _ = child.kill();
                    let out = child.wait_with_output().unwrap();
                    panic!("{name} still running at its deadline: {}", String::from_utf8_lossy(&out.stderr));
                }
                None => std::thread::sleep(Duration::from_millis(100)),
            }
        }
        let out = child.wait_with_output().unwrap();
        (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
    }

    /// The SITL of the 3-agent mission at 20x, external beacons, ground truth recorded; and
    /// the mesh signing key every agent and beacon is given.
    struct Field {
        mission: Mission,
        sitl: swarm_sitl::Sitl,
        key: TempFile,
        /// One field at a time: each runs a SITL and up to six processes at 20x, and two at
        /// once on a loaded machine can starve an agent's GCS heartbeats into a failsafe.
        _alone: std::sync::MutexGuard<'static, ()>,
    }

    static ONE_FIELD: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// A file removed when it goes out of scope.
    struct TempFile(PathBuf);

    impl Drop for TempFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    impl Field {
        fn new() -> Field {
            let alone = ONE_FIELD.lock().unwrap_or_else(|e| e.into_inner());
            let mission = Mission::load(MISSION).unwrap();
            let mut cfg = swarm_sitl::mission::config_from_mission(&mission, mission.target_seed);
            cfg.speedup = SPEEDUP.parse().unwrap();
            cfg.ekf_ready_s = 2.0;
            cfg.params.push(("FS_GCS_ENABLE".into(), 1.0));
            cfg.endpoints = swarm_sitl::Endpoints { tcp_base: None, ..swarm_sitl::Endpoints::loopback_any() };
            let mut mesh = swarm_sitl::mission::mesh_from_mission(&mission);
            mesh.sitl_beacons = false;
            cfg.mesh = Some(mesh);
            let mut sitl = swarm_sitl::Sitl::bind(cfg).expect("the SITL binds loopback ports");
            sitl.record_truth(mission.decision_period);
            let key = std::env::temp_dir().join(format!("swarmctl-field-mesh-{}-{}.key", std::process::id(), sitl.endpoints()[0].udp.map(|a| a.port()).unwrap_or(0)));
            std::fs::write(&key, "6d657368206b6579206f66207468652066696c65642074657374206e6f6e6521\n").unwrap();
            Field { mission, sitl, key: TempFile(key), _alone: alone }
        }

        fn fc(&self, sysid: u8) -> SocketAddr {
            self.sitl.endpoints().iter().find(|e| e.id.sysid == sysid).and_then(|e| e.udp).unwrap()
        }

        fn radio(&self, sysid: u8) -> SocketAddr {
            self.sitl.mesh_endpoints().iter().find(|e| e.id.sysid == sysid).unwrap().addr
        }

        fn places(&self, sysids: impl Iterator<Item = u8>) -> Vec<usize> {
            sysids.map(|id| self.sitl.endpoints().iter().find(|e| e.id.sysid == id).unwrap().place).collect()
        }

        /// One agent process per UAV, flying `max_duration` mission seconds.
        fn agents(&self, max_duration: &str) -> Vec<(u8, Child)> {
            self.agents_with(max_duration, |_| Vec::new())
        }

        /// The same, each agent with the further arguments `extra(sysid)` gives.
        fn agents_with(&self, max_duration: &str, extra: impl Fn(u8) -> Vec<String>) -> Vec<(u8, Child)> {
            let ids: Vec<u8> = self.mission.agents.iter().map(|a| a.id.sysid).collect();
            ids.into_iter()
                .map(|sysid| {
                    let (fc, radio) = (format!("udpout:{}", self.fc(sysid)), format!("udpout:{}", self.radio(sysid)));
                    let mut args = strings(&["agent", "--mission", MISSION, "--sysid", &sysid.to_string(), "--fc", &fc, "--mesh", &radio, "--policy", "dgn", "--speedup", SPEEDUP, "--max-duration", max_duration, "--preflight-timeout", "60", "--json", "--mesh-signing-key", &self.key.0.display().to_string()]);
                    args.extend(extra(sysid));
                    (sysid, swarmctl(&args, Stdio::piped()))
                })
                .collect()
        }

        /// One beacon process per target.
        fn beacons(&self) -> Vec<(u8, Child)> {
            let ids: Vec<u8> = self.mission.targets.iter().map(|t| t.id.sysid).collect();
            ids.into_iter()
                .map(|sysid| {
                    let (from, radio) = (format!("udpout:{}", self.fc(sysid)), format!("udpout:{}", self.radio(sysid)));
                    let args = strings(&["beacon", "--mission", MISSION, "--sysid", &sysid.to_string(), "--from", &from, "--mesh", &radio, "--speedup", SPEEDUP, "--max-duration", "400", "--mesh-signing-key", &self.key.0.display().to_string()]);
                    (sysid, swarmctl(&args, Stdio::null()))
                })
                .collect()
        }

        /// A monitor on the vehicles' telemetry: the mission with their links (their SITL
        /// sockets, beside the agents' and beacons' own). Its mission file is removed by the
        /// caller.
        fn monitor(&self, extra: &[&str]) -> (Child, PathBuf) {
            let text = std::fs::read_to_string(MISSION).unwrap();
            let monitored: String = text
                .lines()
                .map(|l| match l.split_once("{sysid: ").and_then(|(_, r)| r.split_once(", link: sim")) {
                    Some((id, _)) => l.replacen("link: sim", &format!("link: \"udpout:{}\"", self.fc(id.parse().unwrap())), 1),
                    None => l.to_string(),
                })
                .collect::<Vec<_>>()
                .join("\n");
            let file = std::env::temp_dir().join(format!("swarmctl-field-monitor-{}-{}.yaml", std::process::id(), extra.len()));
            std::fs::write(&file, monitored).unwrap();
            let mut args = strings(&["monitor", "--mission", &file.display().to_string(), "--speedup", SPEEDUP, "--json", "--quiet"]);
            args.extend(strings(extra));
            (swarmctl(&args, Stdio::piped()), file)
        }
    }

    /// Every copter of `agents` (places) is on the ground, disarmed.
    fn all_down(sitl: &swarm_sitl::Sitl, agents: &[usize]) {
        for &p in agents {
            let v = sitl.world().vehicle(p);
            assert!(!v.is_armed() && v.is_landed(), "the copter at place {p} is on the ground, disarmed");
        }
    }

    #[test]
    fn agents_and_beacons_as_processes_bridge_on_what_the_mesh_carries_and_land() {
        let field = Field::new();
        let beacons = field.beacons();
        let agents = field.agents("150");
        // The monitor only listens: the swarm does not depend on it.
        let (monitor, monitor_mission) = field.monitor(&["--max-duration", "150"]);
        let (mission, agent_places) = (field.mission.clone(), field.places(field.mission.agents.iter().map(|a| a.id.sysid)));
        let target_places = field.places(mission.targets.iter().map(|t| t.id.sysid));
        // A stranger on the mesh, beside agent 1's radio: unsigned beacons spoofing the first
        // ground radio at a false position, five a second. Every agent refuses them.
        let forger = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        forger.connect(field.radio(mission.agents[0].id.sysid)).unwrap();
        let forging = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
        let forge = {
            let forging = forging.clone();
            std::thread::spawn(move || {
                let mut k = 0u8;
                while forging.load(std::sync::atomic::Ordering::Relaxed) {
                    k = k.wrapping_add(1);
                    let lie = swarm_mesh::MeshMessage::Target(swarm_mesh::TargetPosition { age_ms: 0, lat: -353_700_000, lon: 1_491_700_000, alt: 584_000, target: 0, hops: 0 });
                    let _ = forger.send(&lie.encode(swarm_mesh::Header { sequence: k, system_id: 101, component_id: swarm_mesh::MESH_COMPONENT }));
                    std::thread::sleep(Duration::from_millis(200));
                }
            })
        };
        let running = field.sitl.spawn();
        // 150 s of mission at 20x, with takeoff and the landing after it: well under a minute.
        let deadline = Instant::now() + Duration::from_secs(120);
        let (mut dgn, mut refused) = (0, 0);
        for (sysid, child) in agents {
            let (code, stdout, stderr) = finish(&format!("agent {sysid}"), child, deadline);
            assert_eq!(code, 0, "agent {sysid}: {stderr}");
            let r: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("agent {sysid}'s JSON report ({e}): {stdout}"));
            let (f, m) = (&r["flight"], &r["mesh"]);
            assert_eq!(f["end_reason"], "max duration reached", "agent {sysid}: {f}");
            assert!(f["failure"].is_null() && f["unconfirmed_landings"].as_array().is_some_and(|u| u.is_empty()), "agent {sysid} saw its vehicle land: {f}");
            assert!(f["decisions"].as_u64().unwrap() >= 20, "agent {sysid} flew its decisions: {f}");
            assert!(m["bytes_received"].as_u64().unwrap() > 0 && m["bytes_sent"].as_u64().unwrap() > 0, "agent {sysid}: {m}");
            eprintln!("agent {sysid}: {} decisions, {} by DGN from the mesh, {} relayed", f["decisions"], m["dgn_decisions"], m["relayed"]);
            dgn += m["dgn_decisions"].as_u64().unwrap();
            refused += m["refused_by_signing"].as_u64().unwrap();
        }
        forging.store(false, std::sync::atomic::Ordering::Relaxed);
        forge.join().unwrap();
        assert!(refused > 0, "the forged, unsigned beacons reached agents and were refused");
        for (sysid, child) in beacons {
            let (code, _, stderr) = finish(&format!("beacon {sysid}"), child, deadline);
            assert_eq!(code, 0, "beacon {sysid}: {stderr}");
            assert!(!stderr.contains(" 0 beacons sent"), "beacon {sysid} beaconed: {stderr}");
        }
        let (code, stdout, stderr) = finish("monitor", monitor, deadline);
        let _ = std::fs::remove_file(&monitor_mission);
        assert_eq!(code, 0, "monitor: {stderr}");
        let r: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("the monitor's JSON report ({e}): {stdout}"));
        assert!(r["telemetry_frames"].as_u64().unwrap() > 0 && r["samples"].as_u64().unwrap() > 0, "the monitor heard the swarm and scored it: {r}");
        for v in r["vehicles"].as_array().unwrap() {
            assert_eq!(v["source"], "telemetry", "every vehicle heard by its telemetry: {v}");
        }
        assert_eq!(r["end_action_sent"], false, "a monitor without --end-on-exit commands nothing");
        eprintln!("monitor: coverage as heard {:.1} % ({} of {} samples)", r["coverage_pct"].as_f64().unwrap(), r["linked"], r["samples"]);
        let sitl = running.shutdown().expect("the SITL ran");
        assert!(dgn > 0, "the agents took DGN decisions, which need both targets known: known only from the beacon processes' signed beacons, through the air");
        let stats = sitl.mesh_stats().unwrap();
        for &p in &target_places {
            assert!(stats.sent[p] > 0, "the ground radio at place {p} carried its beacon process's beacons: {stats:?}");
        }
        all_down(&sitl, &agent_places);
        let (samples, linked) = swarmctl::sim::truth_coverage(&mission, sitl.truth(), &agent_places, &target_places);
        eprintln!("ground truth: {linked} of {samples} samples with every agent relaying were linked; {dgn} DGN decisions");
        assert!(samples > 0, "the agents relayed together");
    }

    /// The ground station's one command: `monitor --end-on-exit` sends every agent's vehicle
    /// the end action; each agent sees a mode it did not ask for, releases its vehicle (a
    /// pilot's override is never fought), waits for it to land and exits 1: its mission was
    /// not flown to its end.
    #[test]
    fn the_monitors_end_action_lands_an_onboard_swarm_and_the_agents_let_it() {
        let field = Field::new();
        let agents = field.agents("400");
        let (monitor, monitor_mission) = field.monitor(&["--max-duration", "120", "--end-on-exit"]);
        let agent_places = field.places(field.mission.agents.iter().map(|a| a.id.sysid));
        let running = field.sitl.spawn();
        let deadline = Instant::now() + Duration::from_secs(120);
        let (code, stdout, stderr) = finish("monitor", monitor, deadline);
        let _ = std::fs::remove_file(&monitor_mission);
        assert_eq!(code, 0, "monitor: {stderr}");
        let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        assert_eq!(r["end_action_sent"], true, "{r}");
        for v in r["vehicles"].as_array().unwrap().iter().filter(|v| v["role"].as_str().is_some_and(|r| r.starts_with("agent"))) {
            assert_eq!(v["end_action"], "RTL accepted", "{v}");
        }
        for (sysid, child) in agents {
            let (code, stdout, stderr) = finish(&format!("agent {sysid}"), child, deadline);
            assert_eq!(code, 1, "agent {sysid}: {stderr}");
            assert!(stderr.contains("too few agents left in the swarm"), "agent {sysid}: {stderr}");
            let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
            assert!(r["flight"]["unconfirmed_landings"].as_array().is_some_and(|u| u.is_empty()), "agent {sysid} waited for its vehicle to land: {r}");
        }
        all_down(&running.shutdown().expect("the SITL ran"), &agent_places);
    }
    /// The frames of a tlog still being written (a record cut off at its end is left out).
    fn tlog_messages(path: &std::path::Path) -> Vec<mavlink::dialects::ardupilotmega::MavMessage> {
        let bytes = std::fs::read(path).unwrap_or_default();
        let frames = match swarmctl::tlog::read(&bytes, path) {
            Ok(f) => f,
            Err(e) => swarmctl::tlog::read(&bytes[..e.offset], path).unwrap_or_default(),
        };
        frames.into_iter().map(|(_, f)| f.message).collect()
    }

    /// Waits until the agent's FC tlog holds a position target (it flies its episode), or
    /// fails at `deadline`.
    fn wait_airborne(tlog: &std::path::Path, deadline: Instant) {
        use mavlink::dialects::ardupilotmega::MavMessage;
        while !tlog_messages(tlog).iter().any(|m| matches!(m, MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_))) {
            assert!(Instant::now() < deadline, "the agent of {} never flew its episode", tlog.display());
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Sends SIGTERM to `child`, as `systemctl stop` does.
    fn sigterm(child: &Child) {
        let ok = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().expect("kill runs").success();
        assert!(ok, "kill -TERM {}", child.id());
    }

    /// Whether the tlog holds the end action (DO_SET_MODE to RTL or LAND) sent to `sysid`.
    fn end_action_sent(tlog: &std::path::Path, sysid: u8) -> bool {
        use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage};
        tlog_messages(tlog).iter().any(|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.target_system == sysid && c.command == MavCmd::MAV_CMD_DO_SET_MODE && (c.param2 == 6.0 || c.param2 == 9.0)))
    }

    /// `systemctl stop` on an airborne agent: SIGTERM is taken as Ctrl-C is, so the agent
    /// sends its vehicle the end action, waits for the landing and exits 130.
    #[test]
    fn an_agent_given_sigterm_once_airborne_sends_its_end_action_and_exits_130() {
        let (field, dir) = (Field::new(), crate::common::scratch("sigterm-agent"));
        let tlog_of = |sysid: u8| dir.join(format!("agent-{sysid}.tlog"));
        let beacons = field.beacons();
        let agents = field.agents_with("400", |sysid| vec!["--tlog".into(), tlog_of(sysid).display().to_string()]);
        let running = field.sitl.spawn();
        let deadline = Instant::now() + Duration::from_secs(120);
        wait_airborne(&tlog_of(agents[0].0), deadline);
        for (_, child) in &agents {
            sigterm(child);
        }
        for (sysid, child) in agents {
            let (code, stdout, stderr) = finish(&format!("agent {sysid}"), child, deadline);
            assert_eq!(code, 130, "agent {sysid}: {stderr}");
            let r: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("agent {sysid}'s JSON report ({e}): {stdout}"));
            assert_eq!(r["flight"]["end_reason"], "interrupted", "agent {sysid}: {r}");
            assert!(end_action_sent(&tlog_of(sysid), sysid), "agent {sysid}'s tlog holds its end action");
        }
        for (_, child) in &beacons {
            sigterm(child);
        }
        for (sysid, child) in beacons {
            let (code, _, stderr) = finish(&format!("beacon {sysid}"), child, deadline);
            assert_eq!(code, 130, "beacon {sysid}: {stderr}");
        }
        let _ = running.shutdown();
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// `systemctl stop` on `monitor --end-on-exit`: its end action goes to every agent's
    /// vehicle before it exits 130.
    #[test]
    fn a_monitor_given_sigterm_sends_its_end_action_and_exits_130() {
        let (field, dir) = (Field::new(), crate::common::scratch("sigterm-monitor"));
        let tlog_of = |sysid: u8| dir.join(format!("agent-{sysid}.tlog"));
        let beacons = field.beacons();
        let agents = field.agents_with("400", |sysid| vec!["--tlog".into(), tlog_of(sysid).display().to_string()]);
        let (monitor, monitor_mission) = field.monitor(&["--end-on-exit"]);
        let running = field.sitl.spawn();
        let deadline = Instant::now() + Duration::from_secs(120);
        wait_airborne(&tlog_of(agents[0].0), deadline);
        sigterm(&monitor);
        let (code, stdout, stderr) = finish("monitor", monitor, deadline);
        let _ = std::fs::remove_file(&monitor_mission);
        assert_eq!(code, 130, "monitor: {stderr}");
        let r: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("the monitor's JSON report ({e}): {stdout}"));
        assert_eq!(r["end_action_sent"], true, "{r}");
        for v in r["vehicles"].as_array().unwrap().iter().filter(|v| v["role"].as_str().is_some_and(|r| r.starts_with("agent"))) {
            assert_eq!(v["end_action"], "RTL accepted", "{v}");
        }
        for (_, child) in agents.iter().chain(beacons.iter()) {
            sigterm(child);
        }
        for (name, child) in agents.into_iter().chain(beacons) {
            let _ = finish(&format!("vehicle process {name}"), child, deadline);
        }
        let _ = running.shutdown();
        let _ = std::fs::remove_dir_all(&dir);
    }
}

mod beacon {
    //! `swarmctl beacon`'s core: a target's GLOBAL_POSITION_INT, from its link, on the mesh
    //! as SWARM_MESH_TARGET with its age; nothing without a fresh position. Paused clock.
    use mavlink::dialects::ardupilotmega::{MavMessage, GLOBAL_POSITION_INT_DATA};
    use std::time::Duration;
    use swarm_mesh::{MeshMessage, TargetPosition};
    use swarmctl::agent::beacon::{run_beacon, MAX_AGE};
    use swarmctl::agent::mesh_link::MeshSocket;
    use swarmctl::link::LinkEvent;
    use swarmctl::mav::Inbound;
    use tokio::time::Instant;

    fn position(sysid: u8, lat: i32, lon: i32, alt: i32) -> LinkEvent {
        let message = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { lat, lon, alt, ..Default::default() });
        let header = mavlink::MavHeader { system_id: sysid as _, component_id: 1, sequence: 0 };
        LinkEvent { link: 0, at: Instant::now(), inbound: Inbound { header, message, raw: Vec::new() } }
    }

    #[tokio::test(flavor = "current_thread", start_paused = true)]
    async fn a_beacon_broadcasts_its_targets_fresh_position_with_its_age() {
        let test = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mesh = MeshSocket { socket, dest: test.local_addr().unwrap(), counts: Default::default() };
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(run_beacon(201, 0, rx, mesh, Duration::from_millis(2500), 1.0, swarmctl::agent::seal::Seal::new(None), async move {
            let _ = stop_rx.await;
        }));
        // Another system's position, then none of its own yet: nothing is beaconed.
        tx.send(position(7, 1, 2, 3)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        tx.send(position(201, -353_600_000, 1_491_600_000, 584_000)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(2_500)).await;
        let mut buf = [0u8; 256];
        let (n, _) = tokio::time::timeout(Duration::from_secs(1), test.recv_from(&mut buf)).await.expect("a beacon").unwrap();
        let mut rejected = [0; 6];
        let got = swarm_mesh::decode(&buf[..n], &mut rejected);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].0.system_id, 201);
        let MeshMessage::Target(t) = got[0].1 else { panic!("{:?}", got[0].1) };
        assert_eq!((t.lat, t.lon, t.alt, t.target, t.hops), (-353_600_000, 1_491_600_000, 584_000, 0, 0));
        assert!((2_400..=2_500).contains(&t.age_ms), "the position's age: {}", t.age_ms);
        // The position goes stale: no more beacons.
        tokio::time::sleep(MAX_AGE + Duration::from_secs(3)).await;
        while test.try_recv_from(&mut buf).is_ok() {}
        tokio::time::sleep(Duration::from_secs(5)).await;
        assert!(test.try_recv_from(&mut buf).is_err(), "no beacon from a stale position");
        let _ = stop.send(());
        let r = task.await.unwrap();
        assert_eq!(r.positions_heard, 1);
        assert!(r.skipped >= 2 && r.beacons_sent >= 1, "{r:?}");
        let _ = TargetPosition { age_ms: 0, lat: 0, lon: 0, alt: 0, target: 0, hops: 0 };
    }
}

mod cli {
    //! `swarmctl agent` and `swarmctl beacon` refuse what they cannot fly, before opening
    //! anything (exit 2 for arguments, 3 for a policy).
    fn run(args: &[&str]) -> (i32, String) {
        let out = crate::common::swarmctl(args);
        (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
    }

    #[test]
    fn agent_and_beacon_refuse_bad_arguments_with_what_would_be_accepted() {
        let m = "missions/paper-3-agents.yaml";
        let (code, err) = run(&["agent", "--mission", m, "--sysid", "9", "--fc", "udpin:127.0.0.1:14550", "--mesh", "udpout:127.0.0.1:9"]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("its agents' system ids: 1, 2, 3"), "{err}");
        let (code, err) = run(&["agent", "--mission", m, "--sysid", "1", "--fc", "sim", "--mesh", "udpout:127.0.0.1:9"]);
        assert_eq!(code, 2, "{err}");
        let (code, err) = run(&["agent", "--mission", m, "--sysid", "1", "--fc", "udpin:127.0.0.1:14550", "--mesh", "multicast:1.2.3.4:5"]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("expected udpout:HOST:PORT or udpbcast:ADDR:PORT"), "{err}");
        let (code, err) = run(&["agent", "--mission", m, "--sysid", "1", "--fc", "udpin:127.0.0.1:14550", "--mesh", "udpout:127.0.0.1:9", "--policy", "heuristic"]);
        assert_eq!(code, 3, "onboard mode runs a DGN bundle: {err}");
        let (code, err) = run(&["beacon", "--mission", m, "--sysid", "5", "--mesh", "udpout:127.0.0.1:9"]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("its targets: 101, 102"), "{err}");
        let (code, err) = run(&["sim", "--onboard", "--fallback", "hold"]);
        assert_eq!(code, 2, "{err}");
        let (code, err) = run(&["agent", "--mission", m, "--sysid", "1", "--fc", "udpout:127.0.0.1:9", "--mesh", "udpout:127.0.0.1:9", "--speedup", "0"]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("--speedup 0: expected a number in (0, 1000]"), "{err}");
    }

    /// An agent whose flight controller never answers is refused by preflight and says so in
    /// its exit code (4, as `fly`), not 0.
    #[test]
    fn an_agent_whose_flight_controller_never_answers_exits_4() {
        let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let fc = format!("udpout:{}", silent.local_addr().unwrap());
        let (code, err) = run(&["agent", "--mission", "missions/paper-3-agents.yaml", "--sysid", "1", "--fc", &fc, "--mesh", "udpout:127.0.0.1:9", "--policy", "dgn", "--preflight-timeout", "1"]);
        assert_eq!(code, 4, "{err}");
        assert!(err.contains("swarmctl agent: preflight refused"), "{err}");
    }
}
