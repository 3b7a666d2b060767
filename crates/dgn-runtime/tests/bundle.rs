//! The runtime against a real bundle: the shipped `policies/dgn`, or the directory in
//! `DGN_BUNDLE` (CI points it at the bundle its training smoke run just exported).
//!
//! - parity: the Rust runtime reproduces the golden vectors PyTorch wrote beside the bundle
//!   (each model alone, then a greedy episode through `Policy::decide`), max abs diff 1e-4;
//! - validation: a broken bundle is refused at load with an error naming the problem.

use bridging::observation::ObservationVersion;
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
        // A bundle with `message_age` has cases with its members' ages too.
        let age: Vec<u32> = case.get("age").map(|a| floats(a).iter().map(|&x| x as u32).collect()).unwrap_or_default();
        let latent = p.encode_aged(&raw, &mask, &age).unwrap();
        let d = max_abs_diff(&latent, &floats(&case["latent"]));
        assert!(d <= TOLERANCE, "encoder case {i} (ages {age:?}): max abs diff {d}");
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
            // The bundle's selection over PyTorch's Q-values (its greedy action, or a
            // co-located agent's ranked one: dgn_runtime::select), unless the two actions
            // around that rank were within the tolerance (then either is faithful).
            let members = dgn_runtime::bounded_neighborhood(env.world(), env.graph(), i, p.neighborhood_size());
            let w = env.world();
            let rank = p.selection().rank(i, w.agents[i], members.iter().filter(|&&u| u < n).map(|&u| (u, w.agents[u])));
            let mine = &want_q[i * 9..(i + 1) * 9];
            let mut sorted = mine.to_vec();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let clear = |r: usize| r == 0 || sorted[r - 1] - sorted[r] > 2.0 * TOLERANCE;
            if clear(rank) && (rank + 1 >= 9 || sorted[rank] - sorted[rank + 1] > 2.0 * TOLERANCE) {
                let want = dgn_runtime::select::ranked(mine, rank);
                assert_eq!(out[i].as_ref().unwrap().index(), want, "t={} agent {i} (rank {rank})", step["t"]);
                if rank == 0 {
                    assert_eq!(want, want_a[i], "t={} agent {i}: PyTorch's greedy action", step["t"]);
                }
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
fn message_age_must_match_the_encoders_inputs() {
    let aged = bundle_reads_message_ages();
    // The manifest's message_age and the encoder's age input go together: either one alone
    // is refused at load, naming the encoder's inputs.
    let s = Scratch::copy("age-mismatch");
    s.edit_manifest(|m| {
        if aged {
            m.as_object_mut().unwrap().remove("message_age");
        } else {
            m["message_age"] = serde_json::json!({"max": 3});
        }
    });
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("models.encoder"), "{e}");
    let s = Scratch::copy("age-zero");
    s.edit_manifest(|m| m["message_age"] = serde_json::json!({"max": 0}));
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("message_age.max"), "{e}");
    // A bundle that reads no ages refuses an old member rather than ignoring its age.
    let p = DgnPolicy::load(&bundle_dir()).unwrap();
    let k = p.neighborhood_size();
    let raw = vec![[0.5f32; 9]; k];
    let mask = vec![true; k];
    let mut age = vec![0u32; k];
    age[k - 1] = 1;
    match p.message_age() {
        0 => assert!(p.encode_aged(&raw, &mask, &age).is_err()),
        max => {
            let fresh = p.encode(&raw, &mask).unwrap();
            assert_ne!(p.encode_aged(&raw, &mask, &age).unwrap(), fresh, "an aged bundle reads the age");
            assert_eq!(p.encode_aged(&raw, &mask, &vec![0; k]).unwrap(), fresh);
            assert!(max >= 1);
        }
    }
}

fn bundle_reads_message_ages() -> bool {
    let m: Value = serde_json::from_str(&std::fs::read_to_string(bundle_dir().join("manifest.json")).unwrap()).unwrap();
    m.get("message_age").is_some()
}

