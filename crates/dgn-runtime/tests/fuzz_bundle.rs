//! Fuzzing the policy bundle loader (issue 12): the manifest and the ONNX models of the
//! shipped `policies/dgn`, mutated, must never panic the loader or, when a mutant still loads,
//! a decision. Seeded from the real bundle (its manifest's own values and structure, its
//! models' bytes), on stable with proptest.
//!
//! Properties: (1) a manifest with one value replaced by another of any JSON type, or a key
//! removed, loads or is refused with a typed error; (2) so does a manifest whose text is cut
//! or has bytes flipped; (3) so does a bundle whose encoder or agent model has bytes flipped,
//! a span zeroed or is cut short (this is tract's ONNX parser under fuzz). A mutant that loads
//! must then decide an episode step on the paper task without panicking, every decision an
//! action or a per-agent error.
//!
//! CI runs a bounded number of cases; more with
//! `PROPTEST_CASES=10000 cargo test --workspace --test fuzz_bundle -- --nocapture`
//! (see BENCHMARKS.md, RELIABILITY).

use bridging::{Action, Env, Policy, TaskConfig};
use dgn_runtime::DgnPolicy;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use serde_json::Value;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

fn bundle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/dgn")
}

fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Loaded and refused mutants of one property, for its printed summary.
#[derive(Default)]
struct Tally {
    loaded: AtomicUsize,
    refused: AtomicUsize,
}

fn run<S: Strategy>(name: &str, default_cases: u32, strategy: S, test: impl Fn(S::Value, &Tally) -> Result<(), TestCaseError>) {
    let n = cases(default_cases);
    let start = std::time::Instant::now();
    let tally = Tally::default();
    let mut runner = TestRunner::new(Config { cases: n, failure_persistence: None, ..Config::default() });
    let result = runner.run(&strategy, |v| test(v, &tally));
    eprintln!(
        "{name}: {n} cases in {:?} ({} loaded, {} refused)",
        start.elapsed(),
        tally.loaded.load(Relaxed),
        tally.refused.load(Relaxed)
    );
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

/// A scratch copy of the bundle with its files replaced as given; removed on drop.
struct Scratch(PathBuf);

static NEXT: AtomicUsize = AtomicUsize::new(0);

impl Scratch {
    fn with(files: &[(&str, &[u8])]) -> Scratch {
        let dir = std::env::temp_dir().join(format!("dgn-fuzz-{}-{}", std::process::id(), NEXT.fetch_add(1, Relaxed)));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["manifest.json", "encoder.onnx", "agent.onnx"] {
            match files.iter().find(|(name, _)| *name == f) {
                Some((_, bytes)) => std::fs::write(dir.join(f), bytes).unwrap(),
                None => {
                    std::fs::copy(bundle_dir().join(f), dir.join(f)).unwrap();
                }
            }
        }
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Loads the bundle in `dir` for the paper's 3-agent task and, if it loads, decides twice.
/// `Err` only for a panic (a refusal is a typed error, which is fine).
fn load_and_decide(dir: &Path, tally: &Tally) -> Result<(), TestCaseError> {
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        let cfg = TaskConfig::paper(3);
        let Ok(mut p) = DgnPolicy::load_for_task(dir, &cfg) else { return false };
        let mut env = Env::new(cfg.clone(), 7).unwrap();
        p.reset(0);
        let mut out = vec![Ok(Action::HOLD); 3];
        for _ in 0..2 {
            p.decide(&cfg, env.world(), env.graph(), &mut out);
            let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap_or(&Action::HOLD)).collect();
            env.step(&acts);
        }
        true
    }));
    match outcome {
        Ok(true) => tally.loaded.fetch_add(1, Relaxed),
        Ok(false) => tally.refused.fetch_add(1, Relaxed),
        Err(_) => return Err(TestCaseError::fail("panicked")),
    };
    Ok(())
}

fn manifest() -> Value {
    serde_json::from_slice(&std::fs::read(bundle_dir().join("manifest.json")).unwrap()).unwrap()
}

