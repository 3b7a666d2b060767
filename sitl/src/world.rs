//! The simulated world: every vehicle, the targets' motion, the faults, and the simulated
//! clock, with no sockets and no wall clock.
//!
//! [`World`] is the deterministic core of the SITL. Frames come in with
//! [`World::deliver`] (from the transports, or directly from a test), time moves only with
//! [`World::step`], and what the vehicles send waits in per-vehicle outboxes
//! ([`World::take_output`]) until a transport or a test collects it. Link faults are applied
//! here, on the simulated clock, so a run with the same config, seed and inputs produces the
//! same bytes. [`crate::sitl::Sitl`] wraps a world with real sockets and a real-time clock.

use crate::codec::Frame;
use crate::config::{ConfigError, SitlConfig};
use crate::fault::{scheduled_events, DelayLine, Direction, Event, LinkShaper};
use crate::autopilot::Autopilot;
use crate::params::Params;
use crate::target::TargetTrack;
use crate::vehicle::{Outbox, Vehicle, VehicleInit, VehicleKind};
use swarm_mission::VehicleId;

struct Place {
    vehicle: Vehicle,
    shaper: Option<LinkShaper>,
    inbox: DelayLine<Frame>,
    delayed_out: DelayLine<Vec<u8>>,
    /// Frames ready for the transports.
    ready: Outbox,
    /// The last position target that reached it (what [`Setpoint::starts_targets`] compares).
    last_setpoint: Option<Setpoint>,
}

/// Counters for benchmarks and logs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorldStats {
    pub frames_in: u64,
    pub frames_out: u64,
    pub bytes_out: u64,
    pub frames_dropped: u64,
}

/// What a position target (SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT) asks for, less its
/// timestamp: two frames with the same are one setpoint sent twice. Floats by their bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Setpoint {
    Local { frame: u8, mask: u16, xyz: [u32; 3], v: [u32; 3], yaw: u32 },
    Global { frame: u8, mask: u16, lat: i32, lon: i32, alt: u32, v: [u32; 3], yaw: u32 },
}

impl Setpoint {
    fn of(frame: &Frame) -> Option<Setpoint> {
        use mavlink::dialects::ardupilotmega::MavMessage;
        let crate::codec::Payload::Message(m) = &frame.payload else { return None };
        let bits = |v: [f32; 3]| v.map(f32::to_bits);
        match m {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => Some(Setpoint::Local {
                frame: t.coordinate_frame as u8,
                mask: t.type_mask.bits(),
                xyz: bits([t.x, t.y, t.z]),
                v: bits([t.vx, t.vy, t.vz]),
                yaw: t.yaw.to_bits(),
            }),
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(t) => Some(Setpoint::Global {
                frame: t.coordinate_frame as u8,
                mask: t.type_mask.bits(),
                lat: t.lat_int,
                lon: t.lon_int,
                alt: t.alt.to_bits(),
                v: bits([t.vx, t.vy, t.vz]),
                yaw: t.yaw.to_bits(),
            }),
            _ => None,
        }
    }

    /// Whether this position target, reaching a copter whose previous one was `last`, is the
    /// swarm's first decision ([`crate::config::TargetStart::FirstWaypoint`]): the copter is
    /// armed and the setpoint is a new one. ArduCopter is sent none before its first waypoint;
    /// PX4's OFFBOARD stream sends its hold setpoint (the launch point at altitude) from
    /// before the switch, through the arming and the climb, until that waypoint: a repeat,
    /// which must not set the targets off before the swarm decides.
    fn starts_targets(&self, last: Option<&Setpoint>, armed: bool) -> bool {
        armed && last != Some(self)
    }
}

pub struct World {
    now_us: u64,
    step_us: u64,
    places: Vec<Place>,
    targets: Option<(TargetTrack, Vec<(usize, usize)>)>,
    events: Vec<(u64, usize, Event)>,
    next_event: usize,
    /// Places whose autopilot went down for a reboot since the transports last looked.
    link_resets: Vec<usize>,
    offboard_out: Option<std::net::SocketAddr>,
    pub stats: WorldStats,
}

