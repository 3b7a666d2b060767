//! Issue 12, mission files: one regression test per finding of the hostile-input probe, each
//! failing on the loader as it was, plus the loader's resource bounds.
//!
//! Every refusal must keep the loader's style: `FILE:LINE:COLUMN: yaml.path: message`, the
//! message saying what would be accepted.

use std::path::{Path, PathBuf};
use std::time::Instant;
use swarm_mission::{Mission, MissionError, MAX_MISSION_BYTES, MAX_NAME_BYTES, MAX_NESTING_DEPTH};

const GOOD: &str = include_str!("../../../missions/paper-3-agents.yaml");

fn file() -> &'static Path {
    Path::new("hostile.yaml")
}

fn parse(text: &str) -> Result<Mission, MissionError> {
    Mission::parse(text, file())
}

/// `GOOD` with `from` replaced by `to` (which must occur).
fn edit(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "`{from}` not in the mission");
    GOOD.replacen(from, to, 1)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle in mission") + 1
}

/// Asserts `text` is refused at `line` (any column) for `path`, with `what` in the message.
#[track_caller]
fn refused(text: &str, line: usize, path: &str, what: &str) -> String {
    let e = parse(text).map(|m| m.name).expect_err("must be refused");
    let shown = e.to_string();
    let prefix = format!("hostile.yaml:{line}:{}: {}", e.pos.column, if path.is_empty() { String::new() } else { format!("{path}: ") });
    assert!(shown.starts_with(&prefix), "expected `{prefix}...`, got: {shown}");
    assert!(shown.contains(what), "expected `{what}` in: {shown}");
    shown
}

fn nested(depth: usize) -> String {
    // The probe's shape: one flow sequence in another, on one line, as a mission value.
    GOOD.replacen("seed: 0", &format!("seed: {}{}", "[".repeat(depth), "]".repeat(depth)), 1)
}

#[test]
fn flow_nesting_100k_levels_deep_is_refused_at_the_limit() {
    let text = nested(100_000);
    let start = Instant::now();
    let e = parse(&text).unwrap_err();
    let took = start.elapsed();
    let line = line_of(&text, "seed: [[");
    // The root mapping and `targets` are levels 1 and 2: the 31st `[` opens level 33.
    let col = "  seed: ".len() + MAX_NESTING_DEPTH - 1;
    assert_eq!((e.pos.line, e.pos.column), (line, col), "{e}");
    assert!(e.message.contains(&format!("nested more than {MAX_NESTING_DEPTH} levels")), "{e}");
    assert!(e.to_string().contains(": targets.seed: mappings and sequences nested more than 32 levels deep; a mission needs at most 5"), "{e}");
    // Not a timed assertion (shared machines); the figure is printed for BENCHMARKS.md.
    eprintln!("100k-deep flow nesting ({} bytes) refused in {took:?}", text.len());
}

#[test]
fn nesting_refusal_time_grows_linearly_print_the_figures() {
    // Before the fix: 20k 0.95 s, 40k 5.4 s, 100k 50 s (issue 12). Printed, not asserted.
    for depth in [20_000, 40_000, 100_000] {
        let text = nested(depth);
        let start = Instant::now();
        for _ in 0..10 {
            assert!(parse(&text).is_err());
        }
        eprintln!("nesting {depth:>6}: refused in {:?} (mean of 10)", start.elapsed() / 10);
    }
}

#[test]
fn block_nesting_is_bounded_too() {
    // `- - - - ...`: nested block sequences, two bytes a level.
    let text = format!("agents:\n  {}1\n", "- ".repeat(10_000));
    let e = parse(&text).unwrap_err();
    assert!(e.message.contains("nested more than"), "{e}");
    assert_eq!(e.pos.line, 2);
}

#[test]
fn nesting_within_the_limit_is_left_to_the_schema() {
    // Deep but allowed: refused for its type, not its depth.
    let e = parse(&nested(MAX_NESTING_DEPTH - 3)).unwrap_err();
    assert!(!e.message.contains("nested"), "{e}");
}

#[test]
fn a_name_with_nul_is_refused() {
    let text = edit("name: paper-3-agents", "name: \"paper\\0agents\"");
    refused(&text, 5, "name", "control character \\u{0}");
}

