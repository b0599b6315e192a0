//! The flight stack behind the MAVLink endpoint: modes, arming, commands and setpoint rules
//! of the ArduPilot (ArduCopter) and PX4 personalities, the telemetry streams and their
//! rates. No I/O and no clock: [`FlightStack::handle`] takes one received message at the
//! current simulated time and returns the replies; [`FlightStack::step`] advances the
//! vehicle one controller period and returns the telemetry due.

use mavlink::dialects::ardupilotmega::*;
use mavlink::MavHeader;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::control::{Demand, Vertical};
use crate::vehicle::{Quadrotor, CONTROL_DT};

/// Which autopilot the vehicle imitates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Personality {
    /// ArduCopter: custom modes STABILIZE 0, ALT_HOLD 2, GUIDED 4, LAND 9, GUIDED_NOGPS 20.
    #[default]
    ArduPilot,
    /// PX4 multicopter: custom mode = main << 16 | sub << 24 (OFFBOARD main 6).
    Px4,
}

/// ArduCopter custom modes the simulator flies.
pub mod copter_mode {
    /// STABILIZE: the simulated pilot holds level and altitude.
    pub const STABILIZE: u32 = 0;
    /// ALT_HOLD: level, altitude held.
    pub const ALT_HOLD: u32 = 2;
    /// GUIDED: SET_ATTITUDE_TARGET accepted.
    pub const GUIDED: u32 = 4;
    /// LAND: descend at 0.5 m/s and disarm on the ground.
    pub const LAND: u32 = 9;
    /// GUIDED_NOGPS: SET_ATTITUDE_TARGET accepted.
    pub const GUIDED_NOGPS: u32 = 20;
}

/// PX4 main modes (custom_mode bits 16..23) and AUTO sub modes (bits 24..31).
pub mod px4_mode {
    /// MANUAL (needs RC: rejected here).
    pub const MANUAL: u32 = 1;
    /// ALTCTL.
    pub const ALTCTL: u32 = 2;
    /// POSCTL.
    pub const POSCTL: u32 = 3;
    /// AUTO (with a sub mode).
    pub const AUTO: u32 = 4;
    /// ACRO (needs RC: rejected here).
    pub const ACRO: u32 = 5;
    /// OFFBOARD.
    pub const OFFBOARD: u32 = 6;
    /// STABILIZED (needs RC: rejected here).
    pub const STABILIZED: u32 = 7;
    /// AUTO sub mode TAKEOFF.
    pub const SUB_TAKEOFF: u32 = 2;
    /// AUTO sub mode LOITER (hold).
    pub const SUB_LOITER: u32 = 3;
    /// AUTO sub mode LAND.
    pub const SUB_LAND: u32 = 6;
    /// Encode a PX4 custom mode.
    pub const fn encode(main: u32, sub: u32) -> u32 {
        (main << 16) | (sub << 24)
    }
}

/// ArduCopter GUID_TIMEOUT: without a new setpoint for this long (simulated s) the vehicle
/// levels and holds.
pub const GUID_TIMEOUT: f64 = 3.0;
/// PX4 COM_OF_LOSS_T: setpoint stream loss time (simulated s) before the failsafe (hold).
pub const PX4_OFFBOARD_LOSS: f64 = 1.0;
/// PX4: the setpoint stream must have run this long (s) at > 2 Hz before OFFBOARD is entered.
pub const PX4_STREAM_MIN_DURATION: f64 = 1.0;
/// PX4: largest gap (s) between setpoints that still counts as a > 2 Hz stream.
pub const PX4_STREAM_MAX_GAP: f64 = 0.5;
/// ArduPilot's magic param2 of COMPONENT_ARM_DISARM that forces a disarm in flight.
pub const FORCE_DISARM_MAGIC: f32 = 21196.0;
/// Highest stream rate accepted, Hz.
pub const MAX_STREAM_HZ: f64 = 250.0;

