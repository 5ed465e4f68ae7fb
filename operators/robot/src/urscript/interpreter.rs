//! The threads of a compiled program, advanced one control cycle at a time, and the built-in
//! functions.
//!
//! Time. [`Interpreter::run_cycle`] runs every thread until it gives up the rest of the cycle:
//! `sync()` and `servoj(…, t)` wait for the next cycle(s), `stopj`/`stopl`/`movej`/`movel` until
//! their motion is over, `join` until the thread ends. A thread that computes without waiting is
//! paused after [`STEP_BUDGET`] instructions and goes on in the next cycle; one that never waits
//! for [`STARVED_CYCLES`] cycles in a row is a runtime error, as a real controller's "runtime too
//! much behind". When the program's own thread ends, the program ends and its threads with it.
//!
//! Beyond the subset in [`super`] the built-ins include what the ur_rtde paths used by tests need
//! (`stopl`, `get_forward_kin`, `get_steptime`, `is_steady`, math) and accept, without effect,
//! the force-mode settings ur_rtde's script makes when it starts.

use std::sync::Arc;

use super::compile::{Compiled, Op, Var};
use super::parser::BinOp;
use super::value::{self, Value};
use super::{Machine, MotionCommand, ScriptError, WatchdogAction};
use crate::kinematics::Joints;

/// Instructions one thread may run in one control cycle before it is paused.
pub const STEP_BUDGET: u32 = 20_000;
/// Cycles in a row a thread may use its whole budget without waiting.
pub const STARVED_CYCLES: u32 = 50;
/// Threads running at once, the program's own included.
pub const MAX_THREADS: usize = 32;
/// Nested function calls in one thread.
pub const MAX_CALL_DEPTH: usize = 100;
/// Values on one thread's stack.
pub const MAX_STACK: usize = 10_000;
/// Deceleration (rad/s²) when a thread that commanded the current motion is killed.
pub const KILL_DECELERATION: f64 = 10.0;

/// The handle of the program's own thread.
const MAIN_THREAD: u32 = 1;

/// A motion started by a script (see [`Machine::command_motion`]).
pub type MotionId = u64;

/// How a program ended.
#[derive(Clone, Debug, PartialEq)]
pub enum ProgramEnd {
    /// Its own thread returned.
    Finished,
    /// `halt`.
    Halted { line: u32 },
    /// A runtime error in one of its threads.
    Error { thread: String, error: ScriptError },
}

/// The names [`call_builtin`] answers to.
const BUILTINS: &[&str] = &[
    "sync",
    "sleep",
    "textmsg",
    "popup",
    "servoj",
    "speedj",
    "stopj",
    "stopl",
    "movej",
    "movel",
    "get_inverse_kin",
    "get_forward_kin",
    "get_actual_joint_positions",
    "get_actual_joint_speeds",
    "get_actual_tcp_pose",
    "get_actual_tcp_speed",
    "get_target_joint_positions",
    "get_target_joint_speeds",
    "get_target_tcp_pose",
    "get_target_tcp_speed",
    "read_input_integer_register",
    "read_input_float_register",
    "read_input_boolean_register",
    "write_output_integer_register",
    "write_output_float_register",
    "write_output_boolean_register",
    "rtde_set_watchdog",
    "get_steptime",
    "is_steady",
    "force_mode_set_gain_scaling",
    "force_mode_set_damping",
    "norm",
    "sqrt",
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "pow",
    "floor",
    "ceil",
    "d2r",
    "r2d",
];

/// Whether `name` is a built-in function.
pub fn is_builtin(name: &str) -> bool {
    BUILTINS.contains(&name)
}

#[derive(Clone, Debug, PartialEq)]
enum Wait {
    Ready,
    /// Runnable again in this many cycles (1: the next one).
    Cycles(u64),
    Motion(MotionId),
    Join(u32),
    Popup,
}

#[derive(Clone, Debug)]
struct Frame {
    function: usize,
    pc: usize,
    locals: Vec<Option<Value>>,
}

