//! The sources' side of the live view: a [`Publisher`] takes a [`Snapshot`] at a bounded
//! rate and hands it on through a `tokio::sync::watch` channel, where the latest value wins.
//!
//! Whoever publishes (the flight hub, a replay, the demo) never waits: `watch` keeps one value,
//! a send replaces it without blocking, and a slow browser only ever misses intermediate
//! frames, never backs up the controller. The publisher also keeps the decision record the
//! view needs (tick, linked, the coverage strip, who used the fallback), fed with each
//! decision as the record's `decisions.jsonl` is. [`Publisher::publish_flight`] builds the
//! hub's snapshot from its vehicle table: the only code of the view that reads the hub.

use super::state::{Kind, Snapshot, VehicleView};
use crate::flight::record::DecisionLine;
use crate::flight::vehicle::{Release, Role, Suspension, Vehicle};
use crate::flight::{Moment, Observer, Phase};
use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;
use swarm_mission::Mission;
use tokio::sync::watch;
use tokio::time::Instant;

/// How often a source publishes between decisions (every decision publishes too).
pub const DEFAULT_RATE_HZ: f64 = 5.0;

/// The decisions so far, as the view shows them.
#[derive(Debug, Clone, Default)]
struct DecisionRecord {
    tick: usize,
    linked: Option<bool>,
    covered: usize,
    coverage: String,
    /// (network, sysid) of the agents whose last decision came from the fallback.
    fallback: HashSet<(u16, u8)>,
}

/// Publishes snapshots; dropping it ends the view's streams (the run is over).
pub struct Publisher {
    tx: watch::Sender<Arc<Snapshot>>,
    period: Duration,
    next: Option<Instant>,
    record: DecisionRecord,
}

impl Publisher {
    /// A publisher that publishes at most `rate_hz` times a second between decisions, and the
    /// receiving end for the view's server.
    pub fn new(rate_hz: f64) -> (Publisher, watch::Receiver<Arc<Snapshot>>) {
        let (tx, rx) = watch::channel(Arc::new(Snapshot::empty()));
        let period = Duration::from_secs_f64(1.0 / rate_hz.clamp(0.1, 1000.0));
        (Publisher { tx, period, next: None, record: DecisionRecord::default() }, rx)
    }

    /// Records one decision: `linked` is `None` when none could be taken at that tick.
    pub fn record_decision(&mut self, tick: usize, linked: Option<bool>, fallback: impl IntoIterator<Item = (u16, u8)>) {
        let r = &mut self.record;
        r.tick = tick;
        r.linked = Some(linked.unwrap_or(false));
        if linked == Some(true) {
            r.covered += 1;
        }
        // Bounded: a strip longer than this is not drawn anyway.
        if r.coverage.len() < 100_000 {
            r.coverage.push(match linked {
                Some(true) => '1',
                Some(false) => '0',
                None => '-',
            });
        }
        r.fallback = fallback.into_iter().collect();
    }

    /// Records a decision as the hub logs it.
    pub fn record_line(&mut self, line: &DecisionLine) {
        let linked = if line.skipped.is_some() { None } else { Some(line.linked) };
        let fb: Vec<(u16, u8)> = line.agents.iter().filter(|a| a.fallback).map(|a| (a.network, a.sysid)).collect();
        self.record_decision(line.tick, linked, fb);
    }

    /// Whether a snapshot is due at `now` (the rate's period has passed since the last one).
    pub fn due(&self, now: Instant) -> bool {
        self.next.is_none_or(|at| now >= at)
    }

    /// Publishes `s` with the decision record filled in. Never blocks.
    pub fn publish(&mut self, now: Instant, mut s: Snapshot) {
        let r = &self.record;
        s.tick = r.tick;
        s.linked = r.linked;
        s.covered = r.covered;
        s.coverage.clone_from(&r.coverage);
        for v in &mut s.vehicles {
            v.fallback = v.kind == Kind::Agent && r.fallback.contains(&(v.network, v.sysid));
        }
        self.next = Some(now + self.period);
        self.tx.send_replace(Arc::new(s));
    }

