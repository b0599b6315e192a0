//! Telemetry decoded from MAVLink messages into f64 SI units (rad, rad/s, s), plus the flight
//! mode names of ArduCopter and PX4. This is the only place wire floats become f64.

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage, MavModeFlag, MavType};

/// One ATTITUDE (#30) sample: Euler angles (rad, NED, ZYX), body rates (rad/s), vehicle time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSample {
    /// Vehicle clock (`time_boot_ms`) in seconds.
    pub time_boot_s: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad in (−π, π] as sent (unwrapped later).
    pub yaw: f64,
    /// Roll rate, rad/s.
    pub rollspeed: f64,
    /// Pitch rate, rad/s.
    pub pitchspeed: f64,
    /// Yaw rate, rad/s.
    pub yawspeed: f64,
}

/// One ATTITUDE_TARGET (#83): the setpoint as the vehicle uses it, as Euler angles (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTargetSample {
    /// Vehicle clock in seconds.
    pub time_boot_s: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad.
    pub yaw: f64,
    /// Thrust, 0..1.
    pub thrust: f64,
}

/// The vehicle's HEARTBEAT (#0), decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleStatus {
    /// Sender system id.
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// Autopilot family.
    pub autopilot: MavAutopilot,
    /// Vehicle type.
    pub mav_type: MavType,
    /// Raw custom mode.
    pub custom_mode: u32,
    /// Motors armed (`MAV_MODE_FLAG_SAFETY_ARMED`).
    pub armed: bool,
    /// The mode's name for this autopilot (`GUIDED_NOGPS`, `OFFBOARD`, or `MODE_<n>`).
    pub mode: String,
}

/// RADIO_STATUS (#109) from a telemetry radio (SiK: every second or so), in the radio's own
/// units: `rssi`/`remrssi` and `noise`/`remnoise` on SiK's 0..255 scale (about 1.9 per dB),
/// `txbuf` the free space of the radio's transmit buffer in percent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RadioStatus {
    /// Local signal strength.
    pub rssi: u8,
    /// Remote signal strength.
    pub remrssi: u8,
    /// Free transmit buffer, %.
    pub txbuf: u8,
    /// Local background noise.
    pub noise: u8,
    /// Remote background noise.
    pub remnoise: u8,
    /// Receive errors (the radio's count).
    pub rxerrors: u16,
    /// Packets the radio's error correction fixed.
    pub fixed: u16,
}

impl RadioStatus {
    /// The smaller fade margin of the two ends, `rssi − noise` (radio units).
    pub fn margin(&self) -> i32 {
        (i32::from(self.rssi) - i32::from(self.noise))
            .min(i32::from(self.remrssi) - i32::from(self.remnoise))
    }
}

/// Telemetry mavid acts on.
#[derive(Debug, Clone, PartialEq)]
pub enum Telemetry {
    /// Vehicle heartbeat.
    Heartbeat(VehicleStatus),
    /// Attitude estimate.
    Attitude(AttitudeSample),
    /// Attitude setpoint echo.
    AttitudeTarget(AttitudeTargetSample),
    /// LOCAL_POSITION_NED (#32): height above the origin (m, up positive) and climb rate (m/s, up positive).
    Position {
        /// Vehicle clock in seconds.
        time_boot_s: f64,
        /// Height = −z, m.
        height: f64,
        /// Climb rate = −vz, m/s.
        climb_rate: f64,
    },
    /// Answer to a COMMAND_LONG: command id, MAV_RESULT as number.
    CommandAck {
        /// The command answered.
        command: u32,
        /// MAV_RESULT (0 accepted, 4 failed, 5 in progress, ...).
        result: u32,
    },
    /// STATUSTEXT text.
    StatusText(String),
    /// A telemetry radio's RADIO_STATUS.
    Radio(RadioStatus),
}

/// Convert `[w, x, y, z]` to ZYX Euler angles (roll, pitch, yaw) in rad.
pub fn quaternion_to_euler(q: [f64; 4]) -> (f64, f64, f64) {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    (roll, pitch, yaw)
}

/// Convert ZYX Euler angles (rad) to a unit quaternion `[w, x, y, z]` (LOCAL_NED → BODY_FRD,
/// the convention of SET_ATTITUDE_TARGET.q).
pub fn euler_to_quaternion(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll * 0.5).sin_cos();
    let (sp, cp) = (pitch * 0.5).sin_cos();
    let (sy, cy) = (yaw * 0.5).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Name of a custom flight mode for the given autopilot.
