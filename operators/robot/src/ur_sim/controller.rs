//! The simulated controller: registers, arm, safety, the running program and the RTDE watchdog,
//! advanced one control cycle at a time by [`Controller::cycle`]. No threads, no sockets, no
//! clock: the servers around it decide when a cycle happens (real time or lockstep).
//!
//! Motion model. Each cycle every joint moves toward its target by at most its speed limit times
//! the period (UR5 limits from [`crate::kinematics`]); `servoj` is followed with no further lag, so
//! a setpoint within the speed limits is reached in one cycle. A stop (hold, watchdog, protective
//! stop, program end) sets the target to the current joints: the simulated arm stops at once, an
//! idealisation of the real arm's braking ramp that the tests rely on.

use std::collections::{HashMap, VecDeque};

use cellflow_schemas::{MotionState, RobotStateMsg};

use crate::kinematics::rotation_vector::{isometry_from_ur_pose, ur_pose_from_isometry};
use crate::kinematics::{ArmModel, Joints};
use crate::rtde::protocol::ControlVersion;
use crate::rtde::recipe::Value;
use crate::rtde::variables::{REGISTER_COUNT, Register, output_type};
use crate::ur_sim::program::{CellflowServoParams, ProgramShape};

/// `runtime_state` values.
pub mod runtime_state {
    pub const STOPPED: u32 = 1;
    pub const PLAYING: u32 = 2;
}

/// Bits of `safety_status_bits`.
pub mod safety_bits {
    pub const NORMAL_MODE: u32 = 1 << 0;
    pub const PROTECTIVE_STOPPED: u32 = 1 << 2;
    pub const ROBOT_EMERGENCY_STOPPED: u32 = 1 << 6;
    pub const EMERGENCY_STOPPED: u32 = 1 << 7;
    pub const STOPPED_DUE_TO_SAFETY: u32 = 1 << 10;
}

/// Bits of `robot_status_bits`.
pub mod robot_bits {
    pub const POWER_ON: u32 = 1 << 0;
    pub const PROGRAM_RUNNING: u32 = 1 << 1;
}

/// How many text lines the controller keeps for clients and tests.
const LOG_LINES: usize = 256;

/// ur_rtde command ids its script handles every cycle (servoJ, servoL).
const UR_RTDE_REALTIME: [i32; 2] = [11, 24];

#[derive(Clone, Debug)]
enum Motion {
    Hold,
    Servo(Joints),
    /// Precomputed per-cycle joint targets of a moveL/moveJ.
    Path {
        targets: Vec<Joints>,
        next: usize,
    },
}

#[derive(Clone, Debug)]
struct CellflowState {
    params: CellflowServoParams,
    last_seq: i32,
    stale: u32,
}

#[derive(Clone, Debug)]
struct UrRtdeState {
    off: usize,
    executing: bool,
    /// A blocking move is running; "done" is signalled when it ends.
    blocking: bool,
}

#[derive(Clone, Debug)]
enum Program {
    Cellflow(CellflowState),
    UrRtde(UrRtdeState),
}

#[derive(Clone, Debug)]
struct Watchdog {
    variable: String,
    min_hz: f64,
    last_update: f64,
}

/// The whole simulated controller.
pub struct Controller {
    pub model: ArmModel,
    pub version: ControlVersion,
    /// Control period (s).
    pub period: f64,
    pub cycle: u64,
    q: Joints,
    qd: Joints,
    motion: Motion,
    in_int: [i32; REGISTER_COUNT],
    in_double: [f64; REGISTER_COUNT],
    out_int: [i32; REGISTER_COUNT],
    out_double: [f64; REGISTER_COUNT],
    other_inputs: HashMap<String, Value>,
    protective_stop: bool,
    emergency_stop: bool,
    program: Option<Program>,
    /// Name of the program shape running (for the dashboard), or of the last one.
    program_name: &'static str,
    watchdog: Option<Watchdog>,
    log: VecDeque<String>,
    /// Lines logged since the start (the log keeps the last [`LOG_LINES`]).
    log_total: u64,
    /// Lines not yet handed to RTDE clients as text messages.
    pending_texts: Vec<String>,
}

