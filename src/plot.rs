//! SVG figures, written by hand (no plotting dependency): the paper's "Examples of
//! trajectories" and its coverage comparison.
//!
//! [`trajectories`] (evaluation episodes) and [`trajectory_figure`] (any [`Panel`]s, e.g. a
//! flight's `trajectory.svg`) draw panels side by side on the unit map: each agent's path,
//! each target's path in grey with the steps where T1 and T2 were linked drawn over it in
//! green (T1) and red (T2), start and end markers, the communication range around the final
//! positions, a caption with the coverage as the report states it and, when the map's size in
//! metres is known, a scale bar. Labels never leave the canvas. [`coverage`] draws each policy's mean coverage with a ±1 std whisker against
//! the oracle upper bound.

use crate::eval::{Episode, Report, Trajectory};
use bridging::{Point, TaskConfig};
use std::fmt::Write;

const AGENT_COLORS: [&str; 8] = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"];
const T_COLORS: [&str; 2] = ["#2ca02c", "#d62728"];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// One trajectory panel: positions over time and, per position, whether T1 and T2 were linked.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Caption prefix, e.g. `scenario 3`; empty for none.
    pub label: String,
    /// Positions at every recorded time, `agents[t][i]` and `targets[t]` (`targets` may be
    /// empty when the targets' positions are unknown).
    pub trajectory: &'a Trajectory,
    /// Per recorded time (same length as `trajectory.agents`): were T1 and T2 linked there?
    /// The path segment that ends at a linked position is drawn in the target's colour.
    pub linked_at: Vec<bool>,
    /// The caption's figures: `linked` of `scored` `unit` (`steps`, `decisions`) and their
    /// percentage, exactly as the run's report states them.
    pub linked: usize,
    pub scored: usize,
    pub coverage_pct: f64,
    pub unit: &'static str,
}

impl Panel<'_> {
    fn caption(&self) -> String {
        let figures = format!("linked {} of {} {} ({:.1}%)", self.linked, self.scored, self.unit, self.coverage_pct);
        if self.label.is_empty() {
            figures
        } else {
            format!("{}: {figures}", self.label)
        }
    }
}

/// Trajectory panels for `episodes` (those with a recorded trajectory), titled by `policy`.
pub fn trajectories(policy: &str, episodes: &[(usize, &Episode)], task: &TaskConfig) -> String {
    let panels: Vec<Panel> = episodes
        .iter()
        .filter_map(|(index, ep)| {
            let traj = ep.trajectory.as_ref()?;
            // Position 0 is the start (not scored); position t is the state after step t.
            let linked_at = std::iter::once(false).chain(ep.linked.iter().copied()).collect();
            Some(Panel {
                label: format!("scenario {index}"),
                trajectory: traj,
                linked_at,
                linked: ep.linked.iter().filter(|&&l| l).count(),
                scored: ep.linked.len(),
                coverage_pct: ep.coverage_pct,
                unit: "steps",
            })
        })
        .collect();
    trajectory_figure(&format!("Trajectories: {policy}"), &panels, task, None)
}

/// Approximate width in pixels of `text` at `size` px in a sans-serif font (an upper bound
/// for Latin text: average glyphs are narrower than 0.6 em).
pub fn text_width(text: &str, size: f64) -> f64 {
    text.chars().count() as f64 * size * 0.6
}

/// A "nice" scale-bar length (1, 2 or 5 times a power of ten) of about a quarter of `extent`.
pub fn scale_bar_length(extent: f64) -> f64 {
    let raw = (extent / 4.0).max(f64::MIN_POSITIVE);
    let base = 10f64.powf(raw.log10().floor());
    [5.0, 2.0, 1.0].iter().map(|m| m * base).find(|&l| l <= raw).unwrap_or(base)
}

fn metres(m: f64) -> String {
    if m >= 1000.0 {
        format!("{} km", m / 1000.0)
    } else {
        format!("{m} m")
    }
}