pub fn mode_name(autopilot: MavAutopilot, custom_mode: u32) -> String {
    let name = match autopilot {
        MavAutopilot::MAV_AUTOPILOT_PX4 => match (custom_mode >> 16) & 0xFF {
            1 => Some("MANUAL"),
            2 => Some("ALTCTL"),
            3 => Some("POSCTL"),
            4 => Some("AUTO"),
            5 => Some("ACRO"),
            6 => Some("OFFBOARD"),
            7 => Some("STABILIZED"),
            8 => Some("RATTITUDE"),
            _ => None,
        },
        _ => match custom_mode {
            0 => Some("STABILIZE"),
            1 => Some("ACRO"),
            2 => Some("ALT_HOLD"),
            3 => Some("AUTO"),
            4 => Some("GUIDED"),
            5 => Some("LOITER"),
            6 => Some("RTL"),
            7 => Some("CIRCLE"),
            9 => Some("LAND"),
            11 => Some("DRIFT"),
            13 => Some("SPORT"),
            16 => Some("POSHOLD"),
            17 => Some("BRAKE"),
            20 => Some("GUIDED_NOGPS"),
            21 => Some("SMART_RTL"),
            25 => Some("SYSTEMID"),
            _ => None,
        },
    };
    name.map_or_else(|| format!("MODE_{custom_mode}"), str::to_string)
}

/// Custom mode number of a mode name for the given autopilot (`None` if unknown).
pub fn mode_number(autopilot: MavAutopilot, name: &str) -> Option<u32> {
    (0..=64u32)
        .map(|m| {
            if autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 {
                m << 16
            } else {
                m
            }
        })
        .find(|m| mode_name(autopilot, *m) == name)
}

/// Decode the telemetry mavid uses from `msg` sent by (`system_id`, `component_id`).
pub fn decode(system_id: u8, component_id: u8, msg: &MavMessage) -> Option<Telemetry> {
    match msg {
        MavMessage::HEARTBEAT(h) => Some(Telemetry::Heartbeat(VehicleStatus {
            system_id,
            component_id,
            autopilot: h.autopilot,
            mav_type: h.mavtype,
            custom_mode: h.custom_mode,
            armed: h
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            mode: mode_name(h.autopilot, h.custom_mode),
        })),
        MavMessage::ATTITUDE(a) => Some(Telemetry::Attitude(AttitudeSample {
            time_boot_s: f64::from(a.time_boot_ms) * 1e-3,
            roll: f64::from(a.roll),
            pitch: f64::from(a.pitch),
            yaw: f64::from(a.yaw),
            rollspeed: f64::from(a.rollspeed),
            pitchspeed: f64::from(a.pitchspeed),
            yawspeed: f64::from(a.yawspeed),
        })),
        MavMessage::ATTITUDE_TARGET(t) => {
            let q = t.q.map(f64::from);
            let (roll, pitch, yaw) = quaternion_to_euler(q);
            Some(Telemetry::AttitudeTarget(AttitudeTargetSample {
                time_boot_s: f64::from(t.time_boot_ms) * 1e-3,
                roll,
                pitch,
                yaw,
                thrust: f64::from(t.thrust),
            }))
        }
        MavMessage::LOCAL_POSITION_NED(p) => Some(Telemetry::Position {
            time_boot_s: f64::from(p.time_boot_ms) * 1e-3,
            height: -f64::from(p.z),
            climb_rate: -f64::from(p.vz),
        }),
        MavMessage::COMMAND_ACK(a) => Some(Telemetry::CommandAck {
            command: a.command as u32,
            result: a.result as u32,
        }),
        MavMessage::RADIO_STATUS(r) => Some(Telemetry::Radio(RadioStatus {
            rssi: r.rssi,
            remrssi: r.remrssi,
            txbuf: r.txbuf,
            noise: r.noise,
            remnoise: r.remnoise,
            rxerrors: r.rxerrors,
            fixed: r.fixed,
        })),
        MavMessage::STATUSTEXT(s) => Some(Telemetry::StatusText(
            s.text.to_str().unwrap_or("").to_string(),
        )),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_quaternion_round_trip() {
        for (r, p, y) in [(0.1, -0.2, 3.0), (-0.5, 0.4, -2.0), (0.0, 0.0, 0.0)] {
            let q = euler_to_quaternion(r, p, y);
            let n: f64 = q.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-12);
            let (r2, p2, y2) = quaternion_to_euler(q);
            assert!((r - r2).abs() < 1e-12 && (p - p2).abs() < 1e-12 && (y - y2).abs() < 1e-12);
        }
    }

    #[test]
    fn mode_names() {
        assert_eq!(
            mode_name(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 20),
            "GUIDED_NOGPS"
        );
        assert_eq!(
            mode_number(MavAutopilot::MAV_AUTOPILOT_PX4, "OFFBOARD"),
            Some(6 << 16)
        );
        assert_eq!(
            mode_number(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, "GUIDED"),
            Some(4)
        );
    }
}
