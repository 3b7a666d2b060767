//! Missions at swarm scale: K targets, agents declared by generators, shared altitude bands.
//!
//! Every refusal keeps the loader's style (`FILE:LINE:COLUMN: yaml.path: message`, saying what
//! would be accepted), as in `hostile_input.rs`.

use std::path::Path;
use swarm_mission::{Mission, MissionError, VehicleId};

const GOOD: &str = include_str!("../../../missions/paper-3-agents.yaml");

fn parse(text: &str) -> Result<Mission, MissionError> {
    Mission::parse(text, Path::new("scale.yaml"))
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle in mission") + 1
}

#[track_caller]
fn refused(text: &str, line: usize, path: &str, what: &str) -> String {
    let e = parse(text).map(|m| m.name).expect_err("must be refused");
    let shown = e.to_string();
    let prefix = format!("scale.yaml:{line}:{}: {path}: ", e.pos.column);
    assert!(shown.starts_with(&prefix), "expected `{prefix}...`, got: {shown}");
    assert!(shown.contains(what), "expected `{what}` in: {shown}");
    shown
}

/// The paper's mission with its agents replaced by `agents` and `extra` appended.
fn with_agents(agents: &str, extra: &str) -> String {
    let a = GOOD.find("agents:").unwrap();
    let b = GOOD.find("targets:").unwrap();
    let mut text = GOOD.to_string();
    text.replace_range(a..b, &format!("agents:\n{agents}\n"));
    text.push_str(extra);
    text
}

const BANDS: &str = "bands:\n  altitudes_m: [20, 30]\n  min_horizontal_separation_m: 10\n";

#[test]
fn the_shipped_swarm_mission_expands_to_1000_agents_in_four_bands_and_20_targets() {
    let m = Mission::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions/swarm-1000.yaml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((m.agents.len(), m.targets.len(), m.task.target_count), (1000, 20, 20));
    assert_eq!(m.agents[0].id, VehicleId { network: 0, sysid: 1 });
    assert_eq!(m.agents[999].id, VehicleId { network: 3, sysid: 250 });
    let bands = m.bands.as_ref().unwrap();
    for (g, a) in m.agents.chunks(250).enumerate() {
        assert!(a.iter().all(|a| a.band == Some(g) && a.altitude_m == bands.altitudes_m[g]), "grid {g}");
    }
    let summary = m.summary().join("\n");
    assert!(summary.contains("agents[1]: grid of 250 agents, net 1 sysid 1 to net 1 sysid 250, bases (0.02075, 0.05000) to (0.98075, 0.95000)"), "{summary}");
    assert!(summary.contains("1000 agents, 20 targets, 5 MAVLink network(s)"), "{summary}");
    assert!(summary.contains("30 m: 250, 40 m: 250, 50 m: 250, 60 m: 250"), "{summary}");
    assert!(m.task.validate().is_ok());
}

#[test]
fn a_grid_numbers_its_agents_row_by_row_and_network_by_network() {
    let text = with_agents(
        "  - grid: {count: 7, columns: 3, first_base: [0.1, 0.2], spacing: [0.1, 0.05], link: sim, first_sysid: 250, first_network: 2}",
        BANDS,
    );
    let m = parse(&text).unwrap_or_else(|e| panic!("{e}"));
    let ids: Vec<(u16, u8)> = m.agents.iter().map(|a| (a.id.network, a.id.sysid)).collect();
    assert_eq!(ids, vec![(2, 250), (2, 251), (2, 252), (2, 253), (2, 254), (3, 250), (3, 251)]);
    let b = m.agents[4].base;
    assert!((b.x - 0.2).abs() < 1e-12 && (b.y - 0.25).abs() < 1e-12);
    // 0.1 apart on a 300 m map is 30 m: all in the first band.
    assert!(m.agents.iter().all(|a| a.band == Some(0) && a.altitude_m == 20.0));
}

#[test]
fn agents_too_close_for_one_band_are_spread_over_the_bands() {
    // 0.01 apart on a 300 m map: 3 m, under the 10 m separation.
    let text = with_agents("  - grid: {count: 2, columns: 2, first_base: [0.1, 0.2], spacing: [0.01, 0.0], link: sim}", BANDS);
    let m = parse(&text).unwrap();
    assert_eq!((m.agents[0].band, m.agents[1].band), (Some(0), Some(1)));
    assert_eq!((m.agents[0].altitude_m, m.agents[1].altitude_m), (20.0, 30.0));
}