#[test]
fn a_name_with_control_characters_is_refused() {
    for bad in ["\\e[31mred", "tab\\there", "new\\nline", "del\\x7f", "c1\\x85"] {
        let text = edit("name: paper-3-agents", &format!("name: \"{bad}\""));
        let shown = refused(&text, 5, "name", "control character");
        // What is echoed is escaped: nothing reaches the terminal raw.
        assert!(!shown.chars().any(char::is_control), "{shown:?}");
    }
}

#[test]
fn a_name_of_300_characters_is_refused() {
    let long = "a".repeat(300);
    let text = edit("name: paper-3-agents", &format!("name: {long}"));
    let shown = refused(&text, 5, "name", &format!("expected 1 to {MAX_NAME_BYTES} bytes"));
    assert!(shown.contains("300 bytes"), "{shown}");
    assert!(shown.len() < 400, "the name is cut in the message: {shown}");
    // At the limit it is fine.
    let text = edit("name: paper-3-agents", &format!("name: {}", "a".repeat(MAX_NAME_BYTES)));
    assert!(parse(&text).is_ok());
}

#[test]
fn names_that_are_paths_are_refused() {
    for bad in ["..", ".", "a/b", "'a\\b'", "' padded '"] {
        let text = edit("name: paper-3-agents", &format!("name: {bad}"));
        refused(&text, 5, "name", "expected 1 to");
    }
    // Without `name`, the file's stem is the name, and checked the same way.
    let text = GOOD.replacen("name: paper-3-agents\n", "", 1);
    let e = Mission::parse(&text, Path::new(&format!("/tmp/{}.yaml", "x".repeat(100)))).unwrap_err();
    assert!(e.message.contains("taken from the file name"), "{e}");
    assert!(Mission::parse(&text, Path::new("/tmp/fine.yaml")).is_ok());
}

#[test]
fn decision_period_1e_300_is_refused_with_the_accepted_range() {
    let text = edit("decision_period_s: 5.0", "decision_period_s: 1e-300");
    refused(&text, line_of(&text, "decision_period_s"), "task.decision_period_s", "1e-300 s is not in 0.1..=3600 seconds");
    for bad in ["0.05", "0", "-1", "3601", ".nan", ".inf", "-.inf"] {
        let text = edit("decision_period_s: 5.0", &format!("decision_period_s: {bad}"));
        refused(&text, line_of(&text, "decision_period_s"), "task.decision_period_s", "0.1..=3600");
    }
    let text = edit("decision_period_s: 5.0", "decision_period_s: 0.1");
    assert!(parse(&text).is_ok());
}

#[test]
fn step_5e_324_is_refused_with_the_accepted_range() {
    let text = edit("step: 0.05 ", "step: 5e-324 ");
    let shown = refused(&text, line_of(&text, "step: 5e-324"), "task.step", "5e-324 is too small: expected 0.001..=0.5 in normalized map units");
    assert!(shown.contains("0.300 m east, 0.300 m north on this 300 m x 300 m map"), "{shown}");
    for bad in ["0", "-0.05", "0.6", ".nan", ".inf"] {
        let text = edit("step: 0.05 ", &format!("step: {bad} "));
        refused(&text, line_of(&text, "step:"), "task.step", "");
    }
}

#[test]
fn comm_range_5e_324_is_refused_with_the_accepted_range() {
    let text = edit("comm_range: 0.25 ", "comm_range: 5e-324 ");
    refused(&text, line_of(&text, "comm_range"), "task.comm_range", "5e-324 is too small: expected 0.001..=1.5 in normalized map units");
    for bad in ["0", "-1", "1.6", ".nan", "-.inf"] {
        let text = edit("comm_range: 0.25 ", &format!("comm_range: {bad} "));
        refused(&text, line_of(&text, "comm_range"), "task.comm_range", "");
    }
}

#[test]
fn degenerate_target_separation_and_geofence_are_refused() {
    let text = edit("target_separation: [0.5, 0.7]", "target_separation: [0.5, 0.5]");
    refused(&text, line_of(&text, "target_separation"), "task.target_separation", "narrower than 0.001");
    let text = edit("  max: [1.0, 1.0]", "  max: [1.0, 5e-324]");
    refused(&text, line_of(&text, "max: [1.0, 5e-324]"), "geofence.max", "max (1, 5e-324) must be at least 0.001 above min (0, 0)");
    let text = edit("max_altitude_m: 60", "max_altitude_m: 60\n  layer_separation_m: 1e300");
    refused(&text, line_of(&text, "layer_separation_m"), "geofence.layer_separation_m", "0..=10000");
}