impl World {
    pub fn new(cfg: &SitlConfig) -> Result<World, ConfigError> {
        cfg.validate()?;
        let ids: Vec<VehicleId> = cfg.vehicles.iter().map(|v| v.id).collect();
        let n = cfg.vehicles.len() as u64;
        let mut places = Vec::with_capacity(cfg.vehicles.len());
        for (place, spec) in cfg.vehicles.iter().enumerate() {
            let mut params = Params::defaults(spec.id.sysid);
            params.set(crate::params::id::SIM_EKF_READY_S, cfg.ekf_ready_s as f32);
            // Each copter takes the names its own autopilot's table has (a name both know, as
            // SIM_EKF_READY_S, goes to both); one neither knows was refused by validate.
            let ap_params = if spec.kind == VehicleKind::Copter && spec.autopilot == Autopilot::ArduPilot {
                for (name, value) in cfg.params.iter().filter(|(n, _)| crate::params::index_of(n).is_some()) {
                    params.set_named(name, *value)?;
                }
                Vec::new()
            } else {
                cfg.params.clone()
            };
            let mut vehicle = Vehicle::new(VehicleInit {
                id: spec.id,
                kind: spec.kind,
                autopilot: spec.autopilot,
                origin: spec.home,
                params,
                gps_lock_us: (cfg.gps_lock_s * 1e6) as u64,
                // Spread the vehicles' schedules over a 100 ms window.
                phase_us: (place as u64 * 100_000 / n.max(1)) / 1000 * 1000,
            });
            if spec.kind == VehicleKind::Copter && spec.autopilot == Autopilot::Px4 {
                // PX4's names; an ArduPilot-only name (FS_GCS_ENABLE, ...) is ArduPilot
                // vehicles' business.
                for (name, value) in &ap_params {
                    vehicle.set_px4_param(name, *value);
                }
            }
            places.push(Place {
                vehicle,
                shaper: LinkShaper::for_vehicle(&cfg.faults, spec.id, place, cfg.seed),
                inbox: DelayLine::default(),
                delayed_out: DelayLine::default(),
                ready: Outbox::default(),
                last_setpoint: None,
            });
        }
        let targets = cfg.targets.as_ref().map(|t| {
            let track = TargetTrack::new(&t.motion, &t.task, t.seed, t.map(), (t.decision_period_s * 1e6) as u64);
            let track = match t.start {
                crate::config::TargetStart::Boot => track,
                crate::config::TargetStart::FirstWaypoint => track.parked(),
            };
            let nodes = t.nodes.iter().filter_map(|(slot, id)| ids.iter().position(|x| x == id).map(|p| (*slot, p))).collect();
            (track, nodes)
        });
        let mut w = World {
            now_us: 0,
            step_us: cfg.physics_step_ms as u64 * 1000,
            places,
            targets,
            events: scheduled_events(&cfg.faults, &ids),
            next_event: 0,
            link_resets: Vec::new(),
            offboard_out: cfg.offboard_out,
            stats: WorldStats::default(),
        };
        w.place_targets();
        Ok(w)
    }

    /// Simulated time, microseconds since start.
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    pub fn len(&self) -> usize {
        self.places.len()
    }

    pub fn is_empty(&self) -> bool {
        self.places.is_empty()
    }

    pub fn vehicle(&self, place: usize) -> &Vehicle {
        &self.places[place].vehicle
    }

    pub fn vehicles(&self) -> impl Iterator<Item = &Vehicle> {
        self.places.iter().map(|p| &p.vehicle)
    }

    pub fn place_of(&self, id: VehicleId) -> Option<usize> {
        self.places.iter().position(|p| p.vehicle.id == id)
    }