impl Controller {
    pub fn new(model: ArmModel, version: ControlVersion, start: Joints) -> Controller {
        Controller {
            model,
            version,
            period: 1.0 / version.control_rate_hz(),
            cycle: 0,
            q: start,
            qd: [0.0; 6],
            motion: Motion::Hold,
            in_int: [0; REGISTER_COUNT],
            in_double: [0.0; REGISTER_COUNT],
            out_int: [0; REGISTER_COUNT],
            out_double: [0.0; REGISTER_COUNT],
            other_inputs: HashMap::new(),
            protective_stop: false,
            emergency_stop: false,
            program: None,
            program_name: "<none>",
            watchdog: None,
            log: VecDeque::new(),
            log_total: 0,
            pending_texts: Vec::new(),
        }
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.cycle as f64 * self.period
    }
    pub fn joints(&self) -> Joints {
        self.q
    }
    pub fn joint_speeds(&self) -> Joints {
        self.qd
    }
    /// The flange pose `[x, y, z, rx, ry, rz]` in the base frame (zero TCP offset).
    pub fn tcp_pose(&self) -> [f64; 6] {
        ur_pose_from_isometry(&self.model.forward(&self.q))
    }
    pub fn is_program_running(&self) -> bool {
        self.program.is_some()
    }
    pub fn program_name(&self) -> &'static str {
        self.program_name
    }
    pub fn protective_stopped(&self) -> bool {
        self.protective_stop
    }
    pub fn log_lines(&self) -> impl Iterator<Item = &str> {
        self.log.iter().map(String::as_str)
    }
    /// Lines logged since the start; with [`Controller::log_lines`] a reader finds the new ones.
    pub fn log_total(&self) -> u64 {
        self.log_total
    }
    /// The lines logged after the first `seen` of [`Controller::log_total`], as far as they are
    /// still kept.
    pub fn log_lines_after(&self, seen: u64) -> Vec<String> {
        let fresh = usize::try_from(self.log_total.saturating_sub(seen)).unwrap_or(usize::MAX);
        self.log.iter().skip(self.log.len().saturating_sub(fresh)).cloned().collect()
    }
    pub fn take_texts(&mut self) -> Vec<String> {
        std::mem::take(&mut self.pending_texts)
    }
    pub fn output_int_register(&self, n: usize) -> i32 {
        self.out_int.get(n).copied().unwrap_or(0)
    }

    pub fn note(&mut self, line: String) {
        if self.log.len() == LOG_LINES {
            self.log.pop_front();
        }
        self.log.push_back(line.clone());
        self.log_total += 1;
        self.pending_texts.push(line);
    }

    pub fn safety_status_bits(&self) -> u32 {
        let mut bits = 0;
        if self.protective_stop {
            bits |= safety_bits::PROTECTIVE_STOPPED | safety_bits::STOPPED_DUE_TO_SAFETY;
        }
        if self.emergency_stop {
            bits |= safety_bits::ROBOT_EMERGENCY_STOPPED | safety_bits::EMERGENCY_STOPPED;
        }
        if bits == 0 { safety_bits::NORMAL_MODE } else { bits }
    }

    /// The simulated arm as a `cellflow/RobotState`; it is the controller, so always connected.
    pub fn robot_state(&self) -> RobotStateMsg {
        let safety = self.safety_status_bits();
        let running = self.is_program_running();
        RobotStateMsg {
            controller_time: self.time(),
            connected: true,
            program_running: running,
            joints: self.joints(),
            joint_speeds: self.joint_speeds(),
            tcp_pose: self.tcp_pose(),
            safety_status_bits: safety,
            robot_status_bits: self.robot_status_bits(),
            runtime_state: if running { runtime_state::PLAYING } else { runtime_state::STOPPED },
            protective_stop: safety & safety_bits::PROTECTIVE_STOPPED != 0,
            emergency_stop: safety & safety_bits::EMERGENCY_STOPPED != 0,
            motion: if self.qd.iter().any(|v| *v != 0.0) {
                MotionState::Moving { waypoint: 0, of: 0 }
            } else {
                MotionState::Idle
            },
            ..RobotStateMsg::default()
        }
    }

    fn robot_status_bits(&self) -> u32 {
        robot_bits::POWER_ON | if self.program.is_some() { robot_bits::PROGRAM_RUNNING } else { 0 }
    }

    fn safety_mode(&self) -> i32 {
        match (self.emergency_stop, self.protective_stop) {
            (true, _) => 7,
            (false, true) => 3,
            _ => 1,
        }
    }

    /// The value of output variable `name` now (`None` when the name is not a variable).
    pub fn output(&self, name: &str) -> Option<Value> {
        let v = match name {
            "timestamp" => Value::Double(self.time()),
            "actual_q" | "target_q" => Value::Vector6d(self.q),
            "actual_qd" | "target_qd" => Value::Vector6d(self.qd),
            "actual_TCP_pose" | "target_TCP_pose" => Value::Vector6d(self.tcp_pose()),
            "actual_TCP_speed" | "target_TCP_speed" => Value::Vector6d(self.tcp_speed()),
            "runtime_state" => {
                Value::Uint32(if self.program.is_some() { runtime_state::PLAYING } else { runtime_state::STOPPED })
            }
            "robot_status_bits" => Value::Uint32(self.robot_status_bits()),
            "safety_status_bits" => Value::Uint32(self.safety_status_bits()),
            "robot_mode" => Value::Int32(7), // RUNNING
            "safety_mode" | "safety_status" => Value::Int32(self.safety_mode()),
            "joint_mode" => Value::Vector6Int32([253; 6]), // RUNNING
            "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
            "actual_main_voltage" => Value::Double(48.0),
            "actual_robot_voltage" => Value::Double(48.0),
            "joint_temperatures" => Value::Vector6d([30.0; 6]),
            _ => match Register::parse(name) {
                Some(Register::InputInt(n)) => Value::Int32(self.in_int[n]),
                Some(Register::InputDouble(n)) => Value::Double(self.in_double[n]),
                Some(Register::OutputInt(n)) => Value::Int32(self.out_int[n]),
                Some(Register::OutputDouble(n)) => Value::Double(self.out_double[n]),
                Some(Register::InputBit(_) | Register::OutputBit(_)) => Value::Bool(false),
                None => match self.other_inputs.get(name) {
                    Some(v) => *v,
                    // A known variable the simulator does not model: its zero value.
                    None => output_type(name)?.zero(),
                },
            },
        };
        Some(v)
    }

    fn tcp_speed(&self) -> [f64; 6] {
        // Finite difference of the flange pose over one period.
        let now = self.model.forward(&self.q);
        let before: Joints = std::array::from_fn(|i| self.q[i] - self.qd[i] * self.period);
        let before = self.model.forward(&before);
        let v = (now.translation.vector - before.translation.vector) / self.period;
        let w = crate::kinematics::rotation_vector::rotation_vector_from_quaternion(
            &(now.rotation * before.rotation.inverse()),
        ) / self.period;
        [v.x, v.y, v.z, w.x, w.y, w.z]
    }

    /// Applies one input data package (already decoded against its recipe).
    pub fn apply_inputs(&mut self, names: &[String], values: &[Value]) {
        let now = self.time();
        for (name, value) in names.iter().zip(values) {
            match (Register::parse(name), value) {
                (Some(Register::InputInt(n)), Value::Int32(v)) => self.in_int[n] = *v,
                (Some(Register::InputDouble(n)), Value::Double(v)) => self.in_double[n] = *v,
                _ => {
                    self.other_inputs.insert(name.clone(), *value);
                }
            }
            if let Some(w) = &mut self.watchdog
                && w.variable == *name
            {
                w.last_update = now;
            }
        }
    }

    /// Starts `shape`, replacing any running program (as the script port does).
    pub fn start_program(&mut self, shape: ProgramShape) {
        self.end_program(None);
        if self.protective_stop || self.emergency_stop {
            self.note("program not started: the robot is in a safety stop".into());
            return;
        }
        self.out_int = [0; REGISTER_COUNT];
        let program = match shape {
            ProgramShape::CellflowServo(params) => {
                if let Some((variable, min_hz)) = &params.watchdog {
                    self.watchdog =
                        Some(Watchdog { variable: variable.clone(), min_hz: *min_hz, last_update: self.time() });
                }
                let b = params.register_base;
                self.out_int[b + 1] = 1;
                self.program_name = "cellflow_servo";
                Program::Cellflow(CellflowState { last_seq: self.in_int[b], stale: 0, params })
            }
            ProgramShape::UrRtdeControl { register_offset } => {
                self.out_int[register_offset] = 1; // signal_ready()
                self.program_name = "rtde_control";
                Program::UrRtde(UrRtdeState { off: register_offset, executing: false, blocking: false })
            }
        };
        self.note(format!("program {} started", self.program_name));
        self.program = Some(program);
    }

    /// Stops the running program (if any) and holds the arm.
    pub fn end_program(&mut self, reason: Option<&str>) {
        if self.program.take().is_some() {
            let line = match reason {
                Some(r) => format!("program {} stopped: {r}", self.program_name),
                None => format!("program {} stopped", self.program_name),
            };
            self.note(line);
        }
        self.watchdog = None;
        self.hold();
    }

    fn hold(&mut self) {
        self.motion = Motion::Hold;
    }

    pub fn set_protective_stop(&mut self, on: bool) {
        self.protective_stop = on;
        if on {
            self.qd = [0.0; 6];
            self.end_program(Some("protective stop"));
        }
    }

    pub fn set_emergency_stop(&mut self, on: bool) {
        self.emergency_stop = on;
        if on {
            self.qd = [0.0; 6];
            self.end_program(Some("emergency stop"));
        }
    }

    /// One control cycle: watchdog, program step, motion.
    pub fn cycle(&mut self) {
        self.cycle += 1;
        if let Some(w) = &self.watchdog
            && self.time() - w.last_update > 1.0 / w.min_hz
        {
            let reason = format!("RTDE watchdog: {} not updated at {} Hz", w.variable, w.min_hz);
            self.end_program(Some(&reason));
        }
        if let Some(mut program) = self.program.take() {
            match self.step_program(&mut program) {
                Ok(true) => self.program = Some(program),
                Ok(false) => {
                    self.program = Some(program);
                    self.end_program(None);
                }
                Err(reason) => {
                    self.program = Some(program);
                    self.end_program(Some(&reason));
                }
            }
        }
        self.integrate();
    }

    fn integrate(&mut self) {
        let target = match &mut self.motion {
            Motion::Hold => self.q,
            Motion::Servo(t) => *t,
            Motion::Path { targets, next } => {
                let t = targets[(*next).min(targets.len() - 1)];
                *next += 1;
                t
            }
        };
        let before = self.q;
        for (i, t) in target.iter().enumerate() {
            let max_step = self.model.max_joint_speed[i] * self.period;
            self.q[i] += (t - self.q[i]).clamp(-max_step, max_step);
        }
        self.qd = std::array::from_fn(|i| (self.q[i] - before[i]) / self.period);
    }

    /// Whether a path motion has delivered its last target and the arm is there.
    fn path_done(&self) -> bool {
        match &self.motion {
            Motion::Path { targets, next } => {
                *next >= targets.len() && targets.last().is_none_or(|t| (0..6).all(|i| (t[i] - self.q[i]).abs() < 1e-9))
            }
            _ => true,
        }
    }

    /// IK of a URScript pose, the solution nearest the current joints.
    fn inverse_near(&self, pose: &[f64; 6], near: &Joints) -> Result<Joints, String> {
        let iso = isometry_from_ur_pose(pose).map_err(|e| format!("get_inverse_kin: {e}"))?;
        self.model
            .inverse(&iso, near[5])
            .iter()
            .filter_map(|s| self.model.nearest_equivalent(&s.joints, near))
            .min_by(|a, b| max_abs_diff(a, near).total_cmp(&max_abs_diff(b, near)))
            .ok_or_else(|| format!("get_inverse_kin: no solution for p{pose:?}"))
    }

    fn pose_registers(&self, base: usize) -> [f64; 6] {
        std::array::from_fn(|i| self.in_double[base + i])
    }

    /// `Ok(true)`: keep running; `Ok(false)`: the program ended; `Err`: a runtime error.
    fn step_program(&mut self, program: &mut Program) -> Result<bool, String> {
        match program {
            Program::Cellflow(s) => {
                let b = s.params.register_base;
                let (seq, mode) = (self.in_int[b], self.in_int[b + 1]);
                if seq != s.last_seq {
                    s.last_seq = seq;
                    s.stale = 0;
                } else {
                    s.stale = s.stale.saturating_add(1);
                }
                self.out_int[b] = seq;
                if mode == 1 && s.stale < s.params.max_stale_cycles {
                    let q = self.inverse_near(&self.pose_registers(b), &self.q)?;
                    self.out_int[b + 1] = 2;
                    self.motion = Motion::Servo(q);
                } else {
                    self.out_int[b + 1] = if s.stale >= s.params.max_stale_cycles { 3 } else { 1 };
                    self.hold();
                }
                Ok(true)
            }
            Program::UrRtde(s) => {
                let off = s.off;
                if s.blocking {
                    if !self.path_done() {
                        return Ok(true);
                    }
                    s.blocking = false;
                    self.out_int[off] = 2; // signal_done_with_cmd()
                }
                let cmd = self.in_int[off];
                if UR_RTDE_REALTIME.contains(&cmd) {
                    self.ur_rtde_command(s, cmd)?;
                    self.out_int[off] = 1; // signal_ready()
                } else if cmd == 0 {
                    s.executing = false;
                    self.out_int[off] = 1;
                } else if !s.executing {
                    s.executing = true;
                    if cmd == 255 {
                        self.note("rtde_control: Received stop script!".into());
                        return Ok(false);
                    }
                    self.ur_rtde_command(s, cmd)?;
                    if !s.blocking {
                        self.out_int[off] = 2;
                    }
                }
                Ok(true)
            }
        }
    }

    /// One command of ur_rtde's control script, with its arguments from the registers.
    fn ur_rtde_command(&mut self, s: &mut UrRtdeState, cmd: i32) -> Result<(), String> {
        let off = s.off;
        let d = |i: usize| self.in_double[off + i];
        let is_async = self.in_int[off + 1] == 1;
        match cmd {
            // moveJ (1), moveJ_IK (2), moveL (3), moveL_FK (4): target, velocity [6], acceleration [7].
            1..=4 => {
                let args = self.pose_registers(off);
                let (v, a) = (d(6), d(7));
                if !(v > 0.0 && a > 0.0 && v.is_finite() && a.is_finite()) {
                    return Err(format!("move command {cmd}: velocity {v} and acceleration {a} must be positive"));
                }
                let targets = match cmd {
                    1 => self.joint_path(&args, v, a),
                    2 => {
                        let q = self.inverse_near(&args, &self.q)?;
                        self.joint_path(&q, v, a)
                    }
                    3 => self.linear_path(&args, v, a)?,
                    _ => {
                        let pose = ur_pose_from_isometry(&self.model.forward(&args));
                        self.linear_path(&pose, v, a)?
                    }
                };
                self.motion = Motion::Path { targets, next: 0 };
                s.blocking = !is_async;
            }
            11 => self.motion = Motion::Servo(self.pose_registers(off)),
            24 => {
                let q = self.inverse_near(&self.pose_registers(off), &self.q)?;
                self.motion = Motion::Servo(q);
            }
            // speedStop (15), servoStop (16), stopL (33), stopJ (34).
            15 | 16 | 33 | 34 => self.hold(),
            35 => {
                let min_hz = d(0);
                if !(min_hz > 0.0 && min_hz.is_finite()) {
                    return Err(format!("rtde_set_watchdog: frequency {min_hz}"));
                }
                let variable = format!("input_int_register_{off}");
                self.note(format!("rtde_set_watchdog({variable}, {min_hz}, stop)"));
                self.watchdog = Some(Watchdog { variable, min_hz, last_update: self.time() });
            }
            other => return Err(format!("ur_rtde command {other} is not emulated by ur-sim")),
        }
        Ok(())
    }

    /// Per-cycle samples of a trapezoidal profile over `distance` at speed `v`, acceleration `a`:
    /// the fractions of the way done at the end of each cycle.
    fn profile(&self, distance: f64, v: f64, a: f64) -> Vec<f64> {
        if distance <= 1e-12 {
            return vec![1.0];
        }
        // Triangular when the distance is too short to reach v.
        let v = v.min((a * distance).sqrt());
        let t_acc = v / a;
        let d_acc = 0.5 * a * t_acc * t_acc;
        let t_total = 2.0 * t_acc + (distance - 2.0 * d_acc) / v;
        let steps = (t_total / self.period).ceil().max(1.0) as usize;
        (1..=steps)
            .map(|k| {
                let t = (k as f64 * self.period).min(t_total);
                let s = if t < t_acc {
                    0.5 * a * t * t
                } else if t < t_total - t_acc {
                    d_acc + v * (t - t_acc)
                } else {
                    let r = t_total - t;
                    distance - 0.5 * a * r * r
                };
                (s / distance).clamp(0.0, 1.0)
            })
            .collect()
    }

    fn joint_path(&self, target: &Joints, v: f64, a: f64) -> Vec<Joints> {
        let start = self.q;
        let distance = max_abs_diff(target, &start);
        self.profile(distance, v, a)
            .into_iter()
            .map(|f| std::array::from_fn(|i| start[i] + (target[i] - start[i]) * f))
            .collect()
    }

    /// A straight TCP line (position lerp, rotation slerp) sampled per cycle, IK along the way.
    fn linear_path(&self, target: &[f64; 6], v: f64, a: f64) -> Result<Vec<Joints>, String> {
        let from = self.model.forward(&self.q);
        let to = isometry_from_ur_pose(target).map_err(|e| format!("movel: {e}"))?;
        let distance = (to.translation.vector - from.translation.vector).norm();
        let mut near = self.q;
        let mut out = Vec::new();
        for f in self.profile(distance, v, a) {
            let p = from.translation.vector.lerp(&to.translation.vector, f);
            let r = from.rotation.slerp(&to.rotation, f);
            let pose = nalgebra::Isometry3::from_parts(p.into(), r);
            near = self.inverse_near(&ur_pose_from_isometry(&pose), &near)?;
            out.push(near);
        }
        Ok(out)
    }
}

