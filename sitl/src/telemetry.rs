//! Which telemetry a vehicle sends, and when: the stream schedule.
//!
//! Each periodic message has an interval (from the defaults below, SET_MESSAGE_INTERVAL or
//! REQUEST_DATA_STREAM) and a next due time on the simulated clock, in integer microseconds
//! so that schedules are exact and reproducible. Vehicles start their schedules at staggered
//! phases so that a thousand of them do not all send in the same instant. This module only
//! decides *when*; [`crate::vehicle`] builds the messages.

use crate::autopilot::Autopilot;
use mavlink::dialects::ardupilotmega::MavDataStream;

/// The periodic messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Telemetry {
    Heartbeat,
    SysStatus,
    GpsRawInt,
    GlobalPositionInt,
    LocalPositionNed,
    Attitude,
    VfrHud,
    HomePosition,
    ExtendedSysState,
    EkfStatusReport,
    /// PX4's ESTIMATOR_STATUS (ArduPilot does not stream it).
    EstimatorStatus,
}

pub const ALL: [Telemetry; 11] = [
    Telemetry::Heartbeat,
    Telemetry::SysStatus,
    Telemetry::GpsRawInt,
    Telemetry::GlobalPositionInt,
    Telemetry::LocalPositionNed,
    Telemetry::Attitude,
    Telemetry::VfrHud,
    Telemetry::HomePosition,
    Telemetry::ExtendedSysState,
    Telemetry::EkfStatusReport,
    Telemetry::EstimatorStatus,
];

impl Telemetry {
    /// Whether `autopilot` streams this at all (SET_MESSAGE_INTERVAL refuses the others):
    /// ArduPilot sends EKF_STATUS_REPORT, PX4 ESTIMATOR_STATUS.
    pub fn streamed_by(self, autopilot: Autopilot) -> bool {
        !matches!((autopilot, self), (Autopilot::ArduPilot, Telemetry::EstimatorStatus) | (Autopilot::Px4, Telemetry::EkfStatusReport))
    }

    /// `autopilot`'s default rate of this, Hz (`None`: not streamed unasked). ArduPilot's are
    /// the SITL's defaults ([`Telemetry::default_hz`]). PX4 streams its default set without
    /// being asked, at the rates of mavlink_main.cpp's `configure_streams_to_default` for a
    /// link in MAVLINK_MODE_NORMAL (a telemetry radio, a GCS): GLOBAL_POSITION_INT 5 Hz,
    /// ATTITUDE 15 Hz, VFR_HUD 4 Hz, GPS_RAW_INT, LOCAL_POSITION_NED, SYS_STATUS and
    /// EXTENDED_SYS_STATE 1 Hz, ESTIMATOR_STATUS and HOME_POSITION 0.5 Hz (PX4 v1.15; its
    /// main branch has since raised GPS_RAW_INT to 5 Hz). GLOBAL_POSITION_INT comes only once
    /// the estimator has a global position (the vehicle's own rule, not the schedule's).
    pub fn default_hz_of(self, autopilot: Autopilot) -> Option<f64> {
        if !self.streamed_by(autopilot) {
            return None;
        }
        match (autopilot, self) {
            (Autopilot::Px4, Telemetry::GlobalPositionInt) => Some(5.0),
            (Autopilot::Px4, Telemetry::Attitude) => Some(15.0),
            (Autopilot::Px4, Telemetry::VfrHud) => Some(4.0),
            (Autopilot::Px4, Telemetry::GpsRawInt | Telemetry::LocalPositionNed | Telemetry::SysStatus | Telemetry::ExtendedSysState) => Some(1.0),
            (Autopilot::Px4, Telemetry::HomePosition | Telemetry::EstimatorStatus) => Some(0.5),
            (_, t) => Some(t.default_hz()),
        }
    }

    pub fn message_id(self) -> u32 {
        match self {
            Telemetry::Heartbeat => 0,
            Telemetry::SysStatus => 1,
            Telemetry::GpsRawInt => 24,
            Telemetry::GlobalPositionInt => 33,
            Telemetry::LocalPositionNed => 32,
            Telemetry::Attitude => 30,
            Telemetry::VfrHud => 74,
            Telemetry::HomePosition => 242,
            Telemetry::ExtendedSysState => 245,
            Telemetry::EkfStatusReport => 193,
            Telemetry::EstimatorStatus => 230,
        }
    }

