//! `swarmctl replay RUN_DIR`: a recorded run played through the live view (`--serve`), or its
//! static figure drawn again (`--svg`).
//!
//! A run directory holds `report.json` (the vehicles with their state history in mission
//! seconds, the map, the clock: `time_scale` and `started_unix_us`), `decisions.jsonl` (one
//! line per decision) and `traffic.tlog` (every frame with its wall-clock time). [`Run::load`]
//! reads all three, checking everything once: a missing file, a line that is not a decision,
//! a truncated or corrupt tlog is an error naming the file and the line or byte, never a
//! panic. [`Run::play`] then walks the merged timeline in mission time (tlog times are turned
//! into mission seconds with the run's `time_scale`) and publishes snapshots as the flight
//! hub does: positions and modes from the tlog, states from the report's history, decisions
//! from the log.
//!
//! Runs recorded before the report held its map and clock need `--mission FILE`; their clock
//! is then estimated (the tlog's span against the last state change) and a warning says so.
//! Each MAVLink network has its own tlog (`traffic.tlog` for network 0, `traffic-netK.tlog`
//! for network K: [`crate::tlog::path_for_network`]); a frame is the vehicle's of that
//! network with its system id, so networks that reuse system ids replay apart.

use super::publish::Publisher;
use super::state::{Kind, MapInfo, Snapshot, VehicleView};
use crate::flight::autopilot::Autopilot;
use crate::mav::Inbound;
use bridging::{Point, TaskConfig};
use mavlink::dialects::ardupilotmega::{MavMessage, MavModeFlag, MavState, MavType};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Duration;
use swarm_mission::{Geo, MapFrame, Mission};

/// Positions older than this (mission seconds) take a vehicle out of the graph, as in flight.
const MAX_POSITION_AGE_S: f64 = 2.0;

/// Why a run directory cannot be replayed. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{path}: cannot read it: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}:{line}: {message}")]
    Line { path: PathBuf, line: usize, message: String },
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("{0}")]
    Tlog(#[from] crate::tlog::ReadError),
}

