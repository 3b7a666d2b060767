//! Flight modes, numbered as ArduCopter and ArduRover number them in HEARTBEAT.custom_mode
//! (and PX4's, encoded as PX4 encodes them: [`px4`]),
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

/// PX4's flight modes and their HEARTBEAT.custom_mode encoding, as
/// `src/modules/commander/px4_custom_mode.h` defines it: the main mode in byte 2 and the sub
/// mode (AUTO's) in byte 3 of the 32-bit custom mode (`union px4_custom_mode { struct {
/// uint16_t reserved; uint8_t main_mode; uint8_t sub_mode; }; uint32_t data; }`).
pub mod px4 {
    use super::CopterMode;

    pub const MAIN_MANUAL: u8 = 1;
    pub const MAIN_ALTCTL: u8 = 2;
    pub const MAIN_POSCTL: u8 = 3;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_ACRO: u8 = 5;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;

    pub const SUB_AUTO_READY: u8 = 1;
    pub const SUB_AUTO_TAKEOFF: u8 = 2;
    pub const SUB_AUTO_LOITER: u8 = 3;
    pub const SUB_AUTO_MISSION: u8 = 4;
    pub const SUB_AUTO_RTL: u8 = 5;
    pub const SUB_AUTO_LAND: u8 = 6;

