use std::sync::Arc;

use super::*;
use crate::urscript::compile::Compiled;

/// A stand-in controller: registers, a log, and motions that last a fixed number of cycles
/// (`servoj` moves the joints at once).
struct Bench {
    cycle: u64,
    q: Joints,
    in_int: [i32; 48],
    out_int: [i32; 48],
    log: Vec<String>,
    motions: Vec<(MotionId, MotionCommand, u64)>,
    watchdog: Option<(String, f64, WatchdogAction)>,
}

impl Bench {
    fn new() -> Bench {
        Bench {
            cycle: 0,
            q: [0.0; 6],
            in_int: [0; 48],
            out_int: [0; 48],
            log: Vec::new(),
            motions: Vec::new(),
            watchdog: None,
        }
    }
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
        [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]
    }
    fn actual_tcp_speed(&self) -> [f64; 6] {
        [0.0; 6]
    }
    fn forward_kin(&self, q: &Joints) -> [f64; 6] {
        *q
    }
    fn inverse_kin(&self, pose: &[f64; 6], _near: &Joints) -> Result<Joints, String> {
        if pose[0] > 1.0 { Err("out of reach".into()) } else { Ok(*pose) }
    }
    fn read_input_integer_register(&self, n: i64) -> Result<i32, String> {
        usize::try_from(n).ok().and_then(|i| self.in_int.get(i).copied()).ok_or_else(|| format!("no register {n}"))
    }
    fn read_input_float_register(&self, n: i64) -> Result<f64, String> {
        self.read_input_integer_register(n).map(f64::from)
    }
    fn read_input_boolean_register(&self, n: i64) -> Result<bool, String> {
        self.read_input_integer_register(n).map(|v| v != 0)
    }
    fn write_output_integer_register(&mut self, n: i64, value: i32) -> Result<(), String> {
        let slot =
            usize::try_from(n).ok().and_then(|i| self.out_int.get_mut(i)).ok_or_else(|| format!("no register {n}"))?;
        *slot = value;
        Ok(())
    }
    fn write_output_float_register(&mut self, n: i64, value: f64) -> Result<(), String> {
        self.write_output_integer_register(n, value as i32)
    }
    fn write_output_boolean_register(&mut self, n: i64, value: bool) -> Result<(), String> {
        self.write_output_integer_register(n, i32::from(value))
    }
    fn command_motion(&mut self, command: MotionCommand) -> Result<MotionId, String> {
        let id = self.motions.len() as u64 + 1;
        let lasts = match &command {
            MotionCommand::ServoJ { q, .. } => {
                self.q = *q;
                0
            }
            MotionCommand::MoveJ { .. } | MotionCommand::MoveL { .. } => 10,
            _ => 3,
        };
        self.motions.push((id, command, self.cycle + lasts));
        Ok(id)
    }
    fn motion_active(&self, id: MotionId) -> bool {
        self.motions.last().is_some_and(|(last, _, ends)| *last == id && self.cycle < *ends)
    }
    fn set_watchdog(&mut self, variable: &str, min_frequency: f64, action: WatchdogAction) -> Result<(), String> {
        self.watchdog = Some((variable.to_string(), min_frequency, action));
        Ok(())
    }
    fn log(&mut self, text: String) {
        self.log.push(text);
    }
    fn popup(&mut self, text: String, title: String, _blocking: bool) {
        self.log.push(format!("popup {title}: {text}"));
    }
    fn popup_open(&self) -> bool {
        false
    }
}

fn start(text: &str) -> Interpreter {
    Interpreter::new(Arc::new(Compiled::from_text(text).unwrap_or_else(|e| panic!("{e}"))))
}

/// Runs up to `cycles` cycles; returns how the program ended, if it did.
fn run(interpreter: &mut Interpreter, bench: &mut Bench, cycles: u64) -> Option<ProgramEnd> {
    for _ in 0..cycles {
        if let Some(end) = interpreter.run_cycle(bench) {
            return Some(end);
        }
        bench.cycle += 1;
    }
    None
}

#[test]
fn a_loop_with_sync_runs_once_per_cycle() {
    let mut p = start(
        "def m():\n  n = 0\n  while True:\n    n = n + 1\n    write_output_integer_register(0, n)\n    sync()\n  end\nend\n",
    );
    let mut bench = Bench::new();
    assert_eq!(run(&mut p, &mut bench, 5), None);
    assert_eq!(bench.out_int[0], 5);
    assert_eq!(p.global("n"), Some(&Value::Int(5)));
}

