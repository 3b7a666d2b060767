//! The checks that turn a [`crate::raw::RawMission`] section by section into the parts of a
//! [`Mission`], one function per YAML section, in the order [`Mission::from_raw`] runs them.
//! Each returns its section's checked value or the first [`FieldError`] it finds: the YAML
//! path of the refused value and what is wrong with it, saying what would be accepted.
//! Source positions are not known here: [`Mission::parse`] looks the path up in
//! [`crate::locate`] to say FILE:LINE:COLUMN. Checks that span sections (a band inside the
//! geofence's altitudes, a system id unique among agents and targets) take what the earlier
//! sections produced as arguments. Nothing here reads files or touches the network.

use super::*;
use crate::frame::{Geo, MapFrame};
use crate::link::Link;
use crate::raw::{RawAgent, RawAgentEntry, RawBands, RawGcs, RawGeofence, RawGrid, RawMap, RawSupervision, RawTargets, RawTask};
use bridging::{Point, TargetMotionSpec, TaskConfig};
use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

/// A refused value of a YAML file: its path (`agents[1].sysid`) and what is wrong with it,
/// saying what would be accepted. Positioned later, by whoever holds the file's
/// [`crate::locate::Locations`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct FieldError {
    pub path: String,
    pub message: String,
}

impl FieldError {
    pub fn new(path: impl Into<String>, message: impl Into<String>) -> FieldError {
        FieldError { path: path.into(), message: message.into() }
    }
}

type Checked<T> = Result<T, FieldError>;

fn fail<T>(path: impl Into<String>, message: impl Into<String>) -> Checked<T> {
    Err(FieldError::new(path, message))
}

/// `s` quoted for an error message, cut to 80 characters.
fn quoted(s: &str) -> String {
    let cut: String = s.chars().take(80).collect();
    if cut.len() < s.len() {
        format!("`{cut}`... ({} bytes)", s.len())
    } else {
        format!("`{cut}`")
    }
}

/// A normalized length on a map of `size_m`, in metres east and north, for messages.
fn metres(size_m: [f64; 2], v: f64) -> String {
    let [east, north] = size_m;
    format!("{:.3} m east, {:.3} m north on this {east} m x {north} m map", v * east, v * north)
}

/// Why `name` cannot name a mission, if it cannot.
fn name_problem(name: &str) -> Option<String> {
    if name.is_empty() {
        return Some("the name is empty".into());
    }
    if name.len() > MAX_NAME_BYTES {
        return Some(format!("the name is {} bytes long", name.len()));
    }
    if let Some(c) = name.chars().find(|c| c.is_control()) {
        return Some(format!("the name contains the control character {}", c.escape_default()));
    }
    if name.contains(['/', '\\']) {
        return Some("the name contains a path separator".into());
    }
    if name == "." || name == ".." || name.trim() != name {
        return Some("the name is `.`, `..` or starts or ends with white space".into());
    }
    None
}

/// `name`, or the file's stem when it is not set.
pub(crate) fn check_name(name: Option<&str>, file: &Path) -> Checked<String> {
    let chosen = match name {
        Some(n) => n.to_string(),
        None => file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "mission".into()),
    };
    if let Some(problem) = name_problem(&chosen) {
        let whose = if name.is_some() { "" } else { " (taken from the file name, as `name` is not set)" };
        return fail(
            "name",
            format!(
                "{}{whose}: {problem}; expected 1 to {MAX_NAME_BYTES} bytes without control characters or path separators (`/`, `\\`), not `.` or `..`",
                quoted(&chosen)
            ),
        );
    }
    Ok(chosen)
}

