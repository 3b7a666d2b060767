//! Flight modes, numbered as ArduCopter and ArduRover number them in HEARTBEAT.custom_mode,
//! and the properties the vehicle logic asks of them (may it arm, does it need a position).
//! Called by [`crate::vehicle`].

/// ArduCopter's modes. Every number ArduCopter defines parses, so that a GCS asking for a
/// mode the SITL does not fly gets a refusal (`MAV_RESULT_FAILED`, as ArduCopter answers a
/// mode it cannot enter) rather than silence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CopterMode {
    Stabilize,
    Acro,
    AltHold,
    Auto,
    Guided,
    Loiter,
    Rtl,
    Circle,
    Land,
    Drift,
    Sport,
    Flip,
    AutoTune,
    PosHold,
    Brake,
    Throw,
    AvoidAdsb,
    GuidedNoGps,
    SmartRtl,
    FlowHold,
    Follow,
    ZigZag,
    SystemId,
    Autorotate,
    AutoRtl,
    Turtle,
}

impl CopterMode {
    const TABLE: [(u32, CopterMode, &'static str); 26] = [
        (0, CopterMode::Stabilize, "STABILIZE"),
        (1, CopterMode::Acro, "ACRO"),
        (2, CopterMode::AltHold, "ALT_HOLD"),
        (3, CopterMode::Auto, "AUTO"),
        (4, CopterMode::Guided, "GUIDED"),
        (5, CopterMode::Loiter, "LOITER"),
        (6, CopterMode::Rtl, "RTL"),
        (7, CopterMode::Circle, "CIRCLE"),
        (9, CopterMode::Land, "LAND"),
        (11, CopterMode::Drift, "DRIFT"),
        (13, CopterMode::Sport, "SPORT"),
        (14, CopterMode::Flip, "FLIP"),
        (15, CopterMode::AutoTune, "AUTOTUNE"),
        (16, CopterMode::PosHold, "POSHOLD"),
        (17, CopterMode::Brake, "BRAKE"),
        (18, CopterMode::Throw, "THROW"),
        (19, CopterMode::AvoidAdsb, "AVOID_ADSB"),
        (20, CopterMode::GuidedNoGps, "GUIDED_NOGPS"),
        (21, CopterMode::SmartRtl, "SMART_RTL"),
        (22, CopterMode::FlowHold, "FLOWHOLD"),
        (23, CopterMode::Follow, "FOLLOW"),
        (24, CopterMode::ZigZag, "ZIGZAG"),
        (25, CopterMode::SystemId, "SYSTEMID"),
        (26, CopterMode::Autorotate, "AUTOROTATE"),
        (27, CopterMode::AutoRtl, "AUTO_RTL"),
        (28, CopterMode::Turtle, "TURTLE"),
    ];

    pub fn from_number(n: u32) -> Option<CopterMode> {
        Self::TABLE.iter().find(|(k, _, _)| *k == n).map(|(_, m, _)| *m)
    }

    pub fn number(self) -> u32 {
        Self::TABLE.iter().find(|(_, m, _)| *m == self).map(|(k, _, _)| *k).unwrap_or(0)
    }

    pub fn name(self) -> &'static str {
        Self::TABLE.iter().find(|(_, m, _)| *m == self).map(|(_, _, s)| *s).unwrap_or("UNKNOWN")
    }

    /// Parses a mode name as MAVProxy writes it (`GUIDED`, `guided`) or a number.
    pub fn parse(s: &str) -> Option<CopterMode> {
        if let Ok(n) = s.parse::<u32>() {
            return Self::from_number(n);
        }
        Self::TABLE.iter().find(|(_, _, name)| name.eq_ignore_ascii_case(s)).map(|(_, m, _)| *m)
    }

    /// The modes this SITL flies; the others are refused on entry.
    pub fn is_simulated(self) -> bool {
        matches!(
            self,
            CopterMode::Stabilize
                | CopterMode::AltHold
                | CopterMode::Guided
                | CopterMode::Loiter
                | CopterMode::PosHold
                | CopterMode::Rtl
                | CopterMode::Land
                | CopterMode::Brake
        )
    }

    /// Modes that need a position estimate (a GPS lock) to be entered or armed in.
    pub fn requires_position(self) -> bool {
        matches!(
            self,
            CopterMode::Guided | CopterMode::Loiter | CopterMode::PosHold | CopterMode::Rtl | CopterMode::Brake | CopterMode::Auto
        )
    }

    /// Modes ArduCopter arms in from a GCS command.
    pub fn allows_arming(self) -> bool {
        matches!(
            self,
            CopterMode::Stabilize | CopterMode::AltHold | CopterMode::Guided | CopterMode::Loiter | CopterMode::PosHold
        )
    }

    /// HEARTBEAT.base_mode's GUIDED_ENABLED flag: set in modes that fly themselves.
    pub fn is_autonomous(self) -> bool {
        matches!(self, CopterMode::Guided | CopterMode::Rtl | CopterMode::Land | CopterMode::Auto | CopterMode::SmartRtl)
    }
}

/// ArduRover's mode numbers, for the ground targets (which always drive in AUTO).
pub mod rover {
    pub const MANUAL: u32 = 0;
    pub const HOLD: u32 = 4;
    pub const AUTO: u32 = 10;
    pub const GUIDED: u32 = 15;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_numbers_are_arducopters() {
        assert_eq!(CopterMode::Guided.number(), 4);
        assert_eq!(CopterMode::Land.number(), 9);
        assert_eq!(CopterMode::Rtl.number(), 6);
        assert_eq!(CopterMode::from_number(0), Some(CopterMode::Stabilize));
        assert_eq!(CopterMode::parse("guided"), Some(CopterMode::Guided));
        assert_eq!(CopterMode::from_number(8), None);
    }
}
