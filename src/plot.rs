//! SVG figures, written by hand (no plotting dependency): the paper's "Examples of
//! trajectories" and its coverage comparison.
//!
//! [`trajectories`] draws episodes side by side on the unit map: each agent's path, each
//! target's path in grey with the steps where T1 and T2 were linked drawn over it in green
//! (T1) and red (T2), start and end markers, and the communication range around the final
//! positions. [`coverage`] draws each policy's mean coverage with a ±1 std whisker against
//! the oracle upper bound.

use crate::eval::{Episode, Report};
use bridging::{Point, TaskConfig};
use std::fmt::Write;

const AGENT_COLORS: [&str; 8] = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"];
const T_COLORS: [&str; 2] = ["#2ca02c", "#d62728"];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Trajectory panels for `episodes` (those with a recorded trajectory), titled by `policy`.
pub fn trajectories(policy: &str, episodes: &[(usize, &Episode)], task: &TaskConfig) -> String {
    let panel = 360.0;
    let pad = 40.0;
    let shown: Vec<_> = episodes.iter().filter(|(_, e)| e.trajectory.is_some()).collect();
    let width = (pad + shown.len().max(1) as f64 * (panel + pad)).max(760.0);
    let height = panel + 2.0 * pad + 40.0;
    let mut s = svg_start(width, height, pad, &format!("Trajectories: {} (green/red: steps where T1 and T2 were linked)", esc(policy)));
    for (k, (index, ep)) in shown.iter().enumerate() {
        let traj = ep.trajectory.as_ref().expect("filtered");
        let ox = pad + k as f64 * (panel + pad);
        let oy = pad;
        let map = |p: Point| (ox + p.x * panel, oy + (1.0 - p.y) * panel);
        let _ = writeln!(s, r##"<rect x="{ox}" y="{oy}" width="{panel}" height="{panel}" fill="#fafafa" stroke="#333"/>"##);
        let _ = writeln!(s, r#"<clipPath id="map{k}"><rect x="{ox}" y="{oy}" width="{panel}" height="{panel}"/></clipPath><g clip-path="url(#map{k})">"#);
        let covered = ep.linked.iter().filter(|&&l| l).count();
        let _ = writeln!(
            s,
            r#"<text x="{ox}" y="{}">scenario {index}: linked {covered}/{} steps ({:.0}%)</text>"#,
            oy + panel + 18.0,
            ep.linked.len(),
            ep.coverage_pct
        );
        // Targets: full path in grey, linked steps in colour.
        for (j, color) in T_COLORS.iter().enumerate() {
            let pts: Vec<(f64, f64)> = traj.targets.iter().map(|t| map(t[j])).collect();
            polyline(&mut s, &pts, "#bbbbbb", 1.5, None);
            for (step, &l) in ep.linked.iter().enumerate() {
                if l {
                    let (a, b) = (pts[step], pts[step + 1]);
                    let _ = writeln!(
                        s,
                        r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{color}" stroke-width="4" stroke-linecap="round"/>"#,
                        a.0, a.1, b.0, b.1
                    );
                }
            }
            let (ex, ey) = *pts.last().expect("non-empty");
            let r = task.comm_range * panel;
            let _ = writeln!(s, r#"<circle cx="{ex:.1}" cy="{ey:.1}" r="{r:.1}" fill="{color}" fill-opacity="0.06" stroke="{color}" stroke-dasharray="3 3"/>"#);
            let _ = writeln!(s, r#"<rect x="{:.1}" y="{:.1}" width="8" height="8" fill="{color}"/>"#, ex - 4.0, ey - 4.0);
            let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" fill="{color}">T{}</text>"#, ex + 6.0, ey - 6.0, j + 1);
        }
        let n = traj.agents[0].len();
        for i in 0..n {
            let color = AGENT_COLORS[i % AGENT_COLORS.len()];
            let pts: Vec<(f64, f64)> = traj.agents.iter().map(|a| map(a[i])).collect();
            polyline(&mut s, &pts, color, 1.8, None);
            let (sx, sy) = pts[0];
            let _ = writeln!(s, r#"<circle cx="{sx:.1}" cy="{sy:.1}" r="3" fill="none" stroke="{color}"/>"#);
            let (ex, ey) = *pts.last().expect("non-empty");
            let _ = writeln!(s, r#"<circle cx="{ex:.1}" cy="{ey:.1}" r="4" fill="{color}"/>"#);
            let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" fill="{color}">A{}</text>"#, ex + 5.0, ey + 12.0, i + 1);
        }
        s.push_str("</g>\n");
    }
    s.push_str("</svg>\n");
    s
}

/// An SVG document of the given size on white, with a title at `(title_x, 22)`.
fn svg_start(width: f64, height: f64, title_x: f64, title: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{title_x}" y="22" font-size="15">{title}</text>"#);
    s
}

fn polyline(s: &mut String, pts: &[(f64, f64)], color: &str, width: f64, dash: Option<&str>) {
    let mut d = String::new();
    for (x, y) in pts {
        let _ = write!(d, "{x:.1},{y:.1} ");
    }
    let dash = dash.map(|d| format!(r#" stroke-dasharray="{d}""#)).unwrap_or_default();
    let _ = writeln!(s, r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="{width}"{dash}/>"#, d.trim_end());
}

/// Bar chart of mean coverage (±1 std) per policy, with the oracle bound.
pub fn coverage(report: &Report) -> String {
    let bar = 70.0;
    let gap = 30.0;
    let left = 60.0;
    let top = 50.0;
    let h = 300.0;
    let n = report.results.len() + 1;
    let width = left + n as f64 * (bar + gap) + 20.0;
    let height = top + h + 80.0;
    let y = |pct: f64| top + h * (1.0 - pct.clamp(0.0, 100.0) / 100.0);
    let title = format!("Time-step coverage over {} scenarios (seed {}, {} agents)", report.episodes, report.seed, report.agents);
    let mut s = svg_start(width, height, left, &title);
    for pct in (0..=100).step_by(20) {
        let yy = y(pct as f64);
        let _ = writeln!(s, r##"<line x1="{left}" y1="{yy}" x2="{}" y2="{yy}" stroke="#e0e0e0"/>"##, width - 20.0);
        let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="end">{pct}%</text>"#, left - 6.0, yy + 4.0);
    }
    let bars = report
        .results
        .iter()
        .map(|r| (r.policy.as_str(), r.coverage_pct, "#1f77b4"))
        .chain(std::iter::once(("oracle bound", report.oracle_bound_pct, "#999999")));
    for (k, (name, stat, color)) in bars.enumerate() {
        let x = left + gap / 2.0 + k as f64 * (bar + gap);
        let _ = writeln!(s, r#"<rect x="{x}" y="{:.1}" width="{bar}" height="{:.1}" fill="{color}"/>"#, y(stat.mean), y(0.0) - y(stat.mean));
        let cx = x + bar / 2.0;
        let (lo, hi) = (y(stat.mean - stat.std), y(stat.mean + stat.std));
        let _ = writeln!(s, r#"<line x1="{cx}" y1="{lo:.1}" x2="{cx}" y2="{hi:.1}" stroke="black"/>"#);
        let _ = writeln!(s, r#"<line x1="{}" y1="{lo:.1}" x2="{}" y2="{lo:.1}" stroke="black"/>"#, cx - 8.0, cx + 8.0);
        let _ = writeln!(s, r#"<line x1="{}" y1="{hi:.1}" x2="{}" y2="{hi:.1}" stroke="black"/>"#, cx - 8.0, cx + 8.0);
        let _ = writeln!(s, r#"<text x="{cx}" y="{:.1}" text-anchor="middle">{:.1}%</text>"#, y(stat.mean) - 6.0 - (y(stat.mean) - hi).max(0.0), stat.mean);
        let _ = writeln!(
            s,
            r#"<text x="{cx}" y="{}" text-anchor="end" transform="rotate(-30 {cx} {})">{}</text>"#,
            top + h + 18.0,
            top + h + 18.0,
            esc(name)
        );
    }
    let oy = y(report.oracle_bound_pct.mean);
    let _ = writeln!(s, r##"<line x1="{left}" y1="{oy:.1}" x2="{}" y2="{oy:.1}" stroke="#555" stroke-dasharray="6 4"/>"##, width - 20.0);
    s.push_str("</svg>\n");
    s
}