#[test]
fn manifest_shapes_that_disagree_with_the_model_are_refused() {
    let s = Scratch::copy("shape");
    s.edit_manifest(|m| {
        let k = m["neighborhood"]["size"].as_u64().unwrap() + 1;
        m["neighborhood"]["size"] = k.into();
        // Every encoder input has K slots (features, mask, and age with message_age).
        for input in m["models"]["encoder"]["inputs"].as_array_mut().unwrap() {
            input["shape"][1] = k.into();
        }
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

// ---- swarm sizes and observation versions ---------------------------------------------

#[test]
fn a_task_outside_the_trained_swarm_sizes_is_refused_naming_the_range_and_the_flag() {
    let m = dgn_runtime::Manifest::load(&bundle_dir()).unwrap();
    let sizes = m.sizes();
    let outside = TaskConfig::paper(sizes.agents.max + 1);
    let e = DgnPolicy::load_for_task(&bundle_dir(), &outside).unwrap_err();
    assert!(matches!(e, BundleError::UntrainedSize { what: "agents", .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains(&format!("{} agents", sizes.agents.max + 1)), "{msg}");
    assert!(msg.contains(&sizes.agents.to_string()), "{msg}");
    assert!(msg.contains(dgn_runtime::bundle::UNTRAINED_SIZE_FLAG), "{msg}");
    // The operator's override loads it; the task check still applies.
    assert!(DgnPolicy::load_for_task_with(&bundle_dir(), &outside, true).is_ok());
    let mut bad = outside.clone();
    bad.comm_range = 0.3;
    assert!(matches!(DgnPolicy::load_for_task_with(&bundle_dir(), &bad, true), Err(BundleError::TaskMismatch { .. })));
    if sizes.agents.min > 1 {
        let e = DgnPolicy::load_for_task(&bundle_dir(), &TaskConfig::paper(sizes.agents.min - 1)).unwrap_err();
        assert!(matches!(e, BundleError::UntrainedSize { .. }), "{e}");
    }
}

#[test]
fn a_manifest_saying_five_agents_does_not_run_a_three_agent_task() {
    let s = Scratch::copy("five");
    s.edit_manifest(|m| {
        m["task"]["n_agents"] = 5.into();
        m.as_object_mut().unwrap().remove("swarm_sizes");
    });
    let e = DgnPolicy::load_for_task(&s.0, &TaskConfig::paper(3)).unwrap_err();
    assert!(e.to_string().contains("exactly 5 agents") && e.to_string().contains("3 agents"), "{e}");
    s.edit_manifest(|m| m["swarm_sizes"] = serde_json::json!({"agents": {"min": 5, "max": 3}, "targets": {"min": 2, "max": 2}}));
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("swarm_sizes.agents"), "{e}");
}

#[test]
fn the_observation_version_must_be_known_and_match_the_feature_names() {
    let s = Scratch::copy("obsv9");
    s.edit_manifest(|m| m["observation"] = "v9".into());
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("observation") && e.to_string().contains("v9") && e.to_string().contains("v3"), "{e}");
    let s = Scratch::copy("obsmismatch");
    let other = if DgnPolicy::load(&bundle_dir()).unwrap().observation() == ObservationVersion::V1 { "v2" } else { "v1" };
    s.edit_manifest(|m| m["observation"] = other.into());
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(e.to_string().contains("node_features.names"), "{e}");
}

#[test]
fn an_action_selection_must_be_a_known_rule_with_its_distance() {
    for (name, sel, needle) in [
        ("selrule", serde_json::json!({"rule": "softmax"}), "\"softmax\" is not one of [\"argmax\", \"co_located_rank\"]"),
        ("selnone", serde_json::json!({"rule": "co_located_rank"}), "needs \"within\""),
        ("selneg", serde_json::json!({"rule": "co_located_rank", "within": -0.1}), "above 0 and at most the task's step 0.05"),
        ("selfar", serde_json::json!({"rule": "co_located_rank", "within": 0.3}), "at most the task's step"),
        ("selargw", serde_json::json!({"rule": "argmax", "within": 0.01}), "argmax takes no"),
    ] {
        let s = Scratch::copy(name);
        s.edit_manifest(|m| m["action_selection"] = sel.clone());
        let e = DgnPolicy::load(&s.0).unwrap_err();
        assert!(e.to_string().contains("action_selection") && e.to_string().contains(needle), "{sel}: {e}");
    }
    let s = Scratch::copy("selok");
    s.edit_manifest(|m| m["action_selection"] = serde_json::json!({"rule": "argmax"}));
    assert_eq!(DgnPolicy::load(&s.0).unwrap().selection(), dgn_runtime::Selection::Argmax);
}

#[test]
fn co_located_agents_are_sent_different_ways_and_the_first_keeps_its_argmax() {
    // Three agents on one point (the mission's common base), the targets far apart.
    let cfg = TaskConfig::paper(3);
    let s = Scratch::copy("selrank");
    s.edit_manifest(|m| m["action_selection"] = serde_json::json!({"rule": "co_located_rank", "within": 0.025}));
    let mut ranked = DgnPolicy::load_for_task(&s.0, &cfg).unwrap();
    let a = Scratch::copy("selargmax");
    a.edit_manifest(|m| m["action_selection"] = serde_json::json!({"rule": "argmax"}));
    let mut greedy = DgnPolicy::load_for_task(&a.0, &cfg).unwrap();
    let mut env = Env::new(cfg.clone(), 7).unwrap();
    for i in 0..3 {
        env.set_agent_position(i, bridging::Point::new(0.5, 0.1));
    }
    let (mut r, mut g) = (vec![Ok(Action::HOLD); 3], vec![Ok(Action::HOLD); 3]);
    ranked.decide(&cfg, env.world(), env.graph(), &mut r);
    greedy.decide(&cfg, env.world(), env.graph(), &mut g);
    let r: Vec<usize> = r.iter().map(|d| d.as_ref().unwrap().index()).collect();
    let g: Vec<usize> = g.iter().map(|d| d.as_ref().unwrap().index()).collect();
    // Where the three rank the actions alike (so with the shipped bundle; a smoke bundle's
    // may not), they go three ways.
    let order = |i: usize| {
        let q = greedy.last_q_values()[i].unwrap();
        (0..3).map(|k| dgn_runtime::select::ranked(&q, k)).collect::<Vec<_>>()
    };
    if order(0) == order(1) && order(1) == order(2) {
        assert!(r[0] != r[1] && r[1] != r[2] && r[0] != r[2], "ranked actions {r:?}");
    }
    let tb = bridging::observation::tiebreak;
    let first = (0..3).min_by(|&x, &y| tb(x).total_cmp(&tb(y))).unwrap();
    assert_eq!(r[first], g[first], "the first in tie-break order takes its argmax");
    for i in 0..3 {
        let q = ranked.last_q_values()[i].unwrap();
        let rank = (0..3).filter(|&j| tb(j) < tb(i)).count();
        assert_eq!(r[i], dgn_runtime::select::ranked(&q, rank), "agent {i}");
    }
}

#[test]
fn the_runtime_builds_the_features_of_the_bundles_observation_version() {
    // The same models read as v1 and as v2: column 1 (id vs degree) differs, so the latents
    // differ; the bundle's own version is what reproduces the golden vectors (tests above).
    let v1 = Scratch::copy("asv1");
    v1.edit_manifest(|m| {
        m["observation"] = "v1".into();
        m["node_features"]["names"] = serde_json::json!(bridging::observation::FEATURE_NAMES);
    });
    let v2 = Scratch::copy("asv2");
    v2.edit_manifest(|m| {
        m["observation"] = "v2".into();
        m["node_features"]["names"] = serde_json::json!(bridging::observation::FEATURE_NAMES_V2);
        m["node_features"]["scale"][1] = 1.0.into();
    });
    let (p1, p2) = (DgnPolicy::load(&v1.0).unwrap(), DgnPolicy::load(&v2.0).unwrap());
    assert_eq!((p1.observation(), p2.observation()), (ObservationVersion::V1, ObservationVersion::V2));
    let env = Env::new(TaskConfig::paper(3), 7).unwrap();
    let (w, g) = (env.world(), env.graph());
    // Agent 1 (the middle of the column) has id 2 and degree 2 (+ targets): pick a node whose
    // id and degree differ.
    let v = (0..w.node_count()).find(|&v| (v + 1) != g.neighbors(v).len()).unwrap();
    let (l1, l2) = (p1.node_latent(w, g, v).unwrap(), p2.node_latent(w, g, v).unwrap());
    assert!(max_abs_diff(&l1, &l2) > 1e-6, "node {v}: v1 and v2 features gave the same latent");
    // v3: column 1 is the agent's tie-break (bridging::observation::tiebreak), not its degree.
    let v3 = Scratch::copy("asv3");
    v3.edit_manifest(|m| {
        m["observation"] = "v3".into();
        m["node_features"]["names"] = serde_json::json!(bridging::observation::FEATURE_NAMES_V3);
        m["node_features"]["scale"][1] = 1.0.into();
    });
    let p3 = DgnPolicy::load(&v3.0).unwrap();
    assert_eq!(p3.observation(), ObservationVersion::V3);
    let agent = (0..w.agents.len()).find(|&a| bridging::observation::tiebreak(a) != g.neighbors(a).len() as f32).unwrap();
    let (l2, l3) = (p2.node_latent(w, g, agent).unwrap(), p3.node_latent(w, g, agent).unwrap());
    assert!(max_abs_diff(&l2, &l3) > 1e-6, "agent {agent}: v2 and v3 features gave the same latent");
}

// ---- what a bundle file may be (issue 12) -----------------------------------------------

#[test]
fn an_absurd_but_finite_normalization_scale_is_refused() {
    let s = Scratch::copy("scale");
    s.edit_manifest(|m| m["node_features"]["scale"][2] = 3e38.into());
    let e = DgnPolicy::load(&s.0).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("node_features.scale") && msg.contains("3e38") && msg.contains("\"x\""), "{msg}");
    let s = Scratch::copy("offset");
    s.edit_manifest(|m| m["node_features"]["offset"][0] = (-1e7).into());
    assert!(DgnPolicy::load(&s.0).unwrap_err().to_string().contains("node_features.offset"));
}

#[test]
fn a_device_as_model_file_is_not_a_regular_file_not_missing() {
    let s = Scratch::copy("devzero");
    std::fs::remove_file(s.0.join("encoder.onnx")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", s.0.join("encoder.onnx")).unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::NotRegularFile { .. }), "{e}");
    assert!(e.to_string().contains("not a regular file") && e.to_string().contains("character device"), "{e}");
    // The manifest too.
    let s = Scratch::copy("devzero-manifest");
    std::fs::remove_file(s.0.join("manifest.json")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", s.0.join("manifest.json")).unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::NotRegularFile { .. }), "{e}");
}

#[test]
fn a_fifo_as_model_file_is_refused_without_blocking() {
    let s = Scratch::copy("fifo");
    let path = s.0.join("agent.onnx");
    std::fs::remove_file(&path).unwrap();
    let ok = std::process::Command::new("mkfifo").arg(&path).status().map(|st| st.success()).unwrap_or(false);
    if !ok {
        eprintln!("mkfifo unavailable: skipped");
        return;
    }
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::NotRegularFile { kind: "a FIFO", .. }), "{e}");
    assert!(e.to_string().contains("agent.onnx"), "{e}");
}

#[test]
fn a_directory_as_model_file_is_not_missing_either() {
    let s = Scratch::copy("dirmodel");
    std::fs::remove_file(s.0.join("encoder.onnx")).unwrap();
    std::fs::create_dir(s.0.join("encoder.onnx")).unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::NotRegularFile { kind: "a directory", .. }), "{e}");
}

