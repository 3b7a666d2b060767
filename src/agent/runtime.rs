//! The onboard runtime: one agent's two DGN rounds per decision period on the mesh, and the
//! policy adapters through which `fly`'s controller flies that agent's flight controller.
//!
//! [`run_mesh`] is the mesh task. Its only inputs are the agent's mesh socket and its own
//! state ([`OwnState`]: the position its flight controller reported, the action it last flew,
//! whether it is relaying); its only output is the decision it publishes. Periods are aligned
//! on a shared clock (`epoch + k * period`: the wall clock's epoch on a companion computer,
//! whose clock GPS or NTP keeps; the process start in `sim --onboard`), and split in three:
//!
//! * at `t0`: broadcast SWARM_MESH_NODE phase 1 (own features), and again a third and two
//!   thirds of a round later (each round's message goes [`COPIES`] times, so a neighbour
//!   misses it only when every copy is lost: 2.7 % of the time at 30 % loss, against 9 % with
//!   two copies, which left 11.4 members a flight out of the decisions of each of 3 agents
//!   and 3.7 with three; BENCHMARKS.md has the coverage);
//! * a round later ([`latent_at`]: [`round_length`], a 32nd of the period, at least
//!   [`ROUND_MIN`]): take the phase-1 broadcasts of this decision heard so far (later ones are
//!   late: counted, not used), compute the latent ([`super::dgn::Round::latent`]) and
//!   broadcast phase 2, [`COPIES`] times likewise;
//! * two rounds after `t0` ([`decide_at`]): take the latents that arrived, decide
//!   ([`super::dgn::decide`]); a member whose latent did not arrive is dropped from this
//!   decision and counted.
//!
//! The controller takes the decision three rounds after `t0` ([`fly_at`], its decision grid):
//! it flies at once, on positions under a tenth of a period old, and the vehicle has nine
//! tenths of the period to fly its step before the next phase 1 reads where it is. (Rounds
//! at `period/8` and `period/4`, flown at `5 period/16`, left the vehicle two thirds of the
//! period, short of the step it was sent on when the next phase 1 read its position; rounds at
//! `period/4` and `period/2` with the controller on its own clock flew decisions up to a
//! period and a half after their positions: BENCHMARKS.md's onboard tables have all three.)
//!
//! An agent that knows both targets' positions and its own takes part; otherwise (or when the
//! policy errs) it publishes a fault and the controller flies the local fallback
//! ([`super::fallback`]) from the same view. What it knows of a target is the last news of it
//! (a beacon, first-hand or relayed, or the briefing) until [`super::track::HOLD_PERIODS`]
//! pass without any; then the target's grid filter ([`super::track`]) places it where its walk
//! can have taken it and where neither this agent nor those it heard would have heard it.
//! Target beacons and their relays are handled as they arrive ([`super::heard`]).
//!
//! [`OnboardPolicy`] and [`LocalFallback`] are what the controller (`crate::flight`, the very
//! code `fly` runs, on a one-agent mission) calls at each of its decisions: the first returns
//! the mesh task's decision of the current period, the second the local fallback. Neither
//! reads the world the controller passes in beyond the agent's own last action and whether it
//! relays: an onboard decision uses nothing but the FC link and the mesh.

use super::dgn::{self, Geometry, Memory, Round};
use super::fallback::{local_fallback, Search};
use super::mesh_link::MeshSocket;
use super::seal::Seal;
use super::heard::MeshView;
use super::track::{TargetFilter, TrackGeometry};
#[cfg(test)]
use super::track::HOLD_PERIODS;
use bridging::{Action, Decision, Graph, Policy, PolicyFault, TaskConfig, World};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_mesh::{Header, MeshMessage, NodeState, Phase, QuantizedLatent, MESH_COMPONENT};
use tokio::sync::watch;
use tokio::time::Instant;