/// Messages the vehicle can stream, with their default rates (Hz, 0 = off).
pub const STREAMS: [(u32, f64); 7] = [
    (0, 1.0),  // HEARTBEAT
    (1, 1.0),  // SYS_STATUS
    (2, 1.0),  // SYSTEM_TIME
    (30, 4.0), // ATTITUDE
    (31, 0.0), // ATTITUDE_QUATERNION
    (32, 4.0), // LOCAL_POSITION_NED
    (83, 0.0), // ATTITUDE_TARGET
];

/// The last accepted attitude setpoint.
#[derive(Debug, Clone, Copy)]
struct Setpoint {
    attitude: UnitQuaternion<f64>,
    attitude_ignored: bool,
    rates: Vector3<f64>,
    thrust: f64,
    type_mask: u8,
    received_at: f64,
}

/// Counters of what the stack did with setpoints and commands.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StackStats {
    /// SET_ATTITUDE_TARGET messages used.
    pub setpoints_accepted: u64,
    /// SET_ATTITUDE_TARGET messages ignored (wrong mode, non-unit quaternion, bad mask).
    pub setpoints_rejected: u64,
    /// COMMAND_LONG / COMMAND_INT received for this vehicle.
    pub commands: u64,
    /// Messages addressed to another system or component (ignored).
    pub foreign_target: u64,
    /// Setpoint timeouts (ArduPilot GUID_TIMEOUT levels, PX4 offboard loss failsafes).
    pub setpoint_timeouts: u64,
}

/// Snapshot of the vehicle for in-process observers (ground truth, not noisy).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VehicleSnapshot {
    /// Simulated time since boot, s.
    pub time: f64,
    /// HEARTBEAT custom_mode.
    pub custom_mode: u32,
    /// Armed.
    pub armed: bool,
    /// On the ground.
    pub landed: bool,
    /// Roll, pitch, yaw, rad.
    pub euler: [f64; 3],
    /// Body rates, rad/s.
    pub rates: [f64; 3],
    /// Position NED, m.
    pub position: [f64; 3],
    /// Velocity NED, m/s.
    pub velocity: [f64; 3],
    /// Attitude target as used (roll, pitch, yaw), rad.
    pub target_euler: [f64; 3],
}

/// The autopilot: personality rules around a [`Quadrotor`].
#[derive(Debug)]
pub struct FlightStack {
    personality: Personality,
    /// The simulated vehicle.
    pub quad: Quadrotor,
    system_id: u8,
    component_id: u8,
    mode: u32,
    setpoint: Option<Setpoint>,
    timed_out: bool,
    hold_yaw: f64,
    takeoff_to: Option<f64>,
    landed_since: Option<f64>,
    stream_start: Option<f64>,
    last_setpoint_rx: Option<f64>,
    intervals: Vec<(u32, f64, f64)>,
    stats: StackStats,
    last_demand: Demand,
    boot_unix_us: u64,
    errors_comm: u16,
    drop_rate_comm: u16,
}

fn custom_mode_flags() -> MavModeFlag {
    MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
}

impl FlightStack {
    /// A landed, disarmed vehicle in STABILIZE (ArduPilot) or AUTO.LOITER (PX4).
    pub fn new(
        personality: Personality,
        quad: Quadrotor,
        system_id: u8,
        component_id: u8,
        boot_unix_us: u64,
    ) -> Self {
        let mode = match personality {
            Personality::ArduPilot => copter_mode::STABILIZE,
            Personality::Px4 => px4_mode::encode(px4_mode::AUTO, px4_mode::SUB_LOITER),
        };
        let intervals = STREAMS
            .iter()
            .map(|&(id, hz)| (id, if hz > 0.0 { 1.0 / hz } else { 0.0 }, 0.0))
            .collect();
        Self {
            personality,
            quad,
            system_id,
            component_id,
            mode,
            setpoint: None,
            timed_out: false,
            hold_yaw: 0.0,
            takeoff_to: None,
            landed_since: None,
            stream_start: None,
            last_setpoint_rx: None,
            intervals,
            stats: StackStats::default(),
            last_demand: Demand::level_hold(0.0),
            boot_unix_us,
            errors_comm: 0,
            drop_rate_comm: 0,
        }
    }

    /// Current HEARTBEAT custom_mode.
    pub fn custom_mode(&self) -> u32 {
        self.mode
    }

