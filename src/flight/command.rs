//! Commands to one vehicle, tracked to their `COMMAND_ACK`.
//!
//! One command is in flight per vehicle at a time (as a GCS does with ArduPilot). An ACK
//! counts only if it answers that command and is addressed to this controller
//! (`target_system`/`target_component`, zero meaning "any", as older autopilots send);
//! `IN_PROGRESS` extends the wait; no answer within the ACK timeout re-sends the command with
//! `confirmation` incremented, up to the retry limit. The tracker only keeps the books: the
//! hub sends the frames it asks for, and the supervisor reads [`Outcome`]s.

#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::{MavCmd, MavResult, COMMAND_ACK_DATA};
use std::time::Duration;
use tokio::time::Instant;

/// How a command ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Accepted,
    /// Refused with this result; `TEMPORARILY_REJECTED` and `FAILED` may pass on a later try.
    Refused(MavResult),
    TimedOut,
}

impl Outcome {
    /// Whether asking again later may succeed (ArduPilot answers FAILED while its prearm
    /// checks fail, TEMPORARILY_REJECTED while busy).
    pub fn is_transient(&self) -> bool {
        matches!(self, Outcome::Refused(MavResult::MAV_RESULT_FAILED | MavResult::MAV_RESULT_TEMPORARILY_REJECTED))
    }