/// The rounds' length: this fraction of the period (156 ms of a 5 s one: a mesh radio's
/// latency with room to spare), ...
pub const ROUND_FRACTION: f64 = 1.0 / 32.0;
/// ... and at least this long on the clock the rounds run on, at most an 8th of the period.
/// A SITL run faster than real time shortens the rounds with the period (7.8 ms of the wall
/// clock at 20x), not the scheduling delays of a loaded machine: a message that misses its
/// round there is late, counted, and the decision is taken without it. A longer floor would
/// fly each decision later in the period and leave the vehicle short of its step when the
/// next phase 1 reads its position, which costs more (BENCHMARKS.md).
pub const ROUND_MIN: Duration = Duration::from_millis(5);

/// How long each round lasts in a period of `period` (on the runtime's clock).
pub fn round_length(period: Duration) -> Duration {
    period.mul_f64(ROUND_FRACTION).max(ROUND_MIN).min(period / 8)
}

/// How many times each round's message goes, spread evenly over the round.
pub const COPIES: u32 = 3;

/// From `t0`: when the phase-1 broadcasts are taken and the latent is computed and sent.
pub fn latent_at(period: Duration) -> Duration {
    round_length(period)
}

/// From `t0`: when the latents are taken and the decision is made.
pub fn decide_at(period: Duration) -> Duration {
    round_length(period) * 2
}

/// From `t0`: where the controller takes the decision ([`crate::flight::Timing::decision_grid`]),
/// a round after it is made, so that it flies as soon as it is made, on the positions of
/// this period's phase 1, and the vehicle has the rest of the period to fly its step.
pub fn fly_at(period: Duration) -> Duration {
    round_length(period) * 3
}

/// The agent's own state, as its flight controller and its controller report it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OwnState {
    /// degE7 latitude, longitude and MSL mm, from GLOBAL_POSITION_INT.
    pub position: Option<[i32; 3]>,
    pub last_action: u8,
    /// Whether the controller is flying the episode with this agent relaying.
    pub relaying: bool,
    /// When the controller last asked for a decision: an agent it no longer asks (the episode
    /// ended, it is landing) stops broadcasting.
    pub asked: Option<Instant>,
}

/// Counters of one agent's mesh task.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct MeshReport {
    pub decisions: u64,
    /// Decisions taken by the DGN from the mesh.
    pub dgn_decisions: u64,
    /// Periods the agent could not decide by DGN (no targets known, no position, a fault).
    pub faults: u64,
    /// Members dropped from a decision because their latent did not arrive.
    pub dropped_members: u64,
    /// Mesh messages late for their round.
    pub late: u64,
    pub relayed: u64,
    /// Datagrams refused by the mesh decoder (any reason).
    pub rejected: u64,
    /// Frames refused by the signature check (with a mesh signing key: unsigned, wrongly
    /// signed, replayed).
    pub refused_by_signing: u64,
    pub bytes_sent: u64,
    pub datagrams_sent: u64,
    pub bytes_received: u64,
    /// Mission seconds from the agent's first decision with its own features to its last.
    pub active_s: f64,
    /// Mission seconds the mesh task ran (what `bytes_sent` is counted over).
    pub running_s: f64,
    /// Wall-clock compute time of the two rounds (encoder, agent model), per decision.
    pub compute_ms: Vec<f64>,
}

/// What the mesh task publishes after each decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Published {
    pub decision: u32,
    pub at: Instant,
    pub action: Result<Action, PolicyFault>,
    /// What the local fallback needs: own position, the agents heard, the targets believed
    /// (map coordinates).
    pub me: Option<bridging::Point>,
    pub heard: Vec<bridging::Point>,
    pub targets: [Option<bridging::Point>; 2],
}