/// The parts of `report.json` a replay uses (every other field is ignored).
#[derive(Debug, Clone, Deserialize)]
pub struct ReportFile {
    pub mission: String,
    pub policy: String,
    pub decisions: usize,
    pub linked_decisions: usize,
    pub coverage_pct: f64,
    #[serde(default)]
    pub end_reason: String,
    pub vehicles: Vec<ReportVehicle>,
    /// Mission seconds per wall second of the run (the SITL's speedup; 1 in `fly`).
    pub time_scale: Option<f64>,
    /// When the flight started, microseconds since the Unix epoch (the tlog's clock).
    pub started_unix_us: Option<u64>,
    pub map: Option<ReportMap>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ReportVehicle {
    pub sysid: u8,
    pub network: u16,
    pub role: String,
    /// (mission seconds, state name) at every change.
    pub history: Vec<(f64, String)>,
    /// The autopilot the run read from its HEARTBEAT ("ardupilot", "px4"; absent in reports
    /// from before PX4): whose words name its modes until the tlog's HEARTBEAT says.
    #[serde(default)]
    pub autopilot: Option<String>,
}

impl ReportVehicle {
    fn autopilot(&self) -> Autopilot {
        match self.autopilot.as_deref() {
            Some("px4") => Autopilot::Px4,
            _ => Autopilot::ArduPilot,
        }
    }
}

/// The map as `report.json` records it (what the view and the figure need of the mission).
#[derive(Debug, Clone, serde::Serialize, Deserialize)]
pub struct ReportMap {
    pub origin: Geo,
    pub size_m: [f64; 2],
    /// The geofence's corners, normalized.
    pub fence: [[f64; 2]; 2],
    pub comm_range: f64,
    pub episode_steps: usize,
    pub agent_starts: Vec<[f64; 2]>,
}

impl ReportMap {
    pub fn of_mission(m: &Mission) -> ReportMap {
        ReportMap {
            origin: m.frame.origin,
            size_m: m.frame.size_m,
            fence: [[m.geofence.min.x, m.geofence.min.y], [m.geofence.max.x, m.geofence.max.y]],
            comm_range: m.task.comm_range,
            episode_steps: m.task.episode_steps,
            agent_starts: m.task.agent_starts.iter().map(|p| [p.x, p.y]).collect(),
        }
    }
}

/// One line of `decisions.jsonl`, as [`crate::flight::record::DecisionLine`] writes it.
#[derive(Debug, Clone, Deserialize)]
pub struct Decision {
    pub tick: usize,
    pub t: f64,
    pub linked: bool,
    /// The targets' positions, T1 first (two in the paper's task, K in general).
    pub targets: Option<Vec<[f64; 2]>>,
    pub agents: Vec<DecisionAgent>,
    #[serde(default)]
    pub skipped: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct DecisionAgent {
    pub sysid: u8,
    pub network: u16,
    pub pos: [f64; 2],
    #[serde(default)]
    pub fallback: bool,
}

/// What a replay takes from one tlog frame.
#[derive(Debug, Clone, Copy)]
enum Telemetry {
    Position { geo: Geo, rel_alt: f64 },
    /// `autopilot`: HEARTBEAT.autopilot's, when it names ArduPilot or PX4.
    Heartbeat { mode: u32, autopilot: Option<Autopilot>, armed: bool, critical: bool },
    Other,
}

/// How [`Run::play`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Played {
    /// The whole run was played, its end published.
    ToTheEnd,
    /// Its `stop` resolved first.
    Stopped,
}

/// A recorded run, loaded and checked.
pub struct Run {
    pub dir: PathBuf,
    pub report: ReportFile,
    pub map: ReportMap,
    pub time_scale: f64,
    pub decisions: Vec<Decision>,
    /// (mission seconds, vehicle index, what it said), in time order.
    telemetry: Vec<(f64, usize, Telemetry)>,
    /// Warnings for the operator (an estimated clock).
    pub warnings: Vec<String>,
}

fn read(path: &Path) -> Result<Vec<u8>, ReplayError> {
    std::fs::read(path).map_err(|source| ReplayError::Read { path: path.to_path_buf(), source })
}

impl Run {
    /// Loads `dir`; `mission` supplies the map of a run whose report does not record it.
    pub fn load(dir: &Path, mission: Option<&Mission>) -> Result<Run, ReplayError> {
        let report_path = dir.join("report.json");
        let report: ReportFile = serde_json::from_slice(&read(&report_path)?).map_err(|e| ReplayError::Line {
            path: report_path.clone(),
            line: e.line(),
            message: format!("not a swarmctl report: {e}"),
        })?;
        let map = match (mission, &report.map) {
            (Some(m), _) => ReportMap::of_mission(m),
            (None, Some(map)) => map.clone(),
            (None, None) => {
                return Err(ReplayError::File {
                    path: report_path,
                    message: "the report does not record the map (a run from before `swarmctl replay`): give the mission it flew with --mission FILE".into(),
                })
            }
        };
        if !(map.size_m.iter().all(|s| s.is_finite() && *s > 0.0) && map.comm_range.is_finite() && map.comm_range > 0.0) {
            return Err(ReplayError::File { path: report_path, message: format!("map.size_m {:?} / map.comm_range {}: expected positive numbers", map.size_m, map.comm_range) });
        }
        let decisions = read_decisions(&dir.join("decisions.jsonl"))?;
        let tlog_path = dir.join("traffic.tlog");
        let mut frames = Vec::new();
        for network in report.vehicles.iter().map(|v| v.network).collect::<std::collections::BTreeSet<u16>>() {
            let path = crate::tlog::path_for_network(&tlog_path, network);
            // Network 0's tlog is always written; another network's only once it sent a frame.
            if network != 0 && !path.exists() {
                continue;
            }
            frames.extend(crate::tlog::read(&read(&path)?, &path)?.into_iter().map(|(us, inb)| (us, network, inb)));
        }
        frames.sort_by_key(|f| f.0);

        let mut warnings = Vec::new();
        let last_change = report.vehicles.iter().flat_map(|v| v.history.iter().map(|(t, _)| *t)).fold(0.0f64, f64::max);
        let (first_us, last_us) = (frames.first().map(|f| f.0), frames.last().map(|f| f.0));
        let started = report.started_unix_us.or(first_us).unwrap_or(0);
        let time_scale = match report.time_scale {
            Some(s) if s.is_finite() && s > 0.0 => s,
            _ => {
                let wall = (last_us.unwrap_or(0).saturating_sub(started)) as f64 * 1e-6;
                let est = if wall > 1.0 && last_change > 0.0 { (last_change / wall).max(1e-3) } else { 1.0 };
                warnings.push(format!("{}: no time_scale recorded: the run's clock is estimated at {est:.2} mission seconds per second", report_path.display()));
                est
            }
        };
        let mut telemetry = Vec::new();
        for (us, network, inb) in &frames {
            let Some(v) = vehicle_of(&report.vehicles, *network, inb) else { continue };
            let t = (*us as f64 - started as f64) * 1e-6 * time_scale;
            let what = telemetry_of(&inb.message);
            if !matches!(what, Telemetry::Other) {
                telemetry.push((t, v, what));
            }
        }
        telemetry.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Run { dir: dir.to_path_buf(), report, map, time_scale, decisions, telemetry, warnings })
    }