#[test]
fn servoj_takes_its_time_and_moves_take_theirs() {
    let mut p = start(
        "def m():\n  servoj([0.1, 0, 0, 0, 0, 0], t=0.008)\n  write_output_integer_register(0, 1)\n  movej([0, 0, 0, 0, 0, 0.5], a=1.4, v=1.05)\n  textmsg(\"at \", get_actual_joint_positions())\n  write_output_integer_register(0, 2)\nend\n",
    );
    let mut bench = Bench::new();
    run(&mut p, &mut bench, 3);
    assert_eq!(bench.out_int[0], 0, "servoj with t = 8 ms waits 4 cycles");
    run(&mut p, &mut bench, 2);
    assert_eq!(bench.out_int[0], 1);
    assert!(matches!(bench.motions[1].1, MotionCommand::MoveJ { q, a, v } if q[5] == 0.5 && a == 1.4 && v == 1.05));
    let end = run(&mut p, &mut bench, 20);
    assert_eq!(end, Some(ProgramEnd::Finished));
    assert_eq!(bench.out_int[0], 2, "after the move");
    assert_eq!(bench.log, ["at [0.1, 0, 0, 0, 0, 0]"]);
}

#[test]
fn threads_run_beside_the_program_and_can_be_killed_or_joined() {
    let mut p = start(
        "def m():\n  global count = 0\n  thread counter():\n    while True:\n      count = count + 1\n      sync()\n    end\n  end\n  thread short():\n    sync()\n    sync()\n  end\n  t = run counter()\n  sleep(0.01)\n  kill t\n  write_output_integer_register(1, count)\n  s = run short()\n  join s\n  write_output_integer_register(2, 1)\nend\n",
    );
    let mut bench = Bench::new();
    assert_eq!(run(&mut p, &mut bench, 100), Some(ProgramEnd::Finished));
    // The counter thread starts in the cycle after `run` and counts once per cycle until the
    // program wakes from its 5-cycle sleep and kills it.
    assert!((4..=6).contains(&bench.out_int[1]), "{}", bench.out_int[1]);
    assert_eq!(bench.out_int[2], 1);
    assert_eq!(p.thread_count(), 0);
}

#[test]
fn an_unknown_function_is_a_runtime_error_where_it_is_called() {
    let mut p =
        start("def m():\n  write_output_integer_register(0, 7)\n  sync()\n  force_mode(p[0, 0, 0, 0, 0, 0])\nend\n");
    let mut bench = Bench::new();
    let end = run(&mut p, &mut bench, 10);
    assert_eq!(
        end,
        Some(ProgramEnd::Error { thread: "m".into(), error: ScriptError::new(4, "unknown function `force_mode`") })
    );
    assert_eq!(bench.out_int[0], 7, "what came before ran");
    assert!(Compiled::from_text("def m():\n  force_mode(1)\nend\n").unwrap().unknown_functions == ["force_mode"]);
}

