//! Progress of `swarmctl eval` on stderr.
//!
//! On a terminal: a bar that redraws in place. Anywhere else (a file, a pipe, a CI log): plain
//! lines, as cargo and pip print them there: one when a policy is done and, while one runs, one
//! every few seconds, so a long evaluation is never silent.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// How often a plain line is printed while a policy runs.
pub const LINE_EVERY: Duration = Duration::from_secs(5);

/// The evaluation's progress reporter.
pub enum EvalProgress {
    Bar(indicatif::ProgressBar),
    Lines(Lines<std::io::Stderr>),
}

impl EvalProgress {
    /// A bar when stderr is a terminal, plain lines otherwise; `policies` policies of
    /// `episodes` episodes each.
    pub fn stderr(policies: usize, episodes: usize) -> EvalProgress {
        let total = (policies * episodes) as u64;
        if std::io::stderr().is_terminal() {
            let bar = indicatif::ProgressBar::with_draw_target(Some(total), indicatif::ProgressDrawTarget::stderr());
            bar.set_style(
                indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} episodes {msg} ({eta})")
                    .expect("static template")
                    .progress_chars("=> "),
            );
            bar.set_prefix("eval");
            EvalProgress::Bar(bar)
        } else {
            EvalProgress::Lines(Lines::new(std::io::stderr(), policies, episodes, LINE_EVERY))
        }
    }

    /// After an episode: `done` of `policy`'s episodes are done.
    pub fn tick(&mut self, policy: &str, done: usize) {
        match self {
            EvalProgress::Bar(bar) => {
                bar.set_message(policy.to_string());
                bar.inc(1);
            }
            EvalProgress::Lines(l) => l.tick(policy, done),
        }
    }

    pub fn finish(self) {
        if let EvalProgress::Bar(bar) = self {
            bar.finish_and_clear();
        }
    }
}

/// Plain progress lines on `out`.
pub struct Lines<W: Write> {
    out: W,
    policies: usize,
    episodes: usize,
    every: Duration,
    started: Instant,
    policy_started: Instant,
    last_line: Instant,
    policies_done: usize,
}

impl<W: Write> Lines<W> {
    pub fn new(out: W, policies: usize, episodes: usize, every: Duration) -> Lines<W> {
        let now = Instant::now();
        Lines { out, policies, episodes, every, started: now, policy_started: now, last_line: now, policies_done: 0 }
    }

    pub fn tick(&mut self, policy: &str, done: usize) {
        let now = Instant::now();
        if done == self.episodes {
            self.policies_done += 1;
            let _ = writeln!(
                self.out,
                "eval: {policy}: {} episodes done in {:.1} s ({} of {} policies, {:.1} s in all)",
                self.episodes,
                now.duration_since(self.policy_started).as_secs_f64(),
                self.policies_done,
                self.policies,
                now.duration_since(self.started).as_secs_f64()
            );
            self.policy_started = now;
            self.last_line = now;
        } else if now.duration_since(self.last_line) >= self.every {
            let _ = writeln!(
                self.out,
                "eval: {policy}: {done}/{} episodes ({} of {} policies done, {:.0} s)",
                self.episodes,
                self.policies_done,
                self.policies,
                now.duration_since(self.started).as_secs_f64()
            );
            self.last_line = now;
        }
        let _ = self.out.flush();
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}


/// The live status: on a terminal, a status line redrawn in place; elsewhere (a file, a
/// pipe, CI) a plain line every 10 s and at every stage change, as cargo and pip print.
/// Nothing with `quiet` or `json`. `fly`, `sim` and `monitor` show their status through it.
pub fn status_sink(quiet: bool, json: bool) -> (indicatif::ProgressBar, crate::flight::StatusSink) {
    use std::io::IsTerminal;
    let tty = std::io::stderr().is_terminal();
    let show = !(quiet || json);
    let bar = indicatif::ProgressBar::with_draw_target(None, if show && tty { indicatif::ProgressDrawTarget::stderr() } else { indicatif::ProgressDrawTarget::hidden() });
    let status_bar = bar.clone();
    let mut last_plain: Option<(std::time::Instant, String)> = None;
    let status: crate::flight::StatusSink = Box::new(move |line: &str| {
        if tty {
            status_bar.set_message(line.to_string());
            return;
        }
        if !show {
            return;
        }
        let stage = line.split(" |").next().unwrap_or("").to_string();
        let due = match &last_plain {
            None => true,
            Some((at, st)) => at.elapsed() >= std::time::Duration::from_secs(10) || *st != stage,
        };
        if due {
            eprintln!("swarmctl: {line}");
            last_plain = Some((std::time::Instant::now(), stage));
        }
    });
    bar.set_style(indicatif::ProgressStyle::with_template("{spinner} {msg}").expect("static template"));
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    (bar, status)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_per_policy_done_and_periodic_lines_while_it_runs() {
        // every = 0: a line after every episode.
        let mut l = Lines::new(Vec::new(), 2, 3, Duration::ZERO);
        for p in ["heuristic", "hold"] {
            for done in 1..=3 {
                l.tick(p, done);
            }
        }
        let out = String::from_utf8(l.into_inner()).expect("utf-8");
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 6, "{out}");
        assert!(lines[0].starts_with("eval: heuristic: 1/3 episodes (0 of 2 policies done, "), "{out}");
        assert!(lines[2].starts_with("eval: heuristic: 3 episodes done in "), "{out}");
        assert!(lines[2].contains("(1 of 2 policies, "), "{out}");
        assert!(lines[5].starts_with("eval: hold: 3 episodes done in ") && lines[5].contains("(2 of 2 policies, "), "{out}");
        assert!(!out.contains('\x1b') && !out.contains('\r'), "plain lines only");
    }

    #[test]
    fn a_quick_policy_prints_only_its_done_line() {
        let mut l = Lines::new(Vec::new(), 1, 100, Duration::from_secs(3600));
        for done in 1..=100 {
            l.tick("random", done);
        }
        let out = String::from_utf8(l.into_inner()).expect("utf-8");
        assert_eq!(out.lines().count(), 1, "{out}");
        assert!(out.starts_with("eval: random: 100 episodes done in "));
    }
}
