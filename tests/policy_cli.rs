//! The learned policy through the `swarmctl` binary: `--policy dgn` and the swarm-size check.

mod common;

use common::{repo, scratch, swarmctl, swarmctl_command};

fn shipped_agents() -> (u64, u64) {
    let path = repo().join("policies/dgn/manifest.json");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let a = &m["swarm_sizes"]["agents"];
    (a["min"].as_u64().unwrap(), a["max"].as_u64().unwrap())
}

#[test]
fn policy_dgn_is_the_shipped_bundle_from_any_working_directory() {
    let out = swarmctl_command()
        .args(["eval", "--episodes", "2", "--policy", "dgn", "--json"])
        .current_dir(std::env::temp_dir())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["results"][0]["policy"], "dgn");
}

#[test]
fn a_model_that_makes_tract_panic_is_refused_with_exit_3_and_no_panic_report() {
    // tests/fuzz_bundle.rs found it: a Transpose `perm` naming axis 101 panics tract's
    // shape inference. The bundle is refused like any damaged one.
    let dir = scratch("perm");
    let shipped = repo().join("policies/dgn");
    for f in ["manifest.json", "encoder.onnx", "agent.onnx"] {
        std::fs::copy(shipped.join(f), dir.join(f)).unwrap();
    }
    let mut model = std::fs::read(dir.join("agent.onnx")).unwrap();
    let at = model.windows(5).position(|w| w == b"perm@").expect("a Transpose with a perm") + 5;
    model[at + 2] = 101;
    std::fs::write(dir.join("agent.onnx"), &model).unwrap();
    let out = swarmctl(&["eval", "--episodes", "1", "--policy", dir.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("agent.onnx") && err.contains("damaged"), "{err}");
    assert!(!err.contains("panicked"), "a panic report reached the user: {err}");
}

#[test]
fn a_missing_shipped_bundle_is_a_clear_exit_3() {
    let out = swarmctl_command()
        .args(["eval", "--episodes", "1", "--policy", "dgn"])
        .env("SWARMCTL_DGN_BUNDLE", "/nonexistent/bundle")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("policies/dgn was not found") && err.contains("/nonexistent/bundle"), "{err}");
}

#[test]
fn eval_outside_the_trained_swarm_sizes_exits_3_unless_allowed() {
    let (_, max) = shipped_agents();
    let n = (max + 1).to_string();
    let out = swarmctl(&["eval", "--agents", &n, "--episodes", "2", "--policy", "dgn"]);
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{n} agents")) && err.contains("--allow-untrained-size"), "{err}");
    let out = swarmctl(&["eval", "--agents", &n, "--episodes", "2", "--policy", "dgn", "--allow-untrained-size"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The default comparison leaves the bundle out on such a size instead of failing.
    let out = swarmctl(&["eval", "--agents", &n, "--episodes", "2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn sim_outside_the_trained_swarm_sizes_exits_3_before_anything_flies() {
    let (_, max) = shipped_agents();
    if max >= 5 {
        return; // the 5-agent mission is within the shipped bundle's range
    }
    let out = swarmctl(&["sim", "--mission", "missions/paper-5-agents.yaml", "--policy", "dgn", "--quiet"]);
    assert_eq!(out.status.code(), Some(3), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--allow-untrained-size"));
}

#[test]
fn eval_gives_the_same_table_with_batched_and_per_agent_runs() {
    // Bundles run batched by default; --per-agent-runs runs each node's and agent's model
    // alone. The decisions, so the figures, are the same; 10 agents (past the bundle's 3,
    // with --allow-untrained-size) so that batches hold many rows.
    let run = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["eval", "--agents", "10", "--episodes", "3", "--policy", "dgn", "--allow-untrained-size", "--json"];
        args.extend_from_slice(extra);
        let out = swarmctl(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let batched = run(&[]);
    let per_agent = run(&["--per-agent-runs"]);
    assert_eq!(batched["results"][0]["policy"], "dgn");
    assert_eq!(batched["results"], per_agent["results"]);
}