/// `map:`: where the normalized map lies on Earth and how large it is.
pub(crate) fn check_map(map: &RawMap) -> Checked<MapFrame> {
    let o = map.origin;
    if !(o.lat.is_finite() && (-90.0..=90.0).contains(&o.lat)) {
        return fail("map.origin.lat", format!("latitude {} is not in -90..=90 degrees", N(o.lat)));
    }
    if !(o.lon.is_finite() && (-180.0..=180.0).contains(&o.lon)) {
        return fail("map.origin.lon", format!("longitude {} is not in -180..=180 degrees", N(o.lon)));
    }
    if !(o.alt.is_finite() && (-500.0..=9000.0).contains(&o.alt)) {
        return fail("map.origin.alt", format!("altitude {} m is not in -500..=9000 m AMSL", N(o.alt)));
    }
    for (i, s) in map.size_m.iter().enumerate() {
        if !(s.is_finite() && *s >= 1.0 && *s <= 100_000.0) {
            return fail(format!("map.size_m[{i}]"), format!("map size {} m is not in 1..=100000 m", N(*s)));
        }
    }
    Ok(MapFrame::new(Geo { lat: o.lat, lon: o.lon, alt: o.alt }, map.size_m))
}

/// `task:`, the values the task model does not check itself (its own checks run in
/// [`check_task_model`], once agents and targets are known); gives the decision period.
pub(crate) fn check_task(t: &RawTask, size_m: [f64; 2]) -> Checked<Duration> {
    let (lo, hi) = DECISION_PERIOD_RANGE_S;
    if !(t.decision_period_s.is_finite() && t.decision_period_s >= lo && t.decision_period_s <= hi) {
        return fail("task.decision_period_s", format!("{} s is not in {lo}..={hi} seconds", N(t.decision_period_s)));
    }
    // The upper bounds are the task model's, checked (with its message) later.
    for (path, v, max) in [("task.comm_range", t.comm_range, 1.5), ("task.step", t.step, 0.5)] {
        if v.is_finite() && v < MIN_MAP_FRACTION {
            return fail(
                path,
                format!(
                    "{} is too small: expected {MIN_MAP_FRACTION}..={max} in normalized map units (at least {})",
                    N(v),
                    metres(size_m, MIN_MAP_FRACTION)
                ),
            );
        }
    }
    let [sep_lo, sep_hi] = t.target_separation;
    if sep_lo.is_finite() && sep_hi.is_finite() && sep_lo <= sep_hi && sep_hi - sep_lo < MIN_MAP_FRACTION {
        return fail(
            "task.target_separation",
            format!(
                "[{}, {}] is narrower than {MIN_MAP_FRACTION}: simulated targets could neither be placed nor move; expected [min, max] with 0 <= min, min + {MIN_MAP_FRACTION} <= max <= sqrt(2)",
                N(sep_lo),
                N(sep_hi)
            ),
        );
    }
    Ok(Duration::from_secs_f64(t.decision_period_s))
}

/// `geofence:` (its `layer_separation_m` is checked here and applied to agents and bands).
pub(crate) fn check_geofence(g: &RawGeofence) -> Checked<Geofence> {
    let (gmin, gmax): (Point, Point) = (g.min.into(), g.max.into());
    for (path, p) in [("geofence.min", gmin), ("geofence.max", gmax)] {
        if !(p.is_finite() && p.in_unit_square()) {
            return fail(path, format!("({}, {}) is not a point of the map [0,1]^2", N(p.x), N(p.y)));
        }
    }
    if gmax.x - gmin.x < MIN_MAP_FRACTION || gmax.y - gmin.y < MIN_MAP_FRACTION {
        return fail(
            "geofence.max",
            format!("max ({}, {}) must be at least {MIN_MAP_FRACTION} above min ({}, {}) on both axes", N(gmax.x), N(gmax.y), N(gmin.x), N(gmin.y)),
        );
    }
    if !(g.min_altitude_m.is_finite() && g.min_altitude_m >= 0.0) {
        return fail("geofence.min_altitude_m", format!("{} m: expected a non-negative altitude", N(g.min_altitude_m)));
    }
    if !(g.max_altitude_m.is_finite() && g.max_altitude_m > g.min_altitude_m && g.max_altitude_m <= 10_000.0) {
        return fail(
            "geofence.max_altitude_m",
            format!("{} m: expected more than min_altitude_m ({} m) and at most 10000 m", N(g.max_altitude_m), N(g.min_altitude_m)),
        );
    }
    if !(g.layer_separation_m.is_finite() && g.layer_separation_m >= 0.0 && g.layer_separation_m <= MAX_LAYER_SEPARATION_M) {
        return fail(
            "geofence.layer_separation_m",
            format!("{}: expected metres in 0..={MAX_LAYER_SEPARATION_M} (0 disables the check)", N(g.layer_separation_m)),
        );
    }
    Ok(Geofence { min: gmin, max: gmax, min_altitude_m: g.min_altitude_m, max_altitude_m: g.max_altitude_m })
}

