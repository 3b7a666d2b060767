//! The parameter table of one simulated vehicle: the few ArduCopter parameters the swarm
//! controller and GCS tools read or set, with ArduPilot's names, units, types and defaults.
//!
//! Values are exchanged with ArduPilot's C-cast encoding (the float holds the number, even
//! for integer types: `MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST`). A set is clamped to the
//! parameter's range, rounded for integer types, and reported back in PARAM_VALUE, as
//! ArduPilot does. Called by [`crate::vehicle`]; configuration overrides come from
//! [`crate::config::SitlConfig::params`].

use mavlink::dialects::ardupilotmega::MavParamType;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    pub name: &'static str,
    pub default: f32,
    pub min: f32,
    pub max: f32,
    pub kind: MavParamType,
}

const fn def(name: &'static str, default: f32, min: f32, max: f32, kind: MavParamType) -> ParamDef {
    ParamDef { name, default, min, max, kind }
}

use MavParamType::{MAV_PARAM_TYPE_INT16 as I16, MAV_PARAM_TYPE_INT8 as I8, MAV_PARAM_TYPE_REAL32 as F32};

/// The table, in PARAM_REQUEST_LIST order. Units as ArduCopter 4.x has them.
pub const DEFS: &[ParamDef] = &[
    // This vehicle's system id (older name), and its newer name; both read and set the same
    // value. A change takes effect at the next start, as on ArduPilot.
    def("SYSID_THISMAV", 1.0, 1.0, 255.0, I16),
    def("MAV_SYSID", 1.0, 1.0, 255.0, I16),
    // The GCS whose heartbeats count for the GCS failsafe (ArduCopter 4.5 and older), and the
    // same parameter under ArduPilot 4.7's name; both read and set one value.
    def("SYSID_MYGCS", 255.0, 1.0, 255.0, I16),
    def("MAV_GCS_SYSID", 255.0, 1.0, 255.0, I16),
    // ArduPilot 4.7: when >= MAV_GCS_SYSID, every system id in MAV_GCS_SYSID..=MAV_GCS_SYSID_HI
    // is a GCS; below it (the default 0) only MAV_GCS_SYSID is.
    def("MAV_GCS_SYSID_HI", 0.0, 0.0, 255.0, I16),
    // Horizontal waypoint speed, cm/s.
    def("WPNAV_SPEED", 500.0, 20.0, 2000.0, F32),
    // Climb and descent speeds in auto modes, cm/s.
    def("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, F32),
    def("WPNAV_SPEED_DN", 150.0, 10.0, 500.0, F32),
    // Horizontal acceleration, cm/s/s.
    def("WPNAV_ACCEL", 250.0, 50.0, 500.0, F32),
    // Vertical acceleration, cm/s/s.
    def("WPNAV_ACCEL_Z", 100.0, 50.0, 500.0, F32),
    // Final descent speed below 10 m, cm/s.
    def("LAND_SPEED", 50.0, 30.0, 200.0, I16),
    // RTL return altitude, cm (0: return at the current altitude).
    def("RTL_ALT", 1500.0, 0.0, 8000.0, F32),
    // RTL horizontal speed, cm/s (0: WPNAV_SPEED).
    def("RTL_SPEED", 0.0, 0.0, 2000.0, I16),
    // GCS failsafe: 0 off, 1 RTL, 3 SmartRTL-or-RTL (RTL here), 5 LAND. Others act as 1.
    def("FS_GCS_ENABLE", 0.0, 0.0, 7.0, I8),
    // Seconds without a GCS heartbeat before the GCS failsafe fires.
    def("FS_GCS_TIMEOUT", 5.0, 2.0, 120.0, F32),
    // Seconds an armed, landed copter waits before disarming itself.
    def("DISARM_DELAY", 10.0, 0.0, 127.0, I8),
    // Pre-arm checks: 0 skips them (the GPS lock is then not required).
    def("ARMING_CHECK", 1.0, 0.0, 1048575.0, MavParamType::MAV_PARAM_TYPE_INT32),
    // Maximum lean angle, centidegrees (drives the simulated attitude only).
    def("ANGLE_MAX", 3000.0, 1000.0, 8000.0, I16),
    // Battery failsafe actions (ArduCopter's numbering): 0 warn only, 1 LAND, 2 RTL, 3 SmartRTL
    // or RTL (RTL here), 4 SmartRTL or LAND (LAND here), 5 terminate (disarm), 6 DO_LAND_START
    // or RTL (RTL here), 7 Brake or LAND (LAND here). ArduPilot ships 0 for both; the SITL
    // ships what fleets commonly configure: RTL on low, LAND on critical.
    def("BATT_FS_LOW_ACT", 2.0, 0.0, 7.0, I8),
    def("BATT_FS_CRT_ACT", 1.0, 0.0, 7.0, I8),
    // Low and critical battery voltages, volts (what the battery fault drops the voltage under).
    def("BATT_LOW_VOLT", 10.5, 0.0, 100.0, F32),
    def("BATT_CRT_VOLT", 10.0, 0.0, 100.0, F32),
    // SITL only: simulated seconds after boot until the EKF uses the GPS (origin and home set,
    // position estimate, pre-arm checks can pass). ArduCopter takes about 40 s.
    def("SIM_EKF_READY_S", 40.0, 0.0, 600.0, F32),
];

pub const COUNT: usize = DEFS.len();

/// Index of the parameter named `name`.
pub fn index_of(name: &str) -> Option<usize> {
    DEFS.iter().position(|d| d.name == name)
}

/// Typed indices for the parameters the simulation itself reads.
pub mod id {
    pub const SYSID_THISMAV: usize = 0;
    pub const MAV_SYSID: usize = 1;
    pub const SYSID_MYGCS: usize = 2;
    pub const MAV_GCS_SYSID: usize = 3;
    pub const MAV_GCS_SYSID_HI: usize = 4;
    pub const WPNAV_SPEED: usize = 5;
    pub const WPNAV_SPEED_UP: usize = 6;
    pub const WPNAV_SPEED_DN: usize = 7;
    pub const WPNAV_ACCEL: usize = 8;
    pub const WPNAV_ACCEL_Z: usize = 9;
    pub const LAND_SPEED: usize = 10;
    pub const RTL_ALT: usize = 11;
    pub const RTL_SPEED: usize = 12;
    pub const FS_GCS_ENABLE: usize = 13;
    pub const FS_GCS_TIMEOUT: usize = 14;
    pub const DISARM_DELAY: usize = 15;
    pub const ARMING_CHECK: usize = 16;
    pub const ANGLE_MAX: usize = 17;
    pub const BATT_FS_LOW_ACT: usize = 18;
    pub const BATT_FS_CRT_ACT: usize = 19;
    pub const BATT_LOW_VOLT: usize = 20;
    pub const BATT_CRT_VOLT: usize = 21;
    pub const SIM_EKF_READY_S: usize = 22;
}

/// One vehicle's values.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    values: [f32; COUNT],
}