/// The trajectory figure: `panels` side by side on the unit map. With `size_m` (the map's
/// east and north extent in metres) each panel keeps the map's aspect ratio and gets a scale
/// bar. Every label stays inside the canvas: captions and the scale bar sit below the panels,
/// outside the clipped map, and the node labels are kept inside their panel.
pub fn trajectory_figure(title: &str, panels: &[Panel], task: &TaskConfig, size_m: Option<[f64; 2]>) -> String {
    const PAD: f64 = 30.0;
    const TOP: f64 = 60.0;
    let panel_w = 360.0;
    let panel_h = match size_m {
        Some([e, n]) if e > 0.0 && n > 0.0 => (panel_w * n / e).clamp(120.0, 720.0),
        _ => panel_w,
    };
    let k_targets = panels.iter().filter_map(|p| p.trajectory.targets.first().map(Vec::len)).max().unwrap_or(2);
    let legend = if k_targets > 2 {
        "grey: target paths; green (T1, T3, ...), red (T2, T4, ...): all targets joined"
    } else {
        "grey: target paths; green (T1), red (T2): linked"
    };
    let legend2 = "○ start, ● end, dashed: comm range at the end";
    let captions: Vec<String> = panels.iter().map(Panel::caption).collect();
    let slot = captions.iter().map(|c| text_width(c, 12.0)).fold(panel_w, f64::max);
    let content = PAD + panels.len().max(1) as f64 * (slot + PAD);
    let width = content
        .max(2.0 * PAD + text_width(title, 15.0))
        .max(2.0 * PAD + text_width(legend, 12.0))
        .max(2.0 * PAD + text_width(legend2, 12.0))
        .ceil();
    let below = if size_m.is_some() { 46.0 } else { 26.0 };
    let height = (TOP + panel_h + below + PAD / 2.0).ceil();
    let mut s = svg_start(width, height, PAD, &esc(title));
    let _ = writeln!(s, r##"<text x="{PAD}" y="38" fill="#444">{}</text>"##, esc(legend));
    let _ = writeln!(s, r##"<text x="{PAD}" y="52" fill="#444">{}</text>"##, esc(legend2));
    for (k, p) in panels.iter().enumerate() {
        let traj = p.trajectory;
        let ox = PAD + k as f64 * (slot + PAD);
        let oy = TOP;
        let map = |q: Point| (ox + q.x * panel_w, oy + (1.0 - q.y) * panel_h);
        let _ = writeln!(s, r##"<rect x="{ox}" y="{oy}" width="{panel_w}" height="{panel_h}" fill="#fafafa" stroke="#333"/>"##);
        let _ = writeln!(s, r#"<clipPath id="map{k}"><rect x="{ox}" y="{oy}" width="{panel_w}" height="{panel_h}"/></clipPath><g clip-path="url(#map{k})">"#);
        let mut labels: Vec<(f64, f64, &str, String)> = Vec::new();
        // Targets: full path in grey, the steps that end linked in colour.
        // With K > 2 targets the two colours alternate (T1 green, T2 red, T3 green, ...).
        let n_targets = traj.targets.first().map_or(0, Vec::len);
        for j in 0..n_targets {
            let color = &T_COLORS[j % T_COLORS.len()];
            let pts: Vec<(f64, f64)> = traj.targets.iter().map(|t| map(t[j])).collect();
            polyline(&mut s, &pts, "#bbbbbb", 1.5, None);
            for (t, &l) in p.linked_at.iter().enumerate().take(pts.len()) {
                if !l {
                    continue;
                }
                if t == 0 {
                    let _ = writeln!(s, r#"<circle cx="{:.1}" cy="{:.1}" r="2" fill="{color}"/>"#, pts[0].0, pts[0].1);
                } else {
                    let (a, b) = (pts[t - 1], pts[t]);
                    let _ = writeln!(
                        s,
                        r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{color}" stroke-width="4" stroke-linecap="round"/>"#,
                        a.0, a.1, b.0, b.1
                    );
                }
            }
            let (ex, ey) = *pts.last().expect("non-empty");
            let r = task.comm_range * panel_w;
            let _ = writeln!(s, r#"<circle cx="{ex:.1}" cy="{ey:.1}" r="{r:.1}" fill="{color}" fill-opacity="0.06" stroke="{color}" stroke-dasharray="3 3"/>"#);
            let _ = writeln!(s, r#"<rect x="{:.1}" y="{:.1}" width="8" height="8" fill="{color}"/>"#, ex - 4.0, ey - 4.0);
            labels.push((ex + 6.0, ey - 6.0, color, format!("T{}", j + 1)));
        }
        let n = traj.agents.first().map_or(0, Vec::len);
        for i in 0..n {
            let color = AGENT_COLORS[i % AGENT_COLORS.len()];
            let pts: Vec<(f64, f64)> = traj.agents.iter().map(|a| map(a[i])).collect();
            polyline(&mut s, &pts, color, 1.8, None);
            let (sx, sy) = pts[0];
            let _ = writeln!(s, r#"<circle cx="{sx:.1}" cy="{sy:.1}" r="3" fill="none" stroke="{color}"/>"#);
            let (ex, ey) = *pts.last().expect("non-empty");
            let _ = writeln!(s, r#"<circle cx="{ex:.1}" cy="{ey:.1}" r="4" fill="{color}"/>"#);
            labels.push((ex + 5.0, ey + 12.0, color, format!("A{}", i + 1)));
        }
        s.push_str("</g>\n");
        // Node labels outside the clip, moved inside the panel where they would cross its edge.
        for (x, y, color, text) in labels {
            let w = text_width(&text, 12.0);
            let x = x.clamp(ox + 2.0, ox + panel_w - w - 2.0);
            let y = y.clamp(oy + 12.0, oy + panel_h - 3.0);
            let _ = writeln!(s, r#"<text x="{x:.1}" y="{y:.1}" fill="{color}">{text}</text>"#);
        }
        let cy = oy + panel_h + 18.0;
        let _ = writeln!(s, r#"<text x="{ox}" y="{cy}">{}</text>"#, esc(&captions[k]));
        if let Some([east, _]) = size_m.filter(|[e, n]| *e > 0.0 && *n > 0.0) {
            let len = scale_bar_length(east);
            let px = len / east * panel_w;
            let by = cy + 16.0;
            let _ = writeln!(
                s,
                r##"<g stroke="#333" stroke-width="1.5"><line x1="{ox}" y1="{by}" x2="{:.1}" y2="{by}"/><line x1="{ox}" y1="{}" x2="{ox}" y2="{}"/><line x1="{:.1}" y1="{}" x2="{:.1}" y2="{}"/></g>"##,
                ox + px,
                by - 4.0,
                by + 4.0,
                ox + px,
                by - 4.0,
                ox + px,
                by + 4.0
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{}">{} (map {} x {})</text>"#,
                ox + px + 6.0,
                by + 4.0,
                metres(len),
                metres(east),
                metres(size_m.map_or(0.0, |m| m[1]))
            );
        }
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
    let top = 50.0;
    let h = 300.0;
    let n = report.results.len() + 1;
    // Policy names are drawn under their bars rotated by 30 degrees, ending at the bar's centre:
    // a name of width w and height h reaches w cos 30 + h sin 30 to the left and w sin 30 down.
    // Margins make room.
    let names: Vec<&str> = report.results.iter().map(|r| r.policy.as_str()).chain(std::iter::once("oracle bound")).collect();
    let (cos30, sin30) = (3f64.sqrt() / 2.0, 0.5);
    let left = names
        .iter()
        .enumerate()
        .map(|(k, name)| text_width(name, 12.0) * cos30 + 12.0 * sin30 + 4.0 - (gap / 2.0 + k as f64 * (bar + gap) + bar / 2.0))
        .fold(60.0, f64::max)
        .ceil();
    let longest = names.iter().map(|name| text_width(name, 12.0)).fold(0.0, f64::max);
    let title = format!("Time-step coverage over {} scenarios (seed {}, {} agents)", report.episodes, report.seed, report.agents);
    let width = (left + n as f64 * (bar + gap) + 20.0).max(left + text_width(&title, 15.0) + 20.0).ceil();
    let height = (top + h + 18.0 + longest * sin30 + 12.0 + 16.0).max(top + h + 80.0).ceil();
    let y = |pct: f64| top + h * (1.0 - pct.clamp(0.0, 100.0) / 100.0);
    let mut s = svg_start(width, height, left, &esc(&title));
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


/// A run's trajectory figure from its decisions' positions (`(agents, targets, linked)` per
/// decision) and the report's figures: what `swarmctl fly`/`sim` draw into the run directory, for `swarmctl replay
/// --svg`, which has the record but not the flight.
pub fn trajectory_figure_of(title: &str, trajectory: &[(Vec<bridging::Point>, Vec<bridging::Point>, bool)], linked: usize, decisions: usize, coverage_pct: f64, task: &bridging::TaskConfig, size_m: [f64; 2]) -> String {
    let mut traj = crate::eval::Trajectory { agents: Vec::new(), targets: Vec::new() };
    let mut linked_at = Vec::new();
    for (a, t, l) in trajectory {
        traj.agents.push(a.clone());
        traj.targets.push(t.clone());
        linked_at.push(*l);
    }
    if traj.agents.is_empty() {
        traj.agents.push(task.agent_starts.clone());
        linked_at.push(false);
    }
    let panel = Panel { label: String::new(), trajectory: &traj, linked_at, linked, scored: decisions, coverage_pct, unit: "decisions" };
    trajectory_figure(title, &[panel], task, Some(size_m))
}


/// A policy's name as a file or folder name: letters, digits and `-` kept, anything else `_`
/// (`policies/dgn` -> `policies_dgn`). The plots' file names and `sim --episodes`' folders.
pub fn file_name_of(policy: &str) -> String {
    policy.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (x, y, font size, anchor, content) of every `<text>` element, and the viewBox size.
    pub(crate) fn texts(svg: &str) -> (f64, f64, Vec<(f64, f64, f64, String, String)>) {
        let attr = |tag: &str, name: &str| -> Option<String> {
            let key = format!(" {name}=\"");
            let i = tag.find(&key)? + key.len();
            Some(tag[i..i + tag[i..].find('"')?].to_string())
        };
        let head = &svg[..svg.find('>').expect("svg tag")];
        let vb: Vec<f64> = attr(head, "viewBox").expect("viewBox").split(' ').map(|v| v.parse().expect("number")).collect();
        let default_size: f64 = attr(head, "font-size").map_or(12.0, |v| v.parse().expect("number"));
        let mut out = Vec::new();
        let mut rest = svg;
        while let Some(i) = rest.find("<text ") {
            let tag_end = i + rest[i..].find('>').expect("tag end");
            let close = tag_end + rest[tag_end..].find("</text>").expect("closed");
            let tag = &rest[i..tag_end];
            let num = |n: &str| attr(tag, n).map(|v| v.parse::<f64>().expect("number"));
            out.push((
                num("x").expect("x"),
                num("y").expect("y"),
                num("font-size").unwrap_or(default_size),
                attr(tag, "text-anchor").unwrap_or_else(|| "start".into()),
                rest[tag_end + 1..close].to_string(),
            ));
            rest = &rest[close..];
        }
        (vb[2], vb[3], out)
    }

    fn assert_texts_inside(svg: &str) {
        let (w, h, texts) = texts(svg);
        for (x, y, size, anchor, content) in texts {
            let tw = text_width(&content.replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"), size);
            let (left, right) = match anchor.as_str() {
                "end" => (x - tw, x),
                "middle" => (x - tw / 2.0, x + tw / 2.0),
                _ => (x, x + tw),
            };
            assert!(left >= 0.0 && right <= w && y - size >= 0.0 && y <= h, "{content:?} at ({x}, {y}) leaves the {w}x{h} canvas");
        }
    }

    fn one_flight(targets_end: [Point; 2]) -> Trajectory {
        let n = 100;
        let mut t = Trajectory { agents: Vec::new(), targets: Vec::new() };
        for k in 0..n {
            let f = k as f64 / (n - 1) as f64;
            t.agents.push(vec![Point { x: 0.1 + 0.3 * f, y: 0.42 }, Point { x: 0.1 + 0.4 * f, y: 0.52 }, Point { x: 0.1 + 0.5 * f, y: 0.99 }]);
            let lerp = |a: f64, b: f64| a + (b - a) * f;
            t.targets.push(vec![
                Point { x: lerp(0.2, targets_end[0].x), y: lerp(0.3, targets_end[0].y) },
                Point { x: lerp(0.8, targets_end[1].x), y: lerp(0.7, targets_end[1].y) },
            ]);
        }
        t
    }

    #[test]
    fn the_caption_states_the_given_counts_outside_the_clipped_map() {
        let traj = one_flight([Point { x: 0.2, y: 0.3 }, Point { x: 0.9, y: 1.0 }]);
        let mut linked_at = vec![true; 100];
        for l in linked_at.iter_mut().take(12) {
            *l = false;
        }
        let panel = Panel { label: String::new(), trajectory: &traj, linked_at, linked: 88, scored: 100, coverage_pct: 88.0, unit: "decisions" };
        let svg = trajectory_figure("Trajectories: paper-3-agents (heuristic)", &[panel], &TaskConfig::paper(3), Some([2000.0, 2000.0]));
        let caption = svg.find("linked 88 of 100 decisions (88.0%)").expect("caption");
        // Every clipped group opened before the caption is closed before it.
        assert_eq!(svg[..caption].matches("<g clip-path").count(), svg[..caption].matches("</g>").count(), "caption inside a clipped group");
        assert!(svg.contains(">500 m (map 2 km x 2 km)</text>"), "{svg}");
        assert_texts_inside(&svg);
        // No empty right part: the canvas is the panel and its margins (or the title's width).
        let (w, _, _) = texts(&svg);
        assert!(w <= 30.0 + 360.0 + 30.0 + 1.0, "canvas {w} px wide for one 360 px panel");
    }

    #[test]
    fn labels_at_the_map_edges_stay_inside_their_panel() {
        // T2 ends in the top right corner, A3 on the top edge: their labels would be cut.
        let traj = one_flight([Point { x: 0.0, y: 0.0 }, Point { x: 1.0, y: 1.0 }]);
        let panel = Panel { label: "scenario 0".into(), trajectory: &traj, linked_at: vec![false; 100], linked: 0, scored: 99, coverage_pct: 0.0, unit: "steps" };
        let svg = trajectory_figure("Trajectories: heuristic", &[panel], &TaskConfig::paper(3), None);
        assert_texts_inside(&svg);
        let (_, _, texts) = texts(&svg);
        for (x, y, size, _, content) in texts.iter().filter(|t| t.4 == "T2" || t.4 == "T1" || t.4.starts_with('A')) {
            assert!(*x >= 30.0 && x + text_width(content, *size) <= 30.0 + 360.0, "{content} at x {x}");
            assert!(y - size >= 60.0 && *y <= 60.0 + 360.0, "{content} at y {y}");
        }
    }

    #[test]
    fn eval_panels_caption_each_scenario_with_the_episode_counts() {
        let traj = one_flight([Point { x: 0.5, y: 0.5 }, Point { x: 0.6, y: 0.6 }]);
        let linked: Vec<bool> = (0..99).map(|t| t % 3 != 0).collect();
        let ep = Episode { coverage_pct: 100.0 * 66.0 / 99.0, total_return: 0.0, pairs_pct: 100.0 * 66.0 / 99.0, linked, faults: 0, trajectory: Some(traj) };
        let svg = trajectories("heuristic & co", &[(0, &ep), (1, &ep), (2, &ep)], &TaskConfig::paper(3));
        assert!(svg.contains("scenario 2: linked 66 of 99 steps (66.7%)"), "{svg}");
        assert!(svg.contains("heuristic &amp; co"));
        assert_texts_inside(&svg);
        let (w, _, _) = texts(&svg);
        assert!(w <= 30.0 + 3.0 * 390.0 + 1.0, "canvas {w} px for three panels");
    }

    #[test]
    fn a_flight_without_decisions_draws_the_bases_only() {
        let traj = Trajectory { agents: vec![TaskConfig::paper(3).agent_starts.clone()], targets: Vec::new() };
        let panel = Panel { label: String::new(), trajectory: &traj, linked_at: vec![false], linked: 0, scored: 0, coverage_pct: 0.0, unit: "decisions" };
        let svg = trajectory_figure("Trajectories: x (hold)", &[panel], &TaskConfig::paper(3), Some([1500.0, 750.0]));
        assert!(svg.contains("linked 0 of 0 decisions"));
        assert!(!svg.contains(">T1<"));
        assert!(svg.contains(r#"height="180""#), "the panel keeps the map's 2:1 aspect");
        assert_texts_inside(&svg);
    }

    #[test]
    fn the_coverage_chart_keeps_long_rotated_policy_names_and_its_title_on_the_canvas() {
        let task = TaskConfig::paper(3);
        let plan = crate::eval::Plan::protocol(task.clone(), 2, 0, 0);
        let policies = ["heuristic-paper-literal", "hold"].iter().map(|p| crate::policies::builtin(p).expect("built-in")).collect();
        let report = crate::eval::evaluate(&plan, policies, |_, _| {});
        let svg = coverage(&report);
        let (w, h, texts) = texts(&svg);
        for (x, y, size, anchor, content) in texts {
            let tw = text_width(&content, size);
            let rotated = svg.contains(&format!(r#"transform="rotate(-30 {x} {y})">{content}<"#));
            let (l, r) = match anchor.as_str() {
                "end" => (x - tw, x),
                "middle" => (x - tw / 2.0, x + tw / 2.0),
                _ => (x, x + tw),
            };
            // Corners of the text's box, rotated by -30 degrees about (x, y) when it is.
            let (c, sn) = if rotated { (3f64.sqrt() / 2.0, -0.5) } else { (1.0, 0.0) };
            for (cx, cy) in [(l, y - size), (r, y - size), (l, y), (r, y)] {
                let (dx, dy) = (cx - x, cy - y);
                let (px, py) = (x + dx * c - dy * sn, y + dx * sn + dy * c);
                assert!(px >= 0.0 && px <= w && py >= 0.0 && py <= h, "{content:?} reaches ({px:.0}, {py:.0}) outside the {w}x{h} canvas");
            }
        }
    }

    #[test]
    fn scale_bars_are_round_numbers_near_a_quarter_of_the_map() {
        assert_eq!(scale_bar_length(2000.0), 500.0);
        assert_eq!(scale_bar_length(1000.0), 200.0);
        assert_eq!(scale_bar_length(300.0), 50.0);
        assert_eq!(scale_bar_length(45.0), 10.0);
        assert_eq!(metres(500.0), "500 m");
        assert_eq!(metres(2500.0), "2.5 km");
    }
}
