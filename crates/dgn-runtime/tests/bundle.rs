//! The runtime against a real bundle: the shipped `policies/dgn`, or the directory in
//! `DGN_BUNDLE` (CI points it at the bundle its training smoke run just exported).
//!
//! - parity: the Rust runtime reproduces the golden vectors PyTorch wrote beside the bundle
//!   (each model alone, then a greedy episode through `Policy::decide`), max abs diff 1e-4;
//! - validation: a broken bundle is refused at load with an error naming the problem.

use bridging::{Action, Env, Policy, TaskConfig};
use dgn_runtime::{BundleError, DgnPolicy};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn bundle_dir() -> PathBuf {
    match std::env::var_os("DGN_BUNDLE") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/dgn"),
    }
}

fn golden() -> Value {
    let path = bundle_dir().join("golden.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    match v {
        Value::Array(a) => a.iter().flat_map(floats).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap() as f32],
        other => panic!("not a number array: {other}"),
    }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

const TOLERANCE: f32 = 1e-4;

#[test]
fn encoder_reproduces_the_pytorch_latents() {
    let p = DgnPolicy::load(&bundle_dir()).unwrap();
    let g = golden();
    let cases = g["encoder"].as_array().unwrap();
    assert!(!cases.is_empty());
    for (i, case) in cases.iter().enumerate() {
        let raw: Vec<[f32; 9]> = case["raw_features"].as_array().unwrap().iter().map(|r| floats(r).try_into().unwrap()).collect();
        let mask: Vec<bool> = floats(&case["mask"]).iter().map(|&m| m > 0.5).collect();
        let latent = p.encode(&raw, &mask).unwrap();
        let d = max_abs_diff(&latent, &floats(&case["latent"]));
        assert!(d <= TOLERANCE, "encoder case {i}: max abs diff {d}");
    }
}

#[test]
fn agent_model_reproduces_the_pytorch_q_values_and_state() {
    let p = DgnPolicy::load(&bundle_dir()).unwrap();
    let g = golden();
    let cases = g["agent"].as_array().unwrap();
    assert!(!cases.is_empty());
    for (i, case) in cases.iter().enumerate() {
        let mask: Vec<bool> = floats(&case["mask"]).iter().map(|&m| m > 0.5).collect();
        let (q, h, c) = p.agent_step(&floats(&case["latents"]), &mask, &floats(&case["h"]), &floats(&case["c"])).unwrap();
        for (name, got) in [("q", &q), ("h_out", &h), ("c_out", &c)] {
            let d = max_abs_diff(got, &floats(&case[name]));
            assert!(d <= TOLERANCE, "agent case {i}, {name}: max abs diff {d}");
        }
    }
}

#[test]
fn decentralized_decisions_reproduce_a_pytorch_episode() {
    let g = golden();
    let ep = &g["episode"];
    let n = ep["n_agents"].as_u64().unwrap() as usize;
    let cfg = TaskConfig::paper(n);
    let mut p = DgnPolicy::load_for_task(&bundle_dir(), &cfg).unwrap();
    let mut env = Env::new(cfg.clone(), ep["env_seed"].as_u64().unwrap()).unwrap();
    p.reset(0);
    let mut out = vec![Ok(Action::HOLD); n];
    let steps = ep["steps"].as_array().unwrap();
    assert!(steps.len() >= 10);
    for step in steps {
        p.decide(&cfg, env.world(), env.graph(), &mut out);
        let want_q = floats(&step["q"]);
        let want_a: Vec<usize> = step["actions"].as_array().unwrap().iter().map(|a| a.as_u64().unwrap() as usize).collect();
        for i in 0..n {
            let q = p.last_q_values()[i].expect("active agent decided");
            let d = max_abs_diff(&q, &want_q[i * 9..(i + 1) * 9]);
            assert!(d <= TOLERANCE, "t={} agent {i}: max abs diff {d}", step["t"]);
            // The same greedy action, unless PyTorch's top two were within the tolerance
            // (then either is a faithful reproduction).
            let mut sorted = want_q[i * 9..(i + 1) * 9].to_vec();
            sorted.sort_by(|a, b| b.total_cmp(a));
            if sorted[0] - sorted[1] > 2.0 * TOLERANCE {
                assert_eq!(out[i].as_ref().unwrap().index(), want_a[i], "t={} agent {i}", step["t"]);
            }
        }
        let acts: Vec<Action> = want_a.iter().map(|&a| Action::from_index(a).unwrap()).collect();
        env.step(&acts);
    }
}

#[test]
fn recurrent_state_is_reset_per_episode() {
    let cfg = TaskConfig::paper(3);
    let mut p = DgnPolicy::load_for_task(&bundle_dir(), &cfg).unwrap();
    let mut out = vec![Ok(Action::HOLD); 3];
    let run = |p: &mut DgnPolicy, out: &mut Vec<_>| {
        p.reset(1);
        let mut env = Env::new(cfg.clone(), 99).unwrap();
        let mut qs = Vec::new();
        for _ in 0..5 {
            p.decide(&cfg, env.world(), env.graph(), out);
            qs.push(p.last_q_values().to_vec());
            let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap()).collect();
            env.step(&acts);
        }
        qs
    };
    assert_eq!(run(&mut p, &mut out), run(&mut p, &mut out));
}