#[test]
fn a_mission_whose_bands_cannot_hold_its_agents_is_refused() {
    // Three agents within 3 m of each other and two bands.
    let text = with_agents("  - grid: {count: 3, columns: 3, first_base: [0.1, 0.2], spacing: [0.005, 0.0], link: sim}", BANDS);
    refused(&text, line_of(&text, "grid:"), "agents[0].grid", "agents[0].grid agent 2: no band can take it");
    // More agents than a band can ever hold apart inside the fence (Oler's bound).
    let tiny = GOOD.replace("max: [1.0, 1.0]", "max: [0.05, 0.05]").replace("min: [0.0, 0.0]", "min: [0.0, 0.0]");
    let a = tiny.find("agents:").unwrap();
    let b = tiny.find("targets:").unwrap();
    let mut text = tiny.clone();
    text.replace_range(a..b, "agents:\n  - grid: {count: 400, columns: 20, first_base: [0.0, 0.0], spacing: [0.002, 0.002], link: sim}\n\n");
    text.push_str(BANDS);
    refused(&text, line_of(&text, "bands:") + 1, "bands", "400 agents cannot fit: 2 band(s) hold at most");
}

#[test]
fn a_chosen_band_that_breaks_the_separation_is_refused_naming_both_agents() {
    let text = with_agents(
        "  - {sysid: 1, link: sim, base: [0.1, 0.42], band: 1}\n  - {sysid: 2, link: sim, base: [0.101, 0.42], band: 1}",
        BANDS,
    );
    refused(&text, line_of(&text, "sysid: 2"), "agents[1]", "agents[1]: its base is within 10 m of agents[0] in band 1 (30 m)");
}

#[test]
fn altitudes_and_bands_do_not_mix() {
    let text = with_agents("  - {sysid: 1, link: sim, base: [0.1, 0.42], altitude_m: 20}", BANDS);
    refused(&text, line_of(&text, "sysid: 1"), "agents[0].altitude_m", "with `bands` an agent flies at its band's altitude");
    let text = with_agents("  - {sysid: 1, link: sim, base: [0.1, 0.42]}", "");
    refused(&text, line_of(&text, "sysid: 1"), "agents[0]", "missing field `altitude_m`");
    let text = with_agents("  - grid: {count: 2, columns: 2, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim}", "");
    refused(&text, line_of(&text, "grid:"), "agents[0].grid", "add `bands:");
    let text = with_agents("  - {sysid: 1, link: sim, base: [0.1, 0.42], band: 5}", BANDS);
    refused(&text, line_of(&text, "sysid: 1"), "agents[0].band", "band 5 does not exist: expected 0..=1");
}

#[test]
fn hostile_grids_are_refused_before_anything_is_allocated() {
    for (grid, path, what) in [
        ("{count: 1000000000000, columns: 3, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim}", "agents", "at most 4096"),
        ("{count: 0, columns: 3, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim}", "agents", "no agents"),
        ("{count: 5, columns: 0, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim}", "agents[0].grid.columns", "at least one base a row"),
        ("{count: 5, columns: 3, first_base: [0.1, 0.2], spacing: [.nan, 0.0], link: sim}", "agents[0].grid.spacing", "each in 0..=1"),
        ("{count: 5, columns: 3, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim, per_network: 300}", "agents[0].grid.per_network", "expected 1..=254"),
        ("{count: 5, columns: 3, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim, first_network: 65535, per_network: 2}", "agents[0].grid.first_network", "at most 65535"),
        ("{count: 5, columns: 5, first_base: [0.9, 0.2], spacing: [0.1, 0.0], link: sim}", "agents[0].grid", "agents[0].grid agent 2 (column 2, row 0): base (1.1"),
        ("{count: 5, columns: 5, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim, colour: red}", "", "unknown field `colour`"),
    ] {
        let text = with_agents(&format!("  - grid: {grid}"), BANDS);
        let e = parse(&text).expect_err(grid).to_string();
        assert!(e.starts_with("scale.yaml:"), "{e}");
        if !path.is_empty() {
            assert!(e.contains(&format!(": {path}: ")), "{grid}: {e}");
        }
        assert!(e.contains(what), "{grid}: {e}");
    }
}

#[test]
fn a_grid_that_reuses_a_sysid_is_refused_naming_the_agent() {
    let text = with_agents(
        "  - {sysid: 3, link: sim, base: [0.5, 0.5]}\n  - grid: {count: 5, columns: 5, first_base: [0.1, 0.2], spacing: [0.1, 0.0], link: sim}",
        BANDS,
    );
    refused(&text, line_of(&text, "grid:"), "agents[1].grid.first_sysid.sysid", "agents[1].grid agent 2: duplicate sysid 3: agents[0] already uses it");
}

#[test]
fn missions_take_two_to_256_targets_and_refuse_others() {
    let three = GOOD.replace("    - {sysid: 102, link: sim}\n", "    - {sysid: 102, link: sim}\n    - {sysid: 103, link: sim}\n");
    let m = parse(&three).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((m.targets.len(), m.task.target_count), (3, 3));
    let one = GOOD.replace("    - {sysid: 102, link: sim}\n", "");
    refused(&one, line_of(&one, "nodes:") + 1, "targets.nodes", "1 targets given: expected 2..=256");
    let static3 = three.replace("motion: {kind: random-walk}", "motion: {kind: static, positions: [[0.1, 0.1], [0.9, 0.9]]}");
    refused(&static3, line_of(&static3, "motion:"), "targets.motion", "2 static positions given for 3 targets");
}