    /// The targets' decision index and normalized positions `P_k` (what the controller's
    /// task model sees at each decision).
    pub fn target_decision(&mut self) -> Option<(usize, Vec<bridging::Point>)> {
        let now = self.now_us;
        self.targets.as_mut().map(|(t, _)| t.decision_positions(now))
    }

    /// A frame that arrived on the link of the vehicle at `place`, now. It goes through the
    /// link's faults and is handled at the next step.
    pub fn deliver(&mut self, place: usize, frame: Frame) {
        let now = self.now_us;
        let Some(p) = self.places.get_mut(place) else { return };
        self.stats.frames_in += 1;
        let release = match &mut p.shaper {
            None => now,
            Some(s) => match s.admit(now, Direction::Uplink) {
                Some(t) => t,
                None => {
                    self.stats.frames_dropped += 1;
                    return;
                }
            },
        };
        p.inbox.push(release, frame);
    }

    /// Advances the world by exactly `dt_us`, in physics steps of at most
    /// `physics_step_ms` (the last one shorter if `dt_us` is not a multiple).
    pub fn step(&mut self, dt_us: u64) {
        let end = self.now_us + dt_us;
        while self.now_us < end {
            let dt = self.step_us.min(end - self.now_us);
            self.substep(dt);
        }
    }

    /// Advances to simulated time `t_us` (no-op if already there).
    pub fn advance_to(&mut self, t_us: u64) {
        if t_us > self.now_us {
            self.step(t_us - self.now_us);
        }
    }

    fn place_targets(&mut self) {
        let now = self.now_us;
        if let Some((track, nodes)) = &mut self.targets {
            let at = track.at(now);
            for &(slot, place) in nodes.iter() {
                if let Some(&(g, v)) = at.get(slot) {
                    self.places[place].vehicle.place(g, v);
                }
            }
        }
    }

    fn substep(&mut self, dt: u64) {
        let now = self.now_us + dt;
        self.now_us = now;
        while let Some(&(t, place, ev)) = self.events.get(self.next_event) {
            if t > now {
                break;
            }
            self.next_event += 1;
            let v = &mut self.places[place].vehicle;
            tracing::info!(net = v.id.network, sysid = v.id.sysid, t_ms = now / 1000, event = ?ev, "scheduled fault");
            match ev {
                Event::Fail(f) => v.fail(f, now),
                Event::GpsLost(lost) => v.set_gps_lost(lost, now),
                Event::ModeChange(m) => v.pilot_mode_change(m, now),
                Event::Battery(level) => v.battery_fault(level, now),
                Event::Reboot { down_us } => v.reboot(now, down_us),
                Event::TelemetryStop => v.stop_telemetry(now),
            }
        }
        self.place_targets();
        let stats = &mut self.stats;
        for (place, p) in self.places.iter_mut().enumerate() {
            while let Some(frame) = p.inbox.pop_due(now) {
                if let Some(sp) = Setpoint::of(&frame).filter(|_| p.vehicle.kind == VehicleKind::Copter) {
                    if let Some((track, _)) = self.targets.as_mut().filter(|(t, _)| !t.is_started()) {
                        // The swarm's first decision reaches a copter: parked targets set off.
                        if sp.starts_targets(p.last_setpoint.as_ref(), p.vehicle.is_armed()) {
                            tracing::info!(t_ms = now / 1000, sysid = p.vehicle.id.sysid, "first waypoint: the targets set off");
                            track.start(now);
                        }
                    }
                    p.last_setpoint = Some(sp);
                }
                p.vehicle.handle(&frame, now);
            }
            p.vehicle.update(now, dt);
            p.vehicle.emit_due(now);
            if p.vehicle.take_link_reset() {
                self.link_resets.push(place);
            }
            // Through the link's faults to the ready queue.
            let out = &mut p.vehicle.outbox;
            if out.is_empty() && p.delayed_out.is_empty() {
                continue;
            }
            match &mut p.shaper {
                None => {
                    let base = p.ready.bytes.len();
                    p.ready.bytes.extend_from_slice(&out.bytes);
                    p.ready.ends.extend(out.ends.iter().map(|e| e + base));
                    stats.frames_out += out.ends.len() as u64;
                    stats.bytes_out += out.bytes.len() as u64;
                }
                Some(s) => {
                    for f in out.frames() {
                        match s.admit(now, Direction::Downlink) {
                            Some(t) if t <= now => {
                                p.ready.bytes.extend_from_slice(f);
                                p.ready.ends.push(p.ready.bytes.len());
                                stats.frames_out += 1;
                                stats.bytes_out += f.len() as u64;
                            }
                            Some(t) => p.delayed_out.push(t, f.to_vec()),
                            None => stats.frames_dropped += 1,
                        }
                    }
                    while let Some(f) = p.delayed_out.pop_due(now) {
                        p.ready.bytes.extend_from_slice(&f);
                        p.ready.ends.push(p.ready.bytes.len());
                        stats.frames_out += 1;
                        stats.bytes_out += f.len() as u64;
                    }
                }
            }
            out.clear();
        }
    }

