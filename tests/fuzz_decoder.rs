//! Fuzzing the controller's MAVLink decoder, `swarmctl::mav::Decoder`, on stable.
//!
//! The corpus is real traffic: the frames the bundled SITL's vehicles send (heartbeats,
//! positions, attitude, GPS, status... from `swarm_sitl::World`, no sockets), plus GCS frames,
//! COMMAND_ACKs, MAVLink 1 frames and signed frames encoded with the mavlink crate. Cases
//! mutate them (bit flips, truncation, garbage before, between and after, fake frame
//! markers) and feed them as datagrams and as a stream cut at random points.
//!
//! Properties: the decoder never panics; every frame it yields has a correct CRC and is a
//! verbatim piece of its input; and the valid frames after garbage are recovered, from a
//! stream and from a datagram.
//!
//! CI runs a bounded number of cases (a few seconds in the dev profile); more with
//! `PROPTEST_CASES=100000 cargo test --workspace --test fuzz_decoder -- --nocapture`
//! (see BENCHMARKS.md, RELIABILITY).

#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, Message};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::sync::OnceLock;
use swarmctl::mav::{self, Decoder, Encoder, Inbound, SigningKey};

fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

const KEY: SigningKey = SigningKey([0x5a; 32]);

/// The seed frames, each a complete valid frame.
fn corpus() -> &'static [Vec<u8>] {
    static CORPUS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let mut frames = Vec::new();
        // Three simulated copters and two targets on the ground, 3 simulated seconds.
        let cfg = swarm_sitl::SitlConfig::swarm(3, true, swarm_sitl::CMAC, 0);
        let mut world = swarm_sitl::World::new(&cfg).expect("sitl world");
        for _ in 0..300 {
            world.step(10_000);
            let places: Vec<usize> = world.places_with_output().collect();
            for p in places {
                let out = world.take_output(p);
                frames.extend(out.frames().map(<[u8]>::to_vec));
                out.clear();
            }
        }
        assert!(frames.len() > 100, "the SITL sent {} frames", frames.len());
        // What a GCS sends, unsigned and signed.
        let mut plain = Encoder::new(255, 190, None);
        let mut signed = Encoder::new(255, 190, Some(&KEY));
        for msg in [
            mav::gcs_heartbeat(),
            mav::command_long(2, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            mav::position_target(3, 1000, -35.36, 149.16, 20.0),
            mav::request_data_stream(1, MavDataStream::MAV_DATA_STREAM_ALL, 10),
        ] {
            frames.push(plain.encode(&msg));
            frames.push(signed.encode(&msg));
        }
        // A COMMAND_ACK and a position in MAVLink 1 and 2, as a vehicle sends them.
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            result: MavResult::MAV_RESULT_ACCEPTED,
            target_system: 255,
            target_component: 190,
            ..Default::default()
        });
        let pos = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { lat: -353632610, lon: 1491652300, ..Default::default() });
        for msg in [ack, pos] {
            let header = MavHeader { system_id: 1, component_id: 1, sequence: 7 };
            let mut v1 = Vec::new();
            mavlink::write_v1_msg(&mut v1, header, &msg).unwrap();
            frames.push(v1);
            let mut v2 = Vec::new();
            mavlink::write_v2_msg(&mut v2, header, &msg).unwrap();
            frames.push(v2);
        }
        frames
    })
}

/// The length of the CRC-valid frame (of a message id the dialect knows, signed or not, with
/// an 8- or 32-bit system id as the mavlink crate reads them) that starts `b`, if one does.
fn valid_prefix(b: &[u8]) -> Option<usize> {
    let (header, msgid, trailer) = match *b.first()? {
        0xFE if b.len() >= 6 => (6, b[5] as u32, 0),
        0xFD if b.len() >= 10 && b[2] & !0x03 == 0 => {
            let h = if b[2] & 0x02 != 0 { 13 } else { 10 };
            if b.len() < h {
                return None;
            }
            (h, u32::from_le_bytes([b[h - 3], b[h - 2], b[h - 1], 0]), if b[2] & 0x01 != 0 { 13 } else { 0 })
        }
        _ => return None,
    };
    let len = b[1] as usize;
    let total = header + len + 2 + trailer;
    if b.len() < total || MavMessage::default_message_from_id(msgid).is_none() {
        return None;
    }
    let crc = mavlink::calculate_crc(&b[1..header + len], MavMessage::extra_crc(msgid));
    (crc == u16::from_le_bytes([b[header + len], b[header + len + 1]])).then_some(total)
}

