//! The decision worker: a policy computes its decisions off the event loop, on tokio's
//! blocking pool, from a snapshot of the world, while the hub goes on answering ACKs and
//! sending heartbeats and position targets.
//!
//! A [`Worker`] owns one policy. [`Worker::start`] moves the policy and a [`Job`] (the
//! world of one decision, and its graph when another worker already built it) into a
//! blocking task, which builds the neighborhood graph if needed, runs the policy and hands
//! both back with an [`Answer`]. While a job runs the worker is busy: a second job is refused
//! (the hub then counts the decision as late and asks the fallback). A policy that panics is
//! lost for the rest of the run ([`Worker::lost`]): the panic stays inside its task.
//!
//! Deadlines are not kept here: the hub waits for [`Worker::finished`] on its own clock and
//! goes on without the answer when the deadline passes; a late answer is discarded there.
//! Under tokio's paused clock (tests), a running blocking task holds the clock still, so a
//! policy that answers at once answers at the instant it was asked, on every run. An
//! `inline` worker (lockstep: [`super::Timing::inline_policy`]) computes on the calling
//! thread at [`Worker::start`] instead, and [`Worker::finished`] hands the answer over at
//! once: the order of one instant's events then does not depend on another thread's speed.

use bridging::{Action, Decision, Graph, Policy, TaskConfig, World};
use std::sync::Arc;
use std::time::Duration;
use tokio::task::JoinHandle;

/// One decision to compute.
pub struct Job {
    pub tick: usize,
    /// The world with the mission's K targets (the policy decides for all of them).
    pub world: Arc<World>,
    /// The world's neighborhood graph, if it was built already (for the fallback: the
    /// primary's graph); built by the worker otherwise.
    pub graph: Option<Arc<Graph>>,
    /// The world as measured, when the policy is shown another (its agents on their
    /// waypoints, [`super::decision::on_waypoints`]): the coverage is scored on this one.
    pub measured: Option<Arc<World>>,
}

/// What a worker computed for one [`Job`].
pub struct Answer {
    pub tick: usize,
    /// One decision per agent (entries of inactive agents are ignored).
    pub decisions: Vec<Decision>,
    pub graph: Arc<Graph>,
    /// Whether every target was joined to every other in the graph.
    pub linked: bool,
    /// The share of target pairs connected in the graph.
    pub pairs_connected: f64,
    /// The worker's own computing time (graph and policy), on the wall clock.
    pub compute: Duration,
}

type Running = JoinHandle<(Box<dyn Policy>, Answer)>;

/// One job: the graph if it was not built, the policy's decisions, the coverage figures.
fn compute(mut policy: Box<dyn Policy>, task: &TaskConfig, job: Job) -> (Box<dyn Policy>, Answer) {
    let started = std::time::Instant::now();
    let n = job.world.agents.len();
    let graph = job.graph.unwrap_or_else(|| Arc::new(job.world.graph(task.comm_range)));
    let (linked, pairs_connected) = match &job.measured {
        Some(m) => super::decision::joined(&m.graph(task.comm_range), m),
        None => super::decision::joined(&graph, &job.world),
    };
    let mut decisions: Vec<Decision> = vec![Ok(Action::HOLD); n];
    policy.decide(task, &job.world, &graph, &mut decisions);
    let answer = Answer { tick: job.tick, decisions, graph, linked, pairs_connected, compute: started.elapsed() };
    (policy, answer)
}

pub struct Worker {
    task: Arc<TaskConfig>,
    /// The policy while no job runs.
    idle: Option<Box<dyn Policy>>,
    running: Option<Running>,
    /// Computes on the calling thread; its answer waits here for [`Worker::finished`].
    inline: bool,
    done: Option<Result<(Box<dyn Policy>, Answer), String>>,
    /// Why the policy is gone (it panicked), if it is.
    lost: Option<String>,
}

impl Worker {
    pub fn new(policy: Box<dyn Policy>, task: Arc<TaskConfig>, inline: bool) -> Worker {
        Worker { task, idle: Some(policy), running: None, inline, done: None, lost: None }
    }

    pub fn is_running(&self) -> bool {
        self.running.is_some() || self.done.is_some()
    }

    /// Why the policy can no longer decide (it panicked), if so.
    pub fn lost(&self) -> Option<&str> {
        self.lost.as_deref()
    }

    /// Starts `job`; false (nothing started) when a job is still running or the policy is lost.
    pub fn start(&mut self, job: Job) -> bool {
        let Some(policy) = self.idle.take() else { return false };
        let task = self.task.clone();
        if self.inline {
            let done = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| compute(policy, &task, job)));
            self.done = Some(done.map_err(|_| "the policy panicked".to_string()));
            return true;
        }
        self.running = Some(tokio::task::spawn_blocking(move || compute(policy, &task, job)));
        true
    }

    /// Resolves when the running job ends (never, while none runs): its answer, with the
    /// policy back in the worker, or `None` when the policy panicked (it is lost). Safe to
    /// cancel: a job that has not ended stays running.
    pub async fn finished(&mut self) -> Option<Answer> {
        match self.done.take() {
            Some(Ok((policy, answer))) => {
                self.idle = Some(policy);
                return Some(answer);
            }
            Some(Err(why)) => {
                self.lost = Some(why);
                return None;
            }
            None => {}
        }
        let Some(running) = self.running.as_mut() else { return std::future::pending().await };
        let ended = running.await;
        self.running = None;
        match ended {
            Ok((policy, answer)) => {
                self.idle = Some(policy);
                Some(answer)
            }
            Err(e) => {
                let why = if e.is_panic() { "the policy panicked".to_string() } else { format!("the policy's task ended: {e}") };
                self.lost = Some(why);
                None
            }
        }
    }
}
