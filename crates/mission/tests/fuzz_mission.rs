//! Fuzzing the mission loader (issue 12), on stable: proptest mutates the shipped missions
//! (byte flips, truncations, duplicated and deleted lines, numbers replaced by extremes,
//! YAML punctuation inserted, nesting) and checks that the loader never panics and either
//! accepts the file or refuses it with `FILE:LINE:COLUMN: ...` pointing inside it.
//!
//! CI runs a bounded number of cases (about a second in the dev profile); more with
//! `PROPTEST_CASES=100000 cargo test --workspace --test fuzz_mission -- --nocapture`
//! (see BENCHMARKS.md, RELIABILITY). Each run prints how many files were accepted and
//! refused.

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::path::Path;
use swarm_mission::{Mission, DECISION_PERIOD_RANGE_S, MAX_NAME_BYTES};

const SEEDS: [(&str, &str); 4] = [
    ("paper-3-agents.yaml", include_str!("../../../missions/paper-3-agents.yaml")),
    ("paper-5-agents.yaml", include_str!("../../../missions/paper-5-agents.yaml")),
    ("field-deployment.yaml", include_str!("../../../missions/field-deployment.yaml")),
    // Every optional form the schema has, so that mutations reach them too.
    (
        "forms.yaml",
        "name: forms\nmap: {origin: {lat: 0, lon: 0, alt: 0}, size_m: [100, 200]}\n\
         task: {comm_range: 0.3, step: 0.1, episode_steps: 10, decision_period_s: 1, target_separation: [0.2, 0.9], diagonal: normalized}\n\
         agents:\n  - {sysid: 1, network: 2, link: 'udpin:[::1]:14550', base: {x: 0.5, y: 0.5}, altitude_m: 10}\n\
         targets:\n  nodes: [{sysid: 9, link: sim}, {sysid: 8, network: 1, link: 'tcp:h:1'}]\n\
         \x20 motion: {kind: scripted, t1: [[0.1, 0.1], [0.9, 0.9]], t2: [{x: 0.5, y: 0.5}], repeat: true}\n\
         \x20 seed: 7\npolicy: hold\ngeofence: {min: [0, 0], max: [1, 1], min_altitude_m: 0, max_altitude_m: 100, layer_separation_m: 0}\n\
         end_action: LAND\ngcs: {sysid: 250, compid: 0}\n\
         supervision: {on_failsafe: resume, min_agents: 1, gcs_failsafe_check: refuse}\n",
    ),
];

/// Cases per property: `PROPTEST_CASES` or `default`.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

const EXTREMES: [&str; 24] = [
    "0", "-0", "-1", "1e-300", "5e-324", "-5e-324", "1e308", "1e999", "-1e999", ".nan", ".inf", "-.inf", "255", "256",
    "65535", "65536", "4294967295", "4294967296", "18446744073709551615", "18446744073709551616", "0x10", "0o17",
    "1_000", "~",
];

const PUNCTUATION: [&str; 26] = [
    "[", "]", "{", "}", ",", ":", ": ", "- ", "? ", "\n", "\n  ", "\t", "&a ", "*a", "!!str ", "!!binary ", "'", "\"", "# ",
    "\0", "\u{feff}", "~", "<<: *a", "|\n", "---\n", "%YAML 1.1\n",
];

#[derive(Debug, Clone)]
enum Mutation {
    FlipByte { at: usize, xor: u8 },
    Truncate { at: usize },
    DuplicateLine { line: usize },
    DeleteLine { line: usize },
    SwapLines { a: usize, b: usize },
    /// The `nth` number of the text (cyclically) becomes an extreme.
    ReplaceNumber { nth: usize, with: &'static str },
    Insert { at: usize, text: &'static str },
    Nest { at: usize, depth: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(at, xor)| Mutation::FlipByte { at, xor }),
        any::<usize>().prop_map(|at| Mutation::Truncate { at }),
        any::<usize>().prop_map(|line| Mutation::DuplicateLine { line }),
        any::<usize>().prop_map(|line| Mutation::DeleteLine { line }),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines { a, b }),
        (any::<usize>(), proptest::sample::select(&EXTREMES[..])).prop_map(|(nth, with)| Mutation::ReplaceNumber { nth, with }),
        (any::<usize>(), proptest::sample::select(&PUNCTUATION[..])).prop_map(|(at, text)| Mutation::Insert { at, text }),
        (any::<usize>(), 1usize..200).prop_map(|(at, depth)| Mutation::Nest { at, depth }),
    ]
}

fn lines(b: &[u8]) -> Vec<Vec<u8>> {
    b.split_inclusive(|&c| c == b'\n').map(<[u8]>::to_vec).collect()
}