    /// The PX4 modes the SITL knows (it flies all but ACRO and AUTO.MISSION).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum Px4Mode {
        Manual,
        AltCtl,
        PosCtl,
        Acro,
        Offboard,
        Stabilized,
        AutoTakeoff,
        AutoLoiter,
        AutoMission,
        AutoRtl,
        AutoLand,
    }

    impl Px4Mode {
        const TABLE: [(Px4Mode, u8, u8, &'static str); 11] = [
            (Px4Mode::Manual, MAIN_MANUAL, 0, "MANUAL"),
            (Px4Mode::AltCtl, MAIN_ALTCTL, 0, "ALTCTL"),
            (Px4Mode::PosCtl, MAIN_POSCTL, 0, "POSCTL"),
            (Px4Mode::Acro, MAIN_ACRO, 0, "ACRO"),
            (Px4Mode::Offboard, MAIN_OFFBOARD, 0, "OFFBOARD"),
            (Px4Mode::Stabilized, MAIN_STABILIZED, 0, "STABILIZED"),
            (Px4Mode::AutoTakeoff, MAIN_AUTO, SUB_AUTO_TAKEOFF, "AUTO.TAKEOFF"),
            (Px4Mode::AutoLoiter, MAIN_AUTO, SUB_AUTO_LOITER, "AUTO.LOITER"),
            (Px4Mode::AutoMission, MAIN_AUTO, SUB_AUTO_MISSION, "AUTO.MISSION"),
            (Px4Mode::AutoRtl, MAIN_AUTO, SUB_AUTO_RTL, "AUTO.RTL"),
            (Px4Mode::AutoLand, MAIN_AUTO, SUB_AUTO_LAND, "AUTO.LAND"),
        ];

        /// (main mode, sub mode).
        pub fn main_sub(self) -> (u8, u8) {
            Self::TABLE.iter().find(|r| r.0 == self).map(|r| (r.1, r.2)).unwrap_or((MAIN_MANUAL, 0))
        }

        /// HEARTBEAT.custom_mode (and SET_MODE's): `main << 16 | sub << 24`.
        pub fn custom_mode(self) -> u32 {
            let (main, sub) = self.main_sub();
            ((main as u32) << 16) | ((sub as u32) << 24)
        }

        /// The mode of a (main, sub) pair, as Commander's DO_SET_MODE reads them; AUTO with
        /// sub mode 0 is AUTO.MISSION.
        pub fn from_main_sub(main: u8, sub: u8) -> Option<Px4Mode> {
            let sub = if main == MAIN_AUTO { if sub == 0 { SUB_AUTO_MISSION } else { sub } } else { 0 };
            Self::TABLE.iter().find(|r| r.1 == main && r.2 == sub).map(|r| r.0)
        }

        pub fn from_custom_mode(custom: u32) -> Option<Px4Mode> {
            Self::from_main_sub(((custom >> 16) & 0xff) as u8, ((custom >> 24) & 0xff) as u8)
        }

        pub fn name(self) -> &'static str {
            Self::TABLE.iter().find(|r| r.0 == self).map(|r| r.3).unwrap_or("UNKNOWN")
        }

        /// `OFFBOARD`, `AUTO.LOITER`, `auto.rtl`, `POSCTL`, ... (also MAVSDK's `HOLD`,
        /// `RETURN`, `LAND`, `TAKEOFF`, `POSITION`, `ALTITUDE`).
        pub fn parse(s: &str) -> Option<Px4Mode> {
            let u = s.trim().to_ascii_uppercase();
            let alias = match u.as_str() {
                "HOLD" | "LOITER" => Some(Px4Mode::AutoLoiter),
                "RETURN" | "RTL" => Some(Px4Mode::AutoRtl),
                "LAND" => Some(Px4Mode::AutoLand),
                "TAKEOFF" => Some(Px4Mode::AutoTakeoff),
                "MISSION" => Some(Px4Mode::AutoMission),
                "POSITION" => Some(Px4Mode::PosCtl),
                "ALTITUDE" => Some(Px4Mode::AltCtl),
                _ => None,
            };
            alias.or_else(|| Self::TABLE.iter().find(|r| r.3 == u).map(|r| r.0))
        }

        /// How the SITL flies it: the ArduCopter behaviour it shares (OFFBOARD steers like
        /// GUIDED, AUTO.LOITER and POSCTL without sticks hold position, ...). `None`: not
        /// simulated (ACRO, AUTO.MISSION).
        pub fn behaviour(self) -> Option<CopterMode> {
            Some(match self {
                Px4Mode::Manual | Px4Mode::Stabilized => CopterMode::Stabilize,
                Px4Mode::AltCtl => CopterMode::AltHold,
                Px4Mode::PosCtl => CopterMode::PosHold,
                Px4Mode::Offboard => CopterMode::Guided,
                Px4Mode::AutoTakeoff => CopterMode::Guided,
                Px4Mode::AutoLoiter => CopterMode::Loiter,
                Px4Mode::AutoRtl => CopterMode::Rtl,
                Px4Mode::AutoLand => CopterMode::Land,
                Px4Mode::Acro | Px4Mode::AutoMission => return None,
            })
        }

        /// The PX4 mode a pilot's switch to an ArduCopter mode stands for (the fault files
        /// name modes as ArduCopter does).
        pub fn from_behaviour(m: CopterMode) -> Px4Mode {
            match m {
                CopterMode::Stabilize => Px4Mode::Stabilized,
                CopterMode::AltHold => Px4Mode::AltCtl,
                CopterMode::Guided => Px4Mode::Offboard,
                CopterMode::Rtl | CopterMode::SmartRtl | CopterMode::AutoRtl => Px4Mode::AutoRtl,
                CopterMode::Land => Px4Mode::AutoLand,
                CopterMode::PosHold => Px4Mode::PosCtl,
                CopterMode::Auto => Px4Mode::AutoMission,
                _ => Px4Mode::AutoLoiter,
            }
        }

        /// Modes that need a position estimate (Commander's mode requirements).
        pub fn requires_position(self) -> bool {
            matches!(
                self,
                Px4Mode::PosCtl
                    | Px4Mode::Offboard
                    | Px4Mode::AutoTakeoff
                    | Px4Mode::AutoLoiter
                    | Px4Mode::AutoMission
                    | Px4Mode::AutoRtl
            )
        }

        /// Modes PX4 arms in (not RTL or LAND: their `mode_req_prevent_arming`).
        pub fn allows_arming(self) -> bool {
            !matches!(self, Px4Mode::AutoRtl | Px4Mode::AutoLand | Px4Mode::Acro)
        }

        /// Modes the autopilot flies itself (HEARTBEAT's AUTO and GUIDED flags).
        pub fn is_autonomous(self) -> bool {
            matches!(
                self,
                Px4Mode::Offboard
                    | Px4Mode::AutoTakeoff
                    | Px4Mode::AutoLoiter
                    | Px4Mode::AutoMission
                    | Px4Mode::AutoRtl
                    | Px4Mode::AutoLand
            )
        }
    }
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

    #[test]
    fn px4_custom_modes_put_main_and_sub_mode_in_the_upper_bytes() {
        use px4::Px4Mode;
        assert_eq!(Px4Mode::Offboard.custom_mode(), 6 << 16);
        assert_eq!(Px4Mode::PosCtl.custom_mode(), 3 << 16);
        assert_eq!(Px4Mode::AutoLoiter.custom_mode(), (4 << 16) | (3 << 24));
        assert_eq!(Px4Mode::AutoRtl.custom_mode(), (4 << 16) | (5 << 24));
        assert_eq!(Px4Mode::AutoLand.custom_mode(), (4 << 16) | (6 << 24));
        assert_eq!(Px4Mode::AutoTakeoff.custom_mode(), (4 << 16) | (2 << 24));
        for m in [Px4Mode::Offboard, Px4Mode::AutoLoiter, Px4Mode::AutoRtl, Px4Mode::AutoLand, Px4Mode::AutoTakeoff, Px4Mode::PosCtl] {
            assert_eq!(Px4Mode::from_custom_mode(m.custom_mode()), Some(m));
        }
        assert_eq!(Px4Mode::from_main_sub(4, 0), Some(Px4Mode::AutoMission));
        assert_eq!(Px4Mode::parse("hold"), Some(Px4Mode::AutoLoiter));
        assert_eq!(Px4Mode::from_main_sub(9, 0), None);
    }
}
