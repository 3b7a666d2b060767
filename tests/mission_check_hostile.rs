//! `swarmctl mission check` on hostile mission files: each is refused with
//! exit 2 and `FILE:LINE:COLUMN: ...`, as every other bad mission is, and the deep one fast
//! enough for a test (it took 50 s before; the figures are in BENCHMARKS.md, RELIABILITY).

mod common;

use std::path::PathBuf;

const GOOD: &str = include_str!("../missions/paper-3-agents.yaml");

fn check(name: &str, text: &str) -> (Option<i32>, String, PathBuf) {
    let dir = common::scratch(name);
    let path = dir.join("mission.yaml");
    std::fs::write(&path, text).unwrap();
    let out = common::swarmctl(&["mission", "check", path.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned(), path)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle") + 1
}

#[test]
fn every_hostile_mission_of_the_probe_is_refused_by_mission_check() {
    let deep = format!("seed: {}{}", "[".repeat(100_000), "]".repeat(100_000));
    let long_name = format!("name: {}", "a".repeat(300));
    let cases: [(&str, &str, &str, &str); 8] = [
        ("seed: 0", &deep, "seed: [[", "targets.seed: mappings and sequences nested more than 32 levels"),
        ("name: paper-3-agents", "name: \"paper\\0agents\"", "name:", "name: `paper\\u{0}agents`"),
        ("name: paper-3-agents", &long_name, "name:", "(300 bytes): the name is 300 bytes long"),
        ("decision_period_s: 5.0", "decision_period_s: 1e-300", "decision_period_s", "task.decision_period_s: 1e-300 s is not in 0.1..=3600"),
        ("step: 0.05 ", "step: 5e-324 ", "step: 5e-324", "task.step: 5e-324 is too small: expected 0.001..=0.5"),
        ("comm_range: 0.25 ", "comm_range: 5e-324 ", "comm_range", "task.comm_range: 5e-324 is too small: expected 0.001..=1.5"),
        ("motion: {kind: random-walk}", "motion: {kind: random-walk, sed: 5}", "sed: 5", "unknown field `sed`"),
        ("motion: {kind: random-walk}", "motion: {kind: random-walk, speed: .nan}", "speed", "unknown field `speed`"),
    ];
    for (i, (from, to, at, what)) in cases.into_iter().enumerate() {
        let text = GOOD.replacen(from, to, 1);
        let (code, err, path) = check(&format!("case{i}"), &text);
        assert_eq!(code, Some(2), "{to:.60}: {err}");
        let prefix = format!("{}:{}:", path.display(), line_of(&text, at));
        assert!(err.starts_with(&prefix), "expected `{prefix}...`, got: {err:.300}");
        assert!(err.contains(what), "expected `{what}` in: {err:.300}");
    }
}
