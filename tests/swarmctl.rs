//! Integration tests of the `swarmctl` binary, one test binary for the whole CLI.
//!
//! Modules:
//! - `eval`: the evaluation's JSON shape, reproducibility, plots, argument errors.
//! - `mission_check`: every kind of bad mission gets exit 2 and `FILE:LINE:COLUMN: ...`.

mod common;

use common::{repo, scratch, swarmctl};
use std::path::{Path, PathBuf};
use std::process::Output;

mod eval {
    use super::*;

    #[test]
    fn json_has_the_documented_shape() {
        let out = swarmctl(&["eval", "--episodes", "5", "--policy", "heuristic", "--policy", "hold", "--json"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
        assert_eq!(v["episodes"], 5);
        assert_eq!(v["seed"], 0);
        assert_eq!(v["agents"], 3);
        assert!(v["oracle_bound_pct"]["mean"].is_number() && v["oracle_bound_pct"]["std"].is_number());
        let results = v["results"].as_array().unwrap();
        assert_eq!(results.len(), 2);
        assert_eq!(results[0]["policy"], "heuristic");
        for r in results {
            for k in ["coverage_pct", "return"] {
                assert!(r[k]["mean"].is_number() && r[k]["std"].is_number(), "{k} in {r}");
            }
        }
        let heuristic = results[0]["coverage_pct"]["mean"].as_f64().unwrap();
        let bound = v["oracle_bound_pct"]["mean"].as_f64().unwrap();
        assert!(heuristic <= bound + 1e-9, "heuristic {heuristic} above the bound {bound}");
    }

    #[test]
    fn same_seed_same_numbers_other_seed_other_numbers() {
        let run = |seed: &str| swarmctl(&["eval", "--episodes", "8", "--seed", seed, "--json"]).stdout;
        assert_eq!(run("3"), run("3"));
        assert_ne!(run("3"), run("4"));
    }

    #[test]
    fn the_literal_reading_of_algorithm_1_cannot_bridge_and_the_interior_one_can() {
        let out = swarmctl(&["eval", "--episodes", "20", "--policy", "heuristic-paper", "--policy", "heuristic-paper-literal", "--json"]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let interior = v["results"][0]["coverage_pct"]["mean"].as_f64().unwrap();
        let literal = v["results"][1]["coverage_pct"]["mean"].as_f64().unwrap();
        assert!(interior > 50.0 && literal < 10.0, "interior {interior}, literal {literal}");
    }

    #[test]
    fn plots_are_written_as_svg() {
        let dir = scratch("plots");
        let out = swarmctl(&["eval", "--episodes", "3", "--policy", "heuristic", "--plots", dir.to_str().unwrap()]);
        assert!(out.status.success());
        for f in ["coverage.svg", "trajectories-heuristic.svg"] {
            let text = std::fs::read_to_string(dir.join(f)).unwrap();
            assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"), "{f}");
        }
        let traj = std::fs::read_to_string(dir.join("trajectories-heuristic.svg")).unwrap();
        assert_eq!(traj.matches("scenario ").count(), 3, "three episodes drawn");
    }

    #[test]
    fn a_mission_file_sets_the_task() {
        let m = repo().join("missions/paper-5-agents.yaml");
        let out = swarmctl(&["eval", "--episodes", "2", "--policy", "heuristic", "--mission", m.to_str().unwrap(), "--json"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["agents"], 5);
    }

    #[test]
    fn unknown_policy_exits_3_and_names_the_choices() {
        let out = swarmctl(&["eval", "--episodes", "1", "--policy", "no-such-policy"]);
        assert_eq!(out.status.code(), Some(3));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("no-such-policy") && err.contains("heuristic-paper"), "{err}");
        assert!(out.stdout.is_empty());
    }

    #[test]
    fn bad_arguments_exit_2() {
        assert_eq!(swarmctl(&["eval", "--episodes", "0"]).status.code(), Some(2));
        assert_eq!(swarmctl(&["eval", "--agents", "0"]).status.code(), Some(2));
        assert_eq!(swarmctl(&["eval", "--episodes", "many"]).status.code(), Some(2));
        assert_eq!(swarmctl(&["frobnicate"]).status.code(), Some(2));
    }
}

mod mission_check {
    use super::*;

    const GOOD: &str = include_str!("../missions/paper-3-agents.yaml");

    /// Writes `text` as a mission and checks it; returns (exit code, stderr, path).
    fn check(name: &str, text: &str) -> (Option<i32>, String, PathBuf) {
        let path = scratch(name).join("mission.yaml");
        std::fs::write(&path, text).unwrap();
        let out = swarmctl(&["mission", "check", path.to_str().unwrap()]);
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned(), path)
    }

    fn line_of(text: &str, needle: &str) -> usize {
        text.lines().position(|l| l.contains(needle)).expect("needle in mission") + 1
    }

    fn assert_points_at(err: &str, path: &Path, line: usize, what: &str) {
        let prefix = format!("{}:{}:", path.display(), line);
        assert!(err.starts_with(&prefix), "expected `{prefix}...`, got: {err}");
        assert!(err.contains(what), "expected `{what}` in: {err}");
    }

    #[test]
    fn shipped_missions_are_valid() {
        for m in ["paper-3-agents.yaml", "paper-5-agents.yaml", "field-deployment.yaml"] {
            let out = swarmctl(&["mission", "check", repo().join("missions").join(m).to_str().unwrap()]);
            assert!(out.status.success(), "{m}: {}", String::from_utf8_lossy(&out.stderr));
        }
    }

    /// `mission check` lists the autopilot each agent is pinned to (`autopilot:`).
    #[test]
    fn the_check_lists_each_agents_pinned_autopilot() {
        let check_out = |m: &str| {
            let out = swarmctl(&["mission", "check", repo().join("missions").join(m).to_str().unwrap()]);
            assert!(out.status.success(), "{m}: {}", String::from_utf8_lossy(&out.stderr));
            String::from_utf8_lossy(&out.stdout).into_owned()
        };
        let mixed = check_out("paper-3-agents-mixed.yaml");
        for want in ["agents[0]: agent sysid 1: autopilot: ardupilot", "agents[1]: agent sysid 2: autopilot: px4", "agents[2]: agent sysid 3: autopilot: ardupilot"] {
            assert!(mixed.contains(want), "`{want}` in: {mixed}");
        }
        let px4 = check_out("paper-3-agents-px4.yaml");
        assert_eq!(px4.matches("autopilot: px4").count(), 3, "{px4}");
        assert!(check_out("paper-3-agents.yaml").contains("autopilot: none pinned"));
        // One agent pinned, the others named unpinned.
        let text = GOOD.replace("{sysid: 2, link: sim, base: [0.1, 0.52], altitude_m: 25}", "{sysid: 2, link: sim, base: [0.1, 0.52], altitude_m: 25, autopilot: px4}");
        assert_ne!(text, GOOD, "the mission's agent 2 line changed");
        let path = scratch("check-autopilot").join("mission.yaml");
        std::fs::write(&path, &text).unwrap();
        let out = swarmctl(&["mission", "check", path.to_str().unwrap()]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains("agents[1]: agent sysid 2: autopilot: px4") && stdout.contains("agents[0]: agent sysid 1: autopilot: not pinned"), "{stdout}");
    }

    #[test]
    fn bad_yaml_is_refused_with_its_position() {
        let text = GOOD.replace("  size_m: [300.0, 300.0]", "  size_m: [300.0, 300.0\n  oops: {");
        let (code, err, path) = check("bad-yaml", &text);
        assert_eq!(code, Some(2));
        assert!(err.starts_with(&format!("{}:", path.display())), "{err}");
        let pos: Vec<&str> = err.splitn(4, ':').collect();
        assert!(pos[1].parse::<usize>().is_ok() && pos[2].parse::<usize>().is_ok(), "{err}");
    }

    #[test]
    fn an_unknown_field_is_refused_and_the_known_ones_are_listed() {
        let text = GOOD.replace("end_action: rtl", "end_action: rtl\nwind_speed: 3");
        let (code, err, path) = check("unknown-field", &text);
        assert_eq!(code, Some(2));
        assert_points_at(&err, &path, line_of(&text, "wind_speed"), "unknown field `wind_speed`");
        assert!(err.contains("expected one of"), "{err}");
    }

    #[test]
    fn a_value_out_of_range_is_refused_with_the_accepted_range() {
        let text = GOOD.replace("comm_range: 0.25 ", "comm_range: 7.0  ");
        let (code, err, path) = check("out-of-range", &text);
        assert_eq!(code, Some(2));
        assert_points_at(&err, &path, line_of(&text, "comm_range: 7.0"), "not in (0, 1.5]");

        let text = GOOD.replace("{sysid: 3, link: sim", "{sysid: 300, link: sim");
        let (_, err, path) = check("sysid-range", &text);
        assert_points_at(&err, &path, line_of(&text, "sysid: 300"), "1..=254");
    }

    #[test]
    fn a_duplicate_sysid_is_refused_naming_the_first_user() {
        let text = GOOD.replace("{sysid: 3, link: sim", "{sysid: 2, link: sim");
        let (code, err, path) = check("duplicate", &text);
        assert_eq!(code, Some(2));
        assert_points_at(&err, &path, line_of(&text, "base: [0.1, 0.62]"), "duplicate sysid 2: agents[1]");

        let text = GOOD.replace("{sysid: 102, link: sim}", "{sysid: 1, link: sim}");
        let (_, err, path) = check("duplicate-target", &text);
        assert_points_at(&err, &path, line_of(&text, "{sysid: 1, link: sim}"), "duplicate sysid 1");
    }

    #[test]
    fn a_base_outside_the_geofence_is_refused() {
        let text = GOOD.replace("  max: [1.0, 1.0]", "  max: [0.05, 1.0]");
        let (code, err, path) = check("geofence", &text);
        assert_eq!(code, Some(2));
        assert_points_at(&err, &path, line_of(&text, "base: [0.1, 0.42]"), "outside the geofence");
    }

    #[test]
    fn a_bad_link_is_refused_with_the_accepted_forms() {
        let text = GOOD.replace("{sysid: 2, link: sim", "{sysid: 2, link: \"udp:localhost\"");
        let (code, err, path) = check("bad-link", &text);
        assert_eq!(code, Some(2));
        assert_points_at(&err, &path, line_of(&text, "udp:localhost"), "udpin:HOST:PORT");
    }

    #[test]
    fn a_missing_file_is_refused() {
        let path = scratch("missing").join("nope.yaml");
        let out = swarmctl(&["mission", "check", path.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.starts_with(&format!("{}:1:1: cannot read", path.display())), "{err}");
    }

    #[test]
    fn one_bad_file_among_good_ones_fails_the_check() {
        let good = repo().join("missions/paper-3-agents.yaml");
        let (_, _, bad) = check("mixed", "map: 3\n");
        let out = swarmctl(&["mission", "check", good.to_str().unwrap(), bad.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stdout).contains("ok"));
    }
}

mod sim {
    use super::*;

    /// `sim --lockstep`: the SITL and the controller on one virtual clock, so a loaded
    /// machine changes nothing but the wall time (the real-time tests say so).
    fn sim_json(args: &[&str], name: &str) -> (Output, serde_json::Value, PathBuf) {
        let dir = scratch(name);
        let run = dir.join("run");
        let mut full = vec!["sim", "--lockstep", "--json", "--run-dir", run.to_str().unwrap()];
        full.extend_from_slice(args);
        let out = swarmctl(&full);
        let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
        (out, v, run)
    }

    fn phases(v: &serde_json::Value) -> Vec<(String, String)> {
        v["vehicles"].as_array().unwrap().iter().map(|x| (x["role"].as_str().unwrap().to_string(), x["final_phase"].as_str().unwrap().to_string())).collect()
    }

    #[test]
    fn the_default_mission_takes_off_bridges_the_targets_and_lands() {
        let (out, v, run) = sim_json(&[], "default");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(v["decisions"], 100);
        assert_eq!(v["end_reason"], "episode complete");
        for (role, phase) in phases(&v) {
            if role.starts_with("agent") {
                assert_eq!(phase, "landed", "{role}");
            }
        }
        for veh in v["vehicles"].as_array().unwrap().iter().filter(|x| x["role"].as_str().unwrap().starts_with("agent")) {
            let hist: Vec<&str> = veh["history"].as_array().unwrap().iter().map(|h| h[1].as_str().unwrap()).collect();
            assert!(hist.contains(&"taking_off") && hist.contains(&"relaying"), "{hist:?}");
            assert_eq!(veh["end_action_acked"], true);
        }
        let cov = v["coverage_pct"].as_f64().unwrap();
        assert!(cov > 60.0, "the swarm bridged the targets only {cov}% of the decisions");
        for f in ["traffic.tlog", "decisions.jsonl", "report.json", "trajectory.svg"] {
            assert!(run.join(f).metadata().map(|m| m.len() > 0).unwrap_or(false), "{f} missing");
        }
        let decisions = std::fs::read_to_string(run.join("decisions.jsonl")).unwrap();
        assert_eq!(decisions.lines().count(), 100);
        // `eval --mission-scenario` evaluates the scenario this run flew: the report's figure.
        let mission = repo().join("missions/paper-3-agents.yaml");
        let policy = v["policy"].as_str().unwrap();
        let out = swarmctl(&["eval", "--mission", mission.to_str().unwrap(), "--mission-scenario", "--policy", policy, "--json"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(e["episodes"], 1);
        assert_eq!(e["results"][0]["coverage_pct"]["mean"], v["eval_coverage_pct_same_seed"], "{e}");
    }

    #[test]
    fn a_mission_over_two_networks_flies_with_one_link_each_and_the_same_sysids_in_both() {
        let text = include_str!("../missions/paper-3-agents.yaml")
            .replace("episode_steps: 100", "episode_steps: 8")
            .replace("{sysid: 2, link: sim,", "{sysid: 1, network: 1, link: sim,")
            .replace("{sysid: 3, link: sim,", "{sysid: 2, network: 1, link: sim,")
            .replace("{sysid: 102, link: sim}", "{sysid: 101, network: 1, link: sim}");
        let dir = scratch("two-networks");
        let mission = dir.join("mission.yaml");
        std::fs::write(&mission, text).unwrap();
        let (out, v, run) = sim_json(&["--mission", mission.to_str().unwrap()], "two-networks-run");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(v["decisions"], 8);
        let ids: Vec<(u64, u64, String)> = v["vehicles"].as_array().unwrap().iter().map(|x| (x["network"].as_u64().unwrap(), x["sysid"].as_u64().unwrap(), x["final_phase"].as_str().unwrap().to_string())).collect();
        let want = [(0, 1), (1, 1), (1, 2), (0, 101), (1, 101)];
        assert_eq!(ids.iter().map(|(n, s, _)| (*n, *s)).collect::<Vec<_>>(), want);
        assert!(ids.iter().take(3).all(|(_, _, p)| p == "landed"), "{ids:?}");
        // One controller socket per network, at consecutive ports (the SITL's base + network).
        let links: Vec<String> = v["links"].as_array().unwrap().iter().map(|l| l["name"].as_str().unwrap().to_string()).collect();
        let ports: Vec<u32> = links.iter().map(|n| n.rsplit(':').next().unwrap().parse().unwrap()).collect();
        assert_eq!((links.len(), ports[1]), (2, ports[0] + 1), "{links:?}");
        // Each network has its own tlog; every decision line names agents by (network, sysid).
        for f in ["traffic.tlog", "traffic-net1.tlog"] {
            assert!(run.join(f).metadata().map(|m| m.len() > 0).unwrap_or(false), "{f} missing");
        }
        let first = std::fs::read_to_string(run.join("decisions.jsonl")).unwrap();
        let line: serde_json::Value = serde_json::from_str(first.lines().next().unwrap()).unwrap();
        let agents: Vec<(u64, u64)> = line["agents"].as_array().unwrap().iter().map(|a| (a["network"].as_u64().unwrap(), a["sysid"].as_u64().unwrap())).collect();
        assert_eq!(agents, [(0, 1), (1, 1), (1, 2)]);
        // The report's latency figures.
        assert_eq!(v["deadline_missed"], 0);
        assert_eq!(v["decision_latency_ms"]["samples"], 8);
        assert!(v["decision_latency_ms"]["p99"].as_f64().unwrap() <= v["decision_latency_ms"]["max"].as_f64().unwrap());
        assert!(v["event_loop_lag_ms"]["samples"].as_u64().unwrap() > 100, "{}", v["event_loop_lag_ms"]);
    }

    #[test]
    fn a_mission_of_three_targets_is_flown_with_the_tree_heuristic_and_every_agent_lands() {
        let text = include_str!("../missions/three-targets-6-agents.yaml").replace("episode_steps: 100", "episode_steps: 25");
        let dir = scratch("three-targets");
        let mission = dir.join("mission.yaml");
        std::fs::write(&mission, text).unwrap();
        let (out, v, run) = sim_json(&["--mission", mission.to_str().unwrap(), "--policy", "heuristic-tree"], "three-targets-run");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!((v["end_reason"].as_str(), v["decisions"].as_u64(), v["targets"].as_u64()), (Some("episode complete"), Some(25), Some(3)));
        assert_eq!(v["policy"], "heuristic-tree");
        assert_eq!(v["fallbacks"], 0, "heuristic-tree decided for every agent: {}", v["fallbacks_by_reason"]);
        let phases = phases(&v);
        assert_eq!(phases.iter().filter(|(r, _)| r.starts_with("target")).count(), 3);
        for (role, phase) in phases.iter().filter(|(r, _)| r.starts_with("agent")) {
            assert_eq!(phase, "landed", "{role}");
        }
        // The relays join all three targets for part of the episode; the pairs' share is never
        // below the all-joined coverage.
        let (cov, pairs) = (v["coverage_pct"].as_f64().unwrap(), v["target_pairs_connected_pct"].as_f64().unwrap());
        assert!(v["linked_decisions"].as_u64().unwrap() > 0, "the three targets were never joined: {v}");
        assert!(pairs >= cov && pairs <= 100.0, "pairs {pairs}% against coverage {cov}%");
        assert!(v["waypoints_held_back"].is_u64());
        // Every decision line holds the three targets and its pairs' share.
        let lines = std::fs::read_to_string(run.join("decisions.jsonl")).unwrap();
        let mut held = 0;
        for l in lines.lines() {
            let d: serde_json::Value = serde_json::from_str(l).unwrap();
            assert_eq!(d["targets"].as_array().map(Vec::len), Some(3), "{l}");
            let share = d["pairs_connected"].as_f64().unwrap();
            assert!(if d["linked"] == true { share == 1.0 } else { share < 1.0 }, "{l}");
            held += d["held_back"].as_u64().unwrap_or(0);
        }
        assert_eq!(Some(held), v["waypoints_held_back"].as_u64());
        // The figure draws the three targets, and a replay reads the record again.
        let svg = std::fs::read_to_string(run.join("trajectory.svg")).unwrap();
        assert!(svg.contains(">T3<"), "T3 not drawn");
        let again = swarmctl(&["replay", run.to_str().unwrap(), "--svg"]);
        assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    }

    #[test]
    fn a_two_target_policy_is_refused_for_a_mission_of_three_targets() {
        let mission = repo().join("missions/three-targets-6-agents.yaml");
        let out = swarmctl(&["sim", "--mission", mission.to_str().unwrap(), "--policy", "heuristic", "--quiet"]);
        assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("two targets only") && err.contains("heuristic-tree"), "{err}");
    }

    #[test]
    fn injected_faults_are_survived_and_reported() {
        let faults = repo().join("missions/faults/lossy-with-outages.yaml");
        let (out, v, _run) = sim_json(&["--faults", faults.to_str().unwrap(), "--seed", "3"], "faults");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(v["end_reason"], "episode complete");
        assert_eq!(v["target_seed"], 3);
        let vehicles = v["vehicles"].as_array().unwrap();
        let agent2 = vehicles.iter().find(|x| x["sysid"] == 2).unwrap();
        let events = agent2["events"].as_array().unwrap().iter().map(|e| e.as_str().unwrap()).collect::<Vec<_>>().join("; ");
        assert!(events.contains("lost"), "agent 2 events: {events}");
        // Cut for 30 s with FS_GCS_ENABLE=1, it went home: from then on it is no relay, and the
        // coverage counts only the decisions at which the relays really flew.
        let left = agent2["left_swarm"].as_str().unwrap_or("");
        assert!(left.contains("failsafe") && left.contains("after a link outage"), "agent 2 left_swarm: {left}");
        let relaying = agent2["relaying_decisions"].as_u64().unwrap();
        assert!(relaying < 40, "agent 2 counted as a relay at {relaying} of 100 decisions after its failsafe");
        let lines = std::fs::read_to_string(_run.join("decisions.jsonl")).unwrap();
        let after_cut = lines.lines().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()).filter(|d| d["t"].as_f64().unwrap() > 140.0 && d["skipped"].is_null());
        for d in after_cut {
            let a2 = d["agents"].as_array().unwrap().iter().find(|a| a["sysid"] == 2).unwrap().clone();
            assert_eq!(a2["active"], false, "agent 2 in the graph at t={}", d["t"]);
        }
        let t2 = vehicles.iter().find(|x| x["sysid"] == 102).unwrap();
        assert!(!t2["events"].as_array().unwrap().is_empty(), "the target's outage is reported");
        for veh in vehicles.iter().filter(|x| x["role"].as_str().unwrap().starts_with("agent")) {
            assert_eq!(veh["final_phase"], "landed", "{}", veh["sysid"]);
        }
        let retries: u64 = vehicles.iter().map(|x| x["retries"].as_u64().unwrap()).sum();
        let _ = retries; // with 10 % loss some commands are usually retried; not asserted (seeded loss may spare them)
    }

    /// `sim --lockstep` into `run`: the report and the process.
    fn lockstep_into(run: &Path, args: &[&str]) -> (Output, serde_json::Value) {
        let mut full = vec!["sim", "--lockstep", "--json", "--run-dir", run.to_str().unwrap()];
        full.extend_from_slice(args);
        let out = swarmctl(&full);
        let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
        (out, v)
    }

    /// The report less the fields that measure the wall clock (README, "Lockstep"), the run
    /// directory's own name and the links' names (their OS-chosen ports).
    fn without_wall_clock(mut v: serde_json::Value) -> serde_json::Value {
        for k in ["decision_latency_ms", "event_loop_busy_ms", "run_dir"] {
            v.as_object_mut().unwrap().remove(k);
        }
        for l in v["links"].as_array_mut().unwrap() {
            l.as_object_mut().unwrap().remove("name");
        }
        v
    }

    #[test]
    fn a_lockstep_flight_with_faults_replays_byte_for_byte() {
        let faults = repo().join("missions/faults/lossy-with-outages.yaml");
        let dir = scratch("lockstep-replay");
        let mut reports = Vec::new();
        for k in ["a", "b"] {
            let (out, v) = lockstep_into(&dir.join(k), &["--faults", faults.to_str().unwrap(), "--seed", "3"]);
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            assert_eq!(v["end_reason"], "episode complete");
            assert_eq!(v["lockstep"]["datagrams_lost_to_controller"], 0, "{}", v["lockstep"]);
            assert_eq!(v["lockstep"]["datagrams_lost_to_sitl"], 0, "{}", v["lockstep"]);
            reports.push(v);
        }
        for f in ["decisions.jsonl", "traffic.tlog"] {
            let (a, b) = (std::fs::read(dir.join("a").join(f)).unwrap(), std::fs::read(dir.join("b").join(f)).unwrap());
            assert!(!a.is_empty());
            assert!(a == b, "{f} differs between two lockstep runs of one flight ({} and {} bytes)", a.len(), b.len());
        }
        let [a, b] = [reports[0].clone(), reports[1].clone()].map(without_wall_clock);
        assert_eq!(a, b);
        // The tlog's clock is the flight's virtual one, from a fixed origin.
        assert_eq!(reports[0]["started_unix_us"], 946_684_800_000_000u64);
        assert_eq!(reports[0]["time_scale"], 1.0);
        // The fault file's outage still sends agent 2 home, as in real time.
        let a2 = agent(&reports[0], 2);
        assert!(a2["left_swarm"].as_str().unwrap_or("").contains("failsafe"), "{a2}");
    }

    /// Every agent of `v` with its final phase and the autopilot its HEARTBEAT named.
    fn agents_with_autopilots(v: &serde_json::Value) -> Vec<(String, String, String)> {
        v["vehicles"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|x| x["role"].as_str().unwrap().starts_with("agent"))
            .map(|x| (x["role"].as_str().unwrap().to_string(), x["final_phase"].as_str().unwrap().to_string(), x["autopilot"].as_str().unwrap_or("-").to_string()))
            .collect()
    }

    #[test]
    fn px4_and_mixed_swarms_fly_whole_episodes_within_2_points_of_ardupilots_coverage() {
        let dir = scratch("px4");
        let mut coverage = Vec::new();
        for (name, autopilots) in [("paper-3-agents", ["ardupilot"; 3]), ("paper-3-agents-px4", ["px4"; 3]), ("paper-3-agents-mixed", ["ardupilot", "px4", "ardupilot"])] {
            let mission = repo().join(format!("missions/{name}.yaml"));
            let (out, v) = lockstep_into(&dir.join(name), &["--mission", mission.to_str().unwrap(), "--seed", "0"]);
            assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
            assert_eq!(v["end_reason"], "episode complete", "{name}");
            assert_eq!(v["decisions"], 100, "{name}");
            let agents = agents_with_autopilots(&v);
            for ((role, phase, ap), want) in agents.iter().zip(autopilots) {
                assert_eq!((phase.as_str(), ap.as_str()), ("landed", want), "{name} {role}");
            }
            for veh in v["vehicles"].as_array().unwrap().iter().filter(|x| x["autopilot"] == "px4" && x["role"].as_str().unwrap().starts_with("agent")) {
                let hist: Vec<&str> = veh["history"].as_array().unwrap().iter().map(|h| h[1].as_str().unwrap()).collect();
                assert!(hist.contains(&"relaying") && veh["left_swarm"].is_null(), "{name}: {hist:?} {}", veh["left_swarm"]);
                // PX4's own texts: its estimator's warm-up refusals, then the arming it took.
                let texts: Vec<&str> = veh["statustexts"].as_array().unwrap().iter().map(|t| t["text"].as_str().unwrap()).collect();
                assert!(texts.iter().any(|t| t.starts_with("Preflight Fail:")) && texts.contains(&"Armed by external command"), "{texts:?}");
                assert_eq!(veh["end_action_acked"], true);
            }
            coverage.push(v["coverage_pct"].as_f64().unwrap());
        }
        let ardupilot = coverage[0];
        assert!(ardupilot > 60.0, "{coverage:?}");
        for c in &coverage[1..] {
            assert!((c - ardupilot).abs() <= 2.0, "coverage {coverage:?}: PX4 and mixed must be within 2 points of ArduPilot's");
        }
    }

    /// Issue 26's setup: three PX4 vehicles, system ids 1-3, on one `udpin` link (the SITL's
    /// network 0 socket), cold-started. PX4 streams SYS_STATUS, GPS_RAW_INT,
    /// EXTENDED_SYS_STATE and ESTIMATOR_STATUS from boot but no GLOBAL_POSITION_INT until its
    /// estimator has a global position (40 s here, about 35 s on a PX4 v1.15 SIH): that is
    /// not lost telemetry, and the streams are asked for once, with SET_MESSAGE_INTERVAL.
    #[test]
    #[allow(deprecated)] // REQUEST_DATA_STREAM, counted to be absent
    fn px4s_estimator_warm_up_on_one_link_is_not_read_as_lost_telemetry() {
        use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage};
        use mavlink::Message as _;
        let dir = scratch("px4-one-link");
        let mission = repo().join("missions/paper-3-agents-px4.yaml");
        let (out, v) = lockstep_into(&dir.join("run"), &["--mission", mission.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(v["links"].as_array().unwrap().len(), 1, "one udpin link: {}", v["links"]);
        for sysid in 1..=3u8 {
            let veh = agent(&v, sysid as u64);
            assert_eq!((veh["autopilot"].as_str(), veh["final_phase"].as_str()), (Some("px4"), Some("landed")), "{veh}");
            let events = veh["events"].to_string();
            assert!(!events.contains("no telemetry") && !events.contains("asked for again"), "agent {sysid}: {events}");
        }
        let tlog = swarmctl::tlog::path_for_network(&dir.join("run/traffic.tlog"), 0);
        let bytes = std::fs::read(&tlog).unwrap();
        let frames = swarmctl::tlog::read(&bytes, &tlog).unwrap();
        for sysid in 1..=3u32 {
            let from = |pick: fn(&MavMessage) -> bool| frames.iter().filter(move |(_, f)| f.header.system_id == sysid && pick(&f.message)).map(|(at, _)| *at);
            let first_hb = from(|m| matches!(m, MavMessage::HEARTBEAT(_))).next().unwrap();
            let first_pos = from(|m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_))).next().unwrap();
            assert!(first_pos - first_hb > 30_000_000, "sysid {sysid}: the warm-up sent no position for {} s", (first_pos - first_hb) as f64 * 1e-6);
            let status_before = from(|m| matches!(m, MavMessage::SYS_STATUS(_) | MavMessage::ESTIMATOR_STATUS(_))).filter(|&at| at < first_pos).count();
            assert!(status_before > 30, "sysid {sysid}: its other streams went on ({status_before} before the first position)");
            let to = |pick: &dyn Fn(&MavMessage) -> bool| frames.iter().filter(|(_, f)| f.header.system_id != sysid && f.message.target_system_id() == Some(sysid as u8) && pick(&f.message)).count();
            assert_eq!(to(&|m| matches!(m, MavMessage::REQUEST_DATA_STREAM(_))), 0, "PX4 ignores REQUEST_DATA_STREAM: none sent");
            let position_interval = to(&|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && c.param1 == 33.0));
            assert_eq!(position_interval, 1, "sysid {sysid}: GLOBAL_POSITION_INT's rate asked for once");
        }
    }

    /// A rebooted PX4 comes back in POSCTL and sends no position until its estimator has one
    /// again (40 s): its boot clock in ESTIMATOR_STATUS says it rebooted, not a pilot's switch.
    #[test]
    fn a_px4_reboot_is_read_from_its_estimators_clock_not_as_a_pilots_switch() {
        let dir = scratch("px4-reboot");
        let faults = dir.join("faults.yaml");
        std::fs::write(&faults, r#"{"faults": {"reboots": [{"vehicle": 2, "at_s": 100}]}}"#).unwrap();
        let mission = repo().join("missions/paper-3-agents-px4.yaml");
        let (out, v) = lockstep_into(&dir.join("run"), &["--mission", mission.to_str().unwrap(), "--faults", faults.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let a2 = agent(&v, 2);
        let left = a2["left_swarm"].as_str().unwrap();
        assert!(left.contains("rebooted") && !left.contains("override"), "{left}; {}", a2["events"]);
        assert!(!a2["events"].to_string().contains("asked for again"), "{}", a2["events"]);
        for s in [1, 2, 3] {
            assert_eq!(agent(&v, s)["final_phase"], "landed", "{}", agent(&v, s));
        }
    }

    #[test]
    fn px4s_offboard_loss_is_a_failsafe_and_a_pilots_switch_is_not() {
        let dir = scratch("px4-offboard-loss");
        let mission = repo().join("missions/paper-3-agents-px4.yaml");
        let faults = repo().join("missions/faults/px4-offboard-loss.yaml");
        let (out, v) = lockstep_into(&dir.join("run"), &["--mission", mission.to_str().unwrap(), "--faults", faults.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        // Agent 1: the pilot's AUTO.LOITER, with the link up, is not fought.
        let a1 = agent(&v, 1);
        assert_eq!(a1["final_phase"], "pilot_control", "{a1}");
        assert!(a1["left_swarm"].as_str().unwrap().contains("left OFFBOARD for AUTO.LOITER with the link up: a pilot's override"), "{}", a1["left_swarm"]);
        // Agent 2: its link stalled 2 s, under the controller's lost timeout; its setpoints
        // stopped for COM_OF_LOSS_T and PX4 left OFFBOARD for AUTO.RTL: a failsafe, which
        // brings it home.
        let a2 = agent(&v, 2);
        let left = a2["left_swarm"].as_str().unwrap();
        assert!(left.contains("failsafe: now in AUTO.RTL") && !left.contains("pilot"), "{left}");
        let hist: Vec<&str> = a2["history"].as_array().unwrap().iter().map(|h| h[1].as_str().unwrap()).collect();
        assert!(!hist.contains(&"lost") && hist.contains(&"failsafe"), "{hist:?}");
        assert_eq!(a2["final_phase"], "landed");
        assert_eq!(agent(&v, 3)["final_phase"], "landed");
    }

    #[test]
    fn px4s_data_link_loss_returns_home_and_is_recorded_as_a_failsafe() {
        let dir = scratch("px4-link-loss");
        let mission = repo().join("missions/paper-3-agents-px4.yaml");
        let faults = repo().join("missions/faults/px4-link-loss.yaml");
        let (out, v) = lockstep_into(&dir.join("run"), &["--mission", mission.to_str().unwrap(), "--faults", faults.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        // `sim` turns PX4's GCS failsafe on, as ArduPilot's: every agent reported it.
        for sysid in 1..=3 {
            let a = agent(&v, sysid);
            assert_eq!(a["gcs_params"]["NAV_DLL_ACT"], 2.0, "agent {sysid}: {}", a["gcs_params"]);
            assert_eq!(a["gcs_params"]["COM_DL_LOSS_T"], 10.0);
        }
        // Agent 2: cut 30 s in OFFBOARD, heard again in AUTO.RTL: a failsafe during the
        // outage, and it comes home.
        let a2 = agent(&v, 2);
        let left = a2["left_swarm"].as_str().unwrap();
        assert!(left.contains("failsafe: now in AUTO.RTL after a link outage"), "{left}");
        let hist: Vec<&str> = a2["history"].as_array().unwrap().iter().map(|h| h[1].as_str().unwrap()).collect();
        assert!(hist.ends_with(&["lost", "failsafe", "landed"]), "{hist:?}");
        // Agent 1: the pilot's AUTO.LOITER is not fought; the cut then leaves it without its
        // GCS for COM_DL_LOSS_T and NAV_DLL_ACT brings it down at home; a vehicle on the
        // ground is landed, whoever brought it down (it was reported `pilot_control`).
        let a1 = agent(&v, 1);
        assert!(a1["left_swarm"].as_str().unwrap().contains("a pilot's override, not fought"), "{}", a1["left_swarm"]);
        let texts: Vec<&str> = a1["statustexts"].as_array().unwrap().iter().map(|t| t["text"].as_str().unwrap()).collect();
        assert!(texts.contains(&"Data link regained") && texts.contains(&"Disarmed by landing"), "{texts:?}");
        assert_eq!(a1["final_phase"], "landed", "{a1}");
        assert_eq!(agent(&v, 3)["final_phase"], "landed");
        assert_eq!(v["unconfirmed_landings"].as_array().map(|a| a.len()), Some(0), "{}", v["unconfirmed_landings"]);
    }

    #[test]
    fn a_run_that_ends_in_preflight_exits_1_and_lands_nobody() {
        // 20 s: inside the estimator's warm-up (40 s), so no agent ever arms.
        for mission in ["paper-3-agents", "paper-3-agents-px4"] {
            let dir = scratch(&format!("nothing-flew-{mission}"));
            let path = repo().join(format!("missions/{mission}.yaml"));
            let (out, v) = lockstep_into(&dir.join("run"), &["--mission", path.to_str().unwrap(), "--max-duration", "20"]);
            assert_eq!(out.status.code(), Some(1), "{mission}: {}", String::from_utf8_lossy(&out.stderr));
            assert_eq!(v["end_reason"], "max duration reached");
            assert_eq!(v["decisions"], 0);
            assert!(v["failure"].as_str().unwrap().contains("nothing flew"), "{}", v["failure"]);
            assert!(String::from_utf8_lossy(&out.stderr).contains("nothing flew"));
            for (role, phase, _) in agents_with_autopilots(&v) {
                assert_eq!(phase, "never_took_off", "{mission} {role}: a vehicle that never took off is not landed");
            }
        }
    }

    #[test]
    fn lockstep_refuses_a_mission_with_a_real_autopilot() {
        let text = include_str!("../missions/paper-3-agents.yaml").replace("{sysid: 2, link: sim,", "{sysid: 2, link: 'udpin:127.0.0.1:14999',");
        let dir = scratch("lockstep-real");
        let mission = dir.join("mission.yaml");
        std::fs::write(&mission, text).unwrap();
        let (out, _) = lockstep_into(&dir.join("run"), &["--mission", mission.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("cannot be stepped") && err.contains("udpin:127.0.0.1:14999"), "{err}");
        assert!(!dir.join("run").exists(), "nothing may be started for a refused run");
    }

    #[test]
    fn episodes_fly_the_eval_scenarios_and_give_the_same_figures_at_any_job_count() {
        let text = include_str!("../missions/paper-3-agents.yaml").replace("episode_steps: 100", "episode_steps: 12");
        let dir = scratch("episodes");
        let mission = dir.join("mission.yaml");
        std::fs::write(&mission, text).unwrap();
        let mut runs = Vec::new();
        for jobs in ["1", "2"] {
            let run = dir.join(format!("jobs-{jobs}"));
            let out = swarmctl(&["sim", "--episodes", "3", "--seed", "40", "--jobs", jobs, "--json", "--mission", mission.to_str().unwrap(), "--policy", "heuristic", "--policy", "random", "--run-dir", run.to_str().unwrap()]);
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            runs.push(v);
        }
        let figures = |v: &serde_json::Value| -> Vec<(String, u64, f64, f64, f64)> {
            v["results"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|r| {
                    r["episodes"].as_array().unwrap().iter().map(move |e| (r["policy"].as_str().unwrap().to_string(), e["seed"].as_u64().unwrap(), e["flown"].as_f64().unwrap(), e["truth"].as_f64().unwrap(), e["model"].as_f64().unwrap()))
                })
                .collect()
        };
        let (a, b) = (figures(&runs[0]), figures(&runs[1]));
        assert_eq!(a, b);
        assert_eq!(a.iter().map(|f| (f.0.as_str(), f.1)).collect::<Vec<_>>(), [("heuristic", 40), ("heuristic", 41), ("heuristic", 42), ("random", 40), ("random", 41), ("random", 42)]);
        // The task model's figure is `eval --mission-scenario`'s for a mission of that seed.
        let seeded = std::fs::read_to_string(&mission).unwrap().replace("seed: 0", "seed: 41");
        std::fs::write(dir.join("seed41.yaml"), seeded).unwrap();
        let out = swarmctl(&["eval", "--mission", dir.join("seed41.yaml").to_str().unwrap(), "--mission-scenario", "--policy", "heuristic", "--json"]);
        let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(e["results"][0]["coverage_pct"]["mean"].as_f64().unwrap(), a[1].4);
        // Every episode flew to its end and landed.
        for r in runs[0]["results"].as_array().unwrap() {
            assert_eq!(r["failed"], 0, "{r}");
            for ep in r["episodes"].as_array().unwrap() {
                assert_eq!(ep["decisions"], 12);
                assert_eq!(ep["landed"], 3, "{ep}");
            }
        }
    }

    /// Flies the default mission under `faults` (a `faults:` section as JSON); the report.
    fn sim_with_faults(faults: &str, name: &str) -> (Output, serde_json::Value) {
        let dir = scratch(&format!("{name}-faults"));
        let f = dir.join("faults.yaml");
        std::fs::write(&f, faults).unwrap();
        let (out, v, _) = sim_json(&["--faults", f.to_str().unwrap()], name);
        (out, v)
    }

    fn agent(v: &serde_json::Value, sysid: u64) -> serde_json::Value {
        v["vehicles"].as_array().unwrap().iter().find(|x| x["sysid"] == sysid).unwrap().clone()
    }

    #[test]
    fn a_pilots_mode_switch_in_the_sitl_is_honoured_and_the_agent_leaves_the_coverage() {
        let (out, v) = sim_with_faults(r#"{"faults": {"mode_changes": [{"vehicle": 2, "at_s": 100, "mode": "RTL"}]}}"#, "pilot");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let a2 = agent(&v, 2);
        assert!(a2["left_swarm"].as_str().unwrap_or("").contains("pilot"), "{a2}");
        // Sent home by its pilot: not commanded, but awaited and confirmed on the ground.
        assert_eq!(a2["final_phase"], "landed");
        assert!(a2["relaying_decisions"].as_u64().unwrap() < 30, "{}", a2["relaying_decisions"]);
        // Not commanded after the pilot took it: its last command is older than the switch.
        let cmds_after: Vec<_> = a2["history"].as_array().unwrap().iter().filter(|h| h[1] == "ending").collect();
        assert!(cmds_after.is_empty(), "the end action was sent to the pilot's vehicle: {a2}");
        for s in [1, 3] {
            assert_eq!(agent(&v, s)["final_phase"], "landed");
        }
    }

    #[test]
    fn an_autopilot_reboot_in_flight_takes_the_agent_out_of_the_swarm_and_the_run_ends_on_the_ground() {
        let (out, v) = sim_with_faults(r#"{"faults": {"reboots": [{"vehicle": 3, "at_s": 100}]}}"#, "reboot");
        let a3 = agent(&v, 3);
        let events = a3["events"].as_array().unwrap().iter().map(|e| e.as_str().unwrap().to_string()).collect::<Vec<_>>().join("; ");
        assert!(a3["left_swarm"].is_string(), "{events}");
        assert!(a3["relaying_decisions"].as_u64().unwrap() < 30, "{events}");
        assert_eq!(v["end_reason"], "episode complete");
        // Every agent ends confirmed on the ground, so the run succeeds.
        for s in [1, 2, 3] {
            assert_eq!(agent(&v, s)["final_phase"], "landed", "{}", agent(&v, s));
        }
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }

    /// `--forward` as MAVProxy's `--out`: a ground station on a UDP port of its own hears
    /// every vehicle, and its mode change reaches the vehicle and is honoured as a pilot's.
    #[test]
    #[allow(deprecated)]
    fn a_forwarded_ground_station_sees_the_swarm_and_its_mode_change_is_a_pilots() {
        use mavlink::dialects::ardupilotmega::*;
        use swarmctl::mav::{command_long, Decoder, Encoder};
        let gcs = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        gcs.set_read_timeout(Some(std::time::Duration::from_millis(200))).unwrap();
        let port = gcs.local_addr().unwrap().port();
        let run = scratch("forward").join("run");
        let child = common::swarmctl_command()
            .args(["sim", "--speedup", "15", "--json", "--quiet", "--run-dir", run.to_str().unwrap(), "--forward", &format!("udp:127.0.0.1:{port}")])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut dec = Decoder::new(None);
        let mut enc = Encoder::new(250, 190, None);
        let mut buf = [0u8; 2048];
        let mut heard = std::collections::BTreeSet::new();
        let mut sent = false;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
        while std::time::Instant::now() < deadline && !sent {
            let Ok((n, from)) = gcs.recv_from(&mut buf) else { continue };
            let mut frames = Vec::new();
            dec.push(&buf[..n], false, &mut frames);
            for f in frames {
                let MavMessage::HEARTBEAT(hb) = &f.message else { continue };
                heard.insert(f.header.system_id);
                let relaying = hb.custom_mode == 4 && hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if f.header.system_id == 2 && relaying && !sent {
                    // As an operator's GCS would: LOITER for vehicle 2, through swarmctl.
                    let cmd = command_long(2, MavCmd::MAV_CMD_DO_SET_MODE, 0, [1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
                    for _ in 0..3 {
                        gcs.send_to(&enc.encode(&cmd), from).unwrap();
                    }
                    sent = true;
                }
            }
        }
        assert!(sent, "vehicle 2 never seen relaying through the forward link (heard {heard:?})");
        let out = child.wait_with_output().unwrap();
        assert!(heard.is_superset(&[1, 2, 3, 101, 102].into_iter().collect()), "the forwarded GCS heard only {heard:?}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("report");
        let a2 = v["vehicles"].as_array().unwrap().iter().find(|x| x["sysid"] == 2).unwrap();
        assert_eq!(a2["final_phase"], "pilot_control", "{a2}");
        assert!(a2["left_swarm"].as_str().unwrap().contains("LOITER"), "{a2}");
    }

    #[test]
    fn under_30_percent_loss_the_gcs_heartbeat_speeds_up_and_no_agent_is_sent_home() {
        // At 1 Hz, five GCS heartbeats in a row are lost about once in 500 s per copter at
        // this loss, and FS_GCS_ENABLE=1 sends it home (the fault matrix saw every agent go).
        let dir = scratch("loss30-faults");
        std::fs::create_dir_all(&dir).unwrap();
        let faults = dir.join("faults.yaml");
        std::fs::write(&faults, "faults:\n  links:\n    - {vehicles: all, loss_pct: 30}\n").unwrap();
        let (out, v, _) = sim_json(&["--faults", faults.to_str().unwrap()], "loss30");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(v["end_reason"], "episode complete");
        let hz = v["fastest_heartbeat_hz"].as_f64().unwrap();
        assert!(hz > 1.5, "the heartbeat stayed at {hz} Hz");
        for veh in v["vehicles"].as_array().unwrap().iter().filter(|x| x["role"].as_str().unwrap().starts_with("agent")) {
            assert!(veh["left_swarm"].is_null(), "{}: {}", veh["role"], veh["left_swarm"]);
            let loss = veh["downlink_loss_pct"].as_f64().unwrap();
            assert!((15.0..50.0).contains(&loss), "{}: downlink loss estimated at {loss} %", veh["role"]);
        }
    }

    /// (system id, signed?, message id) of every frame in a `.tlog` (8-byte timestamp, then
    /// the frame).
    fn tlog_frames(bytes: &[u8]) -> Vec<(u8, bool, u32)> {
        let mut out = Vec::new();
        let mut at = 0;
        while at + 8 < bytes.len() {
            let f = &bytes[at + 8..];
            let (len, sysid, signed, msgid) = match f[0] {
                0xFD if f.len() >= 10 => (10 + f[1] as usize + 2 + if f[2] & 1 != 0 { 13 } else { 0 }, f[5], f[2] & 1 != 0, u32::from_le_bytes([f[7], f[8], f[9], 0])),
                0xFE if f.len() >= 6 => (6 + f[1] as usize + 2, f[3], false, f[5] as u32),
                other => panic!("not a frame at tlog offset {at}: {other:#x}"),
            };
            out.push((sysid, signed, msgid));
            at += 8 + len;
        }
        out
    }

    #[test]
    fn vehicles_stop_the_streams_the_controller_does_not_read_and_keep_the_ones_it_does() {
        // 50 s: the preflight (ArduCopter's 40 s EKF delay) and the launch.
        let (out, _, run) = sim_json(&["--max-duration", "50"], "streams");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let frames = tlog_frames(&std::fs::read(run.join("traffic.tlog")).unwrap());
        // The second half of the run: long after every vehicle was asked for its streams.
        let late = &frames[frames.len() / 2..];
        let from_vehicles = |id: u32| late.iter().filter(|(sysid, _, m)| *sysid != 255 && *m == id).count();
        for (id, name) in [(30, "ATTITUDE"), (32, "LOCAL_POSITION_NED"), (74, "VFR_HUD")] {
            assert_eq!(from_vehicles(id), 0, "{name} still streamed");
        }
        for (id, name) in [(33, "GLOBAL_POSITION_INT"), (24, "GPS_RAW_INT"), (245, "EXTENDED_SYS_STATE"), (193, "EKF_STATUS_REPORT"), (0, "HEARTBEAT")] {
            assert!(from_vehicles(id) > 0, "no {name}");
        }
    }

    #[test]
    fn with_a_signing_key_the_sitl_and_the_controller_sign_everything_and_refuse_nothing() {
        let dir = scratch("signed-key");
        std::fs::create_dir_all(&dir).unwrap();
        let key = dir.join("swarm.key");
        std::fs::write(&key, "5a".repeat(32)).unwrap();
        let (out, v, run) = sim_json(&["--signing-key", key.to_str().unwrap(), "--max-duration", "60"], "signed");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(v["decisions"].as_u64().unwrap() > 0, "nothing flew");
        assert_eq!(v["rejected_signing"], 0, "{}", v["rejected_signing_by_reason"]);
        for (role, phase) in phases(&v) {
            if role.starts_with("agent") {
                assert_eq!(phase, "landed", "{role}");
            }
        }
        let frames = tlog_frames(&std::fs::read(run.join("traffic.tlog")).unwrap());
        assert!(frames.len() > 100, "{} frames logged", frames.len());
        let unsigned: Vec<_> = frames.iter().filter(|(_, signed, _)| !signed).collect();
        assert!(unsigned.is_empty(), "{} of {} frames unsigned, e.g. from sysid {}", unsigned.len(), frames.len(), unsigned[0].0);
    }

    #[test]
    fn a_missing_policy_stops_the_run_before_anything_flies() {
        let (out, _, run) = sim_json(&["--policy", "/nonexistent/bundle"], "no-policy");
        assert_eq!(out.status.code(), Some(3));
        assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/bundle"));
        assert!(!run.exists(), "no run directory: nothing was flown");
    }
}

mod learned {
    use super::*;

    #[test]
    fn the_shipped_learned_policy_flies_the_default_mission_over_mavlink() {
        let dgn = repo().join("policies/dgn");
        let run = scratch("dgn-sim").join("run");
        let out = swarmctl(&["sim", "--lockstep", "--json", "--policy", dgn.to_str().unwrap(), "--fallback", "heuristic", "--run-dir", run.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["policy"], "dgn");
        assert_eq!(v["decisions"], 100);
        assert!(v["coverage_pct"].as_f64().unwrap() > 50.0, "{}", v["coverage_pct"]);
        assert!(v["vehicles"].as_array().unwrap().iter().filter(|x| x["role"].as_str().unwrap().starts_with("agent")).all(|x| x["final_phase"] == "landed"));
    }

    #[test]
    fn eval_compares_the_shipped_bundle_with_the_heuristic() {
        let dgn = repo().join("policies/dgn");
        let out = swarmctl(&["eval", "--episodes", "10", "--policy", dgn.to_str().unwrap(), "--policy", "heuristic", "--json"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["results"][0]["policy"], "dgn");
        let dgn_cov = v["results"][0]["coverage_pct"]["mean"].as_f64().unwrap();
        assert!(dgn_cov <= v["oracle_bound_pct"]["mean"].as_f64().unwrap() + 1e-9);
        assert!(dgn_cov > 50.0, "{dgn_cov}");
    }
}