    /// The view's map of this run.
    pub fn map_info(&self) -> MapInfo {
        let [w, h] = self.map.size_m;
        let f = self.map.fence;
        MapInfo {
            mission: self.report.mission.clone(),
            policy: self.report.policy.clone(),
            source: "replay".into(),
            size_m: [w, h],
            fence_m: [[f[0][0] * w, f[0][1] * h], [f[1][0] * w, f[1][1] * h]],
            comm_range: self.map.comm_range,
            comm_range_m: self.map.comm_range * w,
            episode_steps: self.map.episode_steps,
        }
    }

    /// The last instant of the record, mission seconds.
    pub fn end_t(&self) -> f64 {
        let d = self.decisions.last().map(|d| d.t).unwrap_or(0.0);
        let f = self.telemetry.last().map(|f| f.0).unwrap_or(0.0);
        let h = self.report.vehicles.iter().flat_map(|v| v.history.last().map(|h| h.0)).fold(0.0f64, f64::max);
        d.max(f).max(h)
    }

    /// Plays the run at `speed` mission seconds per second, from its start to its end,
    /// publishing snapshots to `publisher`; returns early when `stop` resolves. Whether it did
    /// ([`Played::Stopped`]): `stop` is then spent.
    pub async fn play(&self, publisher: &mut Publisher, speed: f64, stop: impl std::future::Future<Output = ()>) -> Played {
        tokio::pin!(stop);
        let frame = MapFrame::new(self.map.origin, self.map.size_m);
        let mut cursor = Cursor::new(self.report.vehicles.len());
        let start = tokio::time::Instant::now();
        let end = self.end_t();
        let mut ticker = tokio::time::interval(Duration::from_millis(100));
        loop {
            tokio::select! {
                _ = &mut stop => return Played::Stopped,
                at = ticker.tick() => {
                    let t = (at.duration_since(start).as_secs_f64() * speed).min(end);
                    cursor.advance(self, t, publisher);
                    publisher.publish(at, self.snapshot(&cursor, &frame, t));
                    if t >= end {
                        publisher.publish_end(at, &format!("replay over: {}", self.report.end_reason));
                        return Played::ToTheEnd;
                    }
                }
            }
        }
    }