    /// The frames the vehicle at `place` has sent since the last call; the caller sends
    /// them and then clears the outbox.
    pub fn take_output(&mut self, place: usize) -> &mut Outbox {
        &mut self.places[place].ready
    }

    /// Places whose autopilot rebooted since the last call: their connections are dropped.
    pub fn take_link_resets(&mut self) -> Vec<usize> {
        std::mem::take(&mut self.link_resets)
    }

    /// Where the vehicle at `place` sends besides the GCS addresses: PX4 SITL's offboard API
    /// port (`SitlConfig::offboard_out` + place), when configured.
    pub fn extra_out(&self, place: usize) -> Option<std::net::SocketAddr> {
        self.offboard_out.map(|a| std::net::SocketAddr::new(a.ip(), a.port() + place as u16))
    }

    /// Places with frames waiting.
    pub fn places_with_output(&self) -> impl Iterator<Item = usize> + '_ {
        self.places.iter().enumerate().filter(|(_, p)| !p.ready.is_empty()).map(|(i, _)| i)
    }
}

#[cfg(test)]
mod target_start {
    use super::Setpoint;
    use crate::codec::{Frame, Payload};
    use mavlink::dialects::ardupilotmega::*;

    fn global(ms: u32, lat: i32, lon: i32, alt: f32) -> Frame {
        let m = MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
            time_boot_ms: ms,
            lat_int: lat,
            lon_int: lon,
            alt,
            type_mask: PositionTargetTypemask::from_bits_truncate(0b1101_1111_1000),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        });
        Frame { version: mavlink::MavlinkVersion::V2, sequence: 0, system_id: 255, component_id: 190, message_id: 86, payload: Payload::Message(m), signed: None }
    }

    #[test]
    fn px4s_hold_stream_does_not_set_the_targets_off_and_the_first_waypoint_does() {
        let hold = |ms| Setpoint::of(&global(ms, 473_977_420, 85_455_940, 20.0)).unwrap();
        let waypoint = Setpoint::of(&global(9_000, 473_978_000, 85_456_500, 20.0)).unwrap();
        // The stream from preflight: disarmed, then armed, the same setpoint at each tick.
        assert!(!hold(0).starts_targets(None, false), "disarmed: a setpoint only feeds PX4's stream");
        assert!(!hold(200).starts_targets(Some(&hold(0)), false));
        assert!(!hold(400).starts_targets(Some(&hold(200)), true), "armed, the hold setpoint again (its timestamp aside)");
        assert!(waypoint.starts_targets(Some(&hold(400)), true), "the first waypoint");
        // ArduCopter: nothing before its first waypoint, which sets them off.
        assert!(waypoint.starts_targets(None, true));
        // Not a position target.
        let hb = Frame { message_id: 0, payload: Payload::Message(MavMessage::HEARTBEAT(Default::default())), ..global(0, 0, 0, 0.0) };
        assert!(Setpoint::of(&hb).is_none());
    }
}