    /// The hub's snapshot of its vehicles at `now` (`t` mission seconds since the start),
    /// published when due or when `force`d (after a decision, at the end).
    #[allow(clippy::too_many_arguments)]
    pub fn publish_flight(&mut self, now: Instant, force: bool, t: f64, stage: &str, mission: &Mission, vehicles: &[Vehicle], time_scale: f64, max_position_age: Duration) {
        if !(force || self.due(now)) {
            return;
        }
        let views = vehicles.iter().map(|v| vehicle_view(v, mission, now, time_scale, max_position_age)).collect();
        let s = Snapshot { t, stage: stage.to_string(), vehicles: views, ..Snapshot::empty() };
        self.publish(now, s);
    }

    /// Publishes the final state: `stage` becomes `done`, with why the run ended.
    pub fn publish_end(&mut self, now: Instant, end_reason: &str) {
        let mut s = (**self.tx.borrow()).clone();
        s.stage = "done".into();
        s.end_reason = Some(end_reason.to_string());
        self.publish(now, s);
    }
}

/// The flight hub's observer: a snapshot of its vehicles when one is due (or forced), the
/// decision record with each decision, the final state at the end.
impl Observer for Publisher {
    fn on_tick(&mut self, m: &Moment<'_>, force: bool) {
        self.publish_flight(m.now, force, m.t, m.stage, m.mission, m.vehicles, m.time_scale, m.max_position_age);
    }

    fn on_decision(&mut self, line: &DecisionLine) {
        self.record_line(line);
    }

    fn on_end(&mut self, now: Instant, end_reason: &str) {
        self.publish_end(now, end_reason);
    }
}

