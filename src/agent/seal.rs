//! Mesh signing: every frame an agent, a beacon or a monitor sends on the mesh signed, and
//! every frame it takes checked, with MAVLink 2 signing and one key for the whole swarm.
//!
//! The mesh is a broadcast network any radio in range can transmit on; without signing, a
//! stranger's SWARM_MESH_TARGET moves where the swarm believes a ground radio is, and a
//! stranger's SWARM_MESH_NODE joins its decisions. With `--mesh-signing-key FILE` (32 raw
//! bytes or 64 hex digits, the same file format as the flight controllers' key, and a
//! different key from theirs is advisable) a [`Seal`] signs each outgoing frame as MAVLink 2
//! does (SHA-256 over the key and the frame, 48 bits kept, a 48-bit timestamp in 10 µs units
//! since 2015 from the system clock, which GPS keeps; `mav_signing`) and refuses, counted,
//! what is unsigned, wrongly signed, replayed or too old. Without a key nothing is signed and
//! signed frames are refused (they cannot be checked). A relayed target position is signed by
//! the agent that relays it, as its own frame.
//!
//! Costs 13 bytes a frame (the signature) and one SHA-256 per frame each way.

use mav_signing::{Key, Signer};
use swarm_mesh::{Header, MeshMessage};

/// The signing side of one mesh endpoint (none: unsigned).
pub struct Seal {
    signer: Option<Signer>,
    /// Frames refused by the signature check (unsigned, bad signature, replayed, too old).
    pub refused: u64,
}

impl Seal {
    pub fn new(key: Option<Key>) -> Seal {
        Seal { signer: key.map(|k| Signer::new(k, 0, mav_signing::timestamp_now())), refused: 0 }
    }

    /// `msg` from `header` as the bytes to send: signed when there is a key.
    pub fn encode(&mut self, header: Header, msg: &MeshMessage) -> Vec<u8> {
        let mut bytes = msg.encode(header);
        if let Some(s) = &mut self.signer {
            let extra = swarm_mesh::lookup(msg.id()).map(|(e, _)| e).unwrap_or(0);
            s.observe_clock(mav_signing::timestamp_now());
            s.sign(&mut bytes, extra);
        }
        bytes
    }

    /// The messages of one datagram that pass: with a key, only the signed ones whose
    /// signature checks (the others counted in [`Seal::refused`]); without, only unsigned ones
    /// (signed frames counted as rejected by the decoder).
    pub fn open(&mut self, datagram: &[u8], rejected: &mut [u64; 6]) -> Vec<(Header, MeshMessage)> {
        let Some(s) = &mut self.signer else { return swarm_mesh::decode(datagram, rejected) };
        let mut out = Vec::new();
        for (header, msg, at) in swarm_mesh::decode_signed(datagram, rejected) {
            match s.verify(&datagram[at]) {
                Ok(()) => out.push((header, msg)),
                Err(why) => {
                    self.refused += 1;
                    tracing::debug!(sysid = header.system_id, why = why.name(), "mesh frame refused by the signature check");
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_mesh::{TargetPosition, MESH_COMPONENT};

    fn target() -> MeshMessage {
        MeshMessage::Target(TargetPosition { age_ms: 10, lat: -353_600_000, lon: 1_491_600_000, alt: 584_000, target: 1, hops: 0 })
    }

    fn header(sysid: u8, sequence: u8) -> Header {
        Header { sequence, system_id: sysid, component_id: MESH_COMPONENT }
    }

    #[test]
    fn a_signed_frame_passes_and_forged_unsigned_or_replayed_ones_do_not() {
        let key = Key([7; 32]);
        let (mut a, mut b) = (Seal::new(Some(key.clone())), Seal::new(Some(key)));
        let mut rejected = [0; 6];
        let signed = a.encode(header(1, 1), &target());
        assert_eq!(b.open(&signed, &mut rejected), vec![(header(1, 1), target())]);
        // The same bytes again: a replay.
        assert!(b.open(&signed, &mut rejected).is_empty());
        // A stranger's frames: unsigned, and signed with another key.
        let unsigned = target().encode(header(9, 1));
        assert!(b.open(&unsigned, &mut rejected).is_empty());
        let forged = Seal::new(Some(Key([8; 32]))).encode(header(9, 2), &target());
        assert!(b.open(&forged, &mut rejected).is_empty());
        assert_eq!(b.refused, 3);
        // A bit flipped in a signed frame's payload fails its CRC first: rejected, not refused.
        let mut flipped = a.encode(header(1, 2), &target());
        flipped[12] ^= 1;
        assert!(b.open(&flipped, &mut rejected).is_empty());
        assert_eq!(b.refused, 3);
        assert!(rejected.iter().sum::<u64>() >= 1);
    }

    #[test]
    fn without_a_key_frames_are_unsigned_and_signed_ones_are_not_trusted() {
        let mut plain = Seal::new(None);
        let mut rejected = [0; 6];
        let bytes = plain.encode(header(1, 1), &target());
        assert_eq!(bytes, target().encode(header(1, 1)));
        assert_eq!(plain.open(&bytes, &mut rejected).len(), 1);
        let signed = Seal::new(Some(Key([7; 32]))).encode(header(1, 2), &target());
        assert!(plain.open(&signed, &mut rejected).is_empty());
        assert_eq!(rejected[swarm_mesh::Reject::UnsupportedFlags.index()], 1);
    }
}