/// How many agents `agents:` makes, once grids are expanded: 1..=[`MAX_AGENTS`].
pub(crate) fn count_agents(entries: &[RawAgentEntry]) -> Checked<usize> {
    let total = entries.iter().fold(0usize, |n, e| {
        n.saturating_add(match e {
            RawAgentEntry::One(_) => 1,
            RawAgentEntry::Grid(g) => g.count,
        })
    });
    if total == 0 {
        return fail("agents", "no agents: a mission needs at least one agent");
    }
    if total > MAX_AGENTS {
        return fail("agents", format!("{total} agents: at most {MAX_AGENTS} are supported"));
    }
    Ok(total)
}

/// Where agents may fly, from the sections before `agents:`: what their checks need.
pub(crate) struct Airspace<'a> {
    pub geofence: &'a Geofence,
    pub bands: Option<&'a Bands>,
    /// `geofence.layer_separation_m`.
    pub layer_separation_m: f64,
    /// `map.size_m`.
    pub size_m: [f64; 2],
}

/// `bands:`, for `total` agents: altitudes inside the geofence and apart, room for all.
pub(crate) fn check_bands(b: &RawBands, geofence: &Geofence, layer_separation_m: f64, size_m: [f64; 2], total: usize) -> Checked<Bands> {
    if b.altitudes_m.is_empty() {
        return fail("bands.altitudes_m", "no bands: expected at least one altitude in metres");
    }
    let (lo, hi) = HORIZONTAL_SEPARATION_RANGE_M;
    let sep = b.min_horizontal_separation_m;
    if !(sep.is_finite() && (lo..=hi).contains(&sep)) {
        return fail("bands.min_horizontal_separation_m", format!("{} m is not in {lo}..={hi} m", N(sep)));
    }
    for (i, &alt) in b.altitudes_m.iter().enumerate() {
        if !(alt.is_finite() && alt >= geofence.min_altitude_m && alt <= geofence.max_altitude_m) {
            return fail(format!("bands.altitudes_m[{i}]"), outside_altitudes(geofence, alt));
        }
        for (j, &other) in b.altitudes_m[..i].iter().enumerate() {
            if layer_separation_m > 0.0 && (alt - other).abs() < layer_separation_m {
                return fail(
                    format!("bands.altitudes_m[{i}]"),
                    format!(
                        "band at {} m is within {} m of band {j} ({} m); bands must be separated by geofence.layer_separation_m",
                        N(alt),
                        N(layer_separation_m),
                        N(other)
                    ),
                );
            }
        }
    }
    let (w, h) = ((geofence.max.x - geofence.min.x) * size_m[0], (geofence.max.y - geofence.min.y) * size_m[1]);
    let capacity = band_capacity(w, h, sep);
    if total > capacity.saturating_mul(b.altitudes_m.len()) {
        return fail(
            "bands",
            format!(
                "{total} agents cannot fit: {} band(s) hold at most {capacity} agents each {} m apart inside the {:.0} m x {:.0} m geofence; add bands or lower min_horizontal_separation_m",
                b.altitudes_m.len(),
                N(sep),
                w,
                h
            ),
        );
    }
    Ok(Bands { altitudes_m: b.altitudes_m.clone(), min_horizontal_separation_m: sep, capacity })
}