#[test]
fn a_transpose_naming_an_axis_out_of_range_is_a_model_error_not_a_panic() {
    // Found by tests/fuzz_bundle.rs (one byte of agent.onnx flipped): tract's shape inference
    // indexed out of bounds on a Transpose whose `perm` names axis 101 of a 4-axis tensor.
    let s = Scratch::copy("perm");
    let path = s.0.join("agent.onnx");
    let mut bytes = std::fs::read(&path).unwrap();
    // An ONNX attribute `perm` (ints, protobuf field 8: tag 0x40 per value) of four axes.
    let at = bytes.windows(5).position(|w| w == b"perm@").expect("a Transpose with a perm attribute") + 5;
    assert_eq!(bytes[at + 1], 0x40, "perm is a list of ints");
    bytes[at + 2] = 101;
    std::fs::write(&path, &bytes).unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::Model { .. }), "{e}");
    assert!(e.to_string().contains("agent.onnx") && e.to_string().contains("damaged"), "{e}");
}

#[test]
fn corrupt_onnx_file_is_a_model_error() {
    let s = Scratch::copy("corrupt");
    std::fs::write(s.0.join("encoder.onnx"), b"not a model").unwrap();
    let e = DgnPolicy::load(&s.0).unwrap_err();
    assert!(matches!(e, BundleError::Model { .. }), "{e}");
}