#[test]
fn an_orbit_of_radius_5e_324_is_refused() {
    let text = edit("motion: {kind: random-walk}", "motion: {kind: orbit, centre: [0.5, 0.5], radius: 5e-324, period_steps: 10}");
    refused(&text, line_of(&text, "radius"), "targets.motion.radius", "at least 0.001");
    let text = edit("motion: {kind: random-walk}", "motion: {kind: orbit, centre: [0.5, 0.5], radius: 0.2, period_steps: 10}");
    assert!(parse(&text).is_ok());
}

#[test]
fn an_unknown_key_in_targets_motion_is_refused() {
    let text = edit("motion: {kind: random-walk}", "motion: {kind: random-walk, sed: 5}");
    refused(&text, line_of(&text, "sed: 5"), "", "unknown field `sed`");
    for motion in [
        "{kind: static, positions: [[0.2, 0.2], [0.8, 0.8]], sed: 5}",
        "{kind: scripted, t1: [[0.2, 0.2]], t2: [[0.8, 0.8]], speed: 1}",
        "{kind: orbit, centre: [0.5, 0.5], radius: 0.2, period_steps: 10, phase: 1}",
    ] {
        let text = edit("motion: {kind: random-walk}", &format!("motion: {motion}"));
        refused(&text, line_of(&text, "motion:"), "", "unknown field");
    }
}

#[test]
fn speed_nan_in_targets_motion_is_refused() {
    let text = edit("motion: {kind: random-walk}", "motion: {kind: random-walk, speed: .nan}");
    refused(&text, line_of(&text, "speed"), "", "unknown field `speed`");
}

#[test]
fn every_motion_kind_still_reads() {
    for motion in [
        "{kind: random-walk}",
        "{kind: static}",
        "{kind: static, positions: [[0.2, 0.2], {x: 0.8, y: 0.8}]}",
        "{kind: scripted, t1: [[0.2, 0.2], [0.3, 0.3]], t2: [[0.8, 0.8]], repeat: true}",
        "{kind: orbit, centre: {x: 0.5, y: 0.5}, radius: 0.2, period_steps: 10}",
    ] {
        let text = edit("motion: {kind: random-walk}", &format!("motion: {motion}"));
        parse(&text).unwrap_or_else(|e| panic!("{motion}: {e}"));
    }
    let m = parse(GOOD.replacen("  motion: {kind: random-walk}\n", "", 1).as_str()).unwrap();
    assert_eq!(*m.target_motion(), bridging::TargetMotionSpec::RandomWalk);
}

#[test]
fn an_unknown_key_in_a_point_is_refused() {
    let text = edit("base: [0.1, 0.42]", "base: {x: 0.1, y: 0.42, z: 3}");
    refused(&text, line_of(&text, "z: 3"), "", "unknown field `z`, expected `x` or `y`");
    let text = edit("base: [0.1, 0.42]", "base: [0.1, 0.42, 0.5]");
    refused(&text, line_of(&text, "0.42, 0.5"), "", "expected a point [x, y]");
    let text = edit("base: [0.1, 0.42]", "base: {x: 0.1, y: 0.42}");
    assert!(parse(&text).is_ok());
}

#[test]
fn non_finite_values_are_refused_in_every_float_field() {
    let fields: [(&str, &str); 14] = [
        ("lat: -35.363261", "lat: {}"),
        ("lon: 149.165230", "lon: {}"),
        ("alt: 584.0", "alt: {}"),
        ("size_m: [300.0, 300.0]", "size_m: [{}, 300.0]"),
        ("comm_range: 0.25", "comm_range: {}"),
        ("step: 0.05", "step: {}"),
        ("decision_period_s: 5.0", "decision_period_s: {}"),
        ("target_separation: [0.5, 0.7]", "target_separation: [0.5, {}]"),
        ("base: [0.1, 0.42]", "base: [{}, 0.42]"),
        ("altitude_m: 20", "altitude_m: {}"),
        ("min: [0.0, 0.0]", "min: [0.0, {}]"),
        ("max: [1.0, 1.0]", "max: [{}, 1.0]"),
        ("min_altitude_m: 10", "min_altitude_m: {}"),
        ("max_altitude_m: 60", "max_altitude_m: {}"),
    ];
    for (from, to) in fields {
        for bad in [".nan", ".inf", "-.inf", "1e999"] {
            let text = edit(from, &to.replace("{}", bad));
            let written = to.replace("{}", bad);
            let e = parse(&text).map(|_| ()).expect_err(&format!("{written} must be refused"));
            assert_eq!(e.pos.line, line_of(&text, &written), "{written}: {e}");
        }
    }
    let e = parse(&edit("max_altitude_m: 60", "max_altitude_m: 60\n  layer_separation_m: .nan")).unwrap_err();
    assert_eq!(e.path, "geofence.layer_separation_m");
}