#[derive(Clone, Debug)]
struct Thread {
    handle: u32,
    name: String,
    frames: Vec<Frame>,
    stack: Vec<Value>,
    wait: Wait,
    /// Consecutive cycles this thread used its whole budget.
    busy_cycles: u32,
    /// The last motion it commanded.
    motion: Option<MotionId>,
}

/// One running program.
#[derive(Clone, Debug)]
pub struct Interpreter {
    program: Arc<Compiled>,
    globals: Vec<Option<Value>>,
    threads: Vec<Thread>,
    next_handle: u32,
    /// Threads killed during the current slice, removed when it ends.
    killed: Vec<u32>,
}

/// What a thread's slice of a cycle ended with.
enum Slice {
    /// It waits (or was paused by the budget): run it again in a later cycle.
    Continue,
    /// It returned from its function.
    Done,
    Halt(u32),
}

impl Interpreter {
    pub fn new(program: Arc<Compiled>) -> Interpreter {
        let main = program.main;
        let mut interpreter = Interpreter {
            globals: vec![None; program.globals.len()],
            threads: Vec::new(),
            next_handle: 1,
            killed: Vec::new(),
            program,
        };
        let thread = interpreter.new_thread(main);
        interpreter.threads.push(thread);
        interpreter
    }

    /// The program's name.
    pub fn name(&self) -> &str {
        &self.program.name
    }

    /// Threads alive, the program's own included.
    pub fn thread_count(&self) -> usize {
        self.threads.len()
    }

    /// A global's value, if the program set it (for tests and the dashboard).
    pub fn global(&self, name: &str) -> Option<&Value> {
        let i = self.program.globals.iter().position(|g| g == name)?;
        self.globals[i].as_ref()
    }

    fn new_thread(&mut self, function: usize) -> Thread {
        let f = &self.program.functions[function];
        let handle = self.next_handle;
        self.next_handle = self.next_handle.wrapping_add(1).max(1);
        Thread {
            handle,
            name: f.name.clone(),
            frames: vec![Frame { function, pc: 0, locals: vec![None; f.locals.len()] }],
            stack: Vec::new(),
            wait: Wait::Ready,
            busy_cycles: 0,
            motion: None,
        }
    }

    /// One control cycle of every thread; `Some` once the program has ended.
    pub fn run_cycle(&mut self, machine: &mut dyn Machine) -> Option<ProgramEnd> {
        let handles: Vec<u32> = self.threads.iter().map(|t| t.handle).collect();
        for handle in handles {
            let Some(index) = self.threads.iter().position(|t| t.handle == handle) else { continue };
            let outcome = self.slice(index, machine);
            let killed = std::mem::take(&mut self.killed);
            self.threads.retain(|t| !killed.contains(&t.handle));
            match outcome {
                Ok(Slice::Continue) => {}
                Ok(Slice::Done) => {
                    self.threads.retain(|t| t.handle != handle);
                    if handle == MAIN_THREAD {
                        self.threads.clear();
                        return Some(ProgramEnd::Finished);
                    }
                }
                Ok(Slice::Halt(line)) => {
                    self.threads.clear();
                    return Some(ProgramEnd::Halted { line });
                }
                Err(error) => {
                    let thread = self
                        .threads
                        .iter()
                        .find(|t| t.handle == handle)
                        .map_or_else(|| self.program.name.clone(), |t| t.name.clone());
                    self.threads.clear();
                    return Some(ProgramEnd::Error { thread, error });
                }
            }
        }
        if !self.threads.iter().any(|t| t.handle == MAIN_THREAD) {
            self.threads.clear();
            return Some(ProgramEnd::Finished);
        }
        None
    }

    fn ready(&mut self, index: usize, machine: &dyn Machine) -> bool {
        let alive = |h: u32, threads: &[Thread]| threads.iter().any(|t| t.handle == h);
        let ready = match self.threads[index].wait {
            Wait::Ready => true,
            Wait::Cycles(n) if n > 1 => {
                self.threads[index].wait = Wait::Cycles(n - 1);
                false
            }
            Wait::Cycles(_) => true,
            Wait::Motion(id) => !machine.motion_active(id),
            Wait::Join(h) => !alive(h, &self.threads),
            Wait::Popup => !machine.popup_open(),
        };
        if ready {
            self.threads[index].wait = Wait::Ready;
        }
        ready
    }

