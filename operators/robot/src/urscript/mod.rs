//! A URScript interpreter for the controller simulator: the subset that the `robot/ur-rtde`
//! sink's program and SDU ur_rtde's control script use.
//!
//! - [`lexer`]: text into tokens with lines;
//! - [`parser`]: tokens into functions, threads and statements;
//! - [`compile`]: statements into instructions for one stack machine, with every variable
//!   resolved to a local slot or a global;
//! - [`value`]: values and their operators;
//! - [`interpreter`]: threads of that machine, advanced one control cycle at a time against a
//!   [`Machine`] (the simulated controller), and the built-in functions.
//!
//! A key design decision: the interpreter has no host access. Everything a script can touch goes
//! through [`Machine`] — registers, the arm's state, motion commands, the watchdog, the log —
//! and each control cycle a thread runs at most [`interpreter::STEP_BUDGET`] instructions, so no
//! script can stall the simulator. A function the interpreter does not provide is a runtime
//! error of the program when it is called (the program stops and says where), never a crash.
//!
//! Language. `def`/`thread` … `end`, `while`/`if`/`elif`/`else`, `global`/`local` assignments,
//! list and pose (`p[…]`) literals with indexing and element assignment, arithmetic, comparison
//! and logic, `run`/`join`/`kill`, `break`/`continue`/`return`/`halt`, `enter_critical` and
//! `exit_critical` (no-ops: a thread runs uninterrupted within its cycle anyway). Scoping follows
//! the controller: a variable assigned in the program's own body is global, one assigned in a
//! function is local unless it is declared `global` somewhere in the program (ur_rtde's functions
//! update its globals that way) or the function declares it `local`. Division of two integers
//! gives a float.

pub mod compile;
pub mod interpreter;
pub mod lexer;
pub mod parser;
pub mod value;

pub use compile::Compiled;
pub use interpreter::{Interpreter, MotionId, ProgramEnd};

use crate::kinematics::Joints;

/// A problem in a script: at compile time (syntax, undefined thread) or at run time (unknown
/// function, wrong argument, division by zero), with the line it happened on.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct ScriptError {
    pub line: u32,
    pub message: String,
}

impl ScriptError {
    pub fn new(line: u32, message: impl Into<String>) -> ScriptError {
        ScriptError { line, message: message.into() }
    }
}

/// A motion a script commands.
#[derive(Clone, Debug, PartialEq)]
pub enum MotionCommand {
    /// `servoj`: reach `q` (rad) over the next `time` s.
    ServoJ { q: Joints, time: f64 },
    /// `speedj`: joint speeds (rad/s), reached with acceleration `a` (rad/s²).
    SpeedJ { qd: Joints, a: f64 },
    /// `stopj`: decelerate every joint at `a` (rad/s²) to rest.
    StopJ { a: f64 },
    /// `stopl`: decelerate the tool at `a` (m/s²) to rest.
    StopL { a: f64 },
    /// `movej`: to `q` with a trapezoidal joint profile.
    MoveJ { q: Joints, a: f64, v: f64 },
    /// `movel`: a straight tool line to `pose` (`[x, y, z, rx, ry, rz]`, base frame).
    MoveL { pose: [f64; 6], a: f64, v: f64 },
}

/// What `rtde_set_watchdog` does when the variable is not updated in time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WatchdogAction {
    Ignore,
    Pause,
    Stop,
}

/// The controller as a script sees it. Register numbers are checked by the machine (an error
/// names the range).
pub trait Machine {
    /// Control period (s).
    fn period(&self) -> f64;
    fn actual_joints(&self) -> Joints;
    fn actual_joint_speeds(&self) -> Joints;
    /// The TCP pose `[x, y, z, rx, ry, rz]` in the base frame.
    fn actual_tcp_pose(&self) -> [f64; 6];
    fn actual_tcp_speed(&self) -> [f64; 6];
    /// The TCP pose of `q`.
    fn forward_kin(&self, q: &Joints) -> [f64; 6];
    /// The joints that put the TCP at `pose`, nearest `near`.
    fn inverse_kin(&self, pose: &[f64; 6], near: &Joints) -> Result<Joints, String>;
    fn read_input_integer_register(&self, n: i64) -> Result<i32, String>;
    fn read_input_float_register(&self, n: i64) -> Result<f64, String>;
    fn read_input_boolean_register(&self, n: i64) -> Result<bool, String>;
    fn write_output_integer_register(&mut self, n: i64, value: i32) -> Result<(), String>;
    fn write_output_float_register(&mut self, n: i64, value: f64) -> Result<(), String>;
    fn write_output_boolean_register(&mut self, n: i64, value: bool) -> Result<(), String>;
    /// Starts a motion, replacing the current one.
    fn command_motion(&mut self, command: MotionCommand) -> Result<MotionId, String>;
    /// Whether motion `id` is still under way (false once it ended or another replaced it).
    fn motion_active(&self, id: MotionId) -> bool;
    fn set_watchdog(&mut self, variable: &str, min_frequency: f64, action: WatchdogAction) -> Result<(), String>;
    /// A line for the controller log (`textmsg`).
    fn log(&mut self, text: String);
    /// A popup on the pendant; `blocking` ones wait for [`Machine::popup_open`] to end.
    fn popup(&mut self, text: String, title: String, blocking: bool);
    fn popup_open(&self) -> bool;
}