#[test]
fn a_loop_that_never_waits_is_paused_each_cycle_and_then_stopped() {
    let mut p = start("def m():\n  x = 0\n  while True:\n    x = x + 1\n  end\nend\n");
    let mut bench = Bench::new();
    assert_eq!(run(&mut p, &mut bench, u64::from(STARVED_CYCLES) - 1), None, "each cycle returns");
    match run(&mut p, &mut bench, 1) {
        Some(ProgramEnd::Error { error, .. }) => {
            assert!((3..=4).contains(&error.line), "{error}");
            assert!(error.message.contains("runtime too much behind"), "{error}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn runtime_errors_name_their_line() {
    let cases = [
        ("def m():\n  q = [1, 2]\n  x = q[2]\nend\n", 3, "index 2 is out of range"),
        ("def m():\n  x = 1 / 0\nend\n", 2, "division by zero"),
        ("def m():\n  x = y + 1\nend\n", 2, "variable `y` is used before it has a value"),
        ("def m():\n  if 1:\n  end\nend\n", 2, "a condition must be a boolean"),
        ("def m():\n  servoj([0, 0, 0], t=0.002)\nend\n", 2, "`q` must be six numbers"),
        ("def m():\n  servoj([0, 0, 0, 0, 0, 0], t=0.002, gain=5)\nend\n", 2, "gain 5 is not in [100, 2000]"),
        ("def m():\n  stopj(a=2, b=3)\nend\n", 2, "unknown argument `b`"),
        ("def m():\n  read_input_integer_register(99)\nend\n", 2, "no register 99"),
        ("def m():\n  q = get_inverse_kin(p[2, 0, 0, 0, 0, 0])\nend\n", 2, "out of reach"),
        ("def m():\n  def f(n):\n    return f(n + 1)\n  end\n  f(0)\nend\n", 3, "calls nested more than"),
    ];
    for (text, line, message) in cases {
        let mut p = start(text);
        match run(&mut p, &mut Bench::new(), 10) {
            Some(ProgramEnd::Error { error, .. }) => {
                assert_eq!(error.line, line, "{text}: {error}");
                assert!(error.message.contains(message), "{text}: {error}");
            }
            other => panic!("{text}: {other:?}"),
        }
    }
}

#[test]
fn halt_ends_the_program() {
    let mut p =
        start("def m():\n  thread t():\n    while True:\n      sync()\n    end\n  end\n  run t()\n  halt\nend\n");
    assert_eq!(run(&mut p, &mut Bench::new(), 5), Some(ProgramEnd::Halted { line: 8 }));
    assert_eq!(p.thread_count(), 0);
}

#[test]
fn functions_update_declared_globals_and_keep_their_own_locals() {
    // ur_rtde's functions assign the program's globals without a qualifier.
    let mut p = start(
        "def m():\n  global counter = 0\n  def bump(by):\n    counter = counter + by\n    scratch = by\n    return scratch * 2\n  end\n  r = bump(3)\n  r = r + bump(by=1)\n  write_output_integer_register(0, counter)\n  write_output_integer_register(1, r)\nend\n",
    );
    let mut bench = Bench::new();
    assert_eq!(run(&mut p, &mut bench, 2), Some(ProgramEnd::Finished));
    assert_eq!((bench.out_int[0], bench.out_int[1]), (4, 8));
    assert_eq!(p.global("scratch"), None);
}

#[test]
fn lists_poses_and_logic() {
    let mut p = start(
        "def m():\n  q = [0, 0, 0, 0, 0, 0]\n  q[2] = 1.5\n  pose = p[0.1, 0, 0, 0, 0, 0]\n  pose[2] = q[2] * 2\n  ok = pose[2] == 3 and not (q[0] != 0) or False\n  if ok:\n    textmsg(pose)\n  end\n  rtde_set_watchdog(\"input_int_register_24\", 10, \"stop\")\nend\n",
    );
    let mut bench = Bench::new();
    assert_eq!(run(&mut p, &mut bench, 2), Some(ProgramEnd::Finished));
    assert_eq!(bench.log, ["p[0.1, 0, 3, 0, 0, 0]"]);
    assert_eq!(bench.watchdog, Some(("input_int_register_24".into(), 10.0, WatchdogAction::Stop)));
}

#[test]
fn no_edit_of_a_real_program_panics_the_compiler_or_the_interpreter() {
    // Every third character of the sink's program replaced by characters that change its
    // structure: each variant is either refused with an error or runs (and may stop with one).
    let text = crate::ur_rtde_sink::control_program::control_program(
        &crate::ur_rtde_sink::control_program::ProgramParams::normal_priority(500.0),
    );
    let (mut compiled, mut refused) = (0, 0);
    for (at, _) in text.char_indices().step_by(3) {
        for replacement in ["(", "]", ":", "\n", "\"", "9e9", "p[", " end "] {
            let mut edited = text.clone();
            let width = edited[at..].chars().next().map_or(0, char::len_utf8);
            edited.replace_range(at..at + width, replacement);
            match Compiled::from_text(&edited) {
                Ok(program) => {
                    compiled += 1;
                    let mut p = Interpreter::new(Arc::new(program));
                    let mut bench = Bench::new();
                    bench.in_int[25] = 1;
                    run(&mut p, &mut bench, 5);
                }
                Err(e) => {
                    refused += 1;
                    assert!(e.line >= 1, "{e}");
                }
            }
        }
    }
    assert!(compiled > 0 && refused > 0, "{compiled} compiled, {refused} refused");
}
