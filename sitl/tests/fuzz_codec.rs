//! Fuzzing the SITL's MAVLink codec (`swarm_sitl::codec`) and what it feeds, the vehicles'
//! command handling (issue 12), on stable with proptest.
//!
//! The corpus is the SITL's own traffic (`World` on a simulated clock, no sockets) plus GCS
//! frames encoded with the codec and MAVLink 1 frames from the mavlink crate. Properties:
//! no panic on any bytes in any pieces; every frame the reader yields is a CRC-valid frame of
//! the input (checked against an independent scan of the input); valid frames after garbage
//! are recovered, in a stream and in a datagram; and random but well-formed frames of every
//! kind a vehicle handles (commands with any parameters, NaN included, position targets,
//! modes, parameters) never panic the world, which keeps sending CRC-valid frames with
//! finite positions.
//!
//! CI runs a bounded number of cases; more with
//! `PROPTEST_CASES=100000 cargo test --workspace --test fuzz_codec -- --nocapture`
//! (see BENCHMARKS.md, RELIABILITY).

#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, Message};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::sync::OnceLock;
use swarm_sitl::codec::{self, Frame, FrameReader, Sender, MAX_FRAME};
use swarm_sitl::{SitlConfig, World, CMAC};

fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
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

/// Complete valid frames: the SITL's telemetry, GCS frames, MAVLink 1.
fn corpus() -> &'static [Vec<u8>] {
    static CORPUS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let mut frames = Vec::new();
        let mut world = World::new(&SitlConfig::swarm(2, true, CMAC, 0)).expect("world");
        for _ in 0..300 {
            world.step(10_000);
            let places: Vec<usize> = world.places_with_output().collect();
            for p in places {
                let out = world.take_output(p);
                frames.extend(out.frames().map(<[u8]>::to_vec));
                out.clear();
            }
        }
        let gcs = Sender { system_id: 255, component_id: 190 };
        let long = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_NAV_TAKEOFF,
            target_system: 1,
            target_component: 1,
            param7: 20.0,
            ..Default::default()
        });
        for (i, msg) in [long, MavMessage::HEARTBEAT(HEARTBEAT_DATA { mavtype: MavType::MAV_TYPE_GCS, ..Default::default() })].iter().enumerate() {
            let mut b = Vec::new();
            codec::encode(&mut b, gcs, i as u8, msg);
            frames.push(b);
            let mut v1 = Vec::new();
            mavlink::write_v1_msg(&mut v1, MavHeader { system_id: 255, component_id: 190, sequence: i as u8 }, msg).unwrap();
            frames.push(v1);
        }
        let mut b = Vec::new();
        codec::encode_ack(&mut b, Sender { system_id: 1, component_id: 1 }, 9, &codec::Ack { command: 400, result: 0, target_system: 255, target_component: 190 });
        frames.push(b);
        // Signed copies of a few (signed frames are decoded; the key check is the link's).
        let mut signer = swarm_sitl::mav_signing::Signer::new(swarm_sitl::mav_signing::Key([9; 32]), 1, 1);
        let signed: Vec<Vec<u8>> = frames
            .iter()
            .filter(|f| f[0] == 0xFD)
            .take(8)
            .map(|f| {
                let mut f = f.clone();
                assert!(codec::sign(&mut f, &mut signer));
                f
            })
            .collect();
        frames.extend(signed);
        frames
    })
}

/// The length of the CRC-valid frame (of a message id the dialect knows, unsigned or
/// signed) that starts at `at`, if one does: an independent oracle for what the reader may
/// yield.
fn valid_at(data: &[u8], at: usize) -> Option<usize> {
    let b = &data[at..];
    let (header, msgid, signature) = match *b.first()? {
        0xFE if b.len() >= 6 => (6, b[5] as u32, 0),
        0xFD if b.len() >= 10 && b[2] <= 1 => (10, u32::from_le_bytes([b[7], b[8], b[9], 0]), 13 * b[2] as usize),
        _ => return None,
    };
    let len = b[1] as usize;
    let total = header + len + 2 + signature;
    if b.len() < total || MavMessage::default_message_from_id(msgid).is_none() {
        return None;
    }
    let crc = mavlink::calculate_crc(&b[1..header + len], MavMessage::extra_crc(msgid));
    (crc == u16::from_le_bytes([b[header + len], b[header + len + 1]])).then_some(total)
}

