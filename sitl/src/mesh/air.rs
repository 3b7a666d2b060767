//! Who hears whom on the mesh, on the simulated clock: the deterministic core of the mesh
//! emulation (no sockets, no wall clock).
//!
//! [`MeshAir::transmit`] takes a datagram from the radio at one place and queues it for every
//! radio in range, after that receiver's mesh faults; [`MeshAir::beacon`] makes the ground
//! radios transmit when due; [`MeshAir::take_due`] gives a place what has arrived. Positions
//! are passed in (normalized map coordinates by place), so a test drives it with any
//! geometry.

use crate::fault::{DelayLine, Direction, FaultConfig, LinkShaper};
use bridging::Point;
use swarm_mesh::{Header, MeshMessage, TargetPosition, MESH_COMPONENT};
use swarm_mission::VehicleId;

/// Seed salt of the mesh faults' generators (apart from the FC links' ones).
const MESH_SEED_SALT: u64 = 0x6d65_7368;

/// Counters of the mesh, per place (index = place).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MeshStats {
    /// Datagrams and bytes each radio transmitted.
    pub sent: Vec<u64>,
    pub sent_bytes: Vec<u64>,
    /// Datagrams each radio received (delivered to its listener).
    pub delivered: Vec<u64>,
    /// Datagrams lost to a receiver's mesh faults (loss or cut).
    pub dropped: Vec<u64>,
}

struct Radio {
    id: VehicleId,
    /// Whether it receives (copters' radios); a ground radio only beacons.
    listens: bool,
    shaper: Option<LinkShaper>,
    inbox: DelayLine<Vec<u8>>,
}

struct Beacon {
    place: usize,
    target: u8,
    next_us: u64,
    sequence: u8,
}

pub struct MeshAir {
    range: f64,
    radios: Vec<Option<Radio>>,
    beacons: Vec<Beacon>,
    beacon_period_us: u64,
    pub stats: MeshStats,
}

impl MeshAir {
    /// `radios[place]`: `Some((id, listens))` where a radio is. Mesh faults are read from
    /// `faults.mesh` and `faults.mesh_cuts`, per receiving vehicle.
    pub fn new(range: f64, radios: &[Option<(VehicleId, bool)>], beacons: &[(usize, u8)], beacon_period_us: u64, faults: &FaultConfig, seed: u64) -> MeshAir {
        let mesh_faults = FaultConfig { links: faults.mesh.clone(), cuts: faults.mesh_cuts.clone(), ..Default::default() };
        let n = radios.len();
        MeshAir {
            range,
            radios: radios
                .iter()
                .enumerate()
                .map(|(place, r)| {
                    r.map(|(id, listens)| Radio {
                        id,
                        listens,
                        shaper: LinkShaper::for_vehicle(&mesh_faults, id, place, seed ^ MESH_SEED_SALT),
                        inbox: DelayLine::default(),
                    })
                })
                .collect(),
            beacons: beacons.iter().map(|&(place, target)| Beacon { place, target, next_us: 0, sequence: 0 }).collect(),
            beacon_period_us: beacon_period_us.max(1),
            stats: MeshStats { sent: vec![0; n], sent_bytes: vec![0; n], delivered: vec![0; n], dropped: vec![0; n] },
        }
    }

    /// The radio at `from` transmits `bytes` at `now_us`; `positions[place]` is where each
    /// radio is (`None`: nowhere, e.g. not yet placed).
    pub fn transmit(&mut self, now_us: u64, from: usize, bytes: &[u8], positions: &[Option<Point>]) {
        let Some(Some(at)) = positions.get(from).copied() else { return };
        if self.radios.get(from).is_none_or(|r| r.is_none()) {
            return;
        }
        self.stats.sent[from] += 1;
        self.stats.sent_bytes[from] += bytes.len() as u64;
        for (place, radio) in self.radios.iter_mut().enumerate() {
            let Some(radio) = radio else { continue };
            if place == from || !radio.listens {
                continue;
            }
            let Some(Some(there)) = positions.get(place).copied() else { continue };
            if at.dist(there) > self.range {
                continue;
            }
            let release = match &mut radio.shaper {
                None => Some(now_us),
                Some(s) => s.admit(now_us, Direction::Uplink),
            };
            match release {
                Some(t) => radio.inbox.push(t, bytes.to_vec()),
                None => self.stats.dropped[place] += 1,
            }
        }
    }

    /// The ground radios whose beacon is due transmit their position (`geo[place]`, the
    /// vehicle's true position: degE7, MSL mm) as SWARM_MESH_TARGET, first-hand: age 0, hops 0.
    pub fn beacon(&mut self, now_us: u64, geo: &[(i32, i32, i32)], positions: &[Option<Point>]) {
        let mut due = Vec::new();
        for b in self.beacons.iter_mut() {
            if now_us >= b.next_us {
                b.next_us = now_us + self.beacon_period_us;
                b.sequence = b.sequence.wrapping_add(1);
                due.push((b.place, b.target, b.sequence));
            }
        }
        for (place, target, sequence) in due {
            let (Some(Some(radio)), Some(&(lat, lon, alt))) = (self.radios.get(place), geo.get(place)) else { continue };
            let header = Header { sequence, system_id: radio.id.sysid, component_id: MESH_COMPONENT };
            let bytes = MeshMessage::Target(TargetPosition { age_ms: 0, lat, lon, alt, target, hops: 0 }).encode(header);
            self.transmit(now_us, place, &bytes, positions);
        }
    }

    /// What has reached the radio at `place` by `now_us`, in arrival order.
    pub fn take_due(&mut self, now_us: u64, place: usize) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        if let Some(Some(r)) = self.radios.get_mut(place) {
            while let Some(d) = r.inbox.pop_due(now_us) {
                out.push(d);
            }
        }
        self.stats.delivered[place] += out.len() as u64;
        out
    }
}