// Batched execution: one encoder run and one agent run per decision for the whole swarm.

#[test]
fn batched_runs_reproduce_the_golden_vectors() {
    let mut p = DgnPolicy::load(&bundle_dir()).unwrap();
    let g = golden();
    // The batched encoder is the ground station's: every message fresh.
    let cases: Vec<&Value> = g["encoder"].as_array().unwrap().iter().filter(|c| c.get("age").is_none()).collect();
    let mut raw = Vec::new();
    let mut mask = Vec::new();
    for case in &cases {
        raw.extend(case["raw_features"].as_array().unwrap().iter().map(|r| -> [f32; 9] { floats(r).try_into().unwrap() }));
        mask.extend(floats(&case["mask"]).iter().map(|&m| m > 0.5));
    }
    let latents = p.encode_batch(&raw, &mask).unwrap();
    assert_eq!(latents.len(), cases.len());
    for (i, (case, latent)) in cases.iter().zip(&latents).enumerate() {
        let d = max_abs_diff(latent.as_ref().unwrap(), &floats(&case["latent"]));
        assert!(d <= TOLERANCE, "encoder case {i} in a batch of {}: max abs diff {d}", cases.len());
    }
    let cases = g["agent"].as_array().unwrap();
    let (mut lat, mut mask, mut h, mut c) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for case in cases {
        lat.extend(floats(&case["latents"]));
        mask.extend(floats(&case["mask"]).iter().map(|&m| m > 0.5));
        h.extend(floats(&case["h"]));
        c.extend(floats(&case["c"]));
    }
    let rows = p.agent_step_batch(&lat, &mask, &h, &c).unwrap();
    assert_eq!(rows.len(), cases.len());
    for (i, (case, row)) in cases.iter().zip(rows).enumerate() {
        let (q, h, c) = row.unwrap();
        for (name, got) in [("q", &q), ("h_out", &h), ("c_out", &c)] {
            let d = max_abs_diff(got, &floats(&case[name]));
            assert!(d <= TOLERANCE, "agent case {i} in a batch, {name}: max abs diff {d}");
        }
    }
}