fn outside_altitudes(geofence: &Geofence, alt: f64) -> String {
    format!("altitude {} m is outside the geofence's {}..={} m", N(alt), N(geofence.min_altitude_m), N(geofence.max_altitude_m))
}

fn outside(geofence: &Geofence, base: Point) -> String {
    format!(
        "base ({}, {}) is outside the geofence [{}, {}] x [{}, {}]",
        N(base.x),
        N(base.y),
        N(geofence.min.x),
        N(geofence.max.x),
        N(geofence.min.y),
        N(geofence.max.y)
    )
}

/// The vehicle ids given so far (agents, then targets), each with who took it first.
#[derive(Default)]
pub(crate) struct VehicleIds {
    seen: HashMap<VehicleId, String>,
}

impl VehicleIds {
    /// Takes the id `(network, sysid)` for `who`; `at` is the path errors point at, `who`
    /// names the vehicle in messages.
    fn claim(&mut self, at: &str, who: &str, sysid: u32, network: u32) -> Checked<VehicleId> {
        if !(1..=254).contains(&sysid) {
            return fail(format!("{at}.sysid"), format!("sysid {sysid} is not in 1..=254 (0 is broadcast, 255 the GCS)"));
        }
        if network > u16::MAX as u32 {
            return fail(format!("{at}.network"), format!("network {network} is not in 0..=65535"));
        }
        let id = VehicleId { network: network as u16, sysid: sysid as u8 };
        if let Some(first) = self.seen.insert(id, who.to_string()) {
            let whose = if who == at { String::new() } else { format!("{who}: ") };
            return fail(format!("{at}.sysid"), format!("{whose}duplicate {id}: {first} already uses it; every vehicle needs its own sysid in a network"));
        }
        Ok(id)
    }
}

/// `agents:`: every agent with its id, link, base and layer (its own altitude, or a band).
pub(crate) fn check_agents(entries: &[RawAgentEntry], total: usize, air: &Airspace<'_>, ids: &mut VehicleIds) -> Checked<(Vec<Agent>, Vec<AgentGroup>)> {
    let mut agents = Vec::with_capacity(total);
    let mut groups = Vec::with_capacity(entries.len());
    // Explicit band choices, checked once every agent is known.
    let mut chosen_band: Vec<Option<usize>> = Vec::with_capacity(total);
    for (i, entry) in entries.iter().enumerate() {
        let path = format!("agents[{i}]");
        let first = agents.len();
        match entry {
            RawAgentEntry::One(a) => {
                let (agent, band) = check_agent(a, &path, air, ids)?;
                chosen_band.push(band);
                agents.push(agent);
            }
            RawAgentEntry::Grid(grid) => {
                let made = check_grid(grid, &path, air, ids)?;
                chosen_band.extend(made.iter().map(|_| None));
                agents.extend(made);
            }
        }
        groups.push(AgentGroup { path, first, count: agents.len() - first, generated: matches!(entry, RawAgentEntry::Grid(_)) });
    }
    place_in_layers(&mut agents, &chosen_band, &groups, air)?;
    Ok((agents, groups))
}

