//! The simulated controller: registers, arm, safety, the running program and the RTDE watchdog,
//! advanced one control cycle at a time by [`Controller::cycle`]. No threads, no sockets, no
//! clock: the servers around it decide when a cycle happens (real time or lockstep).
//!
//! Programs. An uploaded script is compiled and run by the URScript interpreter
//! ([`crate::urscript`]): each cycle every program thread runs until it waits, then the arm moves.
//! A compile error refuses the script, a runtime error (an unknown function included) ends the
//! program; both are logged and kept for the dashboard ([`Controller::program_error`]).
//!
//! Motion model. `servoj` is followed with no further lag: each cycle every joint moves toward
//! the target by at most its speed limit times the period (UR5 limits from
//! [`crate::kinematics`]), so a setpoint within the speed limits is reached in one cycle.
//! `movej`/`movel` follow trapezoidal profiles, `speedj` ramps to its speeds. Stops decelerate,
//! as a real controller brakes: `stopj(a)` slows every joint at `a` rad/s² (synchronously, so the
//! arm stays on its path), `stopl(a)` at the joint rate that slows the tool at `a` m/s², and a
//! program that ends, a watchdog trip, a protective or emergency stop brake at
//! [`STOP_DECELERATION`].

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;

use cellflow_schemas::{MotionState, RobotStateMsg};

use crate::kinematics::rotation_vector::{isometry_from_ur_pose, ur_pose_from_isometry};
use crate::kinematics::{ArmModel, Joints};
use crate::rtde::protocol::ControlVersion;
use crate::rtde::recipe::Value;
use crate::rtde::variables::{REGISTER_COUNT, Register, output_type};
use crate::urscript::{Compiled, Interpreter, Machine, MotionCommand, MotionId, ProgramEnd, WatchdogAction};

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

/// Joint deceleration (rad/s²) of a stop the program does not command: its end, a watchdog
/// trip, a protective or an emergency stop.
pub const STOP_DECELERATION: f64 = 10.0;

#[derive(Clone, Debug)]
enum Motion {
    /// At rest.
    Rest,
    Servo(Joints),
    Speed {
        target: Joints,
        a: f64,
    },
    /// Slowing every joint at `a` rad/s², in proportion, to rest.
    Stop {
        a: f64,
    },
    /// Per-cycle joint targets of a movej/movel.
    Path {
        targets: Vec<Joints>,
        next: usize,
    },
}