    pub fn from_message_id(id: u32) -> Option<Telemetry> {
        ALL.iter().copied().find(|t| t.message_id() == id)
    }

    /// Default rate, Hz: position and attitude at 10 Hz (what the swarm controller needs),
    /// status at 1 Hz, the home position every 5 s.
    pub fn default_hz(self) -> f64 {
        match self {
            Telemetry::GlobalPositionInt | Telemetry::LocalPositionNed | Telemetry::Attitude => 10.0,
            Telemetry::GpsRawInt => 5.0,
            Telemetry::VfrHud => 4.0,
            Telemetry::Heartbeat
            | Telemetry::SysStatus
            | Telemetry::ExtendedSysState
            | Telemetry::EkfStatusReport
            | Telemetry::EstimatorStatus => 1.0,
            Telemetry::HomePosition => 0.2,
        }
    }

    /// ArduPilot's stream groups (the SRn_* parameters) for REQUEST_DATA_STREAM, as
    /// ArduCopter's GCS_Mavlink.cpp has them (EKF_STATUS_REPORT is in EXTRA3, EXTENDED_SYS_STATE
    /// is sent with SYS_STATUS).
    fn in_stream(self, stream: MavDataStream) -> bool {
        use MavDataStream::*;
        match stream {
            MAV_DATA_STREAM_ALL => {
                self != Telemetry::Heartbeat && self != Telemetry::HomePosition && self != Telemetry::EstimatorStatus
            }
            MAV_DATA_STREAM_EXTENDED_STATUS => {
                matches!(self, Telemetry::SysStatus | Telemetry::GpsRawInt | Telemetry::ExtendedSysState)
            }
            MAV_DATA_STREAM_POSITION => matches!(self, Telemetry::GlobalPositionInt | Telemetry::LocalPositionNed),
            MAV_DATA_STREAM_EXTRA1 => self == Telemetry::Attitude,
            MAV_DATA_STREAM_EXTRA2 => self == Telemetry::VfrHud,
            MAV_DATA_STREAM_EXTRA3 => self == Telemetry::EkfStatusReport,
            _ => false,
        }
    }
}

fn interval_us(hz: f64) -> Option<u64> {
    (hz > 0.0 && hz.is_finite()).then(|| (1e6 / hz).round().max(1000.0) as u64)
}

/// One vehicle's schedule.
#[derive(Debug, Clone)]
pub struct Schedule {
    autopilot: Autopilot,
    /// `None`: not sent.
    interval: [Option<u64>; ALL.len()],
    next: [u64; ALL.len()],
    /// No message is due before this (at most the earliest `next` of a message sent): most
    /// physics steps send nothing, and a thousand vehicles ask every step.
    earliest: u64,
}

impl Schedule {
    /// Default rates, first messages at `phase_us` into the schedule.
    pub fn new(phase_us: u64) -> Schedule {
        Schedule::starting_at(0, phase_us)
    }

    /// Default rates for a vehicle (re)booted at `boot_us`: first messages `phase_us` (modulo
    /// each interval) after it.
    pub fn starting_at(boot_us: u64, phase_us: u64) -> Schedule {
        Schedule::for_autopilot(Autopilot::ArduPilot, boot_us, phase_us)
    }

    /// `autopilot`'s default rates ([`Telemetry::default_hz_of`]) for a vehicle (re)booted at
    /// `boot_us`.
    pub fn for_autopilot(autopilot: Autopilot, boot_us: u64, phase_us: u64) -> Schedule {
        let mut s = Schedule { autopilot, interval: [None; ALL.len()], next: [0; ALL.len()], earliest: 0 };
        for (k, t) in ALL.iter().enumerate() {
            s.interval[k] = t.default_hz_of(autopilot).and_then(interval_us);
            s.next[k] = boot_us + phase_us % s.interval[k].unwrap_or(1_000_000);
        }
        s.earliest = s.earliest_next();
        s
    }