/// Every path (object keys and array indices) in `v`.
fn paths(v: &Value, here: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    out.push(here.clone());
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                here.push(k.clone());
                paths(x, here, out);
                here.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                here.push(i.to_string());
                paths(x, here, out);
                here.pop();
            }
        }
        _ => {}
    }
}

fn at<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    path.iter().try_fold(v, |v, k| match v {
        Value::Object(m) => m.get_mut(k),
        Value::Array(a) => k.parse::<usize>().ok().and_then(|i| a.get_mut(i)),
        _ => None,
    })
}

/// Replacement values: every JSON type, boundaries and absurd magnitudes.
fn replacement() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|i| Value::from(i)),
        prop_oneof![Just(0.0), Just(-1.0), Just(1e-300), Just(3e38), Just(1e308), Just(-1e308), any::<f64>().prop_filter("finite", |f| f.is_finite())]
            .prop_map(|f| serde_json::Number::from_f64(f).map(Value::Number).unwrap_or(Value::Null)),
        Just(Value::from(u64::MAX)),
        ".{0,12}".prop_map(Value::String),
        Just(Value::String("nan".into())),
        Just(Value::Array(vec![])),
        Just(serde_json::json!([[[[[[[[1]]]]]]]])),
        Just(Value::Object(Default::default())),
    ]
}

#[test]
fn a_manifest_with_any_value_replaced_or_removed_never_panics() {
    let base = manifest();
    let mut all = Vec::new();
    paths(&base, &mut Vec::new(), &mut all);
    all.retain(|p| !p.is_empty());
    let strategy = (proptest::sample::select(all), replacement(), any::<bool>());
    run("manifest values", 300, strategy, |(path, value, remove), tally| {
        let mut m = base.clone();
        let (parent, last) = path.split_at(path.len() - 1);
        if remove {
            match at(&mut m, parent) {
                Some(Value::Object(o)) => {
                    o.remove(&last[0]);
                }
                Some(Value::Array(a)) => {
                    if let Ok(i) = last[0].parse::<usize>() {
                        if i < a.len() {
                            a.remove(i);
                        }
                    }
                }
                _ => {}
            }
        } else if let Some(slot) = at(&mut m, &path) {
            *slot = value;
        }
        let s = Scratch::with(&[("manifest.json", serde_json::to_string(&m).unwrap().as_bytes())]);
        load_and_decide(&s.0, tally)
    });
}

#[test]
fn a_manifest_text_cut_or_with_bytes_flipped_never_panics() {
    let text = std::fs::read(bundle_dir().join("manifest.json")).unwrap();
    let n = text.len();
    let strategy = (proptest::collection::vec((0..n, any::<u8>()), 0..6), proptest::option::of(0..n));
    run("manifest bytes", 200, strategy, |(flips, cut), tally| {
        let mut t = text.clone();
        for (i, x) in flips {
            t[i] ^= x;
        }
        if let Some(cut) = cut {
            t.truncate(cut);
        }
        let s = Scratch::with(&[("manifest.json", &t)]);
        load_and_decide(&s.0, tally)
    });
}

#[test]
fn a_model_with_bytes_flipped_zeroed_or_cut_never_panics() {
    let encoder = std::fs::read(bundle_dir().join("encoder.onnx")).unwrap();
    let agent = std::fs::read(bundle_dir().join("agent.onnx")).unwrap();
    let strategy = (
        any::<bool>(),
        proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
        proptest::option::of((any::<prop::sample::Index>(), 1usize..256)),
        proptest::option::of(any::<prop::sample::Index>()),
    );
    run("onnx models", 120, strategy, |(which, flips, zero, cut), tally| {
        let (name, mut bytes) = if which { ("encoder.onnx", encoder.clone()) } else { ("agent.onnx", agent.clone()) };
        let n = bytes.len();
        for (i, x) in flips {
            bytes[i.index(n)] ^= x;
        }
        if let Some((i, len)) = zero {
            let from = i.index(n);
            for b in &mut bytes[from..(from + len).min(n)] {
                *b = 0;
            }
        }
        if let Some(i) = cut {
            bytes.truncate(i.index(n));
        }
        let s = Scratch::with(&[(name, &bytes)]);
        load_and_decide(&s.0, tally)
    });
}