    fn slice(&mut self, index: usize, machine: &mut dyn Machine) -> Result<Slice, ScriptError> {
        if !self.ready(index, machine) {
            return Ok(Slice::Continue);
        }
        for _ in 0..STEP_BUDGET {
            match self.step(index, machine)? {
                Step::Next => {}
                Step::Wait(wait) => {
                    let t = &mut self.threads[index];
                    t.wait = wait;
                    t.busy_cycles = 0;
                    return Ok(Slice::Continue);
                }
                Step::Done => return Ok(Slice::Done),
                Step::Halt(line) => return Ok(Slice::Halt(line)),
            }
        }
        let t = &mut self.threads[index];
        t.busy_cycles += 1;
        if t.busy_cycles >= STARVED_CYCLES {
            let line = self.current_line(index);
            return Err(ScriptError::new(
                line,
                format!(
                    "thread `{}` ran {STARVED_CYCLES} control cycles without sync() or a motion (runtime too much behind)",
                    self.threads[index].name
                ),
            ));
        }
        Ok(Slice::Continue)
    }

    fn current_line(&self, index: usize) -> u32 {
        let Some(frame) = self.threads[index].frames.last() else { return 0 };
        let f = &self.program.functions[frame.function];
        f.lines.get(frame.pc.saturating_sub(1)).or(f.lines.last()).copied().unwrap_or(0)
    }

    fn pop(&mut self, index: usize) -> Value {
        // The compiler balances the stack; an empty one would be its bug, read as "nothing".
        self.threads[index].stack.pop().unwrap_or(Value::None)
    }

    fn push(&mut self, index: usize, v: Value, line: u32) -> Result<(), ScriptError> {
        let stack = &mut self.threads[index].stack;
        if stack.len() >= MAX_STACK {
            return Err(ScriptError::new(line, "the stack is full"));
        }
        stack.push(v);
        Ok(())
    }

