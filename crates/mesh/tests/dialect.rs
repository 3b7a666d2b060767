//! The mesh dialect against its XML, and against hostile bytes.
//!
//! * the XML's messages, with CRC_EXTRA and wire layout computed by MAVLink's rules, match
//!   the hand-written constants and payload layout;
//! * every message round-trips through a frame; trailing zeros are cut on the wire;
//! * truncated frames, wrong checksums, oversize payloads, unknown ids, signed frames, bad
//!   fields and arbitrary garbage are rejected and counted, never a panic, and a valid frame
//!   after garbage is still found.

use proptest::prelude::*;
use swarm_mesh::frame::{self, Header, Reject};
use swarm_mesh::message::{self, MeshMessage, NodeState, Phase, QuantizedLatent, TargetPosition};

struct Field {
    ty: String,
    name: String,
    array: Option<usize>,
}

fn type_size(ty: &str) -> usize {
    match ty {
        "uint64_t" | "int64_t" | "double" => 8,
        "uint32_t" | "int32_t" | "float" => 4,
        "uint16_t" | "int16_t" => 2,
        _ => 1,
    }
}

fn attr(line: &str, name: &str) -> Option<String> {
    let key = format!("{name}=\"");
    let start = line.find(&key)? + key.len();
    let end = line[start..].find('"')? + start;
    Some(line[start..end].to_string())
}

/// `(id, name, fields in XML order)` of every message of the XML.
fn messages() -> Vec<(u32, String, Vec<Field>)> {
    let xml = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/message_definitions/swarmctl.xml")).unwrap();
    let mut out: Vec<(u32, String, Vec<Field>)> = Vec::new();
    for line in xml.lines() {
        let line = line.trim();
        if line.starts_with("<message ") {
            out.push((attr(line, "id").unwrap().parse().unwrap(), attr(line, "name").unwrap(), Vec::new()));
        } else if line.starts_with("<field ") {
            let ty = attr(line, "type").unwrap();
            let (base, array) = match ty.find('[') {
                Some(b) => (ty[..b].to_string(), Some(ty[b + 1..ty.len() - 1].parse().unwrap())),
                None => (ty.clone(), None),
            };
            out.last_mut().unwrap().2.push(Field { ty: base, name: attr(line, "name").unwrap(), array });
        }
    }
    out
}

/// MAVLink 2 wire order: stable sort by element size, largest first.
fn wire_order(fields: &[Field]) -> Vec<&Field> {
    let mut f: Vec<&Field> = fields.iter().collect();
    f.sort_by_key(|f| std::cmp::Reverse(type_size(&f.ty)));
    f
}

/// pymavlink's `message_checksum`.
fn crc_extra(name: &str, fields: &[Field]) -> u8 {
    let mut bytes: Vec<u8> = format!("{name} ").into_bytes();
    for f in wire_order(fields) {
        bytes.extend_from_slice(format!("{} {} ", f.ty, f.name).as_bytes());
        if let Some(n) = f.array {
            bytes.push(n as u8);
        }
    }
    let c = frame::crc(&bytes);
    ((c & 0xFF) ^ (c >> 8)) as u8
}

fn node(phase: Phase, latent: &[f32]) -> NodeState {
    NodeState {
        decision: 0x0102_0304,
        lat: -353_632_610,
        lon: 1_491_652_300,
        alt: 614_000,
        targets: [[-353_600_000, 1_491_600_000, 584_000], [-353_700_000, 1_491_700_000, 584_500]],
        phase,
        last_action: 7,
        degree: 3,
        latent: QuantizedLatent::quantize(latent),
    }
}

const HEADER: Header = Header { sequence: 9, system_id: 12, component_id: message::MESH_COMPONENT };

fn decode_one(bytes: &[u8]) -> (Vec<(Header, MeshMessage)>, [u64; 6]) {
    let mut rejected = [0u64; 6];
    let out = message::decode(bytes, &mut rejected);
    (out, rejected)
}