    /// Stops every stream but HEARTBEAT, as when a vehicle's stream rates are lost (SRn_*
    /// at 0). SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM start them again, one message or
    /// one group at a time.
    pub fn stop_streams(&mut self) {
        for (k, t) in ALL.iter().enumerate() {
            if *t != Telemetry::Heartbeat {
                self.interval[k] = None;
            }
        }
    }

    /// SET_MESSAGE_INTERVAL: `interval_us` < 0 disables, 0 restores the default. Returns
    /// false for a message this vehicle does not stream.
    pub fn set_message_interval(&mut self, message_id: u32, interval_us: i64, now_us: u64) -> bool {
        let Some(t) = Telemetry::from_message_id(message_id).filter(|t| t.streamed_by(self.autopilot)) else { return false };
        let k = ALL.iter().position(|x| *x == t).unwrap_or(0);
        self.interval[k] = match interval_us {
            i if i < 0 => None,
            0 => t.default_hz_of(self.autopilot).and_then(self::interval_us),
            i => Some((i as u64).max(1000)),
        };
        self.next[k] = now_us;
        self.earliest = self.earliest.min(now_us);
        true
    }

    /// The interval in microseconds (for MESSAGE_INTERVAL), `None` when disabled.
    pub fn message_interval(&self, message_id: u32) -> Option<Option<u64>> {
        let t = Telemetry::from_message_id(message_id).filter(|t| t.streamed_by(self.autopilot))?;
        ALL.iter().position(|x| *x == t).map(|k| self.interval[k])
    }

    /// REQUEST_DATA_STREAM: start (at `hz`) or stop a group.
    pub fn request_data_stream(&mut self, stream: MavDataStream, hz: u16, start: bool, now_us: u64) {
        for (k, t) in ALL.iter().enumerate() {
            if t.in_stream(stream) {
                self.interval[k] = if start { interval_us(hz as f64) } else { None };
                self.next[k] = now_us;
                self.earliest = self.earliest.min(now_us);
            }
        }
    }

    /// Calls `send` for every message due at `now_us` and moves its next time on. A
    /// schedule that fell far behind (a paused clock) skips ahead rather than bursting.
    pub fn take_due(&mut self, now_us: u64, mut send: impl FnMut(Telemetry)) {
        if now_us < self.earliest {
            return;
        }
        for (k, t) in ALL.iter().enumerate() {
            let Some(iv) = self.interval[k] else { continue };
            if self.next[k] <= now_us {
                send(*t);
                self.next[k] += iv;
                if self.next[k] <= now_us {
                    self.next[k] = now_us + iv;
                }
            }
        }
        self.earliest = self.earliest_next();
    }

    /// The earliest next time of a message that is sent (`u64::MAX`: none is).
    fn earliest_next(&self) -> u64 {
        (0..ALL.len()).filter(|&k| self.interval[k].is_some()).map(|k| self.next[k]).min().unwrap_or(u64::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn position_is_sent_at_ten_hertz_by_default_and_can_be_silenced() {
        let mut s = Schedule::new(0);
        let mut n = 0;
        for ms in 0..1000u64 {
            s.take_due(ms * 1000, |t| n += (t == Telemetry::GlobalPositionInt) as u32);
        }
        assert_eq!(n, 10);
        assert!(s.set_message_interval(33, -1, 1_000_000));
        let mut m = 0;
        for ms in 1000..2000u64 {
            s.take_due(ms * 1000, |t| m += (t == Telemetry::GlobalPositionInt) as u32);
        }
        assert_eq!(m, 0);
    }

    #[test]
    fn stopped_streams_keep_the_heartbeat_and_restart_on_request() {
        let mut s = Schedule::new(0);
        s.stop_streams();
        let mut seen = Vec::new();
        for ms in 0..2000u64 {
            s.take_due(ms * 1000, |t| seen.push(t));
        }
        assert!(seen.iter().all(|t| *t == Telemetry::Heartbeat) && seen.len() == 2);
        s.request_data_stream(MavDataStream::MAV_DATA_STREAM_POSITION, 5, true, 2_000_000);
        let mut n = 0;
        for ms in 2000..3000u64 {
            s.take_due(ms * 1000, |t| n += (t == Telemetry::GlobalPositionInt) as u32);
        }
        assert_eq!(n, 5);
    }
}