/// How the mesh task runs.
pub struct MeshConfig {
    pub geometry: Geometry,
    /// The mission's agents' system ids, in mission order, and this agent's index.
    pub sysids: Vec<u8>,
    pub me: usize,
    /// The decision period on the runtime's clock (the mission's, divided by the time scale).
    pub period: Duration,
    /// Time scale (SITL speedup; 1 in the field): message ages are in mission time.
    pub time_scale: f64,
    pub epoch: Instant,
    /// Decision `k` after `epoch` has index `index_offset + k` on the mesh (in the field the
    /// periods since the UNIX epoch, so that every agent numbers them alike).
    pub index_offset: u64,
    /// The mesh signing key ([`super::seal`]); none: the mesh is unsigned.
    pub signing: Option<mav_signing::Key>,
    /// Where each target stood at launch, as the mission briefs it (`last_known`: degE7,
    /// degE7, mm), believed until the radio itself is heard.
    pub briefed: Vec<Option<[i32; 3]>>,
    /// The task's step (map units): how far an agent flies in a period.
    pub step: f64,
    /// The task's target walk: no two targets closer than the first, each within the second
    /// of its partner ([`super::track`] follows an unheard target with it).
    pub target_separation: (f64, f64),
}

/// The agent's side of the mesh: its socket, its sequence numbers, its signing, its counters.
struct MeshTx {
    mesh: MeshSocket,
    seal: Seal,
    sysid: u8,
    sequence: u8,
}

impl MeshTx {
    /// Sends one message as this agent, counted in `report`.
    async fn send(&mut self, msg: &MeshMessage, report: &mut MeshReport) {
        self.sequence = self.sequence.wrapping_add(1);
        let bytes = self.seal.encode(Header { sequence: self.sequence, system_id: self.sysid, component_id: MESH_COMPONENT }, msg);
        report.bytes_sent += bytes.len() as u64;
        report.datagrams_sent += 1;
        if self.mesh.socket.send_to(&bytes, self.mesh.dest).await.is_ok() {
            self.mesh.counts.datagrams_out.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }
}

/// The task state shared with the controller's policy adapters.
#[derive(Default)]
pub struct Shared {
    pub own: OwnState,
    pub published: Option<Published>,
}

pub type SharedState = Arc<Mutex<Shared>>;

fn lock(s: &SharedState) -> std::sync::MutexGuard<'_, Shared> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

/// What the agent believes of the two targets, updated once a period at phase 1.
struct Beliefs {
    track: TrackGeometry,
    /// A period in mission seconds.
    period_s: f64,
    /// Per target: its filter, and the mission time of the news it started from.
    filters: [Option<(TargetFilter, Duration)>; 2],
    /// The positions of the agents heard in the last phase 1 (map): where the swarm listened.
    heard: Vec<bridging::Point>,
    /// The points believed this period (degE7, degE7, mm).
    at: [Option<[i32; 3]>; 2],
}

impl Beliefs {
    fn new(track: TrackGeometry, period_s: f64) -> Beliefs {
        Beliefs { track, period_s, filters: [None, None], heard: Vec::new(), at: [None, None] }
    }