    pub fn describe(&self) -> String {
        match self {
            Outcome::Accepted => "accepted".into(),
            Outcome::Refused(r) => format!("{r:?}"),
            Outcome::TimedOut => "no COMMAND_ACK".into(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Pending {
    pub command: MavCmd,
    pub params: [f32; 7],
    pub confirmation: u8,
    pub deadline: Instant,
}

/// The command books of one vehicle.
#[derive(Debug, Default)]
pub struct Tracker {
    pub pending: Option<Pending>,
    /// The last finished command and how it ended, until the supervisor takes it.
    pub outcome: Option<(MavCmd, Outcome)>,
    /// When the last command (or retry) was sent: telemetry older than this says nothing
    /// about its effect.
    pub last_sent: Option<Instant>,
    pub sent: u32,
    pub retries: u32,
}

/// The frame to send: a command and its confirmation counter.
#[derive(Debug, Clone, Copy)]
pub struct Send {
    pub command: MavCmd,
    pub params: [f32; 7],
    pub confirmation: u8,
}

impl Tracker {
    pub fn busy(&self) -> bool {
        self.pending.is_some()
    }

    /// Starts `command` (replacing any pending one); returns the frame to send.
    pub fn start(&mut self, command: MavCmd, params: [f32; 7], now: Instant, ack_timeout: Duration) -> Send {
        self.pending = Some(Pending { command, params, confirmation: 0, deadline: now + ack_timeout });
        self.outcome = None;
        self.sent += 1;
        self.last_sent = Some(now);
        Send { command, params, confirmation: 0 }
    }

    /// Takes an ACK from the vehicle. `gcs` is this controller's (sysid, compid). Returns
    /// false if the ACK answers nothing pending here (another GCS's, a stale or forged one).
    pub fn on_ack(&mut self, ack: &COMMAND_ACK_DATA, gcs: (u8, u8), now: Instant, in_progress_wait: Duration) -> bool {
        let Some(p) = self.pending.as_mut() else { return false };
        if ack.command != p.command {
            return false;
        }
        // ArduPilot fills target_system/component with the requester's ids; 0 is "unknown".
        let to_us = (ack.target_system == 0 || ack.target_system == gcs.0) && (ack.target_component == 0 || ack.target_component == gcs.1);
        if !to_us {
            return false;
        }
        match ack.result {
            MavResult::MAV_RESULT_IN_PROGRESS => p.deadline = now + in_progress_wait,
            MavResult::MAV_RESULT_ACCEPTED => {
                self.outcome = Some((p.command, Outcome::Accepted));
                self.pending = None;
            }
            r => {
                self.outcome = Some((p.command, Outcome::Refused(r)));
                self.pending = None;
            }
        }
        true
    }

    /// At `now`: the retry to send, if the pending command is due one. After `retries`
    /// retries the command times out (its outcome becomes [`Outcome::TimedOut`]) and
    /// `Err(tries)` says how many frames were sent.
    pub fn pump(&mut self, now: Instant, retries: u8, ack_timeout: Duration) -> Result<Option<Send>, u8> {
        let Some(p) = self.pending.as_mut() else { return Ok(None) };
        if now < p.deadline {
            return Ok(None);
        }
        if p.confirmation >= retries {
            let tries = p.confirmation + 1;
            self.outcome = Some((p.command, Outcome::TimedOut));
            self.pending = None;
            return Err(tries);
        }
        p.confirmation += 1;
        p.deadline = now + ack_timeout;
        self.retries += 1;
        self.last_sent = Some(now);
        Ok(Some(Send { command: p.command, params: p.params, confirmation: p.confirmation }))
    }

    /// Whether the pending command has been resent at least once (its first ACK is lost).
    pub fn retried(&self) -> bool {
        self.pending.as_ref().is_some_and(|p| p.confirmation > 0)
    }

    /// The pending command took effect (the vehicle's telemetry shows it): stop waiting for
    /// its ACK, which a lossy link may have lost.
    pub fn settle(&mut self) {
        if let Some(p) = self.pending.take() {
            self.outcome = Some((p.command, Outcome::Accepted));
        }
        self.outcome = None;
    }

    /// Takes the outcome of the last finished command.
    pub fn take_outcome(&mut self) -> Option<(MavCmd, Outcome)> {
        self.outcome.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ack(command: MavCmd, result: MavResult, target: (u8, u8)) -> COMMAND_ACK_DATA {
        COMMAND_ACK_DATA { command, result, target_system: target.0, target_component: target.1, ..Default::default() }
    }

    #[tokio::test(start_paused = true)]
    async fn an_ack_for_another_ground_station_does_not_settle_our_command() {
        let mut t = Tracker::default();
        let now = Instant::now();
        t.start(MavCmd::MAV_CMD_DO_SET_MODE, [0.0; 7], now, Duration::from_secs(1));
        assert!(!t.on_ack(&ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_FAILED, (254, 190)), (255, 190), now, Duration::ZERO));
        assert!(!t.on_ack(&ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, MavResult::MAV_RESULT_ACCEPTED, (255, 190)), (255, 190), now, Duration::ZERO));
        assert!(t.busy());
        assert!(t.on_ack(&ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED, (255, 0)), (255, 190), now, Duration::ZERO));
        assert_eq!(t.take_outcome(), Some((MavCmd::MAV_CMD_DO_SET_MODE, Outcome::Accepted)));
    }

    #[tokio::test(start_paused = true)]
    async fn an_unanswered_command_is_retried_then_times_out() {
        let mut t = Tracker::default();
        let start = Instant::now();
        let to = Duration::from_secs(1);
        t.start(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], start, to);
        assert!(matches!(t.pump(start, 2, to), Ok(None)));
        let r1 = t.pump(start + to, 2, to).unwrap().unwrap();
        assert_eq!(r1.confirmation, 1);
        let r2 = t.pump(start + to * 2, 2, to).unwrap().unwrap();
        assert_eq!(r2.confirmation, 2);
        assert_eq!(t.pump(start + to * 3, 2, to).unwrap_err(), 3);
        assert_eq!(t.take_outcome(), Some((MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, Outcome::TimedOut)));
        assert_eq!(t.retries, 2);
    }

    #[test]
    fn failed_and_temporarily_rejected_are_transient_denied_is_not() {
        assert!(Outcome::Refused(MavResult::MAV_RESULT_FAILED).is_transient());
        assert!(Outcome::Refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED).is_transient());
        assert!(!Outcome::Refused(MavResult::MAV_RESULT_DENIED).is_transient());
        assert!(!Outcome::TimedOut.is_transient());
    }
}