/// (system, sequence, message id) of every valid frame starting anywhere in `data`.
fn oracle(data: &[u8]) -> Vec<(u8, u8, u32)> {
    (0..data.len())
        .filter(|&i| valid_at(data, i).is_some())
        .map(|i| {
            let b = &data[i..];
            if b[0] == 0xFE {
                (b[3], b[2], b[5] as u32)
            } else {
                (b[5], b[4], u32::from_le_bytes([b[7], b[8], b[9], 0]))
            }
        })
        .collect()
}

fn key(f: &Frame) -> (u8, u8, u32) {
    (f.system_id, f.sequence, f.message_id)
}

fn frames() -> impl Strategy<Value = Vec<Vec<u8>>> {
    proptest::collection::vec(proptest::sample::select(corpus()), 1..6)
}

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

fn read_stream(data: &[u8], pieces: &[usize]) -> Vec<Frame> {
    let mut r = FrameReader::new();
    let mut got = Vec::new();
    let mut rest = data;
    for p in pieces.iter().cycle() {
        if rest.is_empty() {
            break;
        }
        let (a, b) = rest.split_at((*p).min(rest.len()));
        r.push(a);
        while let Some(f) = r.next_frame() {
            got.push(f);
        }
        rest = b;
    }
    got
}

#[test]
fn the_corpus_is_valid_and_reads_back() {
    for f in corpus() {
        assert_eq!(valid_at(f, 0), Some(f.len()), "{f:02x?}");
        let mut r = FrameReader::new();
        r.push(f);
        assert!(r.next_frame().is_some(), "{f:02x?}: {:?}", r.discards);
    }
    eprintln!("corpus: {} frames", corpus().len());
}

#[test]
fn mutated_frames_in_any_pieces_never_panic_and_only_valid_frames_come_out() {
    let strategy = (frames(), garbage(), proptest::collection::vec((any::<usize>(), 1u8..=255), 0..6), proptest::collection::vec(1usize..300, 1..8));
    run("codec mutated frames", 2000, strategy, |(frames, noise, flips, pieces)| {
        let mut data = noise;
        for f in &frames {
            data.extend_from_slice(f);
        }
        for (at, x) in flips {
            let n = data.len();
            data[at % n] ^= x;
        }
        let valid = oracle(&data);
        for f in read_stream(&data, &pieces) {
            prop_assert!(valid.contains(&key(&f)), "yielded {:?}, not a valid frame of the input", key(&f));
        }
        let mut r = FrameReader::new();
        r.push(&data);
        let mut ok = true;
        r.finish_datagram(|f| ok &= valid.contains(&key(&f)));
        prop_assert!(ok);
        Ok(())
    });
}

#[test]
fn valid_frames_after_garbage_are_recovered() {
    run("codec recovery", 1500, (garbage(), frames(), proptest::collection::vec(1usize..300, 1..8)), |(noise, frames, pieces)| {
        let mut data = noise.clone();
        let mut want = Vec::new();
        for f in &frames {
            data.extend_from_slice(f);
            want.push(oracle(f)[0]);
        }
        // A valid frame by chance in the garbage that runs into the real ones takes them
        // (found by the 100 000-case run: one whose end came with the stream's padding).
        let chance = |data: &[u8]| (0..noise.len()).any(|i| valid_at(data, i).is_some_and(|n| i + n > noise.len()));
        let in_order = |got: &[(u8, u8, u32)]| {
            let mut it = got.iter();
            want.iter().all(|w| it.any(|g| g == w))
        };
        // A datagram: complete at its end.
        let mut r = FrameReader::new();
        r.push(&data);
        let mut got = Vec::new();
        r.finish_datagram(|f| got.push(key(&f)));
        prop_assert!(chance(&data) || in_order(&got), "datagram: {got:?}, want {want:?}");
        // A stream, followed by more traffic (zeros) that refutes fake headers.
        data.extend_from_slice(&[0u8; MAX_FRAME]);
        prop_assume!(!chance(&data));
        let got: Vec<_> = read_stream(&data, &pieces).iter().map(key).collect();
        prop_assert!(in_order(&got), "stream: {got:?}, want {want:?}");
        Ok(())
    });
}