    /// Counters.
    pub fn stats(&self) -> StackStats {
        self.stats
    }

    /// Link quality figures reported in SYS_STATUS (`errors_comm` = malformed frames,
    /// `drop_rate_comm` in 0.01 %).
    pub fn set_link_quality(&mut self, errors_comm: u64, drop_rate_comm: u16) {
        self.errors_comm = errors_comm.min(u16::MAX as u64) as u16;
        self.drop_rate_comm = drop_rate_comm;
    }

    fn now(&self) -> f64 {
        self.quad.time()
    }

    fn time_boot_ms(&self) -> u32 {
        (self.now() * 1000.0).round() as u32
    }

    fn in_setpoint_mode(&self) -> bool {
        match self.personality {
            Personality::ArduPilot => {
                self.mode == copter_mode::GUIDED || self.mode == copter_mode::GUIDED_NOGPS
            }
            Personality::Px4 => self.mode == px4_mode::encode(px4_mode::OFFBOARD, 0),
        }
    }

    fn set_mode_internal(&mut self, mode: u32) {
        if mode != self.mode {
            self.hold_yaw = self.quad.state().euler().2;
            self.mode = mode;
            self.timed_out = false;
            if !self.in_setpoint_mode() {
                self.takeoff_to = None;
            }
        }
    }

    /// The simulated pilot takes over: ArduPilot switches to STABILIZE, PX4 leaves OFFBOARD for
    /// POSCTL. Both then hold level and altitude.
    pub fn pilot_mode_change(&mut self) {
        match self.personality {
            Personality::ArduPilot => self.set_mode_internal(copter_mode::STABILIZE),
            Personality::Px4 => self.set_mode_internal(px4_mode::encode(px4_mode::POSCTL, 0)),
        }
    }

    fn px4_stream_ok(&self) -> bool {
        match (self.stream_start, self.last_setpoint_rx) {
            (Some(s), Some(l)) => {
                let now = self.now();
                now - l <= PX4_STREAM_MAX_GAP && l - s >= PX4_STREAM_MIN_DURATION
            }
            _ => false,
        }
    }