    /// This period's beliefs at mission time `t`. Before the swarm sets off (`relaying_since`)
    /// they are the view's; from then on a target with no news for a period is followed by
    /// its filter: the walk, the silence of this agent (at `me`) and of the agents it heard
    /// last period, and the partner's band while the partner's news is fresh.
    fn update(&mut self, view: &MeshView, t: Duration, relaying_since: Option<Duration>, me: Option<bridging::Point>, frame: &swarm_mission::MapFrame) -> [Option<[i32; 3]>; 2] {
        let Some(since) = relaying_since else {
            self.at = [view.target(0).map(|b| b.at), view.target(1).map(|b| b.at)];
            return self.at;
        };
        let mut listeners = self.heard.clone();
        listeners.extend(me);
        // A partner heard of within the last period holds the other in its band.
        let fresh = |k: usize| {
            view.target(k)
                .filter(|b| t.saturating_sub(b.true_at).as_secs_f64() <= self.period_s)
                .map(|b| dgn::to_map(frame, b.at))
        };
        let partners = [fresh(1), fresh(0)];
        for k in 0..2 {
            let Some(b) = view.target(k) else {
                self.filters[k] = None;
                continue;
            };
            // A briefing (or a beacon heard before take-off) is news as of the set-off.
            let news_at = b.true_at.max(since);
            match &mut self.filters[k] {
                Some((f, at)) if news_at <= *at => f.period(&listeners, partners[k]),
                slot => {
                    let mut f = TargetFilter::new(self.track, dgn::to_map(frame, b.at));
                    // News already a period old or more has walked on since, unseen.
                    let old = (t.saturating_sub(news_at).as_secs_f64() / self.period_s).floor() as u32;
                    for _ in 0..old.min(100) {
                        f.period(&[], None);
                    }
                    *slot = Some((f, news_at));
                }
            }
        }
        for k in 0..2 {
            self.at[k] = match (&self.filters[k], view.target(k)) {
                (Some((f, _)), Some(b)) if f.walked() == 0 => Some(b.at),
                (Some((f, _)), Some(_)) => Some(frame.map_to_geo(f.estimate(), 0.0).e7()),
                (_, b) => b.map(|b| b.at),
            };
        }
        self.at
    }
}

/// How long the mesh task still reads after it is told to end (one millisecond: a tick of
/// tokio's clock).
const END_GRACE: Duration = Duration::from_millis(1);

/// The mesh task: runs until `shutdown` resolves (and [`END_GRACE`] after). `position` carries the flight controller's
/// reports of the agent's position.
pub async fn run_mesh(
    cfg: MeshConfig,
    policy: dgn_runtime::DgnPolicy,
    mesh: MeshSocket,
    mut position: watch::Receiver<Option<[i32; 3]>>,
    shared: SharedState,
    shutdown: impl std::future::Future<Output = ()>,
) -> MeshReport {
    tokio::pin!(shutdown);
    let started = Instant::now();
    let mut report = MeshReport::default();
    let mut view = MeshView::new(&cfg.sysids, cfg.me, 2);
    for (k, at) in cfg.briefed.iter().enumerate() {
        if let Some(at) = at {
            view.brief(k, *at);
        }
    }
    let mut memory = Memory::zeros(&policy);
    let mut tx = MeshTx { mesh, seal: Seal::new(cfg.signing.clone()), sysid: cfg.sysids[cfg.me], sequence: 0 };
    let mut buf = vec![0u8; 2048];
    let p = cfg.period;
    let since = |t: Instant| t.saturating_duration_since(cfg.epoch);
    // Mission-time "now" for the view's ages.
    let mission_now = |t: Instant| since(t).mul_f64(cfg.time_scale);
    let first_k = (since(Instant::now()).as_nanos() / p.as_nanos().max(1)) as u64 + 1;
    let mut k = first_k;
    // 0: phase 1 due, 1: its repeat, 2: the latent, 3: its repeat, 4: the decision.
    let mut stage = 0u32;
    let mut nb: Option<dgn::Neighborhood> = None;
    let mut own_state: Option<NodeState> = None;
    let mut own_latent: Option<NodeState> = None;
    let mut degree = 0u8;
    let mut first_decision: Option<Instant> = None;
    let mut last_decision: Option<Instant> = None;
    let mut rejected = [0u64; 6];
    let mut compute = Duration::ZERO;
    let mut ending: Option<Instant> = None;
    let mut position_open = true;
    // Mission time of the first period in which the agent relays: a belief's age counts
    // from there at the earliest (a briefing is as good as new when the swarm sets off).
    let mut relaying_since: Option<Duration> = None;
    let mission_period = cfg.period.mul_f64(cfg.time_scale).as_secs_f64();
    // Where the agent believes each target is: the last news of it until a period passes
    // without any, then the grid filter's estimate ([`super::track`]), which follows the
    // target's walk away from where the swarm heard nothing.
    let track = TrackGeometry { step: cfg.step, range: cfg.geometry.range, min_sep: cfg.target_separation.0, max_sep: cfg.target_separation.1 };
    let mut beliefs = Beliefs::new(track, mission_period);
    // A HEARTBEAT a second (mission time), the first at once.
    let mut heartbeat =
        tokio::time::interval(Duration::from_secs(1).div_f64(cfg.time_scale.max(1e-6)));
    heartbeat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        let t0 = cfg.epoch + p * k as u32;
        let copy = round_length(p) / COPIES;
        let due = match stage {
            s if s < COPIES => t0 + copy * s,
            s if s < 2 * COPIES => t0 + latent_at(p) + copy * (s - COPIES),
            _ => t0 + decide_at(p),
        };
        // Biased, for a run that replays exactly (lockstep): the end, then the period's
        // timer (a flood on the socket cannot hold a decision back), then the rest.
        tokio::select! {
            biased;
            _ = &mut shutdown, if ending.is_none() => {
                // Told to end: what is already on its way is still read, for one tick of
                // the clock, and nothing more is sent. (In lockstep, what the SITL sent at
                // this instant is then heard whichever the runtime saw first, the end or it.)
                ending = Some(Instant::now() + END_GRACE);
            }
            _ = tokio::time::sleep_until(ending.unwrap_or(due)), if ending.is_some() => break,
            _ = tokio::time::sleep_until(due), if ending.is_none() => {
                let now = Instant::now();
                let decision = (cfg.index_offset + k) as u32;
                let own = lock(&shared).own;
                match stage {
                    0 => {
                        // Phase 1: own features, if the agent relays and knows what it needs.
                        own_state = None;
                        let t = mission_now(now);
                        if own.relaying && relaying_since.is_none() {
                            relaying_since = Some(t);
                        }
                        let me_at = own.position.map(|at| dgn::to_map(&cfg.geometry.frame, at));
                        let targets = beliefs.update(&view, t, relaying_since, me_at, &cfg.geometry.frame);
                        let asked = own.asked.is_some_and(|t| now.saturating_duration_since(t) <= p * 2);
                        if let (true, Some([lat, lon, alt]), [Some(t1), Some(t2)]) = (own.relaying && asked, own.position, targets) {
                            let s = NodeState {
                                decision, lat, lon, alt, targets: [t1, t2], phase: Phase::Features,
                                last_action: own.last_action.min(8), degree, latent: QuantizedLatent { scale: 0.0, values: Vec::new() },
                            };
                            tx.send(&MeshMessage::Node(s.clone()), &mut report).await;
                            own_state = Some(s);
                        } else {
                            tracing::debug!(decision, relaying = own.relaying, asked, position = own.position.is_some(), t1 = targets[0].is_some(), t2 = targets[1].is_some(), "no phase 1 this period");
                        }
                        stage = 1;
                    }
                    s if s != COPIES && s < 2 * COPIES => {
                        // Each round's message goes COPIES times, spread over the round: a
                        // neighbour then misses it only when every copy is lost.
                        let again = if s < COPIES { own_state.clone() } else { own_latent.clone() };
                        if let Some(msg) = again {
                            tx.send(&MeshMessage::Node(msg), &mut report).await;
                        }
                        stage += 1;
                    }
                    s if s == COPIES => {
                        own_latent = None;
                        let heard = view.take_features(decision, policy.message_age());
                        // A radio heard this period is a neighbour only while its latest
                        // position is within range: one that has just walked out of range is
                        // not, as in the task model's graph (BENCHMARKS.md, "Target neighbours
                        // in range").
                        let me_now = own_state.as_ref().map(|s| dgn::to_map(&cfg.geometry.frame, [s.lat, s.lon, s.alt]));
                        let targets_heard: Vec<_> = view
                            .targets_heard(mission_now(now), cfg.period.mul_f64(cfg.time_scale))
                            .into_iter()
                            .filter(|(_, at)| me_now.is_none_or(|me| me.dist(dgn::to_map(&cfg.geometry.frame, *at)) <= cfg.geometry.range))
                            .collect();
                        degree = (heard.iter().filter(|h| h.age == 0).count() + targets_heard.len()).min(255) as u8;
                        nb = None;
                        if let Some(s) = &own_state {
                            let started = std::time::Instant::now();
                            let round = Round { geometry: &cfg.geometry, me: cfg.me, own: s, heard: &heard, targets_heard: &targets_heard, targets_known: s.targets };
                            match round.latent(&policy) {
                                Ok(n) => {
                                    let mut s2 = s.clone();
                                    s2.phase = Phase::Latent;
                                    s2.latent = QuantizedLatent::quantize(&n.own_latent);
                                    tx.send(&MeshMessage::Node(s2.clone()), &mut report).await;
                                    own_latent = Some(s2);
                                    nb = Some(n);
                                }
                                Err(e) => tracing::debug!(decision, error = %e, "the encoder failed: local fallback this period"),
                            }
                            compute = started.elapsed();
                        }
                        let pos = |st: &NodeState| dgn::to_map(&cfg.geometry.frame, [st.lat, st.lon, st.alt]);
                        beliefs.heard = heard.iter().filter(|h| h.age == 0).map(|h| pos(&h.state)).collect();
                        let believed = |k: usize| beliefs.at[k].map(|at| dgn::to_map(&cfg.geometry.frame, at));
                        let mut l = lock(&shared);
                        // What the fallback needs, fresh for this period.
                        l.published = Some(Published {
                            decision: decision.wrapping_sub(1),
                            at: l.published.as_ref().map(|p| p.at).unwrap_or(now),
                            action: l.published.as_ref().map(|p| p.action.clone()).unwrap_or(Err(PolicyFault::Failed("no decision yet".into()))),
                            me: own.position.map(|at| dgn::to_map(&cfg.geometry.frame, at)),
                            heard: beliefs.heard.clone(),
                            targets: [believed(0), believed(1)],
                        });
                        stage = COPIES + 1;
                    }
                    _ => {
                        let latents = view.take_latents(decision);
                        let action = match &nb {
                            Some(n) => {
                                let started = std::time::Instant::now();
                                let r = dgn::decide(&policy, n, cfg.me, &latents, &mut memory);
                                compute += started.elapsed();
                                match r {
                                    Ok(d) => {
                                        report.dropped_members += d.dropped.len() as u64;
                                        if !d.dropped.is_empty() {
                                            tracing::debug!(decision, dropped = ?d.dropped, "neighbours whose latent did not arrive: dropped from this decision");
                                        }
                                        report.dgn_decisions += 1;
                                        report.compute_ms.push(compute.as_secs_f64() * 1e3);
                                        Ok(d.action)
                                    }
                                    Err(e) => Err(e),
                                }
                            }
                            None => Err(PolicyFault::Failed("no DGN decision this period (not relaying, position or targets unknown, or the encoder failed)".into())),
                        };
                        if own_state.is_some() {
                            report.decisions += 1;
                            if action.is_err() {
                                report.faults += 1;
                            }
                            first_decision.get_or_insert(now);
                            last_decision = Some(now);
                        }
                        let mut l = lock(&shared);
                        if let Some(p) = l.published.as_mut() {
                            p.decision = decision;
                            p.at = now;
                            p.action = action;
                        }
                        stage = 0;
                        k += 1;
                    }
                }
            }
            _ = heartbeat.tick(), if ending.is_none() => tx.send(&MeshMessage::Heartbeat, &mut report).await,
            changed = position.changed(), if position_open => match changed {
                Ok(()) => {
                    let pos = *position.borrow_and_update();
                    lock(&shared).own.position = pos;
                }
                // The FC link is gone (the flight ended): nothing more to hear from it.
                Err(_) => position_open = false,
            },
            r = tx.mesh.socket.recv_from(&mut buf) => {
                let Ok((n, _)) = r else { continue };
                tx.mesh.counts.datagrams_in.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                report.bytes_received += n as u64;
                let now = Instant::now();
                for (header, msg) in tx.seal.open(&buf[..n], &mut rejected) {
                    if let (Some(relay), None) = (view.receive(mission_now(now), header, msg), ending) {
                        tx.send(&MeshMessage::Target(relay), &mut report).await;
                    }
                }
            }
        }
    }
    report.running_s = started.elapsed().as_secs_f64() * cfg.time_scale;
    report.late = view.counters.late;
    report.relayed = view.counters.relayed;
    report.rejected = rejected.iter().sum();
    report.refused_by_signing = tx.seal.refused;
    if let (Some(a), Some(b)) = (first_decision, last_decision) {
        report.active_s = (b - a).as_secs_f64() * cfg.time_scale;
    }
    report
}