#[test]
fn the_xml_and_the_code_agree_on_ids_checksums_and_layout() {
    let msgs = messages();
    assert_eq!(msgs.len(), 2);
    let (id, name, fields) = &msgs[0];
    assert_eq!((*id, name.as_str()), (message::NODE_ID, "SWARM_MESH_NODE"));
    assert_eq!(crc_extra(name, fields), message::NODE_CRC_EXTRA, "SWARM_MESH_NODE CRC_EXTRA");
    let len: usize = fields.iter().map(|f| type_size(&f.ty) * f.array.unwrap_or(1)).sum();
    assert_eq!(len, message::NODE_LEN);
    let order: Vec<&str> = wire_order(fields).iter().map(|f| f.name.as_str()).collect();
    assert_eq!(order, ["decision", "lat", "lon", "alt", "t1_lat", "t1_lon", "t1_alt", "t2_lat", "t2_lon", "t2_alt", "latent_scale", "phase", "last_action", "degree", "latent_len", "latent"]);
    let (id, name, fields) = &msgs[1];
    assert_eq!((*id, name.as_str()), (message::TARGET_ID, "SWARM_MESH_TARGET"));
    assert_eq!(crc_extra(name, fields), message::TARGET_CRC_EXTRA, "SWARM_MESH_TARGET CRC_EXTRA");
    let len: usize = fields.iter().map(|f| type_size(&f.ty) * f.array.unwrap_or(1)).sum();
    assert_eq!(len, message::TARGET_LEN);
    let order: Vec<&str> = wire_order(fields).iter().map(|f| f.name.as_str()).collect();
    assert_eq!(order, ["age_ms", "lat", "lon", "alt", "target", "hops"]);
}

#[test]
fn the_checksum_is_mavlinks_crc_extra_rule() {
    // HEARTBEAT's CRC_EXTRA is 50 in every MAVLink dialect: the same rule on its fields.
    let f = |ty: &str, name: &str| Field { ty: ty.into(), name: name.into(), array: None };
    let heartbeat = [f("uint8_t", "type"), f("uint8_t", "autopilot"), f("uint8_t", "base_mode"), f("uint32_t", "custom_mode"), f("uint8_t", "system_status"), f("uint8_t", "mavlink_version")];
    assert_eq!(crc_extra("HEARTBEAT", &heartbeat), 50);
}

#[test]
fn node_messages_round_trip_and_lose_trailing_zeros_on_the_wire() {
    let latent: Vec<f32> = (0..32).map(|i| (i as f32 - 16.0) / 7.0).collect();
    for msg in [MeshMessage::Node(node(Phase::Latent, &latent)), MeshMessage::Node(node(Phase::Features, &[]))] {
        let bytes = msg.encode(HEADER);
        let (out, rejected) = decode_one(&bytes);
        assert_eq!(rejected, [0; 6]);
        assert_eq!(out, vec![(HEADER, msg.clone())]);
    }
    let phase1 = MeshMessage::Node(node(Phase::Features, &[])).encode(HEADER);
    assert!(phase1.len() <= 10 + 48 + 2, "phase 1 carries no latent bytes");
    let phase2 = MeshMessage::Node(node(Phase::Latent, &latent)).encode(HEADER);
    assert!(phase2.len() <= 10 + 48 + 32 + 2);
}

#[test]
fn heartbeats_round_trip_as_mavlinks_heartbeat() {
    let bytes = MeshMessage::Heartbeat.encode(HEADER);
    // common.xml's HEARTBEAT: id 0, CRC_EXTRA 50, MAV_TYPE_ONBOARD_CONTROLLER (18).
    assert_eq!(&bytes[7..10], &[0, 0, 0]);
    assert_eq!(bytes[14], 18);
    let (out, rejected) = decode_one(&bytes);
    assert_eq!((out, rejected), (vec![(HEADER, MeshMessage::Heartbeat)], [0; 6]));
}

#[test]
fn target_messages_round_trip() {
    let msg = MeshMessage::Target(TargetPosition { age_ms: 1500, lat: 1, lon: -2, alt: 3, target: 1, hops: 2 });
    let (out, rejected) = decode_one(&msg.encode(HEADER));
    assert_eq!((out, rejected), (vec![(HEADER, msg)], [0; 6]));
}