/// Whether `raw` is exactly one MAVLink frame with a correct CRC for its message id.
fn crc_ok(raw: &[u8]) -> bool {
    valid_prefix(raw) == Some(raw.len())
}

/// Whether a valid frame found by chance in the first `garbage` bytes of `data` runs into
/// what follows (then it legitimately takes those bytes with it).
fn chance_frame(data: &[u8], garbage: usize) -> bool {
    (0..garbage).any(|i| valid_prefix(&data[i..]).is_some_and(|n| i + n > garbage))
}

/// Every yielded frame is CRC-valid and a verbatim piece of `input`.
fn assert_sound(out: &[Inbound], input: &[u8]) -> Result<(), TestCaseError> {
    for f in out {
        prop_assert!(crc_ok(&f.raw), "a frame with a wrong CRC was yielded: {:02x?}", f.raw);
        prop_assert!(input.windows(f.raw.len()).any(|w| w == f.raw.as_slice()), "a frame that is not in the input: {:02x?}", f.raw);
    }
    Ok(())
}

/// Whether `want` occur in `got` in order (other frames may come between).
fn in_order(got: &[Inbound], want: &[Vec<u8>]) -> bool {
    let mut it = got.iter();
    want.iter().all(|w| it.any(|g| &g.raw == w))
}

fn frames() -> impl Strategy<Value = Vec<Vec<u8>>> {
    proptest::collection::vec(proptest::sample::select(corpus()), 1..6)
}

/// Garbage: random bytes, with fake frame markers (0xFD/0xFE followed by a large length)
/// planted in a good share of cases.
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    (proptest::collection::vec(any::<u8>(), 0..300), proptest::collection::vec((any::<usize>(), prop_oneof![Just(0xFDu8), Just(0xFE)], any::<u8>()), 0..3))
        .prop_map(|(mut g, fakes)| {
            for (at, stx, len) in fakes {
                let at = at % (g.len() + 1);
                g.splice(at..at, [stx, len]);
            }
            g
        })
}