    /// Handle one received message from `from`; returns the replies to send.
    pub fn handle(&mut self, from: &MavHeader, msg: &MavMessage) -> Vec<MavMessage> {
        let mut out = Vec::new();
        if let (Some(ts), tc) = (msg_target(msg), msg_target_component(msg)) {
            let comp_ok = tc.is_none_or(|c| c == 0 || c == self.component_id);
            if !(ts == 0 || ts == self.system_id) || !comp_ok {
                self.stats.foreign_target += 1;
                return out;
            }
        }
        match msg {
            MavMessage::SET_ATTITUDE_TARGET(sp) => self.handle_setpoint(sp),
            MavMessage::COMMAND_LONG(c) => {
                self.stats.commands += 1;
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                let result = self.command(c.command, p, &mut out);
                out.push(ack(c.command, result, from));
            }
            MavMessage::COMMAND_INT(c) => {
                self.stats.commands += 1;
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                let result = self.command(c.command, p, &mut out);
                out.push(ack(c.command, result, from));
            }
            #[allow(deprecated)]
            MavMessage::SET_MODE(m) => {
                let p = [
                    m.base_mode.bits() as f32,
                    m.custom_mode as f32,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ];
                let result = self.set_mode_cmd(p);
                out.push(ack(MavCmd::MAV_CMD_DO_SET_MODE, result, from));
            }
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                out.push(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (self.now() * 1e9) as i64,
                    ts1: t.ts1,
                    target_system: from.system_id as u8,
                    target_component: from.component_id,
                }));
            }
            _ => {}
        }
        out
    }

    /// A command whose number the dialect does not know: UNSUPPORTED if it is for us (the
    /// returned ACK's `command` is a placeholder the codec patches to the raw number).
    pub fn unknown_command(&mut self, u: &super::wire::UnknownCommand) -> Option<MavMessage> {
        let sys_ok = u.target_system == 0 || u.target_system == self.system_id;
        let comp_ok = u.target_component == 0 || u.target_component == self.component_id;
        if !(sys_ok && comp_ok) {
            self.stats.foreign_target += 1;
            return None;
        }
        self.stats.commands += 1;
        Some(ack(
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavResult::MAV_RESULT_UNSUPPORTED,
            &u.header,
        ))
    }

    fn handle_setpoint(&mut self, sp: &SET_ATTITUDE_TARGET_DATA) {
        let now = self.now();
        if self.personality == Personality::Px4 {
            // PX4 counts the stream whatever the mode (needed before OFFBOARD).
            match self.last_setpoint_rx {
                Some(l) if now - l <= PX4_STREAM_MAX_GAP => {}
                _ => self.stream_start = Some(now),
            }
            self.last_setpoint_rx = Some(now);
        }
        let mask = sp.type_mask.bits();
        let att_ignored = mask & 128 != 0;
        let rate_bits = mask & 7;
        let q = sp.q.map(f64::from);
        let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let ok = match self.personality {
            Personality::ArduPilot => {
                let throttle_ignored = mask & 64 != 0;
                let rates_partial = rate_bits != 0 && rate_bits != 7;
                let unit = (norm - 1.0).abs() <= 1e-3;
                self.in_setpoint_mode()
                    && !throttle_ignored
                    && !rates_partial
                    && (att_ignored || unit)
                    && !(att_ignored && rate_bits != 0)
                    && sp.thrust.is_finite()
            }
            Personality::Px4 => {
                self.in_setpoint_mode() && (att_ignored || (norm > 0.5 && norm.is_finite()))
            }
        };
        let rates_ok = [sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate]
            .iter()
            .all(|r| r.is_finite());
        if !ok || !rates_ok {
            self.stats.setpoints_rejected += 1;
            return;
        }
        let attitude = if att_ignored {
            self.setpoint
                .map(|s| s.attitude)
                .unwrap_or_else(|| self.quad.state().attitude)
        } else {
            UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
        };
        let rates = if rate_bits == 7 {
            Vector3::zeros()
        } else {
            Vector3::new(
                f64::from(sp.body_roll_rate),
                f64::from(sp.body_pitch_rate),
                f64::from(sp.body_yaw_rate),
            )
        };
        let thrust = if self.personality == Personality::Px4 && mask & 32 != 0 {
            -f64::from(sp.thrust_body[2])
        } else {
            f64::from(sp.thrust)
        };
        self.setpoint = Some(Setpoint {
            attitude,
            attitude_ignored: att_ignored,
            rates,
            thrust: if thrust.is_finite() {
                thrust.clamp(0.0, 1.0)
            } else {
                0.0
            },
            type_mask: mask,
            received_at: now,
        });
        self.timed_out = false;
        self.stats.setpoints_accepted += 1;
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7], out: &mut Vec<MavMessage>) -> MavResult {
        use MavCmd::*;
        match cmd {
            MAV_CMD_COMPONENT_ARM_DISARM => self.arm_cmd(p),
            MAV_CMD_DO_SET_MODE => self.set_mode_cmd(p),
            MAV_CMD_SET_MESSAGE_INTERVAL => self.interval_cmd(p),
            MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0];
                if !(id.is_finite() && id >= 0.0) {
                    return MavResult::MAV_RESULT_FAILED;
                }
                match self.telemetry(id as u32) {
                    Some(m) => {
                        out.push(m);
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    None => MavResult::MAV_RESULT_FAILED,
                }
            }
            MAV_CMD_NAV_TAKEOFF => self.takeoff_cmd(p),
            MAV_CMD_NAV_LAND => match self.personality {
                Personality::ArduPilot => {
                    self.set_mode_internal(copter_mode::LAND);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                Personality::Px4 => {
                    self.set_mode_internal(px4_mode::encode(px4_mode::AUTO, px4_mode::SUB_LAND));
                    MavResult::MAV_RESULT_ACCEPTED
                }
            },
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    fn arm_cmd(&mut self, p: [f32; 7]) -> MavResult {
        let arm = p[0] == 1.0;
        let disarm = p[0] == 0.0;
        let force = p[1] == FORCE_DISARM_MAGIC;
        let flying = !self.quad.state().on_ground;
        let reject = match self.personality {
            Personality::ArduPilot => MavResult::MAV_RESULT_FAILED,
            Personality::Px4 => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        };
        if disarm {
            if self.quad.armed() && flying && !force {
                return reject;
            }
            self.quad.set_armed(false);
            self.takeoff_to = None;
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if !arm {
            return MavResult::MAV_RESULT_DENIED;
        }
        if self.quad.armed() {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        let armable = match self.personality {
            Personality::ArduPilot => matches!(
                self.mode,
                copter_mode::STABILIZE
                    | copter_mode::ALT_HOLD
                    | copter_mode::GUIDED
                    | copter_mode::GUIDED_NOGPS
            ),
            Personality::Px4 => {
                (self.mode != px4_mode::encode(px4_mode::OFFBOARD, 0) || self.px4_stream_ok())
                    && self.mode != px4_mode::encode(px4_mode::AUTO, px4_mode::SUB_LAND)
            }
        };
        if !armable {
            return reject;
        }
        self.hold_yaw = self.quad.state().euler().2;
        self.quad.set_armed(true);
        self.landed_since = None;
        if self.personality == Personality::ArduPilot
            && self.in_setpoint_mode()
            && self.quad.state().on_ground
        {
            self.takeoff_to = Some(self.quad.airframe().takeoff_altitude);
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn set_mode_cmd(&mut self, p: [f32; 7]) -> MavResult {
        let base = p[0];
        if !(base.is_finite() && (base as u32) & 1 == 1) {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        if !(p[1].is_finite() && p[1] >= 0.0) {
            return MavResult::MAV_RESULT_FAILED;
        }
        match self.personality {
            Personality::ArduPilot => {
                let m = p[1] as u32;
                match m {
                    copter_mode::STABILIZE
                    | copter_mode::ALT_HOLD
                    | copter_mode::GUIDED
                    | copter_mode::LAND
                    | copter_mode::GUIDED_NOGPS => {
                        let entering_guided = !self.in_setpoint_mode();
                        self.set_mode_internal(m);
                        if self.in_setpoint_mode() && entering_guided {
                            // Guided starts from a level hold until a setpoint arrives.
                            self.setpoint = None;
                        }
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    _ => MavResult::MAV_RESULT_FAILED,
                }
            }
            Personality::Px4 => {
                let main = p[1] as u32;
                let sub = if p[2].is_finite() && p[2] >= 0.0 {
                    p[2] as u32
                } else {
                    0
                };
                use px4_mode::*;
                let mode = match main {
                    OFFBOARD => {
                        if !self.px4_stream_ok() {
                            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                        }
                        encode(OFFBOARD, 0)
                    }
                    ALTCTL | POSCTL => encode(main, 0),
                    AUTO => match sub {
                        SUB_LOITER | SUB_LAND => encode(AUTO, sub),
                        SUB_TAKEOFF => return self.takeoff_cmd([0.0; 7]),
                        _ => return MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                    },
                    // Manual modes need an RC link the simulator does not have.
                    MANUAL | ACRO | STABILIZED => {
                        return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                    }
                    _ => return MavResult::MAV_RESULT_UNSUPPORTED,
                };
                self.set_mode_internal(mode);
                MavResult::MAV_RESULT_ACCEPTED
            }
        }
    }

    fn takeoff_cmd(&mut self, p: [f32; 7]) -> MavResult {
        let alt = if p[6].is_finite() && p[6] > 0.0 {
            f64::from(p[6]).min(100.0)
        } else {
            self.quad.airframe().takeoff_altitude
        };
        match self.personality {
            Personality::ArduPilot => {
                let taking_off = self.quad.state().on_ground || self.takeoff_to.is_some();
                if self.in_setpoint_mode() && self.quad.armed() && taking_off {
                    self.takeoff_to = Some(alt);
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_FAILED
                }
            }
            Personality::Px4 => {
                if self.quad.armed() && self.quad.state().on_ground {
                    self.set_mode_internal(px4_mode::encode(px4_mode::AUTO, px4_mode::SUB_TAKEOFF));
                    self.takeoff_to = Some(alt);
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                }
            }
        }
    }

    fn interval_cmd(&mut self, p: [f32; 7]) -> MavResult {
        let id = p[0];
        let us = p[1];
        if !(id.is_finite() && id >= 0.0 && us.is_finite()) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let id = id as u32;
        let Some(default_hz) = STREAMS.iter().find(|s| s.0 == id).map(|s| s.1) else {
            return MavResult::MAV_RESULT_DENIED;
        };
        let now = self.now();
        let Some(entry) = self.intervals.iter_mut().find(|e| e.0 == id) else {
            return MavResult::MAV_RESULT_DENIED;
        };
        entry.1 = if us < 0.0 {
            0.0
        } else if us == 0.0 {
            if default_hz > 0.0 {
                1.0 / default_hz
            } else {
                0.0
            }
        } else {
            (f64::from(us) * 1e-6).max(1.0 / MAX_STREAM_HZ)
        };
        entry.2 = now;
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn demand(&mut self) -> Demand {
        let now = self.now();
        let altitude = self.quad.state().altitude();
        let (takeoff_speed, climb_max, descent_max) = {
            let af = self.quad.airframe();
            (af.takeoff_speed, af.climb_rate_max, af.descent_rate_max)
        };
        let level = Demand::level_hold(self.hold_yaw);
        if let Some(alt) = self.takeoff_to {
            if altitude >= alt - 0.05 {
                self.takeoff_to = None;
                if self.personality == Personality::Px4 {
                    self.set_mode_internal(px4_mode::encode(px4_mode::AUTO, px4_mode::SUB_LOITER));
                }
            } else {
                let mut d = level;
                d.vertical = Vertical::ClimbRate(takeoff_speed);
                return d;
            }
        }
        let landing = match self.personality {
            Personality::ArduPilot => self.mode == copter_mode::LAND,
            Personality::Px4 => self.mode == px4_mode::encode(px4_mode::AUTO, px4_mode::SUB_LAND),
        };
        if landing {
            let mut d = level;
            d.vertical = Vertical::ClimbRate(-0.5);
            return d;
        }
        if !self.in_setpoint_mode() {
            return level;
        }
        let timeout = match self.personality {
            Personality::ArduPilot => GUID_TIMEOUT,
            Personality::Px4 => PX4_OFFBOARD_LOSS,
        };
        match self.setpoint {
            Some(sp) if now - sp.received_at <= timeout => {
                let vertical = match self.personality {
                    Personality::ArduPilot => {
                        let t = sp.thrust;
                        let c = if t >= 0.5 {
                            (t - 0.5) * 2.0 * climb_max
                        } else {
                            (t - 0.5) * 2.0 * descent_max
                        };
                        Vertical::ClimbRate(c)
                    }
                    Personality::Px4 => Vertical::Thrust(sp.thrust),
                };
                let attitude = if sp.attitude_ignored {
                    // Rate control: the target attitude moves with the commanded rates.
                    let q = self.last_demand.attitude
                        * UnitQuaternion::from_scaled_axis(sp.rates * CONTROL_DT);
                    if let Some(s) = self.setpoint.as_mut() {
                        s.attitude = q;
                    }
                    q
                } else {
                    sp.attitude
                };
                Demand {
                    attitude,
                    rate_feedforward: sp.rates,
                    vertical,
                }
            }
            Some(_) => {
                if !self.timed_out {
                    self.timed_out = true;
                    self.stats.setpoint_timeouts += 1;
                    self.hold_yaw = self.quad.state().euler().2;
                    if self.personality == Personality::Px4 {
                        self.set_mode_internal(px4_mode::encode(
                            px4_mode::AUTO,
                            px4_mode::SUB_LOITER,
                        ));
                        return Demand::level_hold(self.hold_yaw);
                    }
                }
                Demand::level_hold(self.hold_yaw)
            }
            None => level,
        }
    }

    /// Advance one controller period and emit every stream that fell due (an unlimited link:
    /// everything due is sent). A baud-limited link uses [`advance`](Self::advance),
    /// [`due`](Self::due) and [`sent`](Self::sent) instead.
    pub fn step(&mut self, out: &mut Vec<MavMessage>) {
        self.advance();
        let mut due = Vec::new();
        self.due(&mut due);
        for (i, m) in due {
            self.sent(i);
            out.push(m);
        }
    }

    /// Advance one controller period (the vehicle, the landing auto-disarm); no telemetry.
    pub fn advance(&mut self) {
        let d = self.demand();
        self.last_demand = d;
        self.quad.step(&d);
        // Auto-disarm after landing in a landing mode (1 s on the ground).
        let now = self.now();
        let landing = match self.personality {
            Personality::ArduPilot => self.mode == copter_mode::LAND,
            Personality::Px4 => self.mode == px4_mode::encode(px4_mode::AUTO, px4_mode::SUB_LAND),
        };
        if self.quad.armed() && landing && self.quad.state().on_ground {
            let since = *self.landed_since.get_or_insert(now);
            if now - since >= 1.0 {
                self.quad.set_armed(false);
                self.landed_since = None;
            }
        } else {
            self.landed_since = None;
        }
    }

    /// The streams due now, most overdue first, as (stream, message) in `out`. A stream stays
    /// due until [`sent`](Self::sent) is called for it: as ArduPilot's deferred-message
    /// scheduler, a message that finds no room in the transmit buffer waits for the next pass
    /// (it is not dropped), and the longest-waiting goes first, so a congested link slows
    /// every stream instead of starving the low-rate ones.
    pub fn due(&self, out: &mut Vec<(usize, MavMessage)>) {
        let now = self.now();
        let start = out.len();
        for (i, &(id, interval, next)) in self.intervals.iter().enumerate() {
            if interval <= 0.0 || now + 1e-9 < next {
                continue;
            }
            if let Some(m) = self.telemetry(id) {
                out.push((i, m));
            }
        }
        out[start..].sort_by(|a, b| self.intervals[a.0].2.total_cmp(&self.intervals[b.0].2));
    }

    /// Stream `i` (an index from [`due`](Self::due)) was sent now: schedule its next one.
    pub fn sent(&mut self, i: usize) {
        let now = self.now();
        let Some((_, interval, next)) = self.intervals.get(i).copied() else {
            return;
        };
        self.intervals[i].2 = if now - next > interval {
            now + interval
        } else {
            next + interval
        };
    }

    /// Ground-truth snapshot.
    pub fn snapshot(&self) -> VehicleSnapshot {
        let s = self.quad.state();
        let (r, p, y) = s.euler();
        let (tr, tp, ty) = self.quad.controller.used_attitude.euler_angles();
        VehicleSnapshot {
            time: self.now(),
            custom_mode: self.mode,
            armed: self.quad.armed(),
            landed: s.on_ground,
            euler: [r, p, y],
            rates: s.rates.into(),
            position: s.position.into(),
            velocity: s.velocity.into(),
            target_euler: [tr, tp, ty],
        }
    }

    /// The telemetry message with MAVLink id `id`, if the vehicle can send it.
    pub fn telemetry(&self, id: u32) -> Option<MavMessage> {
        let t = self.time_boot_ms();
        let m = self.quad.measured();
        let st = self.quad.state();
        Some(match id {
            0 => self.heartbeat(),
            1 => {
                let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
                let minutes = self.now() / 60.0;
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 250,
                    voltage_battery: (12600.0 - 20.0 * minutes).max(10500.0) as u16,
                    current_battery: if self.quad.armed() { 1500 } else { 50 },
                    drop_rate_comm: self.drop_rate_comm,
                    errors_comm: self.errors_comm,
                    battery_remaining: (100.0 - 4.0 * minutes).max(0.0) as i8,
                    ..Default::default()
                })
            }
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.boot_unix_us + (self.now() * 1e6) as u64,
                time_boot_ms: t,
            }),
            30 => {
                let (r, p, y) = m.attitude.euler_angles();
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: t,
                    roll: r as f32,
                    pitch: p as f32,
                    yaw: y as f32,
                    rollspeed: m.rates.x as f32,
                    pitchspeed: m.rates.y as f32,
                    yawspeed: m.rates.z as f32,
                })
            }
            31 => {
                let q = m.attitude.into_inner();
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: t,
                    q1: q.w as f32,
                    q2: q.i as f32,
                    q3: q.j as f32,
                    q4: q.k as f32,
                    rollspeed: m.rates.x as f32,
                    pitchspeed: m.rates.y as f32,
                    yawspeed: m.rates.z as f32,
                    repr_offset_q: [0.0; 4],
                })
            }
            32 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t,
                x: st.position.x as f32,
                y: st.position.y as f32,
                z: st.position.z as f32,
                vx: st.velocity.x as f32,
                vy: st.velocity.y as f32,
                vz: st.velocity.z as f32,
            }),
            83 => {
                let q = self.quad.controller.used_attitude.into_inner();
                let rt = self.quad.controller.rate_target;
                let (thrust, mask) = match self.setpoint {
                    Some(sp) if self.in_setpoint_mode() && !self.timed_out => {
                        (sp.thrust as f32, sp.type_mask)
                    }
                    _ => (0.5, 0),
                };
                MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
                    time_boot_ms: t,
                    q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                    body_roll_rate: rt.x as f32,
                    body_pitch_rate: rt.y as f32,
                    body_yaw_rate: rt.z as f32,
                    thrust,
                    type_mask: AttitudeTargetTypemask::from_bits_truncate(mask),
                })
            }
            _ => return None,
        })
    }

    fn heartbeat(&self) -> MavMessage {
        let mut base = custom_mode_flags() | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        if self.in_setpoint_mode() {
            base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        }
        if self.quad.armed() {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: match self.personality {
                Personality::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                Personality::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            },
            base_mode: base,
            system_status: if self.quad.armed() {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }
}

fn ack(command: MavCmd, result: MavResult, to: &MavHeader) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to.system_id as u8,
        target_component: to.component_id,
    })
}