/// Message ids a vehicle acts on, and where the target system byte is in each payload
/// (found by probing the generated decoder, so no layout is written down twice).
fn handled() -> &'static [(u32, Option<usize>)] {
    static IDS: OnceLock<Vec<(u32, Option<usize>)>> = OnceLock::new();
    IDS.get_or_init(|| {
        let ids = [0u32, 11, 20, 21, 23, 39, 40, 43, 44, 51, 66, 73, 75, 76, 84, 86, 110, 111];
        ids.iter()
            .map(|&id| {
                let target = (0..255).find(|&i| {
                    let mut p = [0u8; 255];
                    p[i] = 0x77;
                    match MavMessage::parse(mavlink::MavlinkVersion::V2, id, &p) {
                        Ok(m) => m.target_system_id() == Some(0x77),
                        Err(_) => false,
                    }
                });
                (id, if id == 75 || id == 76 { Some(30) } else { target })
            })
            .collect()
    })
}

/// A CRC-valid frame of message `id` with `payload` (whatever it says), from the GCS.
fn frame_of(id: u32, payload: &[u8], seq: u8) -> Vec<u8> {
    let mut n = payload.len();
    while n > 1 && payload[n - 1] == 0 {
        n -= 1;
    }
    let idb = id.to_le_bytes();
    let mut out = vec![0xFD, n as u8, 0, 0, seq, 255, 190, idb[0], idb[1], idb[2]];
    out.extend_from_slice(&payload[..n]);
    let crc = mavlink::calculate_crc(&out[1..], MavMessage::extra_crc(id));
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

#[test]
fn well_formed_frames_with_any_values_never_panic_the_vehicles() {
    let one = (
        proptest::sample::select(handled()),
        proptest::collection::vec(any::<u8>(), 1..80),
        prop_oneof![Just(0u8), Just(1u8), any::<u8>()],
        // Some floats that matter: NaN, infinities, huge.
        proptest::collection::vec((0usize..80, prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY), Just(f32::MAX), Just(-1e9f32), any::<f32>()]), 0..4),
        0u64..300_000,
    );
    run("vehicle commands", 400, proptest::collection::vec(one, 1..40), |script| {
        let mut world = World::new(&SitlConfig::swarm(1, false, CMAC, 0)).expect("world");
        world.step(3_000_000); // past GPS lock
        let mut reader = FrameReader::new();
        for (seq, ((id, target), mut payload, to, floats, wait_us)) in script.into_iter().enumerate() {
            for (at, v) in floats {
                let at = at / 4 * 4;
                if at + 4 <= payload.len() {
                    payload[at..at + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
            if let Some(t) = target {
                if payload.len() < t + 2 {
                    payload.resize(t + 2, 0);
                }
                payload[t] = to;
                payload[t + 1] = 1;
            }
            reader.push(&frame_of(id, &payload, seq as u8));
            while let Some(f) = reader.next_frame() {
                world.deliver(0, f);
            }
            world.step(wait_us);
            let out = world.take_output(0);
            for f in out.frames() {
                prop_assert_eq!(valid_at(f, 0), Some(f.len()), "the vehicle sent an invalid frame after message {}", id);
            }
            out.clear();
            let p = world.vehicle(0).position_ned();
            prop_assert!(p.iter().all(|v| v.is_finite()), "position {:?} after message {} {:02x?}", p, id, payload);
        }
        Ok(())
    });
}