impl Params {
    pub fn defaults(sysid: u8) -> Params {
        let mut values = [0f32; COUNT];
        for (v, d) in values.iter_mut().zip(DEFS) {
            *v = d.default;
        }
        values[id::SYSID_THISMAV] = sysid as f32;
        values[id::MAV_SYSID] = sysid as f32;
        Params { values }
    }

    pub fn get(&self, index: usize) -> f32 {
        self.values[index]
    }

    /// Sets a value, clamped and rounded as its definition says; returns what was stored, or
    /// `None` for a value that is not a finite number (ArduPilot ignores those).
    pub fn set(&mut self, index: usize, value: f32) -> Option<f32> {
        if !value.is_finite() {
            return None;
        }
        let d = &DEFS[index];
        let mut v = value.clamp(d.min, d.max);
        if d.kind != F32 {
            v = v.round();
        }
        self.values[index] = v;
        // The two names of the system id, and of the GCS's, are one parameter each.
        match index {
            id::SYSID_THISMAV => self.values[id::MAV_SYSID] = v,
            id::MAV_SYSID => self.values[id::SYSID_THISMAV] = v,
            id::SYSID_MYGCS => self.values[id::MAV_GCS_SYSID] = v,
            id::MAV_GCS_SYSID => self.values[id::SYSID_MYGCS] = v,
            _ => {}
        }
        Some(v)
    }

    /// Sets by name; `Err` names an unknown parameter.
    pub fn set_named(&mut self, name: &str, value: f32) -> Result<Option<f32>, UnknownParam> {
        let i = index_of(name).ok_or_else(|| UnknownParam(name.to_string()))?;
        Ok(self.set(i, value))
    }

    /// Whether MAVLink system `sysid` is this vehicle's ground station (ArduPilot 4.7's
    /// `sysid_is_gcs`: MAV_GCS_SYSID, or the range up to MAV_GCS_SYSID_HI when that is not
    /// below it).
    pub fn is_gcs(&self, sysid: u8) -> bool {
        let lo = self.values[id::MAV_GCS_SYSID] as u32;
        let hi = self.values[id::MAV_GCS_SYSID_HI] as u32;
        let s = sysid as u32;
        s == lo || (hi >= lo && (lo..=hi).contains(&s))
    }