    /// Runs one instruction of thread `index`.
    fn step(&mut self, index: usize, machine: &mut dyn Machine) -> Result<Step, ScriptError> {
        let program = self.program.clone();
        let Some(frame) = self.threads[index].frames.last_mut() else { return Ok(Step::Done) };
        let function = &program.functions[frame.function];
        let Some(op) = function.code.get(frame.pc) else { return Ok(Step::Done) };
        let line = function.lines[frame.pc];
        frame.pc += 1;
        let err = |message: String| ScriptError::new(line, message);
        match op {
            Op::Const(v) => self.push(index, v.clone(), line)?,
            Op::Load(var) => {
                let v = self.read(index, *var).map_err(err)?;
                self.push(index, v, line)?;
            }
            Op::Store(var) => {
                let v = self.pop(index);
                self.write(index, *var, v);
            }
            Op::StoreIndex(var, depth) => {
                let v = self.pop(index);
                let mut path: Vec<Value> = (0..*depth).map(|_| self.pop(index)).collect();
                path.reverse();
                let mut target = self.read(index, *var).map_err(err)?;
                target.set_at(&path, v).map_err(err)?;
                self.write(index, *var, target);
            }
            Op::MakeList(n) => {
                let stack = &mut self.threads[index].stack;
                let items = stack.split_off(stack.len().saturating_sub(*n));
                self.push(index, Value::List(items), line)?;
            }
            Op::MakePose => {
                let stack = &mut self.threads[index].stack;
                let items = stack.split_off(stack.len().saturating_sub(6));
                let mut pose = [0.0; 6];
                for (p, v) in pose.iter_mut().zip(&items) {
                    *p = v.as_f64().ok_or_else(|| err(format!("a pose takes numbers, not {}", v.kind())))?;
                }
                self.push(index, Value::Pose(pose), line)?;
            }
            Op::Index => {
                let i = self.pop(index);
                let target = self.pop(index);
                let v = target.index(&i).map_err(err)?;
                self.push(index, v, line)?;
            }
            Op::Unary(op) => {
                let v = self.pop(index);
                let r = value::unary(*op, &v).map_err(err)?;
                self.push(index, r, line)?;
            }
            Op::Binary(op) => {
                let b = self.pop(index);
                let a = self.pop(index);
                let r = value::binary(*op, &a, &b).map_err(err)?;
                self.push(index, r, line)?;
            }
            Op::Jump(to) => self.jump(index, *to),
            Op::JumpIfFalse(to) => {
                if !self.pop(index).truth().map_err(err)? {
                    self.jump(index, *to);
                }
            }
            Op::ShortCircuit { op, to } => {
                let decided = {
                    let top = self.threads[index].stack.last().cloned().unwrap_or(Value::None);
                    let t = top.truth().map_err(err)?;
                    if *op == BinOp::And { !t } else { t }
                };
                if decided {
                    self.jump(index, *to);
                } else {
                    self.pop(index);
                }
            }
            Op::Call { function: f, args } => {
                let callee = &program.functions[*f];
                if self.threads[index].frames.len() >= MAX_CALL_DEPTH {
                    return Err(err(format!("calls nested more than {MAX_CALL_DEPTH} deep (in `{}`)", callee.name)));
                }
                let stack = &mut self.threads[index].stack;
                let values = stack.split_off(stack.len().saturating_sub(*args));
                let mut locals = vec![None; callee.locals.len()];
                for (slot, v) in locals.iter_mut().zip(values) {
                    *slot = Some(v);
                }
                self.threads[index].frames.push(Frame { function: *f, pc: 0, locals });
            }
            Op::CallBuiltin { name, args, keywords } => {
                let stack = &mut self.threads[index].stack;
                let mut values = stack.split_off(stack.len().saturating_sub(*args));
                let named = values.split_off(values.len().saturating_sub(keywords.len()));
                let args = Args { name, positional: values, named: keywords.iter().cloned().zip(named).collect() };
                let (result, wait) = call_builtin(args, machine, &mut self.threads[index].motion).map_err(err)?;
                self.push(index, result, line)?;
                if let Some(wait) = wait {
                    return Ok(Step::Wait(wait));
                }
            }
            Op::Return => {
                let v = self.pop(index);
                let t = &mut self.threads[index];
                t.frames.pop();
                if t.frames.is_empty() {
                    return Ok(Step::Done);
                }
                self.push(index, v, line)?;
            }
            Op::Pop => {
                self.pop(index);
            }
            Op::Run(f) => {
                if self.threads.len() >= MAX_THREADS {
                    return Err(err(format!("more than {MAX_THREADS} threads")));
                }
                let thread = self.new_thread(*f);
                let handle = thread.handle;
                self.threads.push(thread);
                self.push(index, Value::Thread(handle), line)?;
            }
            Op::Kill => match self.pop(index) {
                Value::Thread(h) => {
                    let own = self.threads[index].handle;
                    if let Some(k) = self.threads.iter().position(|t| t.handle == h) {
                        // A killed thread's motion ends with it.
                        if let Some(id) = self.threads[k].motion
                            && machine.motion_active(id)
                        {
                            machine.command_motion(MotionCommand::StopJ { a: KILL_DECELERATION }).map_err(err)?;
                        }
                        if h == own {
                            return Ok(Step::Done);
                        }
                        self.killed.push(h);
                    }
                }
                // Handles are initialised to 0 before their thread runs: killing it does nothing.
                Value::Int(0) => {}
                other => return Err(err(format!("`kill` takes a thread, not {}", other.kind()))),
            },
            Op::Join => match self.pop(index) {
                Value::Thread(h) => return Ok(Step::Wait(Wait::Join(h))),
                Value::Int(0) => {}
                other => return Err(err(format!("`join` takes a thread, not {}", other.kind()))),
            },
            Op::Halt => return Ok(Step::Halt(line)),
        }
        Ok(Step::Next)
    }