/// Runs a per-agent and a batched policy side by side over an episode of `n` agents (the
/// per-agent actions flown), with agent 1 inactive from step 3 on; asserts the same
/// decision for every agent at every step, and Q-values equal within 1e-5.
fn batched_matches_per_agent(n: usize, seed: u64) {
    let cfg = TaskConfig::paper(n);
    let mut per_agent = DgnPolicy::load_for_task_with(&bundle_dir(), &cfg, true).unwrap();
    let mut batched = DgnPolicy::load_for_task_with(&bundle_dir(), &cfg, true).unwrap();
    batched.set_execution(dgn_runtime::Execution::Batched);
    per_agent.reset(0);
    batched.reset(0);
    let mut env = Env::new(cfg.clone(), seed).unwrap();
    let (mut a, mut b) = (vec![Ok(Action::HOLD); n], vec![Ok(Action::HOLD); n]);
    let mut t = 0;
    while !env.is_done() {
        if t == 3 {
            env.set_active(1, false);
        }
        per_agent.decide(&cfg, env.world(), env.graph(), &mut a);
        batched.decide(&cfg, env.world(), env.graph(), &mut b);
        assert_eq!(a, b, "{n} agents, step {t}");
        for i in 0..n {
            match (per_agent.last_q_values()[i], batched.last_q_values()[i]) {
                (Some(x), Some(y)) => assert!(max_abs_diff(&x, &y) <= 1e-5, "{n} agents, step {t}, agent {i}: {x:?} vs {y:?}"),
                (x, y) => assert_eq!(x.is_some(), y.is_some(), "{n} agents, step {t}, agent {i}"),
            }
        }
        let acts: Vec<Action> = a.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
        env.step(&acts);
        t += 1;
    }
    assert!(t >= 10);
}

#[test]
fn batched_decisions_are_the_per_agent_ones_over_the_golden_episode() {
    let g = golden();
    let ep = &g["episode"];
    batched_matches_per_agent(ep["n_agents"].as_u64().unwrap() as usize, ep["env_seed"].as_u64().unwrap());
}

#[test]
fn batched_decisions_are_the_per_agent_ones_over_a_30_agent_episode() {
    batched_matches_per_agent(30, 11);
}