/// One agent written out, at `path`, with its chosen band; its altitude is NaN until a
/// band is assigned when the mission has bands.
fn check_agent(a: &RawAgent, path: &str, air: &Airspace<'_>, ids: &mut VehicleIds) -> Checked<(Agent, Option<usize>)> {
    let id = ids.claim(path, path, a.sysid, a.network)?;
    let link = Link::parse(&a.link).map_err(|e| FieldError::new(format!("{path}.link"), e.to_string()))?;
    let base: Point = a.base.into();
    if !base.is_finite() || !air.geofence.contains(base) {
        return fail(format!("{path}.base"), outside(air.geofence, base));
    }
    let altitude_m = match (air.bands, a.altitude_m) {
        (None, None) => return fail(path, "missing field `altitude_m`: an agent needs its flight altitude in metres (or the mission's `bands`)"),
        (Some(_), Some(_)) => {
            return fail(format!("{path}.altitude_m"), "with `bands` an agent flies at its band's altitude: remove altitude_m (or give `band: N`)")
        }
        (Some(_), None) => f64::NAN, // set by the band assignment
        (None, Some(alt)) => {
            if !(alt.is_finite() && alt >= air.geofence.min_altitude_m && alt <= air.geofence.max_altitude_m) {
                return fail(format!("{path}.altitude_m"), outside_altitudes(air.geofence, alt));
            }
            alt
        }
    };
    match (air.bands, a.band) {
        (None, Some(_)) => return fail(format!("{path}.band"), "`band` needs the mission's `bands`; without them give altitude_m"),
        (Some(b), Some(k)) if k >= b.altitudes_m.len() => {
            return fail(format!("{path}.band"), format!("band {k} does not exist: expected 0..={}", b.altitudes_m.len() - 1))
        }
        _ => {}
    }
    let autopilot = check_autopilot(a.autopilot.as_deref(), &format!("{path}.autopilot"))?;
    Ok((Agent { id, link, base, altitude_m, band: None, autopilot }, a.band))
}

/// An agent's `autopilot:` (at `path`), when given.
fn check_autopilot(s: Option<&str>, path: &str) -> Checked<Option<Autopilot>> {
    match s {
        None => Ok(None),
        Some(s) => match Autopilot::parse(s) {
            Some(a) => Ok(Some(a)),
            None => fail(path, format!("{} is not an autopilot; expected {}", quoted(s), Autopilot::ACCEPTED)),
        },
    }
}

/// The agents of a `grid:` generator at `path` (they fly in bands, assigned later).
fn check_grid(grid: &RawGrid, path: &str, air: &Airspace<'_>, ids: &mut VehicleIds) -> Checked<Vec<Agent>> {
    if air.bands.is_none() {
        return fail(
            format!("{path}.grid"),
            "a grid of agents flies in the mission's altitude bands: add `bands: {altitudes_m: [..], min_horizontal_separation_m: ..}`",
        );
    }
    let expanded = expand_grid(grid, &format!("{path}.grid"))?;
    let autopilot = check_autopilot(grid.autopilot.as_deref(), &format!("{path}.grid.autopilot"))?;
    let mut agents = Vec::with_capacity(expanded.len());
    let first_sysid = format!("{path}.grid.first_sysid");
    for (j, (id, base)) in expanded.into_iter().enumerate() {
        let who = format!("{path}.grid agent {j}");
        let id = ids.claim(&first_sysid, &who, id.sysid as u32, id.network as u32)?;
        if !base.is_finite() || !air.geofence.contains(base) {
            return fail(
                format!("{path}.grid"),
                format!(
                    "{who} (column {}, row {}): {}; expected first_base + spacing x (columns - 1, rows - 1) inside it",
                    j % grid.columns,
                    j / grid.columns,
                    outside(air.geofence, base)
                ),
            );
        }
        let link = Link::parse(&grid.link).map_err(|e| FieldError::new(format!("{path}.grid.link"), e.to_string()))?;
        agents.push(Agent { id, link, base, altitude_m: f64::NAN, band: None, autopilot });
    }
    Ok(agents)
}