/// One hub vehicle as the view shows it.
fn vehicle_view(v: &Vehicle, mission: &Mission, now: Instant, time_scale: f64, max_position_age: Duration) -> VehicleView {
    let mission_secs = |at: Instant| now.saturating_duration_since(at).as_secs_f64() * time_scale;
    let map = v.tel.position.map(|(g, _, _)| mission.frame.geo_to_map(g));
    let [w, h] = mission.frame.size_m;
    let fresh = v.tel.position.is_some_and(|(_, _, at)| mission_secs(at) <= max_position_age.as_secs_f64());
    let (kind, in_graph) = match v.role {
        Role::Agent(_) => (Kind::Agent, v.phase == Phase::Relaying && fresh),
        Role::Target(_) => (Kind::Target, fresh),
    };
    VehicleView {
        sysid: v.id.sysid,
        network: v.id.network,
        kind,
        role: v.role_name(),
        phase: v.phase.name().to_string(),
        // A target is a ground radio: its autopilot mode means nothing here.
        mode: if kind == Kind::Agent { v.tel.mode.map(|m| v.ap().mode_name(m)) } else { None },
        armed: v.tel.armed,
        pos_m: map.map(|p| [p.x * w, p.y * h]),
        alt_m: v.tel.position.map(|(_, rel, _)| rel),
        age_s: v.tel.heard.map(mission_secs),
        in_graph,
        lost: matches!(v.phase, Phase::Suspended(Suspension::Silent)),
        overridden: matches!(v.phase, Phase::Released(Release::PilotOverride { .. })),
        failsafe: matches!(v.phase, Phase::Released(Release::Failsafe { .. })) || v.tel.failsafe_state,
        fallback: false,
        map,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The live view names an agent's mode in its autopilot's words (the one its HEARTBEAT
    /// names, else the one the mission pins): OFFBOARD and AUTO.* for PX4, GUIDED for ArduPilot.
    #[tokio::test(start_paused = true)]
    async fn an_agents_mode_is_named_in_its_autopilots_words() {
        use crate::flight::autopilot::{Autopilot, Mode};
        use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage, MavType, HEARTBEAT_DATA};
        let mission = Mission::load(concat!(env!("CARGO_MANIFEST_DIR"), "/missions/paper-3-agents-px4.yaml")).unwrap();
        let now = Instant::now();
        let view = |autopilot: MavAutopilot, custom_mode: u32, pinned: Option<Autopilot>| {
            let mut v = Vehicle::new(swarm_mission::VehicleId { network: 0, sysid: 1 }, 0, Role::Agent(0), now);
            v.pinned = pinned;
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode, autopilot, mavtype: MavType::MAV_TYPE_QUADROTOR, ..Default::default() });
            v.ingest(1, &hb, now, 0.0);
            vehicle_view(&v, &mission, now, 1.0, Duration::from_secs(3)).mode
        };
        let px4 = |m| Autopilot::Px4.custom_mode(m);
        assert_eq!(view(MavAutopilot::MAV_AUTOPILOT_PX4, px4(Mode::Control), None), Some("OFFBOARD"));
        assert_eq!(view(MavAutopilot::MAV_AUTOPILOT_PX4, px4(Mode::Rtl), None), Some("AUTO.RTL"));
        assert_eq!(view(MavAutopilot::MAV_AUTOPILOT_PX4, (4 << 16) | (3 << 24), None), Some("AUTO.LOITER"));
        assert_eq!(view(MavAutopilot::MAV_AUTOPILOT_PX4, 3 << 16, None), Some("POSCTL"));
        assert_eq!(view(MavAutopilot::MAV_AUTOPILOT_GENERIC, px4(Mode::Land), Some(Autopilot::Px4)), Some("AUTO.LAND"));
        assert_eq!(view(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4, Some(Autopilot::Px4)), Some("GUIDED"));
    }

    #[tokio::test(start_paused = true)]
    async fn between_decisions_snapshots_are_published_at_the_bounded_rate_only() {
        let (mut p, rx) = Publisher::new(5.0);
        let start = Instant::now();
        assert!(p.due(start));
        p.publish(start, Snapshot::empty());
        assert!(!p.due(start + Duration::from_millis(199)));
        assert!(p.due(start + Duration::from_millis(200)));
        assert!(rx.has_changed().unwrap());
    }

    #[tokio::test(start_paused = true)]
    async fn the_latest_snapshot_wins_and_a_reader_that_never_reads_blocks_nothing() {
        let (mut p, mut rx) = Publisher::new(5.0);
        let now = Instant::now();
        for tick in 1..=1000 {
            p.record_decision(tick, Some(tick % 2 == 0), []);
            p.publish(now, Snapshot::empty());
        }
        let s = rx.borrow_and_update().clone();
        assert_eq!(s.tick, 1000);
        assert_eq!(s.covered, 500);
        assert_eq!(s.coverage.len(), 1000);
    }

    #[tokio::test(start_paused = true)]
    async fn the_decision_record_marks_skipped_ticks_and_fallback_agents() {
        let (mut p, rx) = Publisher::new(5.0);
        p.record_decision(1, Some(true), []);
        p.record_decision(2, None, []);
        p.record_decision(3, Some(false), [(0, 2)]);
        let mut s = Snapshot::empty();
        for sysid in [1, 2] {
            s.vehicles.push(VehicleView {
                sysid,
                network: 0,
                kind: Kind::Agent,
                role: String::new(),
                phase: "relaying".into(),
                mode: None,
                armed: true,
                pos_m: None,
                alt_m: None,
                age_s: None,
                in_graph: true,
                lost: false,
                overridden: false,
                failsafe: false,
                fallback: false,
                map: None,
            });
        }
        p.publish(Instant::now(), s);
        let s = rx.borrow().clone();
        assert_eq!(s.coverage, "1-0");
        assert_eq!((s.tick, s.covered, s.linked), (3, 1, Some(false)));
        assert_eq!(s.vehicles.iter().map(|v| v.fallback).collect::<Vec<_>>(), vec![false, true]);
    }
}
