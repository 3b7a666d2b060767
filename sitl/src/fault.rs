//! Fault injection: what goes wrong, when, and to whom.
//!
//! [`FaultConfig`] is the YAML section (`faults:`) and what the command-line flags build:
//! per-link packet loss, latency and jitter; link cuts with restore times; vehicles that
//! fail (go silent, or fall); GPS loss. [`LinkShaper`] applies the link faults to one
//! vehicle's frames, in both directions, drawing from a generator seeded by the run's seed
//! and the vehicle's place, so that a run with the same seed and inputs loses and delays the
//! very same frames. The scheduled events (failures, GPS loss) are applied by
//! [`crate::world`] at their simulated times.

use crate::vehicle::Failure;
use bridging::rng::{derive_seed, TaskRng};
use serde::{Deserialize, Serialize};
use swarm_mission::VehicleId;

/// A vehicle named in a fault: `3` (network 0, sysid 3) or `"1:3"` (network 1, sysid 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "RawRef", into = "String")]
pub struct VehicleRef(pub VehicleId);

#[derive(Deserialize)]
#[serde(untagged)]
enum RawRef {
    Sysid(u8),
    Text(String),
}

impl TryFrom<RawRef> for VehicleRef {
    type Error = String;
    fn try_from(r: RawRef) -> Result<Self, String> {
        match r {
            RawRef::Sysid(s) => Ok(VehicleRef(VehicleId { network: 0, sysid: s })),
            RawRef::Text(t) => t.parse(),
        }
    }
}

impl From<VehicleRef> for String {
    fn from(v: VehicleRef) -> String {
        format!("{}:{}", v.0.network, v.0.sysid)
    }
}

impl std::str::FromStr for VehicleRef {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("vehicle `{s}`: expected SYSID or NETWORK:SYSID, e.g. 3 or 1:3");
        let (net, sys) = match s.split_once(':') {
            Some((n, s)) => (n.trim().parse::<u16>().map_err(|_| bad())?, s),
            None => (0, s),
        };
        let sysid = sys.trim().parse::<u8>().map_err(|_| bad())?;
        Ok(VehicleRef(VehicleId { network: net, sysid }))
    }
}

/// Which vehicles a fault applies to: `all` (the default), one vehicle, or a list.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Selector {
    #[default]
    All,
    Some(Vec<VehicleRef>),
}

impl Serialize for Selector {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Selector::All => s.serialize_str("all"),
            Selector::Some(v) => v.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Selector {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            List(Vec<VehicleRef>),
            Sysid(u8),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::List(v) => Ok(Selector::Some(v)),
            Raw::Sysid(s) => Ok(Selector::Some(vec![VehicleRef(VehicleId { network: 0, sysid: s })])),
            Raw::Text(t) if t == "all" => Ok(Selector::All),
            Raw::Text(t) => t.parse::<VehicleRef>().map(|r| Selector::Some(vec![r])).map_err(serde::de::Error::custom),
        }
    }
}

impl Selector {
    pub fn matches(&self, id: VehicleId) -> bool {
        match self {
            Selector::All => true,
            Selector::Some(list) => list.iter().any(|r| r.0 == id),
        }
    }
}

/// Loss, latency and jitter on the links of some vehicles (both directions).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFault {
    #[serde(default)]
    pub vehicles: Selector,
    #[serde(default)]
    pub loss_pct: f64,
    #[serde(default)]
    pub latency_ms: f64,
    /// Extra delay drawn uniformly from `[0, jitter_ms)` per frame (frames may reorder).
    #[serde(default)]
    pub jitter_ms: f64,
}

/// A link cut at `at_s` and restored at `restore_s` (never, if absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkCut {
    #[serde(default)]
    pub vehicles: Selector,
    pub at_s: f64,
    #[serde(default)]
    pub restore_s: Option<f64>,
}

/// A vehicle that fails at `at_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleFailure {
    pub vehicle: VehicleRef,
    pub at_s: f64,
    pub kind: Failure,
}