/// The `(id, base)` of every agent of `grid` (errors at `path`'s fields).
fn expand_grid(grid: &RawGrid, path: &str) -> Checked<Vec<(VehicleId, Point)>> {
    let refuse = |field: &str, msg: String| fail(format!("{path}.{field}"), msg);
    if grid.count == 0 || grid.count > MAX_AGENTS {
        return refuse("count", format!("{}: a grid makes 1..={MAX_AGENTS} agents", grid.count));
    }
    if grid.columns == 0 {
        return refuse("columns", "0: expected at least one base a row".into());
    }
    let (b, d) = (grid.first_base, grid.spacing);
    if !(b.x.is_finite() && b.y.is_finite()) {
        return refuse("first_base", format!("({}, {}) is not a point of the map", N(b.x), N(b.y)));
    }
    if !(d.x.is_finite() && d.y.is_finite() && d.x >= 0.0 && d.y >= 0.0 && d.x <= 1.0 && d.y <= 1.0) {
        return refuse("spacing", format!("[{}, {}]: expected [dx, dy] with each in 0..=1 (normalized map units)", N(d.x), N(d.y)));
    }
    if !(1..=254).contains(&grid.first_sysid) {
        return refuse("first_sysid", format!("{} is not in 1..=254", grid.first_sysid));
    }
    let room = 255 - grid.first_sysid;
    let per = grid.per_network.unwrap_or(room);
    if per == 0 || per > room {
        return refuse("per_network", format!("{per}: expected 1..={room} (system ids {}..=254 in each network)", grid.first_sysid));
    }
    let last_network = grid.first_network as u64 + (grid.count as u64 - 1) / per as u64;
    if last_network > u16::MAX as u64 {
        return refuse("first_network", format!("the grid would need networks up to {last_network}: expected at most 65535"));
    }
    Ok((0..grid.count)
        .map(|j| {
            let id = VehicleId { network: (grid.first_network as u64 + (j as u64) / per as u64) as u16, sysid: (grid.first_sysid + (j as u32) % per) as u8 };
            let base = Point::new(b.x + (j % grid.columns) as f64 * d.x, b.y + (j / grid.columns) as f64 * d.y);
            (id, base)
        })
        .collect())
}

/// Keeps the agents apart: in bands (each agent in its chosen band or the first with room
/// at its base), or without bands in their own layers `geofence.layer_separation_m` apart.
fn place_in_layers(agents: &mut [Agent], chosen_band: &[Option<usize>], groups: &[AgentGroup], air: &Airspace<'_>) -> Checked<()> {
    match air.bands {
        Some(b) => assign_bands(agents, chosen_band, b, air.size_m).map_err(|(a, other, band)| {
            let (at, who) = group_path(groups, a);
            let message = match other {
                Some(o) => format!(
                    "{who}: its base is within {} m of {} in band {band} ({} m); agents of a band keep bands.min_horizontal_separation_m apart",
                    N(b.min_horizontal_separation_m),
                    group_path(groups, o).1,
                    N(b.altitudes_m[band])
                ),
                None => format!(
                    "{who}: no band can take it: its base is within {} m of an agent in each of the {} bands; add bands, space the bases further apart or lower bands.min_horizontal_separation_m",
                    N(b.min_horizontal_separation_m),
                    b.altitudes_m.len()
                ),
            };
            FieldError::new(at, message)
        }),
        None if air.layer_separation_m > 0.0 => {
            let sep = air.layer_separation_m;
            for i in 0..agents.len() {
                for j in 0..i {
                    if (agents[i].altitude_m - agents[j].altitude_m).abs() < sep {
                        return fail(
                            format!("agents[{i}].altitude_m"),
                            format!(
                                "altitude {} m is within {} m of agents[{j}] ({} m); flight layers must be separated by geofence.layer_separation_m",
                                N(agents[i].altitude_m),
                                N(sep),
                                N(agents[j].altitude_m)
                            ),
                        );
                    }
                }
            }
            Ok(())
        }
        None => Ok(()),
    }
}

/// The path an error about agent `a` points at, and how a message names it.
fn group_path(groups: &[AgentGroup], a: usize) -> (String, String) {
    let g = groups.iter().find(|g| (g.first..g.first + g.count).contains(&a)).expect("every agent is in a group");
    if g.generated {
        (format!("{}.grid", g.path), format!("{}.grid agent {}", g.path, a - g.first))
    } else {
        (g.path.clone(), g.path.clone())
    }
}