    fn jump(&mut self, index: usize, to: usize) {
        if let Some(frame) = self.threads[index].frames.last_mut() {
            frame.pc = to;
        }
    }

    fn read(&self, index: usize, var: Var) -> Result<Value, String> {
        match var {
            Var::Local(slot) => {
                let frame = self.threads[index].frames.last().ok_or("no frame")?;
                frame.locals.get(slot).cloned().flatten().ok_or_else(|| {
                    let name = &self.program.functions[frame.function].locals[slot];
                    format!("variable `{name}` is used before it has a value")
                })
            }
            Var::Global(g) => self.globals.get(g).cloned().flatten().ok_or_else(|| {
                let name = self.program.globals.get(g).map_or("?", String::as_str);
                format!("variable `{name}` is used before it has a value")
            }),
        }
    }

    fn write(&mut self, index: usize, var: Var, v: Value) {
        match var {
            Var::Local(slot) => {
                if let Some(frame) = self.threads[index].frames.last_mut()
                    && let Some(s) = frame.locals.get_mut(slot)
                {
                    *s = Some(v);
                }
            }
            Var::Global(g) => {
                if let Some(s) = self.globals.get_mut(g) {
                    *s = Some(v);
                }
            }
        }
    }
}

enum Step {
    Next,
    Wait(Wait),
    Done,
    Halt(u32),
}

/// The arguments of one built-in call.
struct Args<'a> {
    name: &'a str,
    positional: Vec<Value>,
    named: Vec<(String, Value)>,
}

impl Args<'_> {
    /// Argument `i`, by position or by `key`.
    fn take(&mut self, i: usize, key: &str) -> Option<Value> {
        if let Some(at) = self.named.iter().position(|(k, _)| k == key) {
            return Some(self.named.remove(at).1);
        }
        self.positional.get_mut(i).map(|v| std::mem::replace(v, Value::None)).filter(|v| *v != Value::None)
    }

    fn required(&mut self, i: usize, key: &str) -> Result<Value, String> {
        self.take(i, key).ok_or_else(|| format!("{}: missing argument `{key}`", self.name))
    }

    fn number(&mut self, i: usize, key: &str, default: Option<f64>) -> Result<f64, String> {
        match self.take(i, key) {
            Some(v) => {
                let x =
                    v.as_f64().ok_or_else(|| format!("{}: `{key}` must be a number, not {}", self.name, v.kind()))?;
                if !x.is_finite() {
                    return Err(format!("{}: `{key}` is not finite", self.name));
                }
                Ok(x)
            }
            None => default.ok_or_else(|| format!("{}: missing argument `{key}`", self.name)),
        }
    }

    fn positive(&mut self, i: usize, key: &str, default: Option<f64>) -> Result<f64, String> {
        let x = self.number(i, key, default)?;
        if x > 0.0 { Ok(x) } else { Err(format!("{}: `{key}` must be positive, not {x}", self.name)) }
    }

    fn integer(&mut self, i: usize, key: &str) -> Result<i64, String> {
        match self.required(i, key)? {
            Value::Int(v) => Ok(v),
            Value::Float(v) if v.fract() == 0.0 && v.abs() < 1e15 => Ok(v as i64),
            other => Err(format!("{}: `{key}` must be an integer, not {}", self.name, other.kind())),
        }
    }

    fn six(&mut self, i: usize, key: &str) -> Result<(Value, [f64; 6]), String> {
        let v = self.required(i, key)?;
        let six = v.as_six().ok_or_else(|| format!("{}: `{key}` must be six numbers, not {}", self.name, v.kind()))?;
        if !six.iter().all(|x| x.is_finite()) {
            return Err(format!("{}: `{key}` is not finite", self.name));
        }
        Ok((v, six))
    }

    fn string(&mut self, i: usize, key: &str, default: &str) -> Result<String, String> {
        match self.take(i, key) {
            None => Ok(default.to_string()),
            Some(Value::Str(s)) => Ok(s),
            Some(other) => Err(format!("{}: `{key}` must be a string, not {}", self.name, other.kind())),
        }
    }

    fn boolean(&mut self, i: usize, key: &str, default: bool) -> Result<bool, String> {
        match self.take(i, key) {
            None => Ok(default),
            Some(Value::Bool(b)) => Ok(b),
            Some(other) => Err(format!("{}: `{key}` must be True or False, not {}", self.name, other.kind())),
        }
    }

    /// Refuses arguments left over (a misspelt keyword is an error, not ignored).
    fn done(self) -> Result<(), String> {
        if let Some((k, _)) = self.named.first() {
            return Err(format!("{}: unknown argument `{k}`", self.name));
        }
        if self.positional.iter().any(|v| *v != Value::None) {
            return Err(format!("{}: too many arguments", self.name));
        }
        Ok(())
    }
}