    fn stage_at(&self, t: f64) -> &'static str {
        match (self.decisions.first(), self.decisions.last()) {
            (Some(first), _) if t < first.t => "launch",
            (Some(_), Some(last)) if t <= last.t => "episode",
            (Some(_), _) => "ending",
            _ => "preflight",
        }
    }

    fn snapshot(&self, c: &Cursor, frame: &MapFrame, t: f64) -> Snapshot {
        let [w, h] = self.map.size_m;
        let vehicles = self
            .report
            .vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let s = &c.vehicles[i];
                let phase = v.history.get(s.history).map(|h| h.1.clone()).unwrap_or_else(|| "waiting".into());
                let map = s.position.map(|(g, _, _)| frame.geo_to_map(g));
                let fresh = s.position.is_some_and(|(_, _, at)| t - at <= MAX_POSITION_AGE_S);
                let kind = if v.role.starts_with("agent") { Kind::Agent } else { Kind::Target };
                VehicleView {
                    sysid: v.sysid,
                    network: v.network,
                    kind,
                    role: v.role.clone(),
                    in_graph: fresh && (kind == Kind::Target || phase == "relaying"),
                    lost: phase == "lost",
                    overridden: phase == "pilot_control",
                    failsafe: phase == "failsafe" || s.critical,
                    fallback: false,
                    phase,
                    // In its autopilot's words: GUIDED, RTL for ArduCopter; OFFBOARD, AUTO.RTL for PX4.
                    mode: if kind == Kind::Agent { s.mode.map(|m| s.autopilot.unwrap_or_else(|| v.autopilot()).mode_name(m)) } else { None },
                    armed: s.armed,
                    pos_m: map.map(|p| [p.x * w, p.y * h]),
                    alt_m: s.position.map(|(_, rel, _)| rel),
                    age_s: s.heard.map(|at| (t - at).max(0.0)),
                    map,
                }
            })
            .collect();
        Snapshot { t, stage: self.stage_at(t).into(), vehicles, ..Snapshot::empty() }
    }

    /// The run's trajectory figure, drawn again from `decisions.jsonl` and the report's
    /// figures (as the run wrote `trajectory.svg`).
    pub fn trajectory_svg(&self) -> String {
        let mut trajectory = Vec::new();
        for d in self.decisions.iter().filter(|d| d.skipped.is_none()) {
            let Some(targets) = d.targets.as_ref().filter(|t| t.len() >= 2) else { continue };
            let agents = d.agents.iter().map(|a| Point::new(a.pos[0], a.pos[1])).collect();
            trajectory.push((agents, targets.iter().map(|t| Point::new(t[0], t[1])).collect(), d.linked));
        }
        let starts: Vec<Point> = self.map.agent_starts.iter().map(|p| Point::new(p[0], p[1])).collect();
        let n = starts.len().max(1);
        let mut task = TaskConfig::paper(n);
        task.comm_range = self.map.comm_range;
        task.episode_steps = self.map.episode_steps;
        if !starts.is_empty() {
            task.agent_starts = starts;
        }
        let r = &self.report;
        let title = format!("Trajectories: {} ({})", r.mission, r.policy);
        crate::plot::trajectory_figure_of(&title, &trajectory, r.linked_decisions, r.decisions, r.coverage_pct, &task, self.map.size_m)
    }
}

/// How far a replay has got: per vehicle its latest telemetry and state.
struct Cursor {
    telemetry: usize,
    decisions: usize,
    vehicles: Vec<VehicleAt>,
}

#[derive(Debug, Clone, Default)]
struct VehicleAt {
    /// Index into the vehicle's history of its state now.
    history: usize,
    position: Option<(Geo, f64, f64)>,
    heard: Option<f64>,
    mode: Option<u32>,
    autopilot: Option<Autopilot>,
    armed: bool,
    critical: bool,
}

impl Cursor {
    fn new(n: usize) -> Cursor {
        Cursor { telemetry: 0, decisions: 0, vehicles: vec![VehicleAt::default(); n] }
    }