#[test]
fn quantization_error_is_at_most_half_a_step() {
    let x: Vec<f32> = (0..64).map(|i| ((i * 37 % 101) as f32 - 50.0) / 13.0).collect();
    let q = QuantizedLatent::quantize(&x);
    let max = x.iter().fold(0f32, |m, v| m.max(v.abs()));
    assert!((q.scale - max / 127.0).abs() < 1e-9);
    for (a, b) in x.iter().zip(q.dequantize()) {
        assert!((a - b).abs() <= q.scale / 2.0 + 1e-6, "{a} -> {b}");
    }
    assert_eq!(QuantizedLatent::quantize(&[0.0; 4]).dequantize(), vec![0.0; 4]);
    assert_eq!(QuantizedLatent::quantize(&[f32::NAN, 1.0]).values, vec![0, 127]);
}

#[test]
fn hostile_frames_are_rejected_for_their_reason() {
    let good = MeshMessage::Target(TargetPosition { age_ms: 1, lat: 2, lon: 3, alt: 4, target: 0, hops: 0 }).encode(HEADER);
    let count = |bytes: &[u8], why: Reject| {
        let (out, rejected) = decode_one(bytes);
        assert!(out.is_empty(), "{why:?}: accepted");
        assert!(rejected[why.index()] >= 1, "{why:?}: counted as {rejected:?}");
    };
    count(&good[..good.len() - 1], Reject::Truncated);
    let mut bad_crc = good.clone();
    bad_crc[12] ^= 0x40;
    count(&bad_crc, Reject::BadCrc);
    // Another dialect's message id (SYS_STATUS).
    let other = frame::encode(HEADER, 1, 124, &[1; 31]);
    count(&other, Reject::UnknownMessage);
    // A payload longer than SWARM_MESH_TARGET's 18 bytes, with a correct checksum.
    let long = frame::encode(HEADER, message::TARGET_ID, message::TARGET_CRC_EXTRA, &[1; 24]);
    count(&long, Reject::Oversize);
    // Signed: flag set, 13 signature bytes, checksum right.
    let mut signed = good.clone();
    signed[2] = frame::IFLAG_SIGNED;
    let body_end = signed.len() - 2;
    let c = frame::crc_accumulate(frame::crc(&signed[1..body_end]), message::TARGET_CRC_EXTRA);
    signed.truncate(body_end);
    signed.extend_from_slice(&c.to_le_bytes());
    signed.extend_from_slice(&[0; 13]);
    count(&signed, Reject::UnsupportedFlags);
    // An action of 9 in a node message.
    let mut p = MeshMessage::Node(node(Phase::Features, &[])).payload();
    p[45] = 9;
    count(&frame::encode(HEADER, message::NODE_ID, message::NODE_CRC_EXTRA, &p), Reject::BadField);
    // A latent length above 64.
    let mut p = MeshMessage::Node(node(Phase::Latent, &[1.0])).payload();
    p[47] = 65;
    count(&frame::encode(HEADER, message::NODE_ID, message::NODE_CRC_EXTRA, &p), Reject::BadField);
}

#[test]
fn a_valid_frame_after_garbage_and_a_stray_marker_is_found() {
    let good = MeshMessage::Target(TargetPosition { age_ms: 1, lat: 2, lon: 3, alt: 4, target: 1, hops: 4 }).encode(HEADER);
    let mut bytes = vec![0x00, 0xFD, 0x05, 0xFD, 0xFF, 0x13];
    bytes.extend_from_slice(&good);
    bytes.extend_from_slice(&good[..7]);
    let (out, _) = decode_one(&bytes);
    assert_eq!(out.len(), 1);
}

proptest! {
    #[test]
    fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = decode_one(&bytes);
    }

    #[test]
    fn corrupted_frames_never_panic_and_never_decode_to_something_else(
        latent in proptest::collection::vec(-10f32..10f32, 0..64), flip in 0usize..200, bit in 0u8..8,
    ) {
        let msg = MeshMessage::Node(node(if latent.is_empty() { Phase::Features } else { Phase::Latent }, &latent));
        let mut bytes = msg.encode(HEADER);
        let at = flip % bytes.len();
        bytes[at] ^= 1 << bit;
        let (out, _) = decode_one(&bytes);
        // A single bit flip is always caught by the CRC (or breaks the framing).
        prop_assert!(out.is_empty(), "a corrupted frame decoded (bit {bit} of byte {at})");
    }
}