/// Puts every agent in a band: its chosen one, or the first where its base is at least the
/// separation from every agent already there. Err `(agent, Some(other), band)` when a chosen
/// band is too close to `other`, `(agent, None, 0)` when no band can take it. Linear in the
/// agents (a hash grid of cells of the separation per band).
fn assign_bands(agents: &mut [Agent], chosen: &[Option<usize>], bands: &Bands, size_m: [f64; 2]) -> Result<(), (usize, Option<usize>, usize)> {
    let sep = bands.min_horizontal_separation_m;
    let metres = |p: Point| (p.x * size_m[0], p.y * size_m[1]);
    let cell = |(x, y): (f64, f64)| ((x / sep).floor() as i64, (y / sep).floor() as i64);
    let mut occupied: Vec<HashMap<(i64, i64), Vec<usize>>> = vec![HashMap::new(); bands.altitudes_m.len()];
    let too_close = |occupied: &HashMap<(i64, i64), Vec<usize>>, agents: &[Agent], at: (f64, f64)| -> Option<usize> {
        let (cx, cy) = cell(at);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &o in occupied.get(&(cx + dx, cy + dy)).map(Vec::as_slice).unwrap_or(&[]) {
                    let (ox, oy) = metres(agents[o].base);
                    if (ox - at.0).hypot(oy - at.1) < sep {
                        return Some(o);
                    }
                }
            }
        }
        None
    };
    for a in 0..agents.len() {
        let at = metres(agents[a].base);
        let band = match chosen[a] {
            Some(k) => {
                if let Some(o) = too_close(&occupied[k], agents, at) {
                    return Err((a, Some(o), k));
                }
                k
            }
            None => (0..bands.altitudes_m.len()).find(|&k| too_close(&occupied[k], agents, at).is_none()).ok_or((a, None, 0))?,
        };
        occupied[band].entry(cell(at)).or_default().push(a);
        agents[a].band = Some(band);
        agents[a].altitude_m = bands.altitudes_m[band];
    }
    Ok(())
}

/// `targets:`: the target nodes (ids unique among all vehicles) and how they move.
pub(crate) fn check_targets(t: &RawTargets, size_m: [f64; 2], ids: &mut VehicleIds) -> Checked<(Vec<TargetNode>, TargetMotionSpec)> {
    let k = t.nodes.len();
    if !(2..=MAX_TARGETS).contains(&k) {
        return fail("targets.nodes", format!("{k} targets given: expected 2..={MAX_TARGETS} (T1, T2, ...)"));
    }
    let mut targets = Vec::with_capacity(k);
    for (i, tn) in t.nodes.iter().enumerate() {
        let path = format!("targets.nodes[{i}]");
        let id = ids.claim(&path, &path, tn.sysid, tn.network)?;
        let link = Link::parse(&tn.link).map_err(|e| FieldError::new(format!("{path}.link"), e.to_string()))?;
        let last_known = match tn.last_known.map(Point::from) {
            Some(p) if !(p.is_finite() && p.in_unit_square()) => {
                return fail(format!("{path}.last_known"), format!("({}, {}) is not a point of the map: expected [x, y] in [0, 1]^2", N(p.x), N(p.y)));
            }
            p => p,
        };
        targets.push(TargetNode { id, link, last_known });
    }
    let motion: TargetMotionSpec = t.motion.clone().into();
    motion.validate().map_err(|e| FieldError::new("targets.motion", e.to_string()))?;
    if let TargetMotionSpec::Orbit { radius, .. } = motion {
        if radius < MIN_MAP_FRACTION {
            return fail(
                "targets.motion.radius",
                format!("orbit radius {} is too small: expected at least {MIN_MAP_FRACTION} ({})", N(radius), metres(size_m, MIN_MAP_FRACTION)),
            );
        }
    }
    Ok((targets, motion))
}