fn joints(v: [f64; 6]) -> Joints {
    v
}

/// Cycles a wait of `t` seconds takes (at least one).
fn cycles(t: f64, period: f64) -> u64 {
    ((t / period) - 1e-9).ceil().max(1.0) as u64
}

/// One call of built-in `args.name`: its value and, for a function that takes time, what the
/// thread waits for.
fn call_builtin(
    mut args: Args<'_>,
    m: &mut dyn Machine,
    motion: &mut Option<MotionId>,
) -> Result<(Value, Option<Wait>), String> {
    let period = m.period();
    let mut start = |m: &mut dyn Machine, command: MotionCommand| -> Result<MotionId, String> {
        let id = m.command_motion(command)?;
        *motion = Some(id);
        Ok(id)
    };
    let name = args.name;
    let result = match name {
        "sync" => (Value::None, Some(Wait::Cycles(1))),
        "sleep" => {
            let t = args.number(0, "t", None)?;
            if t < 0.0 {
                return Err(format!("sleep: t = {t} is negative"));
            }
            (Value::None, Some(Wait::Cycles(cycles(t, period))))
        }
        "textmsg" => {
            let a = args.required(0, "s1")?;
            let b = args.take(1, "s2").map(|v| v.to_string()).unwrap_or_default();
            m.log(format!("{a}{b}"));
            (Value::None, None)
        }
        "popup" => {
            let text = args.required(0, "s")?.to_string();
            let title = args.string(1, "title", "Popup")?;
            let _warning = args.boolean(2, "warning", false)?;
            let _error = args.boolean(3, "error", false)?;
            let blocking = args.boolean(4, "blocking", false)?;
            m.popup(text, title, blocking);
            (Value::None, blocking.then_some(Wait::Popup))
        }
        "servoj" => {
            let (_, q) = args.six(0, "q")?;
            let _a = args.number(1, "a", Some(0.0))?;
            let _v = args.number(2, "v", Some(0.0))?;
            let t = args.positive(3, "t", Some(0.002))?;
            let lookahead = args.number(4, "lookahead_time", Some(0.1))?;
            let gain = args.number(5, "gain", Some(300.0))?;
            // The controller's ranges for these two.
            if !(0.03..=0.2).contains(&lookahead) {
                return Err(format!("servoj: lookahead_time {lookahead} is not in [0.03, 0.2]"));
            }
            if !(100.0..=2000.0).contains(&gain) {
                return Err(format!("servoj: gain {gain} is not in [100, 2000]"));
            }
            start(m, MotionCommand::ServoJ { q: joints(q), time: t })?;
            (Value::None, Some(Wait::Cycles(cycles(t, period))))
        }
        "speedj" => {
            let (_, qd) = args.six(0, "qd")?;
            let a = args.positive(1, "a", None)?;
            let t = args.number(2, "t", Some(0.0))?;
            start(m, MotionCommand::SpeedJ { qd, a })?;
            (Value::None, Some(Wait::Cycles(if t > 0.0 { cycles(t, period) } else { 1 })))
        }
        "stopj" => {
            let a = args.positive(0, "a", None)?;
            let id = start(m, MotionCommand::StopJ { a })?;
            (Value::None, Some(Wait::Motion(id)))
        }
        "stopl" => {
            let a = args.positive(0, "a", None)?;
            let _a_rot = args.number(1, "aRot", Some(0.0))?;
            let id = start(m, MotionCommand::StopL { a })?;
            (Value::None, Some(Wait::Motion(id)))
        }
        "movej" | "movel" => {
            let (target, six) = args.six(0, if name == "movej" { "q" } else { "pose" })?;
            let (default_a, default_v) = if name == "movej" { (1.4, 1.05) } else { (1.2, 0.25) };
            let a = args.positive(1, "a", Some(default_a))?;
            let v = args.positive(2, "v", Some(default_v))?;
            let t = args.number(3, "t", Some(0.0))?;
            let r = args.number(4, "r", Some(0.0))?;
            if t != 0.0 || r != 0.0 {
                return Err(format!("{name}: the simulator supports neither t nor r (got t = {t}, r = {r})"));
            }
            let is_pose = matches!(target, Value::Pose(_));
            let command = match (name, is_pose) {
                ("movej", false) => MotionCommand::MoveJ { q: six, a, v },
                ("movej", true) => MotionCommand::MoveJ { q: m.inverse_kin(&six, &m.actual_joints())?, a, v },
                (_, true) => MotionCommand::MoveL { pose: six, a, v },
                (_, false) => MotionCommand::MoveL { pose: m.forward_kin(&six), a, v },
            };
            let id = start(m, command)?;
            (Value::None, Some(Wait::Motion(id)))
        }
        "get_inverse_kin" => {
            let (_, x) = args.six(0, "x")?;
            let near = match args.take(1, "qnear") {
                Some(v) => v
                    .as_six()
                    .ok_or_else(|| format!("get_inverse_kin: `qnear` must be six numbers, not {}", v.kind()))?,
                None => m.actual_joints(),
            };
            let _ = args.number(2, "maxPositionError", Some(1e-10))?;
            let _ = args.number(3, "maxOrientationError", Some(1e-10))?;
            no_tcp(&mut args, 4)?;
            (Value::list_of(&m.inverse_kin(&x, &near)?), None)
        }
        "get_forward_kin" => {
            let q = match args.take(0, "q") {
                Some(v) => {
                    v.as_six().ok_or_else(|| format!("get_forward_kin: `q` must be six numbers, not {}", v.kind()))?
                }
                None => m.actual_joints(),
            };
            no_tcp(&mut args, 1)?;
            (Value::Pose(m.forward_kin(&q)), None)
        }
        "get_actual_joint_positions" | "get_target_joint_positions" => (Value::list_of(&m.actual_joints()), None),
        "get_actual_joint_speeds" | "get_target_joint_speeds" => (Value::list_of(&m.actual_joint_speeds()), None),
        "get_actual_tcp_pose" | "get_target_tcp_pose" => (Value::Pose(m.actual_tcp_pose()), None),
        "get_actual_tcp_speed" | "get_target_tcp_speed" => (Value::list_of(&m.actual_tcp_speed()), None),
        "read_input_integer_register" => {
            let n = args.integer(0, "address")?;
            (Value::Int(i64::from(m.read_input_integer_register(n)?)), None)
        }
        "read_input_float_register" => {
            let n = args.integer(0, "address")?;
            (Value::Float(m.read_input_float_register(n)?), None)
        }
        "read_input_boolean_register" => {
            let n = args.integer(0, "address")?;
            (Value::Bool(m.read_input_boolean_register(n)?), None)
        }
        "write_output_integer_register" => {
            let n = args.integer(0, "address")?;
            let v = args.integer(1, "value")?;
            let v = i32::try_from(v).map_err(|_| format!("{name}: {v} does not fit in 32 bits"))?;
            m.write_output_integer_register(n, v)?;
            (Value::None, None)
        }
        "write_output_float_register" => {
            let n = args.integer(0, "address")?;
            let v = args.number(1, "value", None)?;
            m.write_output_float_register(n, v)?;
            (Value::None, None)
        }
        "write_output_boolean_register" => {
            let n = args.integer(0, "address")?;
            let v = args.boolean(1, "value", false)?;
            m.write_output_boolean_register(n, v)?;
            (Value::None, None)
        }
        "rtde_set_watchdog" => {
            let variable = args.string(0, "variable_name", "")?;
            let frequency = args.positive(1, "min_frequency", None)?;
            let action = match args.string(2, "action", "pause")?.as_str() {
                "ignore" => WatchdogAction::Ignore,
                "pause" => WatchdogAction::Pause,
                "stop" => WatchdogAction::Stop,
                other => return Err(format!("rtde_set_watchdog: action `{other}` is not ignore, pause or stop")),
            };
            m.set_watchdog(&variable, frequency, action)?;
            (Value::None, None)
        }
        "get_steptime" => (Value::Float(period), None),
        "is_steady" => (Value::Bool(m.actual_joint_speeds().iter().all(|v| *v == 0.0)), None),
        "force_mode_set_gain_scaling" => {
            let s = args.number(0, "scaling", None)?;
            if !(0.0..=2.0).contains(&s) {
                return Err(format!("{name}: scaling {s} is not in [0, 2]"));
            }
            (Value::None, None)
        }
        "force_mode_set_damping" => {
            let d = args.number(0, "damping", None)?;
            if !(0.0..=1.0).contains(&d) {
                return Err(format!("{name}: damping {d} is not in [0, 1]"));
            }
            (Value::None, None)
        }
        "norm" => {
            let v = args.required(0, "a")?;
            let n = match &v {
                Value::Int(_) | Value::Float(_) => v.as_f64().map(f64::abs),
                Value::Pose(p) => Some((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()),
                Value::List(items) => items
                    .iter()
                    .map(Value::as_f64)
                    .sum::<Option<f64>>()
                    .map(|_| items.iter().filter_map(Value::as_f64).map(|x| x * x).sum::<f64>().sqrt()),
                _ => None,
            };
            (Value::Float(n.ok_or_else(|| format!("norm: cannot take the norm of {}", v.kind()))?), None)
        }
        "sqrt" | "sin" | "cos" | "tan" | "asin" | "acos" | "atan" | "floor" | "ceil" | "d2r" | "r2d" => {
            let x = args.number(0, "f", None)?;
            let y = match name {
                "sqrt" if x < 0.0 => return Err(format!("sqrt of {x}")),
                "sqrt" => x.sqrt(),
                "sin" => x.sin(),
                "cos" => x.cos(),
                "tan" => x.tan(),
                "asin" | "acos" if !(-1.0..=1.0).contains(&x) => return Err(format!("{name} of {x}")),
                "asin" => x.asin(),
                "acos" => x.acos(),
                "atan" => x.atan(),
                "floor" => return args.done().map(|()| (Value::Int(x.floor() as i64), None)),
                "ceil" => return args.done().map(|()| (Value::Int(x.ceil() as i64), None)),
                "d2r" => x.to_radians(),
                _ => x.to_degrees(),
            };
            (Value::Float(y), None)
        }
        "atan2" | "pow" => {
            let a = args.number(0, "f1", None)?;
            let b = args.number(1, "f2", None)?;
            let y = if name == "atan2" { a.atan2(b) } else { a.powf(b) };
            if !y.is_finite() {
                return Err(format!("{name}({a}, {b}) is not finite"));
            }
            (Value::Float(y), None)
        }
        other => return Err(format!("unknown function `{other}`")),
    };
    args.done()?;
    Ok(result)
}

/// `tcp` arguments: the simulator's TCP is the flange, so only a zero offset is meaningful.
fn no_tcp(args: &mut Args<'_>, i: usize) -> Result<(), String> {
    match args.take(i, "tcp") {
        None => Ok(()),
        Some(v) if v.as_six() == Some([0.0; 6]) => Ok(()),
        Some(v) => {
            Err(format!("{}: the simulator has no TCP offset, `tcp` must be p[0, 0, 0, 0, 0, 0], not {v}", args.name))
        }
    }
}

#[cfg(test)]
mod tests;