/// The controller's primary policy in onboard mode: the mesh task's decision of this period.
pub struct OnboardPolicy {
    pub shared: SharedState,
    /// A decision older than this is not used (the mesh task stalled).
    pub max_age: Duration,
}

impl OnboardPolicy {
    fn note_own(&self, world_last: Option<Action>, active: bool) {
        let mut l = lock(&self.shared);
        if let Some(a) = world_last {
            l.own.last_action = a.index() as u8;
        }
        l.own.relaying = active;
        l.own.asked = Some(Instant::now());
    }
}

impl Policy for OnboardPolicy {
    fn name(&self) -> String {
        "dgn-onboard".into()
    }
    fn decide(&mut self, _: &TaskConfig, world: &World, _: &Graph, out: &mut [Decision]) {
        self.note_own(
            world.last_actions.first().copied(),
            world.active.first().copied().unwrap_or(false),
        );
        let l = lock(&self.shared);
        let d = match &l.published {
            Some(p) if p.at.elapsed() <= self.max_age => p.action.clone(),
            Some(_) => Err(PolicyFault::Deadline),
            None => Err(PolicyFault::Failed(
                "the mesh task has not decided yet".into(),
            )),
        };
        out.fill(d);
    }
}

/// The controller's fallback in onboard mode: [`local_fallback`] from the mesh view.
pub struct LocalFallback {
    pub shared: SharedState,
    pub step: f64,
    pub search: Search,
}