    /// Applies everything recorded up to mission time `t`.
    fn advance(&mut self, run: &Run, t: f64, publisher: &mut Publisher) {
        while let Some(&(at, v, what)) = run.telemetry.get(self.telemetry).filter(|e| e.0 <= t) {
            let s = &mut self.vehicles[v];
            s.heard = Some(at);
            match what {
                Telemetry::Position { geo, rel_alt } => s.position = Some((geo, rel_alt, at)),
                Telemetry::Heartbeat { mode, autopilot, armed, critical } => {
                    s.mode = Some(mode);
                    s.autopilot = autopilot.or(s.autopilot);
                    s.armed = armed;
                    s.critical = critical;
                }
                Telemetry::Other => {}
            }
            self.telemetry += 1;
        }
        while let Some(d) = run.decisions.get(self.decisions).filter(|d| d.t <= t) {
            let linked = if d.skipped.is_some() { None } else { Some(d.linked) };
            publisher.record_decision(d.tick, linked, d.agents.iter().filter(|a| a.fallback).map(|a| (a.network, a.sysid)));
            self.decisions += 1;
        }
        for (i, v) in run.report.vehicles.iter().enumerate() {
            let s = &mut self.vehicles[i];
            while v.history.get(s.history + 1).is_some_and(|h| h.0 <= t) {
                s.history += 1;
            }
        }
    }
}

/// The index of the vehicle a frame came from: its autopilot (component 1), by system id.
fn vehicle_of(vehicles: &[ReportVehicle], network: u16, inb: &Inbound) -> Option<usize> {
    if inb.header.component_id != 1 {
        return None;
    }
    if let MavMessage::HEARTBEAT(hb) = &inb.message {
        if hb.mavtype == MavType::MAV_TYPE_GCS {
            return None;
        }
    }
    let sysid = u8::try_from(inb.header.system_id).ok()?;
    vehicles.iter().position(|v| v.sysid == sysid && v.network == network)
}

fn telemetry_of(m: &MavMessage) -> Telemetry {
    match m {
        MavMessage::GLOBAL_POSITION_INT(p) if !(p.lat == 0 && p.lon == 0) => {
            let geo = Geo { lat: p.lat as f64 * 1e-7, lon: p.lon as f64 * 1e-7, alt: p.alt as f64 * 1e-3 };
            if geo.lat.abs() <= 90.0 && geo.lon.abs() <= 180.0 {
                Telemetry::Position { geo, rel_alt: p.relative_alt as f64 * 1e-3 }
            } else {
                Telemetry::Other
            }
        }
        MavMessage::HEARTBEAT(hb) => Telemetry::Heartbeat {
            mode: hb.custom_mode,
            autopilot: Autopilot::from_heartbeat(hb.autopilot),
            armed: hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            critical: matches!(hb.system_status, MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY),
        },
        _ => Telemetry::Other,
    }
}

/// Reads `decisions.jsonl`: every non-empty line one decision, in tick order.
pub fn read_decisions(path: &Path) -> Result<Vec<Decision>, ReplayError> {
    let bytes = read(path)?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
        ReplayError::Line { path: path.to_path_buf(), line, message: "not UTF-8 text".into() }
    })?;
    let mut out: Vec<Decision> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let d: Decision = serde_json::from_str(line).map_err(|e| ReplayError::Line {
            path: path.to_path_buf(),
            line: i + 1,
            message: format!("not a decision ({e}){}", if i + 1 == text.lines().count() && !text.ends_with('\n') { "; the last line is cut off: the run ended while writing it" } else { "" }),
        })?;
        if !d.t.is_finite() {
            return Err(ReplayError::Line { path: path.to_path_buf(), line: i + 1, message: format!("t = {}: expected a finite time", d.t) });
        }
        if let Some(prev) = out.last() {
            if d.tick <= prev.tick {
                return Err(ReplayError::Line { path: path.to_path_buf(), line: i + 1, message: format!("tick {} after tick {}: expected increasing ticks", d.tick, prev.tick) });
            }
        }
        out.push(d);
    }
    Ok(out)
}