fn max_abs_diff(a: &Joints, b: &Joints) -> f64 {
    (0..6).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::UR5;
    use crate::ur_rtde_sink::control_program::{ProgramParams, control_program};

    const HOME: Joints = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];

    fn controller() -> Controller {
        Controller::new(UR5, ControlVersion { major: 5, minor: 11, bugfix: 1, build: 0 }, HOME)
    }

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_robot_state_and_the_new_log_lines_read_the_controller() {
        let mut c = controller();
        let state = c.robot_state();
        assert!(state.connected && !state.program_running);
        assert_eq!((state.joints, state.motion), (HOME, MotionState::Idle));
        assert_eq!(state.runtime_state, runtime_state::STOPPED);
        c.note("one".into());
        let seen = c.log_total();
        c.note("two".into());
        c.note("three".into());
        assert_eq!(c.log_lines_after(seen), vec!["two".to_string(), "three".to_string()]);
        assert!(c.log_lines_after(c.log_total()).is_empty());
        // Lines no longer kept are skipped, not repeated.
        for i in 0..2 * LOG_LINES {
            c.note(format!("line {i}"));
        }
        assert_eq!(c.log_lines_after(seen).len(), LOG_LINES);
    }

    #[test]
    fn cellflow_program_servos_and_holds_when_stale() {
        let mut c = controller();
        c.start_program(ProgramShape::recognise(&control_program(&ProgramParams::for_rate(500.0))).unwrap());
        let mut pose = c.tcp_pose();
        let regs = names(&[
            "input_int_register_24",
            "input_int_register_25",
            "input_double_register_24",
            "input_double_register_25",
            "input_double_register_26",
            "input_double_register_27",
            "input_double_register_28",
            "input_double_register_29",
        ]);
        for seq in 1..=10 {
            pose[0] += 0.0005;
            let mut values = vec![Value::Int32(seq), Value::Int32(1)];
            values.extend(pose.iter().map(|v| Value::Double(*v)));
            c.apply_inputs(&regs, &values);
            c.cycle();
            assert_eq!(c.output_int_register(25), 2);
        }
        assert!((c.tcp_pose()[0] - pose[0]).abs() < 1e-9);
        // No new sequence number: one cycle still servos to the same target, then it holds.
        c.cycle();
        c.cycle();
        assert_eq!(c.output_int_register(25), 3);
        assert_eq!(c.joint_speeds(), [0.0; 6]);
        assert!(c.is_program_running());
    }

    #[test]
    fn watchdog_stops_the_program() {
        let mut c = controller();
        c.start_program(ProgramShape::recognise(&control_program(&ProgramParams::for_rate(500.0))).unwrap());
        // 10 Hz: 100 ms = 50 cycles of grace, then the program stops.
        for _ in 0..49 {
            c.cycle();
        }
        assert!(c.is_program_running());
        for _ in 0..3 {
            c.cycle();
        }
        assert!(!c.is_program_running());
        assert!(c.log_lines().any(|l| l.contains("RTDE watchdog")));
    }

    #[test]
    fn ur_rtde_movel_signals_done_after_the_motion() {
        let mut c = controller();
        c.start_program(ProgramShape::UrRtdeControl { register_offset: 0 });
        assert_eq!(c.output_int_register(0), 1);
        let mut target = c.tcp_pose();
        target[2] += 0.05;
        let mut regs = vec!["input_int_register_0".to_string()];
        let mut values = vec![Value::Int32(3)];
        for i in 0..8 {
            regs.push(format!("input_double_register_{i}"));
        }
        values.extend(target.iter().map(|v| Value::Double(*v)));
        values.extend([Value::Double(0.25), Value::Double(1.2)]);
        regs.push("input_int_register_1".into());
        values.push(Value::Int32(0));
        c.apply_inputs(&regs, &values);
        let mut cycles = 0;
        while c.output_int_register(0) != 2 {
            c.cycle();
            cycles += 1;
            assert!(cycles < 2000, "moveL never finished");
        }
        // 5 cm at 0.25 m/s with 1.2 m/s² ramps: about 0.41 s.
        assert!((180..240).contains(&cycles), "{cycles} cycles");
        assert!((c.tcp_pose()[2] - target[2]).abs() < 1e-6);
        c.apply_inputs(&regs[..1], &[Value::Int32(0)]);
        c.cycle();
        assert_eq!(c.output_int_register(0), 1);
    }

    #[test]
    fn protective_stop_halts_and_ends_the_program() {
        let mut c = controller();
        c.start_program(ProgramShape::UrRtdeControl { register_offset: 0 });
        c.set_protective_stop(true);
        assert!(!c.is_program_running());
        assert_ne!(c.safety_status_bits() & safety_bits::PROTECTIVE_STOPPED, 0);
        c.start_program(ProgramShape::UrRtdeControl { register_offset: 0 });
        assert!(!c.is_program_running(), "no program starts in a safety stop");
    }
}