/// GPS lost at `at_s`, back at `restore_s` (never, if absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsLoss {
    #[serde(default)]
    pub vehicles: Selector,
    pub at_s: f64,
    #[serde(default)]
    pub restore_s: Option<f64>,
}

/// The `faults:` section.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultConfig {
    #[serde(default)]
    pub links: Vec<LinkFault>,
    #[serde(default)]
    pub cuts: Vec<LinkCut>,
    #[serde(default)]
    pub failures: Vec<VehicleFailure>,
    #[serde(default)]
    pub gps_loss: Vec<GpsLoss>,
}

#[derive(Debug, thiserror::Error)]
pub enum FaultError {
    #[error("faults: {0}")]
    Yaml(#[from] serde_yaml::Error),
    #[error("faults: {0}")]
    Invalid(String),
}

impl FaultConfig {
    /// Parses a YAML document that is either the section itself or has a `faults:` key.
    pub fn from_yaml(text: &str) -> Result<FaultConfig, FaultError> {
        #[derive(Deserialize)]
        struct Wrapped {
            faults: FaultConfig,
        }
        let cfg = match serde_yaml::from_str::<Wrapped>(text) {
            Ok(w) => w.faults,
            Err(_) => serde_yaml::from_str::<FaultConfig>(text)?,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), FaultError> {
        let bad = |m: String| Err(FaultError::Invalid(m));
        for l in &self.links {
            if !(0.0..=100.0).contains(&l.loss_pct) {
                return bad(format!("loss_pct {} is not a percentage in [0, 100]", l.loss_pct));
            }
            if !(l.latency_ms >= 0.0 && l.latency_ms.is_finite() && l.jitter_ms >= 0.0 && l.jitter_ms.is_finite()) {
                return bad("latency_ms and jitter_ms must be finite and >= 0".into());
            }
        }
        let times = self
            .cuts
            .iter()
            .map(|c| (c.at_s, c.restore_s))
            .chain(self.gps_loss.iter().map(|g| (g.at_s, g.restore_s)))
            .chain(self.failures.iter().map(|f| (f.at_s, None)));
        for (at, restore) in times {
            if !(at >= 0.0 && at.is_finite()) {
                return bad(format!("time {at} s must be finite and >= 0"));
            }
            if let Some(r) = restore {
                if !(r > at && r.is_finite()) {
                    return bad(format!("restore time {r} s must come after {at} s"));
                }
            }
        }
        Ok(())
    }

    pub fn is_empty(&self) -> bool {
        self.links.is_empty() && self.cuts.is_empty() && self.failures.is_empty() && self.gps_loss.is_empty()
    }
}

fn us(s: f64) -> u64 {
    (s * 1e6).round() as u64
}

/// The link faults of one vehicle, with its own seeded generators.
#[derive(Debug)]
pub struct LinkShaper {
    loss: f64,
    latency_us: u64,
    jitter_us: u64,
    cuts: Vec<(u64, u64)>,
    up: TaskRng,
    down: TaskRng,
}

/// Direction of a frame on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From the ground station to the vehicle.
    Uplink,
    /// From the vehicle to the ground station.
    Downlink,
}

impl LinkShaper {
    /// The faults of the vehicle at `place` with identity `id`; `None` when its link is
    /// perfect (the common, fast case).
    pub fn for_vehicle(cfg: &FaultConfig, id: VehicleId, place: usize, seed: u64) -> Option<LinkShaper> {
        let mut s = LinkShaper {
            loss: 0.0,
            latency_us: 0,
            jitter_us: 0,
            cuts: Vec::new(),
            up: TaskRng::new(derive_seed(seed, place as u64, 0x11)),
            down: TaskRng::new(derive_seed(seed, place as u64, 0x12)),
        };
        // Several matching entries compose: losses combine, delays add.
        let mut keep = 1.0;
        for l in cfg.links.iter().filter(|l| l.vehicles.matches(id)) {
            keep *= 1.0 - l.loss_pct / 100.0;
            s.latency_us += us(l.latency_ms / 1000.0);
            s.jitter_us += us(l.jitter_ms / 1000.0);
        }
        s.loss = 1.0 - keep;
        for c in cfg.cuts.iter().filter(|c| c.vehicles.matches(id)) {
            s.cuts.push((us(c.at_s), c.restore_s.map(us).unwrap_or(u64::MAX)));
        }
        let idle = s.loss == 0.0 && s.latency_us == 0 && s.jitter_us == 0 && s.cuts.is_empty();
        (!idle).then_some(s)
    }