/// The task model built from `task:`, the agents' bases and the targets, with the task
/// model's own checks (their errors pointed at the section the value came from).
pub(crate) fn check_task_model(t: &RawTask, agents: &[Agent], target_count: usize, motion: TargetMotionSpec) -> Checked<TaskConfig> {
    let mut task = TaskConfig::paper(agents.len());
    task.target_count = target_count;
    task.agent_starts = agents.iter().map(|a| a.base).collect();
    task.comm_range = t.comm_range;
    task.step = t.step;
    task.episode_steps = t.episode_steps;
    task.target_min_sep = t.target_separation[0];
    task.target_max_sep = t.target_separation[1];
    task.diagonal = t.diagonal;
    task.target_motion = motion;
    if let Err(bridging::ConfigError::Invalid { field, message }) = task.validate() {
        let path = match field {
            "comm_range" => "task.comm_range",
            "step" => "task.step",
            "episode_steps" => "task.episode_steps",
            "target_separation" => "task.target_separation",
            "target_motion" => "targets.motion",
            "target_count" => "targets.nodes",
            _ => "agents",
        };
        return fail(path, message);
    }
    Ok(task)
}

/// `policy:` and `fallback:`, bundle paths resolved against `base_dir`.
pub(crate) fn check_policies(policy: &str, fallback: Option<&str>, base_dir: &Path) -> Checked<(PolicyRef, Option<PolicyRef>)> {
    let policy = PolicyRef::parse(policy, base_dir).map_err(|m| FieldError::new("policy", m))?;
    let fallback = match fallback {
        None => None,
        Some(f) => Some(PolicyRef::parse(f, base_dir).map_err(|m| FieldError::new("fallback", m))?),
    };
    Ok((policy, fallback))
}

/// `end_action:`.
pub(crate) fn check_end_action(end_action: &str) -> Checked<EndAction> {
    match end_action.to_ascii_lowercase().as_str() {
        "rtl" => Ok(EndAction::Rtl),
        "land" => Ok(EndAction::Land),
        _ => fail("end_action", format!("{} is not an end action; expected rtl or land", quoted(end_action))),
    }
}

/// `gcs:`: the controller's own system and component id.
pub(crate) fn check_gcs(gcs: &RawGcs) -> Checked<(u8, u8)> {
    if !(1..=255).contains(&gcs.sysid) {
        return fail("gcs.sysid", format!("{} is not in 1..=255", gcs.sysid));
    }
    if gcs.compid > 255 {
        return fail("gcs.compid", format!("{} is not in 0..=255", gcs.compid));
    }
    Ok((gcs.sysid as u8, gcs.compid as u8))
}

/// `supervision:`, for a mission of `agent_count` agents.
pub(crate) fn check_supervision(sv: &RawSupervision, agent_count: usize) -> Checked<Supervision> {
    let resume_after_failsafe = match sv.on_failsafe.to_ascii_lowercase().as_str() {
        "release" => false,
        "resume" => true,
        _ => return fail("supervision.on_failsafe", format!("{} is not accepted; expected release or resume", quoted(&sv.on_failsafe))),
    };
    if sv.min_agents < 1 || sv.min_agents > agent_count {
        return fail("supervision.min_agents", format!("{} is not in 1..={} (the mission's agent count)", sv.min_agents, agent_count));
    }
    let refuse_unseen_gcs = match sv.gcs_failsafe_check.to_ascii_lowercase().as_str() {
        "warn" => false,
        "refuse" => true,
        _ => return fail("supervision.gcs_failsafe_check", format!("{} is not accepted; expected warn or refuse", quoted(&sv.gcs_failsafe_check))),
    };
    Ok(Supervision { resume_after_failsafe, min_agents: sv.min_agents, refuse_unseen_gcs })
}