#[derive(Clone, Debug)]
struct Watchdog {
    variable: String,
    min_hz: f64,
    action: WatchdogAction,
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
    /// Id of the current motion; every command starts a new one.
    motion_id: MotionId,
    in_int: [i32; REGISTER_COUNT],
    in_double: [f64; REGISTER_COUNT],
    out_int: [i32; REGISTER_COUNT],
    out_double: [f64; REGISTER_COUNT],
    other_inputs: HashMap<String, Value>,
    out_bits: [bool; 128],
    protective_stop: bool,
    emergency_stop: bool,
    program: Option<Interpreter>,
    /// Name of the program running, or of the last one.
    program_name: String,
    /// Why the last program ended with an error (compile or runtime), for the dashboard.
    program_error: Option<String>,
    watchdog: Option<Watchdog>,
    popup: Option<String>,
    /// Input packages are dropped until this cycle (fault injection).
    ignore_inputs_until: u64,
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
            motion: Motion::Rest,
            motion_id: 0,
            in_int: [0; REGISTER_COUNT],
            in_double: [0.0; REGISTER_COUNT],
            out_int: [0; REGISTER_COUNT],
            out_double: [0.0; REGISTER_COUNT],
            other_inputs: HashMap::new(),
            out_bits: [false; 128],
            protective_stop: false,
            emergency_stop: false,
            program: None,
            program_name: "<none>".into(),
            program_error: None,
            watchdog: None,
            popup: None,
            ignore_inputs_until: 0,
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
    pub fn program_name(&self) -> &str {
        &self.program_name
    }
    /// Why the last program was refused or stopped with an error.
    pub fn program_error(&self) -> Option<&str> {
        self.program_error.as_deref()
    }
    /// The running program (for tests: its globals).
    pub fn program(&self) -> Option<&Interpreter> {
        self.program.as_ref()
    }
    pub fn protective_stopped(&self) -> bool {
        self.protective_stop
    }
    pub fn popup_text(&self) -> Option<&str> {
        self.popup.as_deref()
    }
    pub fn close_popup(&mut self) {
        self.popup = None;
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
                Some(Register::OutputBit(n)) => Value::Bool(self.out_bits.get(n).copied().unwrap_or(false)),
                Some(Register::InputBit(_)) => match self.other_inputs.get(name) {
                    Some(v) => *v,
                    None => Value::Bool(false),
                },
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

    /// Applies one input data package (already decoded against its recipe), unless inputs are
    /// being dropped ([`Controller::ignore_inputs`]).
    pub fn apply_inputs(&mut self, names: &[String], values: &[Value]) {
        if self.cycle < self.ignore_inputs_until {
            return;
        }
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

    /// Drops every input package for the next `cycles` cycles, as if the network lost them.
    pub fn ignore_inputs(&mut self, cycles: u64) {
        self.ignore_inputs_until = self.cycle + cycles;
    }

    /// Compiles and starts a script, replacing any running program (as the script port does).
    pub fn start_script(&mut self, text: &str) {
        let compiled = match Compiled::from_text(text) {
            Ok(c) => c,
            Err(e) => {
                let first = text.lines().map(str::trim).find(|l| !l.is_empty()).unwrap_or("");
                let error = format!("script `{first}` refused: {e}");
                self.note(error.clone());
                self.program_error = Some(error);
                return;
            }
        };
        self.end_program(None);
        if self.protective_stop || self.emergency_stop {
            self.note(format!("program {} not started: the robot is in a safety stop", compiled.name));
            return;
        }
        self.out_int = [0; REGISTER_COUNT];
        self.program_name = compiled.name.clone();
        self.program_error = None;
        if !compiled.unknown_functions.is_empty() {
            self.note(format!(
                "program {} calls functions the simulator does not provide (a runtime error if reached): {}",
                compiled.name,
                compiled.unknown_functions.join(", ")
            ));
        }
        self.note(format!("program {} started", compiled.name));
        self.program = Some(Interpreter::new(Arc::new(compiled)));
    }

    /// Stops the running program (if any); the arm brakes to rest.
    pub fn end_program(&mut self, reason: Option<&str>) {
        if self.program.take().is_some() {
            let line = match reason {
                Some(r) => format!("program {} stopped: {r}", self.program_name),
                None => format!("program {} ended", self.program_name),
            };
            self.note(line);
        }
        self.watchdog = None;
        self.brake(STOP_DECELERATION);
    }

    fn brake(&mut self, a: f64) {
        self.new_motion(if self.qd == [0.0; 6] { Motion::Rest } else { Motion::Stop { a } });
    }

    fn new_motion(&mut self, motion: Motion) -> MotionId {
        self.motion = motion;
        self.motion_id += 1;
        self.motion_id
    }

    pub fn set_protective_stop(&mut self, on: bool) {
        self.protective_stop = on;
        if on {
            self.end_program(Some("protective stop"));
        }
    }

    pub fn set_emergency_stop(&mut self, on: bool) {
        self.emergency_stop = on;
        if on {
            self.end_program(Some("emergency stop"));
        }
    }

    /// An operator moves the arm by hand (freedrive): only with no program running and the arm
    /// at rest, as on a real arm.
    pub fn move_by_hand(&mut self, joints: Joints) -> Result<(), String> {
        if self.program.is_some() {
            return Err(format!("program {} is running", self.program_name));
        }
        if self.qd != [0.0; 6] {
            return Err("the arm is moving".into());
        }
        if let Some((joint, value)) = self.model.limit_violation(&joints) {
            return Err(format!("joint {joint} at {value} rad is outside its limits"));
        }
        self.q = joints;
        self.note("arm moved by hand".into());
        Ok(())
    }

    /// One control cycle: watchdog, program threads, motion.
    pub fn cycle(&mut self) {
        self.cycle += 1;
        if let Some(w) = &self.watchdog
            && w.action != WatchdogAction::Ignore
            && self.time() - w.last_update > 1.0 / w.min_hz
        {
            let reason = format!("RTDE watchdog: {} not updated at {} Hz", w.variable, w.min_hz);
            self.end_program(Some(&reason));
        }
        if let Some(mut program) = self.program.take() {
            match program.run_cycle(self) {
                None => {
                    // A program may have been replaced from inside (never here) or ended by a
                    // stop during its own cycle; keep it only if nothing ended it.
                    if self.program.is_none() {
                        self.program = Some(program);
                    }
                }
                Some(end) => {
                    let reason = match end {
                        ProgramEnd::Finished => None,
                        ProgramEnd::Halted { line } => Some(format!("halt at line {line}")),
                        ProgramEnd::Error { thread, error } => {
                            let text = format!("runtime error in `{thread}`, {error}");
                            self.program_error = Some(text.clone());
                            Some(text)
                        }
                    };
                    self.program = Some(program);
                    self.end_program(reason.as_deref());
                }
            }
        }
        self.integrate();
    }

    fn integrate(&mut self) {
        let dt = self.period;
        let before = self.q;
        let limit = |i: usize| self.model.max_joint_speed[i];
        let target = match &mut self.motion {
            Motion::Rest => {
                self.qd = [0.0; 6];
                return;
            }
            Motion::Servo(t) => Some(*t),
            Motion::Path { targets, next } => {
                let t = targets[(*next).min(targets.len().saturating_sub(1))];
                *next += 1;
                Some(t)
            }
            Motion::Speed { target, a } => {
                let (target, a) = (*target, *a);
                for (i, t) in target.iter().enumerate() {
                    let v = self.qd[i] + (t - self.qd[i]).clamp(-a * dt, a * dt);
                    self.qd[i] = v.clamp(-limit(i), limit(i));
                    self.q[i] += self.qd[i] * dt;
                }
                None
            }
            Motion::Stop { a } => {
                let a = *a;
                let fastest = self.qd.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                if fastest <= a * dt {
                    self.qd = [0.0; 6];
                    self.motion = Motion::Rest;
                } else {
                    let scale = (fastest - a * dt) / fastest;
                    for i in 0..6 {
                        self.qd[i] *= scale;
                        self.q[i] += self.qd[i] * dt;
                    }
                }
                None
            }
        };
        if let Some(target) = target {
            for (i, t) in target.iter().enumerate() {
                let max_step = limit(i) * dt;
                self.q[i] += (t - self.q[i]).clamp(-max_step, max_step);
            }
            self.qd = std::array::from_fn(|i| (self.q[i] - before[i]) / dt);
        }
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

    /// IK of a URScript pose, the solution nearest `near`.
    fn inverse_near(&self, pose: &[f64; 6], near: &Joints) -> Result<Joints, String> {
        let iso = isometry_from_ur_pose(pose).map_err(|e| format!("get_inverse_kin: {e}"))?;
        self.model
            .inverse(&iso, near[5])
            .iter()
            .filter_map(|s| self.model.nearest_equivalent(&s.joints, near))
            .min_by(|a, b| max_abs_diff(a, near).total_cmp(&max_abs_diff(b, near)))
            .ok_or_else(|| format!("get_inverse_kin: no solution for p{pose:?}"))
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

    fn register(n: i64) -> Result<usize, String> {
        usize::try_from(n)
            .ok()
            .filter(|&i| i < REGISTER_COUNT)
            .ok_or_else(|| format!("register {n} is not in 0..{}", REGISTER_COUNT - 1))
    }

    fn bit_register(n: i64) -> Result<usize, String> {
        usize::try_from(n).ok().filter(|&i| i < 128).ok_or_else(|| format!("boolean register {n} is not in 0..127"))
    }
}

impl Machine for Controller {
    fn period(&self) -> f64 {
        self.period
    }
    fn actual_joints(&self) -> Joints {
        self.q
    }
    fn actual_joint_speeds(&self) -> Joints {
        self.qd
    }
    fn actual_tcp_pose(&self) -> [f64; 6] {
        self.tcp_pose()
    }
    fn actual_tcp_speed(&self) -> [f64; 6] {
        self.tcp_speed()
    }
    fn forward_kin(&self, q: &Joints) -> [f64; 6] {
        ur_pose_from_isometry(&self.model.forward(q))
    }
    fn inverse_kin(&self, pose: &[f64; 6], near: &Joints) -> Result<Joints, String> {
        self.inverse_near(pose, near)
    }
    fn read_input_integer_register(&self, n: i64) -> Result<i32, String> {
        Ok(self.in_int[Controller::register(n)?])
    }
    fn read_input_float_register(&self, n: i64) -> Result<f64, String> {
        Ok(self.in_double[Controller::register(n)?])
    }
    fn read_input_boolean_register(&self, n: i64) -> Result<bool, String> {
        let i = Controller::bit_register(n)?;
        Ok(matches!(self.other_inputs.get(&format!("input_bit_register_{i}")), Some(Value::Bool(true))))
    }
    fn write_output_integer_register(&mut self, n: i64, value: i32) -> Result<(), String> {
        self.out_int[Controller::register(n)?] = value;
        Ok(())
    }
    fn write_output_float_register(&mut self, n: i64, value: f64) -> Result<(), String> {
        self.out_double[Controller::register(n)?] = value;
        Ok(())
    }
    fn write_output_boolean_register(&mut self, n: i64, value: bool) -> Result<(), String> {
        self.out_bits[Controller::bit_register(n)?] = value;
        Ok(())
    }
    fn command_motion(&mut self, command: MotionCommand) -> Result<MotionId, String> {
        let limits_ok = |q: &Joints| self.model.limit_violation(q);
        let motion = match command {
            MotionCommand::ServoJ { q, .. } => {
                if let Some((joint, value)) = limits_ok(&q) {
                    return Err(format!("servoj: joint {joint} at {value} rad is outside its limits"));
                }
                Motion::Servo(q)
            }
            MotionCommand::SpeedJ { qd, a } => Motion::Speed { target: qd, a },
            MotionCommand::StopJ { a } => Motion::Stop { a },
            MotionCommand::StopL { a } => {
                // The joint deceleration that brings the tool to rest at `a` m/s².
                let tool = self.tcp_speed();
                let v = (tool[0] * tool[0] + tool[1] * tool[1] + tool[2] * tool[2]).sqrt();
                let fastest = self.qd.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
                let joint_a = if v > 1e-9 { fastest * a / v } else { a };
                Motion::Stop { a: joint_a.max(1e-6) }
            }
            MotionCommand::MoveJ { q, a, v } => {
                if let Some((joint, value)) = limits_ok(&q) {
                    return Err(format!("movej: joint {joint} at {value} rad is outside its limits"));
                }
                Motion::Path { targets: self.joint_path(&q, v, a), next: 0 }
            }
            MotionCommand::MoveL { pose, a, v } => Motion::Path { targets: self.linear_path(&pose, v, a)?, next: 0 },
        };
        let motion = match motion {
            Motion::Stop { .. } if self.qd == [0.0; 6] => Motion::Rest,
            other => other,
        };
        Ok(self.new_motion(motion))
    }
    fn motion_active(&self, id: MotionId) -> bool {
        if id != self.motion_id {
            return false;
        }
        match &self.motion {
            Motion::Rest => false,
            Motion::Stop { .. } => true,
            Motion::Path { .. } => !self.path_done(),
            Motion::Servo(_) | Motion::Speed { .. } => true,
        }
    }
    fn set_watchdog(&mut self, variable: &str, min_frequency: f64, action: WatchdogAction) -> Result<(), String> {
        match Register::parse(variable) {
            Some(Register::InputInt(_) | Register::InputDouble(_) | Register::InputBit(_)) => {}
            _ => return Err(format!("rtde_set_watchdog: `{variable}` is not an input register")),
        }
        self.note(format!("rtde_set_watchdog({variable}, {min_frequency}, {action:?})"));
        self.watchdog =
            Some(Watchdog { variable: variable.to_string(), min_hz: min_frequency, action, last_update: self.time() });
        Ok(())
    }
    fn log(&mut self, text: String) {
        self.note(text);
    }
    fn popup(&mut self, text: String, title: String, _blocking: bool) {
        self.note(format!("popup {title}: {text}"));
        self.popup = Some(text);
    }
    fn popup_open(&self) -> bool {
        self.popup.is_some()
    }
}

fn max_abs_diff(a: &Joints, b: &Joints) -> f64 {
    (0..6).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::UR5;
    use crate::ur_rtde_sink::control_program::{ProgramParams, control_program, program_state};

    const HOME: Joints = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];

    fn controller() -> Controller {
        Controller::new(UR5, ControlVersion { major: 5, minor: 11, bugfix: 1, build: 0 }, HOME)
    }

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    fn sink_registers() -> Vec<String> {
        let p = ProgramParams::normal_priority(500.0);
        let mut regs = vec![p.sequence_register(), p.mode_register()];
        regs.extend(p.joint_registers());
        regs
    }

    fn setpoint(c: &mut Controller, seq: i32, q: &Joints) {
        let mut values = vec![Value::Int32(seq), Value::Int32(1)];
        values.extend(q.iter().map(|v| Value::Double(*v)));
        c.apply_inputs(&sink_registers(), &values);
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
    fn the_sinks_program_servos_the_joints_and_holds_when_stale() {
        let mut c = controller();
        let params = ProgramParams::realtime_priority(500.0);
        c.start_script(&control_program(&params));
        assert!(c.is_program_running(), "{:?}", c.log_lines().collect::<Vec<_>>());
        let mut q = HOME;
        for seq in 1..=10 {
            q[0] += 0.001;
            setpoint(&mut c, seq, &q);
            c.cycle();
            assert_eq!(c.output_int_register(25), program_state::SERVOING);
        }
        assert_eq!(c.joints(), q);
        // No new sequence number: one more cycle servos to the same joints, then it holds.
        c.cycle();
        c.cycle();
        assert_eq!(c.output_int_register(25), program_state::HOLDING);
        assert_eq!(c.joint_speeds(), [0.0; 6]);
        assert!(c.is_program_running());
    }

    #[test]
    fn a_setpoint_that_jumps_stops_the_arm_and_ends_the_program() {
        let mut c = controller();
        c.start_script(&control_program(&ProgramParams::normal_priority(500.0)));
        let mut q = HOME;
        q[2] += 0.2;
        setpoint(&mut c, 1, &q);
        // The check, then `stopj` (at rest: one cycle), then `halt`.
        c.cycle();
        c.cycle();
        assert!(!c.is_program_running());
        assert_eq!(c.joints(), HOME, "the arm never moved");
        assert_eq!(c.output_int_register(25), program_state::REFUSED);
        assert!(
            c.log_lines().any(|l| l == "cellflow_servo: setpoint jumps on joint 2"),
            "{:?}",
            c.log_lines().collect::<Vec<_>>()
        );
        assert!(c.log_lines().any(|l| l.contains("stopped: halt at line")));
    }

    #[test]
    fn watchdog_stops_the_program() {
        let mut c = controller();
        c.start_script(&control_program(&ProgramParams::normal_priority(500.0)));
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
    fn a_script_error_is_logged_and_kept_for_the_dashboard() {
        let mut c = controller();
        c.start_script("def broken():\n  x = (1\nend\n");
        assert!(!c.is_program_running());
        assert!(c.program_error().is_some_and(|e| e.contains("refused: line 3")), "{:?}", c.program_error());
        c.start_script("def p():\n  sync()\n  frobnicate(1)\nend\n");
        assert!(c.is_program_running());
        assert!(c.log_lines().any(|l| l.contains("does not provide") && l.contains("frobnicate")));
        c.cycle();
        c.cycle();
        assert!(!c.is_program_running());
        let error = c.program_error().unwrap();
        assert_eq!(error, "runtime error in `p`, line 3: unknown function `frobnicate`");
        assert!(c.log_lines().any(|l| l == format!("program p stopped: {error}")));
    }

    #[test]
    fn movel_reaches_its_target_and_stopj_brakes() {
        let mut c = controller();
        let mut target = c.tcp_pose();
        target[2] += 0.05;
        let p = |v: &[f64; 6]| format!("p[{}]", v.map(|x| x.to_string()).join(", "));
        c.start_script(&format!(
            "def m():\n  movel({}, a=1.2, v=0.25)\n  write_output_integer_register(0, 2)\nend\n",
            p(&target)
        ));
        let mut cycles = 0;
        while c.output_int_register(0) != 2 {
            c.cycle();
            cycles += 1;
            assert!(cycles < 2000, "moveL never finished");
        }
        // 5 cm at 0.25 m/s with 1.2 m/s² ramps: about 0.41 s.
        assert!((180..240).contains(&cycles), "{cycles} cycles");
        assert!((c.tcp_pose()[2] - target[2]).abs() < 1e-6);
        // speedj, then stopj at 2 rad/s²: from 0.2 rad/s that is 100 ms, 50 cycles.
        c.start_script("def s():\n  speedj([0.2, 0, 0, 0, 0, 0], a=5, t=0.1)\n  stopj(2)\n  write_output_integer_register(0, 3)\nend\n");
        let mut braking = 0;
        while c.output_int_register(0) != 3 {
            c.cycle();
            if c.joint_speeds()[0] > 0.0 && c.joint_speeds()[0] < 0.2 - 1e-9 {
                braking += 1;
            }
            assert!(c.cycle < 10_000);
        }
        assert!((55..=70).contains(&braking), "{braking} cycles of ramps");
        assert_eq!(c.joint_speeds(), [0.0; 6]);
    }

    #[test]
    fn a_protective_stop_ends_the_program_and_brakes() {
        let mut c = controller();
        c.start_script("def s():\n  speedj([0.5, 0, 0, 0, 0, 0], a=100)\n  while True:\n    sync()\n  end\nend\n");
        for _ in 0..10 {
            c.cycle();
        }
        assert!((c.joint_speeds()[0] - 0.5).abs() < 1e-12);
        c.set_protective_stop(true);
        assert!(!c.is_program_running());
        assert_ne!(c.safety_status_bits() & safety_bits::PROTECTIVE_STOPPED, 0);
        // 0.5 rad/s at 10 rad/s²: 25 cycles.
        let mut cycles = 0;
        while c.joint_speeds() != [0.0; 6] {
            c.cycle();
            cycles += 1;
        }
        assert!((24..=26).contains(&cycles), "{cycles}");
        c.start_script("def s():\n  sync()\nend\n");
        assert!(!c.is_program_running(), "no program starts in a safety stop");
        assert!(c.move_by_hand(HOME).is_ok());
        assert_eq!(c.joints(), HOME);
    }

    #[test]
    fn inputs_can_be_dropped_and_the_hand_moves_only_a_resting_arm_without_a_program() {
        let mut c = controller();
        c.ignore_inputs(5);
        c.apply_inputs(&names(&["input_int_register_24"]), &[Value::Int32(7)]);
        assert_eq!(c.output("input_int_register_24"), Some(Value::Int32(0)));
        for _ in 0..5 {
            c.cycle();
        }
        c.apply_inputs(&names(&["input_int_register_24"]), &[Value::Int32(7)]);
        assert_eq!(c.output("input_int_register_24"), Some(Value::Int32(7)));
        c.start_script("def s():\n  while True:\n    sync()\n  end\nend\n");
        assert!(c.move_by_hand(HOME).unwrap_err().contains("is running"));
    }
}