#[test]
fn inactive_agent_is_skipped_and_the_others_still_decide() {
    let cfg = TaskConfig::paper(3);
    let mut p = DgnPolicy::load_for_task(&bundle_dir(), &cfg).unwrap();
    let mut env = Env::new(cfg.clone(), 5).unwrap();
    env.set_active(1, false);
    let mut out = vec![Ok(Action::HOLD); 3];
    p.decide(&cfg, env.world(), env.graph(), &mut out);
    assert!(p.last_q_values()[1].is_none());
    assert!(p.last_q_values()[0].is_some() && p.last_q_values()[2].is_some());
}

// ---- validation -------------------------------------------------------------------------

/// A scratch copy of the bundle, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn copy(tag: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("dgn-bundle-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["manifest.json", "encoder.onnx", "agent.onnx"] {
            std::fs::copy(bundle_dir().join(f), dir.join(f)).unwrap();
        }
        Scratch(dir)
    }
    fn edit_manifest(&self, f: impl FnOnce(&mut Value)) {
        let path = self.0.join("manifest.json");
        let mut m: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        f(&mut m);
        std::fs::write(&path, serde_json::to_string(&m).unwrap()).unwrap();
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn missing_model_file_is_named() {
    let s = Scratch::copy("missing");
    std::fs::remove_file(s.0.join("agent.onnx")).unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::MissingFile { .. }), "{e}");
    assert!(e.to_string().contains("agent.onnx"), "{e}");
}

#[test]
fn directory_without_manifest_is_not_a_bundle() {
    let s = Scratch::copy("nomanifest");
    std::fs::remove_file(s.0.join("manifest.json")).unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("manifest.json"), "{e}");
    let e = DgnPolicy::load(&s.0.join("nope")).unwrap_err();
    assert!(matches!(e, BundleError::NotADirectory { .. }), "{e}");
}

#[test]
fn unknown_format_version_says_which_are_supported() {
    let s = Scratch::copy("version");
    s.edit_manifest(|m| m["format_version"] = 99.into());
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::UnsupportedVersion { found: 99, .. }), "{e}");
    assert!(e.to_string().contains("[1]"), "{e}");
}

#[test]
fn manifest_shapes_that_disagree_with_the_model_are_refused() {
    let s = Scratch::copy("shape");
    s.edit_manifest(|m| {
        let k = m["neighborhood"]["size"].as_u64().unwrap() + 1;
        m["neighborhood"]["size"] = k.into();
        m["models"]["encoder"]["inputs"][0]["shape"][1] = k.into();
        m["models"]["encoder"]["inputs"][1]["shape"][1] = k.into();
        m["models"]["agent"]["inputs"][0]["shape"][1] = k.into();
        m["models"]["agent"]["inputs"][1]["shape"][1] = k.into();
    });
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::Shape { .. } | BundleError::Model { .. }), "{e}");
    assert!(e.to_string().contains("encoder.onnx"), "{e}");

    let s = Scratch::copy("shape2");
    s.edit_manifest(|m| m["models"]["agent"]["inputs"][2]["shape"][1] = 7.into());
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("models.agent"), "{e}");
}

#[test]
fn feature_layout_and_action_map_must_be_this_runtimes() {
    let s = Scratch::copy("layout");
    s.edit_manifest(|m| m["node_features"]["names"][2] = "lat".into());
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("node_features.names"), "{e}");

    let s = Scratch::copy("actions");
    s.edit_manifest(|m| m["actions"]["signs"][0] = serde_json::json!([1, 1]));
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("actions.signs"), "{e}");
}

#[test]
fn comm_range_or_step_other_than_trained_is_refused() {
    let mut cfg = TaskConfig::paper(3);
    cfg.comm_range = 0.3;
    let e = DgnPolicy::load_for_task(&bundle_dir(), &cfg).unwrap_err();
    assert!(matches!(e, BundleError::TaskMismatch { field: "comm_range", .. }), "{e}");
    assert!(e.to_string().contains("0.25"), "{e}");
    let mut cfg = TaskConfig::paper(3);
    cfg.step = 0.1;
    let e = DgnPolicy::load_for_task(&bundle_dir(), &cfg).unwrap_err();
    assert!(matches!(e, BundleError::TaskMismatch { field: "step", .. }), "{e}");
    // And a policy loaded without the check refuses to decide on such a task.
    let mut p = DgnPolicy::load(&bundle_dir()).unwrap();
    let env = Env::new(cfg.clone(), 1).unwrap();
    let mut out = vec![Ok(Action::HOLD); 3];
    p.decide(&cfg, env.world(), env.graph(), &mut out);
    assert!(out.iter().all(|d| d.is_err()));
}

#[test]
fn corrupt_onnx_file_is_a_model_error() {
    let s = Scratch::copy("corrupt");
    std::fs::write(s.0.join("encoder.onnx"), b"not a model").unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::Model { .. }), "{e}");
}