    pub fn is_cut(&self, now_us: u64) -> bool {
        self.cuts.iter().any(|&(a, b)| now_us >= a && now_us < b)
    }

    /// Whether a frame sent at `now_us` gets through, and when it arrives.
    pub fn admit(&mut self, now_us: u64, dir: Direction) -> Option<u64> {
        if self.is_cut(now_us) {
            return None;
        }
        let rng = match dir {
            Direction::Uplink => &mut self.up,
            Direction::Downlink => &mut self.down,
        };
        if self.loss > 0.0 && rng.unit() < self.loss {
            return None;
        }
        let jitter = if self.jitter_us > 0 { (rng.unit() * self.jitter_us as f64) as u64 } else { 0 };
        Some(now_us + self.latency_us + jitter)
    }
}

/// A scheduled change to a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    Fail(Failure),
    GpsLost(bool),
}

/// The failures and GPS losses of a run, as `(time, place, event)`, sorted by time (then
/// place, then order of appearance) so that they apply in a reproducible order.
pub fn scheduled_events(cfg: &FaultConfig, ids: &[VehicleId]) -> Vec<(u64, usize, Event)> {
    let mut ev = Vec::new();
    for f in &cfg.failures {
        if let Some(place) = ids.iter().position(|id| *id == f.vehicle.0) {
            ev.push((us(f.at_s), place, Event::Fail(f.kind)));
        }
    }
    for g in &cfg.gps_loss {
        for (place, _) in ids.iter().enumerate().filter(|(_, id)| g.vehicles.matches(**id)) {
            ev.push((us(g.at_s), place, Event::GpsLost(true)));
            if let Some(r) = g.restore_s {
                ev.push((us(r), place, Event::GpsLost(false)));
            }
        }
    }
    ev.sort_by_key(|(t, p, _)| (*t, *p));
    ev
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_yaml_section_reads_with_or_without_its_key() {
        let text = "faults:\n  links:\n    - {vehicles: all, loss_pct: 10, latency_ms: 50, jitter_ms: 20}\n  cuts:\n    - {vehicles: [2, \"1:7\"], at_s: 10, restore_s: 20}\n  failures:\n    - {vehicle: 3, at_s: 30, kind: fall}\n  gps_loss:\n    - {vehicles: [1], at_s: 5}\n";
        let f = FaultConfig::from_yaml(text).unwrap();
        assert_eq!(f.links[0].vehicles, Selector::All);
        assert!(f.cuts[0].vehicles.matches(VehicleId { network: 1, sysid: 7 }));
        assert_eq!(f.failures[0].kind, Failure::Fall);
        let bare = FaultConfig::from_yaml("links: [{loss_pct: 5}]").unwrap();
        assert_eq!(bare.links[0].loss_pct, 5.0);
        assert!(FaultConfig::from_yaml("links: [{loss_pct: 500}]").is_err());
    }

    #[test]
    fn a_cut_link_passes_nothing_until_it_is_restored() {
        let cfg = FaultConfig {
            cuts: vec![LinkCut { vehicles: Selector::All, at_s: 1.0, restore_s: Some(2.0) }],
            ..Default::default()
        };
        let mut s = LinkShaper::for_vehicle(&cfg, VehicleId { network: 0, sysid: 1 }, 0, 0).unwrap();
        assert_eq!(s.admit(500_000, Direction::Downlink), Some(500_000));
        assert_eq!(s.admit(1_500_000, Direction::Downlink), None);
        assert_eq!(s.admit(2_000_000, Direction::Uplink), Some(2_000_000));
    }
}
