//! What a person sees when the output goes to a file or a pipe (a CI log, `2> log`): log lines
//! without ANSI escapes that name their component, `eval`'s plain progress lines, and the
//! trajectory figure of a `sim` run with the report's coverage in its caption and every label
//! on the canvas. (The figure is also rendered to PNG by scripts/ci.d/50-figures.sh.)

mod common;

use common::scratch;
use std::process::{Output, Stdio};

/// Runs swarmctl with stdout and stderr on pipes (never a terminal), with `env`.
fn swarmctl(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = common::swarmctl_command();
    c.args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    c.env_remove("SWARMCTL_LOG").env_remove("RUST_LOG").env_remove("NO_COLOR");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("swarmctl runs")
}

fn assert_no_escapes(what: &str, bytes: &[u8]) {
    let text = String::from_utf8_lossy(bytes);
    assert!(!text.contains('\x1b'), "{what} holds ANSI escape codes:\n{text}");
}

#[test]
fn logs_to_a_pipe_carry_no_colour_codes_and_name_their_component() {
    let bad = scratch("bad-mission").join("bad.yaml");
    std::fs::write(&bad, "name: x\nwind: 3\n").unwrap();
    for args in [&["mission", "check", "missions/paper-3-agents.yaml"][..], &["mission", "check", bad.to_str().unwrap()][..]] {
        let out = swarmctl(args, &[("SWARMCTL_LOG", "debug")]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("DEBUG") && err.contains("swarmctl::logging"), "no debug line naming its component: {err}");
        assert!(err.contains("colour=false"), "{err}");
        assert_no_escapes("stderr", &out.stderr);
        assert_no_escapes("stdout", &out.stdout);
    }
}

#[test]
fn eval_prints_plain_progress_lines_when_stderr_is_not_a_terminal() {
    let out = swarmctl(&["eval", "--episodes", "4", "--policy", "hold", "--policy", "random"], &[("SWARMCTL_LOG", "info")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("eval: hold: 4 episodes done in ") && err.contains("(1 of 2 policies, "), "{err}");
    assert!(err.contains("eval: random: 4 episodes done in ") && err.contains("(2 of 2 policies, "), "{err}");
    assert!(!err.contains('\r'), "a redrawn bar in a log: {err:?}");
    assert_no_escapes("stderr", &out.stderr);
}

/// (x, y, font size, anchor, content) of every `<text>`, and the viewBox's width and height.
fn texts(svg: &str) -> (f64, f64, Vec<(f64, f64, f64, String, String)>) {
    let attr = |tag: &str, name: &str| -> Option<String> {
        let key = format!(" {name}=\"");
        let i = tag.find(&key)? + key.len();
        Some(tag[i..i + tag[i..].find('"')?].to_string())
    };
    let head = &svg[..svg.find('>').unwrap()];
    let vb: Vec<f64> = attr(head, "viewBox").unwrap().split(' ').map(|v| v.parse().unwrap()).collect();
    let mut out = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find("<text ") {
        let tag_end = i + rest[i..].find('>').unwrap();
        let close = tag_end + rest[tag_end..].find("</text>").unwrap();
        let tag = &rest[i..tag_end];
        let num = |n: &str| attr(tag, n).map(|v| v.parse::<f64>().unwrap());
        out.push((
            num("x").unwrap(),
            num("y").unwrap(),
            num("font-size").unwrap_or(12.0),
            attr(tag, "text-anchor").unwrap_or_else(|| "start".into()),
            rest[tag_end + 1..close].to_string(),
        ));
        rest = &rest[close..];
    }
    (vb[2], vb[3], out)
}

#[test]
fn a_sim_run_logs_both_components_plainly_and_its_figure_states_the_reports_coverage() {
    let run = scratch("sim").join("run");
    let out = swarmctl(&["sim", "--lockstep", "--json", "--run-dir", run.to_str().unwrap()], &[("SWARMCTL_LOG", "info")]);
    // Whether the flight itself succeeds is tests/swarmctl.rs's business: a run that ends early
    // (exit 1, or 130 when stopped) still writes its report and figure, and those are checked.
    assert!(matches!(out.status.code(), Some(0 | 1 | 130)), "{}", String::from_utf8_lossy(&out.stderr));
    assert_no_escapes("stderr", &out.stderr);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.lines().any(|l| l.contains(" swarmctl::")), "no controller line names its component:\n{err}");
    assert!(err.lines().any(|l| l.contains(" swarm_sitl::")), "no SITL line names its component:\n{err}");

    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(run.join("report.json")).unwrap()).unwrap();
    let (linked, decisions, pct) = (report["linked_decisions"].as_u64().unwrap(), report["decisions"].as_u64().unwrap(), report["coverage_pct"].as_f64().unwrap());
    let svg = std::fs::read_to_string(run.join("trajectory.svg")).unwrap();
    let caption = format!("linked {linked} of {decisions} decisions ({pct:.1}%)");
    let at = svg.find(&caption).unwrap_or_else(|| panic!("caption {caption:?} not in the figure:\n{svg}"));
    assert_eq!(svg[..at].matches("<g clip-path").count(), svg[..at].matches("</g>").count(), "the caption is inside a clipped group");
    assert!(svg.contains(" m (map "), "no scale bar in metres");
    let (w, h, texts) = texts(&svg);
    for (x, y, size, anchor, content) in &texts {
        let tw = content.chars().count() as f64 * size * 0.6;
        let (l, r) = if anchor == "end" { (x - tw, *x) } else { (*x, x + tw) };
        assert!(l >= 0.0 && r <= w && y - size >= 0.0 && *y <= h, "{content:?} at ({x}, {y}) leaves the {w}x{h} canvas");
    }
    assert!(w <= 430.0, "one panel on a {w} px wide canvas: an empty right part");
}
