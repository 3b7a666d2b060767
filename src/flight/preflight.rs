//! Preflight: whether every vehicle is heard and ready, and whether each agent's GCS failsafe
//! would see this controller; what is missing, worded for the report when the preflight
//! times out or refuses. The hub runs [`Hub::preflight_step`] on every tick of the preflight
//! stage; the per-vehicle readiness rules are the supervisor's ([`super::supervisor`]).

use super::autopilot::Autopilot;
use super::vehicle::Phase;
use super::{EndCause, Hub, Stage};
use mav_signing::Rejection;
use std::sync::atomic::Ordering::Relaxed;
use tokio::time::Instant;

impl Hub {
    /// Preflight: what is missing, and whether the GCS failsafe would see this controller.
    fn preflight_gaps(&self, now: Instant) -> Vec<String> {
        let cx = self.ctx(now);
        self.vehicles
            .iter()
            .filter(|v| v.phase != Phase::Ready)
            .map(|v| {
                let mut why = cx.not_ready(v).unwrap_or_else(|| "not ready".into());
                let refused = self.cfg.links.get(v.link).map_or(0, |l| l.stats.rejected_signing_by_sysid[v.id.sysid as usize].load(Relaxed));
                if v.tel.heard.is_none() && refused > 0 {
                    why = format!("never heard: {refused} frames claiming it refused by signing ({})", self.signing_reasons(v.link));
                }
                format!("{} ({why})", v.id)
            })
            .collect()
    }

    /// The signing refusals of link `link`, as "N unsigned, M bad_signature" (wrong key?).
    fn signing_reasons(&self, link: usize) -> String {
        let Some(l) = self.cfg.links.get(link) else { return String::new() };
        let parts: Vec<String> = Rejection::ALL
            .iter()
            .filter_map(|r| {
                let n = l.stats.rejected_signing[r.index()].load(Relaxed);
                (n > 0).then(|| format!("{n} {}", r.name()))
            })
            .collect();
        let hint = if l.stats.rejected_signing[Rejection::BadSignature.index()].load(Relaxed) > 0 {
            ": a bad signature means another key"
        } else if l.stats.rejected_signing[Rejection::Unsigned.index()].load(Relaxed) > 0 {
            ": is signing set up on the vehicle?"
        } else {
            ""
        };
        format!("on {}: {}{hint}", l.name, parts.join(", "))
    }

    /// Agents whose GCS failsafe would not see this controller (first), and agents that did
    /// not report the parameters to tell (second). PX4 counts any GCS's heartbeat as its data
    /// link (no GCS id to match), so a PX4 agent is only checked for having reported its
    /// data-link and offboard-loss actions (NAV_DLL_ACT, COM_OBL_RC_ACT).
    fn gcs_failsafe_problems(&self) -> (Vec<String>, Vec<String>) {
        let gcs = self.cfg.mission.gcs_sysid as f32;
        let mut problems = Vec::new();
        let mut unknown = Vec::new();
        for &v in &self.agents {
            let veh = &self.vehicles[v];
            let p = &veh.tel.params;
            if veh.ap() == Autopilot::Px4 {
                if !(p.contains_key("NAV_DLL_ACT") && p.contains_key("COM_OBL_RC_ACT")) {
                    unknown.push(format!("{}: did not report NAV_DLL_ACT and COM_OBL_RC_ACT: cannot tell what it does when this controller is lost", veh.id));
                }
                continue;
            }
            let fs = p.get("FS_GCS_ENABLE").copied();
            let my_gcs = p.get("MAV_GCS_SYSID").or_else(|| p.get("SYSID_MYGCS")).copied();
            match (fs, my_gcs) {
                (Some(fs), Some(id)) if fs != 0.0 && id != gcs => problems.push(format!(
                    "{}: FS_GCS_ENABLE={fs} but its GCS sysid (MAV_GCS_SYSID/SYSID_MYGCS) is {id}, not this controller's {gcs}: its GCS failsafe would not see this controller",
                    veh.id
                )),
                (Some(_), Some(_)) => {}
                _ => unknown.push(format!("{}: did not report FS_GCS_ENABLE and MAV_GCS_SYSID/SYSID_MYGCS: cannot tell whether its GCS failsafe sees this controller", veh.id)),
            }
        }
        (problems, unknown)
    }

    /// One tick of the preflight stage: on to the launch once every vehicle is ready (or,
    /// with `--allow-missing`, at the timeout with every target and some agent ready) and the
    /// GCS failsafe check allows it; the end (refused) otherwise.
    pub(super) fn preflight_step(&mut self, now: Instant) {
        // An agent that runs another autopilot than the mission pins is refused at once: no
        // waiting makes it the right one.
        let wrong: Vec<String> = self.agents.iter().filter_map(|&v| self.vehicles[v].autopilot_mismatch().map(|why| format!("{}: {why}", self.vehicles[v].id))).collect();
        if !wrong.is_empty() {
            return self.begin_end(now, EndCause::PreflightRefused(format!("wrong autopilot: {}", wrong.join("; "))));
        }
        // Only the vehicles' phases on every tick: what is missing is worded (a string per
        // vehicle) only when the preflight times out.
        let go = self.vehicles.iter().all(|v| v.phase == Phase::Ready);
        if !go && now.duration_since(self.start) > self.timing.preflight_timeout {
            let gaps = self.preflight_gaps(now);
            let agents_ok = self.count(|p| *p == Phase::Ready);
            let targets_ok = self.targets.iter().filter(|&&v| self.vehicles[v].phase == Phase::Ready).count();
            if !(self.cfg.allow_missing && agents_ok > 0 && targets_ok == self.targets.len()) {
                let why = format!("not ready after {:.0} s: {}", self.cfg.timing.preflight_timeout.as_secs_f64(), gaps.join(", "));
                return self.begin_end(now, EndCause::PreflightRefused(why));
            }
            tracing::warn!("flying without: {}", gaps.join(", "));
        } else if !go {
            return;
        }
        let (problems, unknown) = self.gcs_failsafe_problems();
        let waited = now.duration_since(self.start) > self.timing.heartbeat_period;
        let refuse = self.cfg.mission.supervision.refuse_unseen_gcs;
        let check = "GCS failsafe check (supervision.gcs_failsafe_check: refuse)";
        if refuse && !problems.is_empty() {
            self.begin_end(now, EndCause::PreflightRefused(format!("{check}: {}", problems.join("; "))));
        } else if refuse && !unknown.is_empty() && now.duration_since(self.start) > self.timing.preflight_timeout {
            self.begin_end(now, EndCause::PreflightRefused(format!("{check}: {}", unknown.join("; "))));
        } else if (unknown.is_empty() || waited) && !refuse || (refuse && unknown.is_empty()) {
            for p in &problems {
                tracing::warn!("{p}");
            }
            for p in &unknown {
                tracing::debug!("{p}");
            }
            for &v in &self.agents.clone() {
                let id = self.vehicles[v].id.to_string();
                for p in problems.iter().filter(|p| p.starts_with(&id)) {
                    self.vehicles[v].event(format!("preflight: {p}"));
                }
            }
            self.stage = Stage::Launch { since: now };
        }
    }
}