#[test]
fn a_mission_file_over_the_size_limit_is_refused_unread() {
    let dir = std::env::temp_dir().join(format!("swarm-mission-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.yaml");
    let mut text = GOOD.to_string();
    text.push_str(&format!("# {}\n", "x".repeat(MAX_MISSION_BYTES)));
    std::fs::write(&big, &text).unwrap();
    let e = Mission::load(&big).unwrap_err();
    assert!(e.to_string().starts_with(&format!("{}:1:1: the mission file is larger than {MAX_MISSION_BYTES} bytes", big.display())), "{e}");
    assert!(parse(&text).unwrap_err().message.contains("larger than"));
    // Exactly at the limit: read and parsed.
    let mut text = GOOD.to_string();
    let pad = MAX_MISSION_BYTES - text.len() - 3;
    text.push_str(&format!("# {}\n", "x".repeat(pad)));
    assert_eq!(text.len(), MAX_MISSION_BYTES);
    std::fs::write(&big, &text).unwrap();
    Mission::load(&big).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn an_endless_file_is_refused_after_the_size_limit() {
    let start = Instant::now();
    let e = Mission::load("/dev/zero").unwrap_err();
    assert!(e.message.contains("larger than"), "{e}");
    eprintln!("/dev/zero refused in {:?}", start.elapsed());
}

#[test]
fn bytes_that_are_not_utf8_are_refused_at_their_position() {
    let dir = std::env::temp_dir().join(format!("swarm-mission-utf8-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p: PathBuf = dir.join("latin1.yaml");
    let mut bytes = GOOD.as_bytes().to_vec();
    let at = GOOD.find("paper-3-agents").unwrap() + 5;
    bytes[at] = 0xE9; // "paper\xE9..." in Latin-1
    std::fs::write(&p, &bytes).unwrap();
    let e = Mission::load(&p).unwrap_err();
    assert_eq!((e.pos.line, e.pos.column), (5, 12), "{e}");
    assert!(e.message.contains("byte 0xe9 is not UTF-8"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn control_characters_and_huge_keys_are_not_echoed_raw() {
    let text = edit("end_action: rtl", "end_action: rtl\n\"\\e]0;pwned\\a\": 1");
    let shown = refused(&text, line_of(&text, "pwned"), "", "unknown field");
    assert!(!shown.chars().any(char::is_control), "{shown:?}");
    // A long unknown key (libyaml takes keys up to 1024 characters) is cut in the middle,
    // keeping the list of accepted keys at the end.
    let text = edit("end_action: rtl", &format!("end_action: rtl\n{}: 1", "k".repeat(1020)));
    let shown = parse(&text).unwrap_err().to_string();
    assert!(shown.len() < 1100 && shown.contains("[...]") && shown.contains("expected one of"), "{} bytes: {shown}", shown.len());
    // A long value is quoted cut.
    let text = edit("end_action: rtl", &format!("end_action: {}", "r".repeat(500_000)));
    let shown = refused(&text, line_of(&text, "end_action"), "end_action", "is not an end action; expected rtl or land");
    assert!(shown.len() < 300, "{shown}");
}

#[test]
fn a_bad_link_string_is_refused() {
    let text = edit("{sysid: 2, link: sim", "{sysid: 2, link: \"serial:/dev/tty\\0USB0:57600\"");
    refused(&text, line_of(&text, "sysid: 2"), "agents[1].link", "control character");
}

#[test]
fn too_many_agents_are_refused_before_the_pairwise_checks() {
    let mut text = GOOD.to_string();
    let mut agents = String::from("agents:\n");
    for i in 0..5000 {
        agents.push_str(&format!("  - {{sysid: {}, network: {}, link: sim, base: [0.1, 0.42], altitude_m: 20}}\n", i % 254 + 1, i / 254));
    }
    let a = text.find("agents:").unwrap();
    let b = text.find("targets:").unwrap();
    text.replace_range(a..b, &agents);
    let e = parse(&text).unwrap_err();
    assert!(e.to_string().contains("agents: 5000 agents: at most 4096"), "{e}");
}
