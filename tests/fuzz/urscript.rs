//! The URScript interpreter (`operators/robot/src/urscript/`): program text compiled by
//! `Compiled::from_text` and, when it compiles, run for a bounded number of control cycles
//! against a stand-in controller whose registers, inverse kinematics and motions answer
//! whatever the script asks (some requests refused), so that every built-in is reached.
//!
//! Checked besides "no panic": a compile error names a line of the text; a running program
//! stays within the interpreter's thread limit; a runtime error names a line. Motion targets
//! that are not finite are counted in the outcome (the interpreter hands on what a script
//! computes; refusing them is the simulated controller's job).
//!
//! NOT YET COMPILED: the interpreter is on branch feat/safety. When it is on main, add
//! `mod urscript;` and `&urscript::TARGET` to `tests/fuzz/mod.rs`, and a test `urscript` to
//! `tests/fuzz.rs` (its list test names the targets).

use std::sync::Arc;

use cellflow_robot::kinematics::Joints;
use cellflow_robot::ur_rtde_sink::control_program::{ProgramParams, control_program};
use cellflow_robot::urscript::interpreter::MAX_THREADS;
use cellflow_robot::urscript::{Compiled, Interpreter, Machine, MotionCommand, MotionId, ProgramEnd, WatchdogAction};

use super::Target;

pub static TARGET: Target = Target {
    name: "urscript",
    about: "URScript text compiled and run for bounded cycles against a stand-in controller",
    seeds,
    dictionary: &[
        "def ",
        "thread ",
        "end\n",
        "while True:\n",
        "if ",
        "elif ",
        "else:\n",
        "global ",
        "local ",
        "run ",
        "join ",
        "kill ",
        "return ",
        "break\n",
        "continue\n",
        "halt\n",
        "sync()\n",
        "servoj(",
        "speedj(",
        "stopj(",
        "movej(",
        "movel(",
        "get_inverse_kin(",
        "get_actual_joint_positions()",
        "get_actual_tcp_pose()",
        "read_input_integer_register(",
        "write_output_integer_register(",
        "read_input_float_register(",
        "rtde_set_watchdog(",
        "textmsg(",
        "popup(",
        "p[0, 0, 0, 0, 0, 0]",
        "[0, 0, 0, 0, 0, 0]",
        " / 0",
        "1e308 * 1e308",
        "-9223372036854775808",
        "\"input_int_register_24\"",
    ],
    run,
};

/// Cycles a program runs for: enough for loops, threads and motions to interact.
const CYCLES: u32 = 40;

/// A stand-in controller: registers that echo their number, motions that last a few cycles,
/// inverse kinematics that refuses far poses.
#[derive(Default)]
struct Bench {
    cycle: u64,
    q: Joints,
    motions: Vec<(MotionId, u64)>,
    log_lines: usize,
    non_finite_targets: usize,
}

fn register(n: i64) -> Result<usize, String> {
    usize::try_from(n).ok().filter(|&i| i < 48).ok_or_else(|| format!("no register {n}"))
}