    /// Metres per second (the table holds cm/s).
    pub fn m(&self, index: usize) -> f64 {
        self.values[index] as f64 / 100.0
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown parameter `{0}`; the SITL knows {known}", known = DEFS.iter().map(|d| d.name).collect::<Vec<_>>().join(", "))]
pub struct UnknownParam(pub String);

/// The PX4 personality's parameter table: PX4's names, units and defaults (v1.15,
/// `src/modules/commander/commander_params.c`, `src/modules/navigator/*_params.c`,
/// `src/modules/mc_pos_control/*params.c`, `src/modules/mavlink/mavlink_params.c`). A name
/// that PX4 and the SITL's physics share (speeds, accelerations, RTL altitude, the system id)
/// reads and writes the ArduPilot-indexed value the physics uses, converted to PX4's units
/// ([`px4::Px4Def::alias`]); the others live in [`px4::Px4Params`]. Every type is INT32 or REAL32, as
/// in PX4, and PARAM_VALUE encodes them bytewise (an INT32's bits in the float).
pub mod px4 {
    use super::{id, MavParamType, Params};

    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Px4Def {
        pub name: &'static str,
        pub default: f32,
        pub min: f32,
        pub max: f32,
        pub kind: MavParamType,
        /// `(ArduPilot-table index, its units per PX4 unit)`: the value lives there.
        pub alias: Option<(usize, f32)>,
    }

    const I32: MavParamType = MavParamType::MAV_PARAM_TYPE_INT32;
    const F32: MavParamType = MavParamType::MAV_PARAM_TYPE_REAL32;

    const fn own(name: &'static str, default: f32, min: f32, max: f32, kind: MavParamType) -> Px4Def {
        Px4Def { name, default, min, max, kind, alias: None }
    }
    const fn alias(name: &'static str, default: f32, min: f32, max: f32, kind: MavParamType, index: usize, scale: f32) -> Px4Def {
        Px4Def { name, default, min, max, kind, alias: Some((index, scale)) }
    }

    /// In PARAM_REQUEST_LIST order.
    pub const DEFS: &[Px4Def] = &[
        // This vehicle's system id (mavlink_params.c).
        alias("MAV_SYS_ID", 1.0, 1.0, 250.0, I32, id::MAV_SYSID, 1.0),
        // Offboard: seconds without a setpoint before the offboard signal counts as lost, and
        // what then (0 position mode, 1 altitude mode, 2 stabilized, 3 return, 4 land, 5 hold,
        // 6 terminate, 7 disarm; modes 0-2 need RC, without it NAV_RCL_ACT's action is taken).
        own("COM_OF_LOSS_T", 1.0, 0.0, 60.0, F32),
        own("COM_OBL_RC_ACT", 0.0, 0.0, 7.0, I32),
        // Data-link (GCS heartbeat) loss: 0 disabled, 1 hold, 2 return, 3 land, 5 terminate,
        // 6 disarm; after COM_DL_LOSS_T seconds; COM_DLL_EXCEPT's bits exempt modes (1 mission,
        // 2 auto modes, 4 offboard).
        own("NAV_DLL_ACT", 0.0, 0.0, 6.0, I32),
        own("COM_DL_LOSS_T", 10.0, 5.0, 300.0, I32),
        own("COM_DLL_EXCEPT", 0.0, 0.0, 31.0, I32),
        // RC loss: the action (also offboard loss's fallback without RC: 2 return) and the
        // modes exempt from it (bits as COM_DLL_EXCEPT's). The SITL has no RC, and PX4 treats
        // RC lost at arming as optional, so RC loss itself never fires here.
        own("NAV_RCL_ACT", 2.0, 0.0, 7.0, I32),
        own("COM_RCL_EXCEPT", 0.0, 0.0, 31.0, I32),
        // Automatic disarm, seconds: after landing, and when armed but not taking off.
        own("COM_DISARM_LAND", 2.0, -1.0, 20.0, F32),
        own("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, F32),
        // Takeoff altitude above home when NAV_TAKEOFF gives none, metres (navigator).
        own("MIS_TAKEOFF_ALT", 2.5, 0.0, 1000.0, F32),
        // Low battery action: 0 warning, 2 land, 3 return at critical and land at emergency.
        // PX4 ships 0; the SITL ships what fleets configure (3), as it does for ArduPilot.
        own("COM_LOW_BAT_ACT", 3.0, 0.0, 3.0, I32),
        // Geofence breach action (no fence is simulated; read by ground stations).
        own("GF_ACTION", 2.0, 0.0, 5.0, I32),
        // Speeds (m/s), acceleration (m/s/s), tilt (degrees), the RTL altitude (m).
        alias("MPC_XY_CRUISE", 5.0, 0.2, 20.0, F32, id::WPNAV_SPEED, 100.0),
        alias("MPC_Z_V_AUTO_UP", 3.0, 0.1, 10.0, F32, id::WPNAV_SPEED_UP, 100.0),
        alias("MPC_Z_V_AUTO_DN", 1.5, 0.1, 5.0, F32, id::WPNAV_SPEED_DN, 100.0),
        alias("MPC_ACC_HOR", 3.0, 0.5, 5.0, F32, id::WPNAV_ACCEL, 100.0),
        alias("MPC_LAND_SPEED", 0.7, 0.3, 2.0, F32, id::LAND_SPEED, 100.0),
        alias("MPC_TILTMAX_AIR", 45.0, 20.0, 80.0, F32, id::ANGLE_MAX, 100.0),
        alias("RTL_RETURN_ALT", 60.0, 0.0, 80.0, F32, id::RTL_ALT, 100.0),
        // SITL only, as for ArduPilot: seconds from boot until the estimator is ready.
        alias("SIM_EKF_READY_S", 40.0, 0.0, 600.0, F32, id::SIM_EKF_READY_S, 1.0),
    ];

    pub const COUNT: usize = DEFS.len();

    pub fn index_of(name: &str) -> Option<usize> {
        DEFS.iter().position(|d| d.name == name)
    }

    /// Typed indices of the PX4-only values the simulation reads.
    pub mod pid {
        pub const COM_OF_LOSS_T: usize = 1;
        pub const COM_OBL_RC_ACT: usize = 2;
        pub const NAV_DLL_ACT: usize = 3;
        pub const COM_DL_LOSS_T: usize = 4;
        pub const COM_DLL_EXCEPT: usize = 5;
        pub const NAV_RCL_ACT: usize = 6;
        pub const COM_RCL_EXCEPT: usize = 7;
        pub const COM_DISARM_LAND: usize = 8;
        pub const COM_DISARM_PRFLT: usize = 9;
        pub const MIS_TAKEOFF_ALT: usize = 10;
        pub const COM_LOW_BAT_ACT: usize = 11;
    }

    /// The values PX4 holds that the ArduPilot table has no place for.
    #[derive(Debug, Clone, PartialEq)]
    pub struct Px4Params {
        values: [f32; COUNT],
    }

    impl Px4Params {
        /// PX4's defaults; the aliased ones are written into `ap` (the SITL's EKF delay, set
        /// by the config, is kept).
        pub fn defaults(ap: &mut Params) -> Px4Params {
            let mut values = [0f32; COUNT];
            for (v, d) in values.iter_mut().zip(DEFS) {
                *v = d.default;
                if let Some((i, scale)) = d.alias {
                    if i != id::SIM_EKF_READY_S && i != id::MAV_SYSID {
                        ap.set(i, d.default * scale);
                    }
                }
            }
            Px4Params { values }
        }

        pub fn get(&self, ap: &Params, index: usize) -> f32 {
            match DEFS[index].alias {
                Some((i, scale)) => ap.get(i) / scale,
                None => self.values[index],
            }
        }

        /// Sets a value clamped to its range (integers rounded); returns what was stored.
        pub fn set(&mut self, ap: &mut Params, index: usize, value: f32) -> Option<f32> {
            if !value.is_finite() {
                return None;
            }
            let d = &DEFS[index];
            let mut v = value.clamp(d.min, d.max);
            if d.kind == I32 {
                v = v.round();
            }
            match d.alias {
                Some((i, scale)) => ap.set(i, v * scale).map(|x| x / scale),
                None => {
                    self.values[index] = v;
                    Some(v)
                }
            }
        }

        pub fn set_named(&mut self, ap: &mut Params, name: &str, value: f32) -> Option<Option<f32>> {
            index_of(name).map(|i| self.set(ap, i, value))
        }
    }

    /// PARAM_VALUE's float for `value` of `kind`, bytewise as PX4 sends it.
    pub fn encode(kind: MavParamType, value: f32) -> f32 {
        if kind == I32 {
            f32::from_bits(value as i32 as u32)
        } else {
            value
        }
    }

    /// PARAM_SET's float read as PX4 reads it (bytewise for INT32).
    pub fn decode(kind: MavParamType, wire: f32) -> f32 {
        if kind == I32 {
            wire.to_bits() as i32 as f32
        } else {
            wire
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_typed_indices_name_the_right_rows() {
        for (i, name) in [
            (id::SYSID_THISMAV, "SYSID_THISMAV"),
            (id::MAV_SYSID, "MAV_SYSID"),
            (id::SYSID_MYGCS, "SYSID_MYGCS"),
            (id::MAV_GCS_SYSID, "MAV_GCS_SYSID"),
            (id::MAV_GCS_SYSID_HI, "MAV_GCS_SYSID_HI"),
            (id::WPNAV_SPEED, "WPNAV_SPEED"),
            (id::WPNAV_SPEED_UP, "WPNAV_SPEED_UP"),
            (id::WPNAV_SPEED_DN, "WPNAV_SPEED_DN"),
            (id::WPNAV_ACCEL, "WPNAV_ACCEL"),
            (id::WPNAV_ACCEL_Z, "WPNAV_ACCEL_Z"),
            (id::LAND_SPEED, "LAND_SPEED"),
            (id::RTL_ALT, "RTL_ALT"),
            (id::RTL_SPEED, "RTL_SPEED"),
            (id::FS_GCS_ENABLE, "FS_GCS_ENABLE"),
            (id::FS_GCS_TIMEOUT, "FS_GCS_TIMEOUT"),
            (id::DISARM_DELAY, "DISARM_DELAY"),
            (id::ARMING_CHECK, "ARMING_CHECK"),
            (id::ANGLE_MAX, "ANGLE_MAX"),
            (id::BATT_FS_LOW_ACT, "BATT_FS_LOW_ACT"),
            (id::BATT_FS_CRT_ACT, "BATT_FS_CRT_ACT"),
            (id::BATT_LOW_VOLT, "BATT_LOW_VOLT"),
            (id::BATT_CRT_VOLT, "BATT_CRT_VOLT"),
            (id::SIM_EKF_READY_S, "SIM_EKF_READY_S"),
        ] {
            assert_eq!(DEFS[i].name, name);
        }
    }

    #[test]
    fn both_names_of_the_system_id_move_together_and_sets_are_clamped() {
        let mut p = Params::defaults(3);
        p.set(id::MAV_SYSID, 9.4);
        assert_eq!(p.get(id::SYSID_THISMAV), 9.0);
        assert_eq!(p.set(id::WPNAV_SPEED, 1e9), Some(2000.0));
        assert_eq!(p.set(id::WPNAV_SPEED, f32::NAN), None);
        p.set(id::SYSID_MYGCS, 200.0);
        assert_eq!(p.get(id::MAV_GCS_SYSID), 200.0);
        assert!(p.is_gcs(200) && !p.is_gcs(255));
        p.set(id::MAV_GCS_SYSID_HI, 210.0);
        assert!(p.is_gcs(205) && !p.is_gcs(211));
    }

    #[test]
    fn px4_names_alias_the_physics_values_in_px4_units_and_ints_go_bytewise() {
        use px4::*;
        let mut ap = Params::defaults(2);
        let mut p = Px4Params::defaults(&mut ap);
        let cruise = index_of("MPC_XY_CRUISE").unwrap();
        assert_eq!(p.get(&ap, cruise), 5.0);
        assert_eq!(ap.get(id::WPNAV_SPEED), 500.0);
        p.set(&mut ap, cruise, 8.0);
        assert_eq!(ap.get(id::WPNAV_SPEED), 800.0);
        assert_eq!(p.get(&ap, index_of("MAV_SYS_ID").unwrap()), 2.0);
        assert_eq!(p.get(&ap, pid::COM_OF_LOSS_T), 1.0);
        assert_eq!(DEFS[pid::NAV_DLL_ACT].name, "NAV_DLL_ACT");
        assert_eq!(DEFS[pid::COM_LOW_BAT_ACT].name, "COM_LOW_BAT_ACT");
        assert_eq!(DEFS[pid::MIS_TAKEOFF_ALT].name, "MIS_TAKEOFF_ALT");
        assert_eq!(DEFS[pid::COM_RCL_EXCEPT].name, "COM_RCL_EXCEPT");
        let wire = encode(MavParamType::MAV_PARAM_TYPE_INT32, 3.0);
        assert_eq!(wire.to_bits(), 3);
        assert_eq!(decode(MavParamType::MAV_PARAM_TYPE_INT32, wire), 3.0);
    }
}