impl Policy for LocalFallback {
    fn name(&self) -> String {
        "local-fallback".into()
    }
    fn decide(&mut self, _: &TaskConfig, world: &World, _: &Graph, out: &mut [Decision]) {
        let l = lock(&self.shared);
        let a = match &l.published {
            Some(p) => match p.me.or_else(|| world.agents.first().copied()) {
                Some(me) => local_fallback(me, &p.heard, p.targets, self.step, &mut self.search),
                None => Action::HOLD,
            },
            None => Action::HOLD,
        };
        out.fill(Ok(a));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_mission::{Geo, MapFrame};

    fn frame() -> MapFrame {
        MapFrame::new(Geo { lat: -35.36, lon: 149.16, alt: 584.0 }, [300.0, 300.0])
    }

    #[test]
    fn a_briefed_target_no_agent_hears_is_believed_away_from_the_agents_that_listened() {
        let f = frame();
        let e7 = |x: f64, y: f64| f.map_to_geo(bridging::Point::new(x, y), 0.0).e7();
        let track = TrackGeometry { step: 0.05, range: 0.25, min_sep: 0.5, max_sep: 0.7 };
        let mut view = MeshView::new(&[1, 2], 0, 2);
        view.brief(0, e7(0.65, 0.45));
        view.brief(1, e7(0.1, 0.1));
        let mut b = Beliefs::new(track, 5.0);
        let me = Some(bridging::Point::new(0.6, 0.37));
        // Before the swarm sets off, and for the first periods after, the briefing stands.
        assert_eq!(b.update(&view, Duration::ZERO, None, me, &f)[0], Some(e7(0.65, 0.45)));
        let since = Some(Duration::from_secs(5));
        for k in 1..=HOLD_PERIODS {
            let at = b.update(&view, Duration::from_secs(5 * k as u64), since, me, &f)[0];
            assert_eq!(at, Some(e7(0.65, 0.45)), "period {k}");
        }
        // Then the silence where the agent flies moves the belief beyond its range.
        let mut at = None;
        for k in HOLD_PERIODS + 1..=10 {
            at = b.update(&view, Duration::from_secs(5 * k as u64), since, me, &f)[0];
        }
        let p = dgn::to_map(&f, at.unwrap());
        assert!(p.dist(me.unwrap()) > 0.25, "believed at {p:?}, within range of the agent");
    }
}