fn run<S: Strategy>(name: &str, default_cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>) {
    let n = cases(default_cases);
    let start = std::time::Instant::now();
    let mut runner = TestRunner::new(Config { cases: n, failure_persistence: None, ..Config::default() });
    let result = runner.run(&strategy, test);
    eprintln!("{name}: {n} cases in {:?}", start.elapsed());
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

#[test]
fn the_corpus_is_valid_and_decodes() {
    let corpus = corpus();
    let mut out = Vec::new();
    for f in corpus {
        assert!(crc_ok(f), "{f:02x?}");
        Decoder::new(None).push(f, false, &mut out);
    }
    // Signed frames too (no key configured: signing is not enforced).
    assert_eq!(out.len(), corpus.len());
    eprintln!("corpus: {} frames", corpus.len());
}

#[test]
fn mutated_frames_never_panic_and_every_frame_yielded_is_crc_valid() {
    let strategy = (
        frames(),
        garbage(),
        proptest::collection::vec((any::<usize>(), 1u8..=255), 0..6),
        any::<usize>(),
        proptest::collection::vec(1usize..300, 1..8),
    );
    run("mutated frames", 2000, strategy, |(frames, noise, flips, cut, pieces)| {
        let mut data = noise;
        for f in &frames {
            data.extend_from_slice(f);
        }
        for (at, x) in flips {
            let n = data.len();
            data[at % n] ^= x;
        }
        data.truncate(data.len() - cut % (data.len() / 4 + 1));
        // As one datagram, with and without signing enforced.
        for signing in [None, Some(&KEY)] {
            let enforce = signing.is_some();
            let mut dec = Decoder::new(signing);
            let mut out = Vec::new();
            dec.push(&data, false, &mut out);
            assert_sound(&out, &data)?;
            if enforce {
                // Only frames signed with the key get through.
                for f in &out {
                    prop_assert!(f.raw[0] == 0xFD && f.raw[2] & 0x01 != 0, "unsigned frame accepted: {:02x?}", f.raw);
                }
            }
        }
        // As a stream in pieces.
        let mut dec = Decoder::new(None);
        let mut out = Vec::new();
        let mut rest = &data[..];
        for p in pieces.iter().cycle() {
            if rest.is_empty() {
                break;
            }
            let (a, b) = rest.split_at((*p).min(rest.len()));
            dec.push(a, true, &mut out);
            rest = b;
        }
        assert_sound(&out, &data)
    });
}

#[test]
fn random_bytes_never_panic() {
    run("random bytes", 2000, (proptest::collection::vec(any::<u8>(), 0..2000), 1usize..64), |(data, piece)| {
        let mut out = Vec::new();
        Decoder::new(None).push(&data, false, &mut out);
        let mut dec = Decoder::new(Some(&KEY));
        for p in data.chunks(piece) {
            dec.push(p, true, &mut out);
        }
        assert_sound(&out, &data)
    });
}

#[test]
fn valid_frames_after_garbage_are_recovered_from_a_stream() {
    let strategy = (garbage(), frames(), proptest::collection::vec(1usize..300, 1..8));
    run("stream recovery", 1500, strategy, |(noise, frames, pieces)| {
        let mut data = noise.clone();
        for f in &frames {
            data.extend_from_slice(f);
        }
        // More traffic after (here zeros), so that a fake header in the garbage that
        // announced a long frame is refuted by its CRC.
        data.extend_from_slice(&[0u8; 300]);
        let mut dec = Decoder::new(None);
        let mut out = Vec::new();
        let mut rest = &data[..];
        for p in pieces.iter().cycle() {
            if rest.is_empty() {
                break;
            }
            let (a, b) = rest.split_at((*p).min(rest.len()));
            dec.push(a, true, &mut out);
            rest = b;
        }
        assert_sound(&out, &data)?;
        // A frame found by chance in the garbage may run into the real ones; then they are
        // legitimately part of it (yielded or not: its payload may not decode).
        prop_assume!(!chance_frame(&data, noise.len()));
        prop_assert!(in_order(&out, &frames), "lost frames after {} bytes of garbage {:02x?}", noise.len(), noise);
        Ok(())
    });
}

/// Issue 12 finding: in a datagram, a stray frame marker whose length ran past the end of the
/// datagram made `Decoder::push` stop (the mavlink reader reported end of input) and drop
/// every valid frame after it; one bit error in a frame forwarded by a serial-to-UDP bridge
/// did that. Fixed in src/mav.rs (e013c03: a bad candidate costs one byte).
#[test]
fn a_stray_marker_in_a_datagram_does_not_hide_the_frames_after_it() {
    let good = Encoder::new(1, 1, None).encode(&mav::gcs_heartbeat());
    // Found by `valid_frames_after_garbage_are_recovered_from_a_datagram`: two bytes, a
    // MAVLink 1 marker announcing 117 payload bytes, before a frame of 21.
    let mut data = vec![0xFE, 0x75];
    data.extend_from_slice(&good);
    let mut out = Vec::new();
    Decoder::new(None).push(&data, false, &mut out);
    assert_eq!(out.len(), 1, "the heartbeat after a stray 0xFE 0x75 was lost");
}

#[test]
fn valid_frames_after_garbage_are_recovered_from_a_datagram() {
    run("datagram recovery", 1500, (garbage(), frames()), |(noise, frames)| {
        let mut data = noise.clone();
        for f in &frames {
            data.extend_from_slice(f);
        }
        let mut out = Vec::new();
        Decoder::new(None).push(&data, false, &mut out);
        assert_sound(&out, &data)?;
        prop_assume!(!chance_frame(&data, noise.len()));
        prop_assert!(in_order(&out, &frames), "lost frames after {} bytes of garbage {:02x?}", noise.len(), noise);
        Ok(())
    });
}

#[test]
fn decoding_cost_per_datagram_print_the_figure() {
    // A full UDP datagram of the smallest frames: the decoder's cost per datagram bounds how
    // much CPU a sender of such datagrams can take. Printed, not asserted.
    let mut enc = Encoder::new(1, 1, None);
    let small = enc.encode(&MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA::default()));
    let mut data = Vec::new();
    while data.len() + small.len() <= 65_507 {
        data.extend_from_slice(&small);
    }
    let start = std::time::Instant::now();
    let mut out = Vec::new();
    Decoder::new(None).push(&data, false, &mut out);
    eprintln!("one {}-byte datagram of {} frames of {} bytes: {} decoded in {:?}", data.len(), data.len() / small.len(), small.len(), out.len(), start.elapsed());
}