fn apply(mut b: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let n = b.len().max(1);
    match *m {
        Mutation::FlipByte { at, xor } => {
            if !b.is_empty() {
                b[at % n] ^= xor;
            }
        }
        Mutation::Truncate { at } => b.truncate(at % n),
        Mutation::DuplicateLine { line } => {
            let mut l = lines(&b);
            if !l.is_empty() {
                let i = line % l.len();
                let copy = l[i].clone();
                l.insert(i, copy);
            }
            b = l.concat();
        }
        Mutation::DeleteLine { line } => {
            let mut l = lines(&b);
            if !l.is_empty() {
                l.remove(line % l.len());
            }
            b = l.concat();
        }
        Mutation::SwapLines { a, b: c } => {
            let mut l = lines(&b);
            if !l.is_empty() {
                let len = l.len();
                l.swap(a % len, c % len);
            }
            b = l.concat();
        }
        Mutation::ReplaceNumber { nth, with } => {
            // Runs of digits, '.', 'e', '-' that start with a digit.
            let mut spans = Vec::new();
            let mut i = 0;
            while i < b.len() {
                if b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphanumeric()) {
                    let s = i;
                    while i < b.len() && (b[i].is_ascii_digit() || b".e-".contains(&b[i])) {
                        i += 1;
                    }
                    spans.push((s, i));
                } else {
                    i += 1;
                }
            }
            if !spans.is_empty() {
                let (s, e) = spans[nth % spans.len()];
                b.splice(s..e, with.bytes());
            }
        }
        Mutation::Insert { at, text } => {
            let at = at % (b.len() + 1);
            b.splice(at..at, text.bytes());
        }
        Mutation::Nest { at, depth } => {
            let at = at % (b.len() + 1);
            let open = "[".repeat(depth);
            b.splice(at..at, open.bytes());
        }
    }
    b
}

/// Lines as YAML counts them: `\r\n`, `\n`, `\r`, NEL, LS and PS each end one.
fn yaml_lines(text: &str) -> usize {
    text.replace("\r\n", "\n").chars().filter(|c| matches!(c, '\n' | '\r' | '\u{85}' | '\u{2028}' | '\u{2029}')).count() + 1
}

/// The loader's contract on any text: no panic; `Ok` only for a mission that holds the
/// checked invariants; otherwise `FILE:LINE:COLUMN: ` with the position inside the text.
fn check(text: &str, file: &Path) -> Result<bool, TestCaseError> {
    let lines = yaml_lines(text);
    match Mission::parse(text, file) {
        Ok(m) => {
            prop_assert!(m.task.validate().is_ok());
            let p = m.decision_period.as_secs_f64();
            prop_assert!(p >= DECISION_PERIOD_RANGE_S.0 - 1e-9 && p <= DECISION_PERIOD_RANGE_S.1, "{p}");
            prop_assert!(!m.name.is_empty() && m.name.len() <= MAX_NAME_BYTES && !m.name.chars().any(char::is_control));
            Ok(true)
        }
        Err(e) => {
            let shown = e.to_string();
            let prefix = format!("{}:{}:{}: ", file.display(), e.pos.line, e.pos.column);
            prop_assert!(shown.starts_with(&prefix), "{shown:?}");
            prop_assert!(e.pos.line >= 1 && e.pos.column >= 1, "{shown:?}");
            // libyaml puts the end of a text without a final line break on the next line.
            prop_assert!(e.pos.line <= lines + 1, "line {} of {lines}: {shown:?}", e.pos.line);
            prop_assert!(!e.message.is_empty() && !e.message.chars().any(char::is_control), "{shown:?}");
            Ok(false)
        }
    }
}

fn run(name: &str, default_cases: u32, strategy: impl Strategy<Value = (usize, Vec<Mutation>)>) {
    let n = cases(default_cases);
    let mut runner = TestRunner::new(Config { cases: n, failure_persistence: None, ..Config::default() });
    let (ok, refused) = (std::cell::Cell::new(0u32), std::cell::Cell::new(0u32));
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions");
    let start = std::time::Instant::now();
    let result = runner.run(&strategy, |(seed, muts)| {
        let (file, text) = SEEDS[seed];
        let bytes = muts.iter().fold(text.as_bytes().to_vec(), apply);
        let text = String::from_utf8_lossy(&bytes);
        // Under missions/, so that policy bundle paths resolve as they would.
        let accepted = check(&text, &dir.join(file))?;
        if accepted { ok.set(ok.get() + 1) } else { refused.set(refused.get() + 1) }
        Ok(())
    });
    eprintln!("{name}: {n} cases in {:?}: {} accepted, {} refused", start.elapsed(), ok.get(), refused.get());
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

#[test]
fn mutated_shipped_missions_are_accepted_or_refused_with_file_line_column() {
    run("mutated missions", 4000, (0..SEEDS.len(), proptest::collection::vec(mutation(), 1..6)));
}

#[test]
fn heavily_mutated_missions_too() {
    run("heavily mutated missions", 1000, (0..SEEDS.len(), proptest::collection::vec(mutation(), 6..40)));
}

#[test]
fn random_bytes_through_the_file_reader() {
    // The reader itself: invalid UTF-8, NULs, anything, through a real file.
    let dir = std::env::temp_dir().join(format!("swarm-mission-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("random.yaml");
    let mut runner = TestRunner::new(Config { cases: cases(200), failure_persistence: None, ..Config::default() });
    let result = runner.run(
        &(0..SEEDS.len(), proptest::collection::vec(mutation(), 0..8), proptest::collection::vec(any::<u8>(), 0..64)),
        |(seed, muts, noise)| {
            let mut bytes = muts.iter().fold(SEEDS[seed].1.as_bytes().to_vec(), apply);
            bytes.extend_from_slice(&noise);
            std::fs::write(&path, &bytes).unwrap();
            match Mission::load(&path) {
                Ok(_) => {}
                Err(e) => {
                    let shown = e.to_string();
                    prop_assert!(shown.starts_with(&format!("{}:{}:{}: ", path.display(), e.pos.line, e.pos.column)), "{shown:?}");
                    prop_assert!(!e.message.chars().any(char::is_control), "{shown:?}");
                }
            }
            Ok(())
        },
    );
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = result {
        panic!("{e}");
    }
}