impl Machine for Bench {
    fn period(&self) -> f64 {
        0.002
    }
    fn actual_joints(&self) -> Joints {
        self.q
    }
    fn actual_joint_speeds(&self) -> Joints {
        [0.0; 6]
    }
    fn actual_tcp_pose(&self) -> [f64; 6] {
        [0.1, 0.2, 0.3, 0.0, 3.14, 0.0]
    }
    fn actual_tcp_speed(&self) -> [f64; 6] {
        [0.0; 6]
    }
    fn forward_kin(&self, q: &Joints) -> [f64; 6] {
        *q
    }
    fn inverse_kin(&self, pose: &[f64; 6], _near: &Joints) -> Result<Joints, String> {
        if pose.iter().all(|v| v.abs() < 2.0) { Ok(*pose) } else { Err("out of reach".into()) }
    }
    fn read_input_integer_register(&self, n: i64) -> Result<i32, String> {
        register(n).map(|i| i as i32 * if self.cycle % 2 == 0 { 1 } else { -1 })
    }
    fn read_input_float_register(&self, n: i64) -> Result<f64, String> {
        register(n).map(|i| i as f64 * 0.1)
    }
    fn read_input_boolean_register(&self, n: i64) -> Result<bool, String> {
        register(n).map(|i| (i + self.cycle as usize) % 2 == 0)
    }
    fn write_output_integer_register(&mut self, n: i64, _value: i32) -> Result<(), String> {
        register(n).map(drop)
    }
    fn write_output_float_register(&mut self, n: i64, _value: f64) -> Result<(), String> {
        register(n).map(drop)
    }
    fn write_output_boolean_register(&mut self, n: i64, _value: bool) -> Result<(), String> {
        register(n).map(drop)
    }
    fn command_motion(&mut self, command: MotionCommand) -> Result<MotionId, String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let ok = match &command {
            MotionCommand::ServoJ { q, time } => finite(q) && time.is_finite(),
            MotionCommand::SpeedJ { qd, a } => finite(qd) && a.is_finite(),
            MotionCommand::StopJ { a } | MotionCommand::StopL { a } => a.is_finite(),
            MotionCommand::MoveJ { q, a, v } => finite(q) && a.is_finite() && v.is_finite(),
            MotionCommand::MoveL { pose, a, v } => finite(pose) && a.is_finite() && v.is_finite(),
        };
        if !ok {
            self.non_finite_targets += 1;
        }
        let id = self.motions.len() as u64 + 1;
        self.motions.push((id, self.cycle + 3));
        Ok(id)
    }
    fn motion_active(&self, id: MotionId) -> bool {
        self.motions.last().is_some_and(|(last, ends)| *last == id && self.cycle < *ends)
    }
    fn set_watchdog(&mut self, _variable: &str, _min_frequency: f64, _action: WatchdogAction) -> Result<(), String> {
        Ok(())
    }
    fn log(&mut self, _text: String) {
        self.log_lines += 1;
    }
    fn popup(&mut self, _text: String, _title: String, _blocking: bool) {
        self.log_lines += 1;
    }
    fn popup_open(&self) -> bool {
        false
    }
}

/// The input is the program text (lossy UTF-8).
fn run(data: &[u8]) -> String {
    let text = String::from_utf8_lossy(data);
    let lines = text.lines().count().max(1) as u32;
    let compiled = match Compiled::from_text(&text) {
        Ok(c) => c,
        Err(e) => {
            assert!(e.line >= 1 && e.line <= lines + 1, "line {} of {lines}: {e}", e.line);
            return "compile error".into();
        }
    };
    let mut interpreter = Interpreter::new(Arc::new(compiled));
    let mut bench = Bench::default();
    for _ in 0..CYCLES {
        let end = interpreter.run_cycle(&mut bench);
        assert!(interpreter.thread_count() <= MAX_THREADS, "{} threads", interpreter.thread_count());
        match end {
            Some(ProgramEnd::Finished) => return "finished".into(),
            Some(ProgramEnd::Halted { .. }) => return "halted".into(),
            Some(ProgramEnd::Error { error, .. }) => {
                assert!(error.line >= 1, "{error}");
                return "runtime error".into();
            }
            None => bench.cycle += 1,
        }
    }
    if bench.non_finite_targets > 0 { "running, non-finite target".into() } else { "running".into() }
}

fn seeds() -> Vec<Vec<u8>> {
    let sink = control_program(&ProgramParams::normal_priority(500.0));
    let small = "def m():\n  q = [0, 0, 0, 0, 0, 0]\n  q[2] = 1.5\n  pose = p[0.1, 0, 0, 0, 0, 0]\n  \
                 pose[2] = q[2] * 2\n  thread t():\n    while True:\n      sync()\n    end\n  end\n  \
                 h = run t()\n  servoj(q, 0, 0, 0.008, 0.1, 300)\n  kill h\n  textmsg(pose)\nend\n";
    vec![sink.into_bytes(), small.as_bytes().to_vec()]
}