fn msg_target(msg: &MavMessage) -> Option<u8> {
    use mavlink::Message;
    msg.target_system_id()
}

fn msg_target_component(msg: &MavMessage) -> Option<u8> {
    use mavlink::Message;
    msg.target_component_id()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Airframe, Environment};
    use mavlink::Message;

    fn stack() -> FlightStack {
        let quad = Quadrotor::new(Airframe::default(), Environment::default()).unwrap();
        FlightStack::new(Personality::ArduPilot, quad, 1, 1, 0)
    }

    fn ids(due: &[(usize, MavMessage)]) -> Vec<u32> {
        due.iter().map(|(_, m)| m.message_id()).collect()
    }

    #[test]
    fn a_stream_not_sent_stays_due_and_goes_first_once_it_waited_longest() {
        let mut s = stack();
        let mut due = Vec::new();
        s.due(&mut due);
        // At boot every stream with a rate is due; send all but LOCAL_POSITION_NED (32).
        assert!(ids(&due).contains(&32), "{:?}", ids(&due));
        for (i, m) in due.drain(..) {
            if m.message_id() != 32 {
                s.sent(i);
            }
        }
        // A quarter second on, ATTITUDE (4 Hz) is due again, and the waiting position first.
        let steps = (0.25 / CONTROL_DT).round() as usize;
        for _ in 0..steps {
            s.advance();
        }
        s.due(&mut due);
        let order = ids(&due);
        assert_eq!(order.first(), Some(&32), "{order:?}");
        assert!(order.contains(&30), "{order:?}");
        // Sent now, it is not due again until its interval has passed.
        for (i, _) in due.drain(..) {
            s.sent(i);
        }
        s.advance();
        s.due(&mut due);
        assert!(!ids(&due).contains(&32), "{:?}", ids(&due));
    }

    #[test]
    fn step_sends_everything_due() {
        let mut s = stack();
        let mut out = Vec::new();
        s.step(&mut out);
        assert_eq!(
            out.len(),
            STREAMS.iter().filter(|(_, hz)| *hz > 0.0).count()
        );
        out.clear();
        s.step(&mut out);
        assert!(out.is_empty(), "{} frames due again one step on", out.len());
    }
}
