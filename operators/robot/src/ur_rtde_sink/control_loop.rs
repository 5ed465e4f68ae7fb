//! The sink's real-time side: one thread that owns the RTDE connection and every controller
//! cycle reads the arm's state and sends one package (a joint setpoint or "hold").
//!
//! A checked trajectory goes through three states:
//! 1. pending — the control program is uploaded if it is not running (only now: a program that
//!    stopped is never restarted without a new trajectory), and the arm's measured joints are
//!    compared with the path's start: beyond the path's tolerance, or with the arm moving, or
//!    checked from a state older than the last stop, it is refused with both joint vectors named;
//! 2. streaming — the path's setpoints, one per cycle ([`super::joint_setpoints`]);
//! 3. settling — the last setpoint until the arm is there (then the trajectory counts as
//!    completed), at most `settle_timeout`.
//!
//! Stop rules, in every state, idle included: a safety bit (protective or emergency stop), the
//! program no longer running (dashboard stop, watchdog trip, program error, the sink's own
//! refusal), no state package for `state_timeout` (stalled data; after `stall_reconnect` the
//! connection is dropped), a dropped connection. Each one makes the sink forget every target:
//! it sends "hold" and nothing else until a new checked trajectory arrives, and that one must be
//! checked from a state measured after the stop.
//!
//! When the sink itself goes quiet, the program keeps the last setpoint for its stale limit, then
//! holds, and the RTDE watchdog ends it (see [`super::control_program`]).

use std::io::Write;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cellflow_schemas::{CheckedTrajectory, MotionState, RobotStateMsg};

use crate::cycle_clock::CycleClock;
use crate::kinematics::{ArmModel, Joints, UR5};
use crate::rtde::client::{ClientError, RtdeClient};
use crate::rtde::recipe::{Recipe, Value};
use crate::ur_rtde_sink::control_program::{ProgramParams, control_program, mode, program_state};
use crate::ur_rtde_sink::joint_setpoints::JointSetpoints;
use crate::ur_sim::controller::{runtime_state, safety_bits};

/// A measured joint speed above this (rad/s) means the arm is moving.
const MOVING: f64 = 1e-3;
/// How long an uploaded program may take to start.
const PROGRAM_START_TIMEOUT: Duration = Duration::from_secs(2);

/// Everything the control loop needs.
#[derive(Clone, Debug)]
pub struct SinkConfig {
    pub rtde_addr: SocketAddr,
    pub script_addr: SocketAddr,
    /// Control rate (Hz); `None` takes it from the controller version (500 e-Series, 125 CB3).
    pub rate_hz: Option<f64>,
    /// The arm the controller drives: trajectories checked for another model are refused.
    pub model: ArmModel,
    pub watchdog_hz: f64,
    /// How long the program keeps the last setpoint without a new one before it holds; `None`:
    /// [`ProgramParams::normal_priority`]'s limit, or two cycles when the loop got real-time
    /// priority.
    pub stale_limit: Option<Duration>,
    /// No state package for this long: stalled data.
    pub state_timeout: Duration,
    /// Stalled this long: reconnect.
    pub stall_reconnect: Duration,
    pub reconnect_initial: Duration,
    pub reconnect_max: Duration,
    /// After the last setpoint, how long the arm may take to reach it.
    pub settle_timeout: Duration,
    /// The arm has reached the path's end when every joint is this close (rad).
    pub arrival_tolerance: f64,
    /// Record the start time of every cycle (for the loop benchmark).
    pub record_cycle_times: bool,
    /// `SCHED_FIFO` priority of the loop thread; `None` keeps the normal scheduler. When the
    /// system refuses (no CAP_SYS_NICE), the loop runs at normal priority and says so in
    /// `last_fault`.
    pub realtime_priority: Option<i32>,
}

impl SinkConfig {
    pub fn new(rtde_addr: SocketAddr, script_addr: SocketAddr) -> SinkConfig {
        SinkConfig {
            rtde_addr,
            script_addr,
            rate_hz: None,
            model: UR5,
            watchdog_hz: 10.0,
            stale_limit: None,
            state_timeout: Duration::from_millis(50),
            stall_reconnect: Duration::from_millis(1000),
            reconnect_initial: Duration::from_millis(100),
            reconnect_max: Duration::from_secs(2),
            settle_timeout: Duration::from_secs(1),
            arrival_tolerance: 1e-3,
            record_cycle_times: false,
            realtime_priority: None,
        }
    }
}

enum Command {
    Execute(Box<CheckedTrajectory>),
    Hold,
}

struct Status {
    state: RobotStateMsg,
    cycle_times: Vec<Instant>,
}

/// A running control loop. Dropping it stops the thread (the arm then holds via the program's
/// stale check and the watchdog).
pub struct ControlLoop {
    commands: Sender<Command>,
    status: Arc<Mutex<Status>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

fn lock(m: &Mutex<Status>) -> MutexGuard<'_, Status> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl ControlLoop {
    pub fn start(config: SinkConfig) -> std::io::Result<ControlLoop> {
        let (tx, rx) = std::sync::mpsc::channel();
        let status = Arc::new(Mutex::new(Status { state: RobotStateMsg::default(), cycle_times: Vec::new() }));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (status.clone(), stop.clone());
        let thread = std::thread::Builder::new().name("ur-rtde-loop".into()).spawn(move || {
            Worker {
                config,
                commands: rx,
                status: s,
                stop: st,
                motion: Motion::Idle,
                realtime: false,
                last_stop_time: None,
                completed: 0,
            }
            .run()
        })?;
        Ok(ControlLoop { commands: tx, status, stop, thread: Some(thread) })
    }

    /// Runs `trajectory` once the arm is at its start; refused while another one runs.
    pub fn execute(&self, trajectory: CheckedTrajectory) {
        let _ = self.commands.send(Command::Execute(Box::new(trajectory)));
    }

    /// Forgets the current trajectory and holds.
    pub fn hold(&self) {
        let _ = self.commands.send(Command::Hold);
    }

    pub fn state(&self) -> RobotStateMsg {
        lock(&self.status).state.clone()
    }

    /// Start times of the cycles recorded so far (with `record_cycle_times`), emptied.
    pub fn take_cycle_times(&self) -> Vec<Instant> {
        std::mem::take(&mut lock(&self.status).cycle_times)
    }

    /// Waits until `condition` holds on the published state, at most `timeout`.
    pub fn wait_until(&self, timeout: Duration, mut condition: impl FnMut(&RobotStateMsg) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if condition(&self.state()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        condition(&self.state())
    }
}

impl Drop for ControlLoop {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Why a session with the controller ended.
#[derive(Debug, thiserror::Error)]
enum SessionEnd {
    #[error(transparent)]
    Rtde(#[from] ClientError),
    #[error("no state from the controller for {} ms", .0.as_millis())]
    Stalled(Duration),
    #[error("stopping")]
    Stopping,
}

const OUTPUTS: [&str; 8] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "actual_TCP_pose",
    "safety_status_bits",
    "robot_status_bits",
    "runtime_state",
    "output_int_register_25",
];

/// What the sink does with motion.
enum Motion {
    Idle,
    /// Waiting for the program and for a state to compare with the path's start.
    Pending {
        path: Box<CheckedTrajectory>,
        uploaded: Option<Instant>,
    },
    Streaming(Box<JointSetpoints>),
    /// The last setpoint is out; the arm is on its way there.
    Settling {
        id: String,
        end: Joints,
        since: Instant,
    },
}

impl Motion {
    fn id(&self) -> Option<&str> {
        match self {
            Motion::Idle => None,
            Motion::Pending { path, .. } => Some(&path.id),
            Motion::Streaming(s) => Some(&s.path().id),
            Motion::Settling { id, .. } => Some(id),
        }
    }
}

struct Worker {
    config: SinkConfig,
    commands: Receiver<Command>,
    status: Arc<Mutex<Status>>,
    stop: Arc<AtomicBool>,
    motion: Motion,
    /// The loop runs in `SCHED_FIFO`.
    realtime: bool,
    /// Controller time of the last stop: no trajectory checked from an older state runs.
    last_stop_time: Option<f64>,
    completed: u64,
}

struct Session {
    client: RtdeClient,
    inputs: Recipe,
    params: ProgramParams,
    seq: i32,
    /// The program ran at the last state package (a change to not running is a stop).
    program_was_running: bool,
    /// The program state register at the last package (for counting holds).
    program_state: i32,
    /// A safety bit was set at the last package.
    safety_stopped: bool,
    /// No state package for `state_timeout`.
    stalled: bool,
    last_state: Instant,
}

/// Joints as `[a, b, …]` with four decimals, for messages.
fn vector(q: &Joints) -> String {
    let items: Vec<String> = q.iter().map(|v| format!("{v:.4}")).collect();
    format!("[{}]", items.join(", "))
}

impl Worker {
    fn run(mut self) {
        if let Some(p) = self.config.realtime_priority {
            match crate::cycle_clock::set_realtime_priority(p) {
                Ok(()) => self.realtime = true,
                Err(e) => {
                    lock(&self.status).state.last_fault =
                        Some(format!("real-time priority {p} refused ({e}); running at normal priority"))
                }
            }
        }
        let mut backoff = self.config.reconnect_initial;
        let mut first = true;
        while !self.stop.load(Ordering::Acquire) {
            match self.open() {
                Ok(session) => {
                    if !first {
                        lock(&self.status).state.reconnects += 1;
                    }
                    first = false;
                    backoff = self.config.reconnect_initial;
                    let end = self.run_session(session);
                    lock(&self.status).state.connected = false;
                    if matches!(end, SessionEnd::Stopping) {
                        return;
                    }
                    self.forget(format!("connection lost: {end}"));
                }
                Err(SessionEnd::Stopping) => return,
                Err(e) => {
                    lock(&self.status).state.last_fault = Some(format!("cannot connect: {e}"));
                    self.sleep(backoff);
                    backoff = (backoff * 2).min(self.config.reconnect_max);
                }
            }
        }
    }

    fn sleep(&self, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end && !self.stop.load(Ordering::Acquire) {
            std::thread::sleep(Duration::from_millis(5).min(end - Instant::now()));
        }
    }

    /// A stop: forgets every target, whatever the sink was doing, and remembers when, so a
    /// trajectory checked before it never runs.
    fn forget(&mut self, reason: String) {
        let had = !matches!(self.motion, Motion::Idle);
        self.motion = Motion::Idle;
        let mut st = lock(&self.status);
        if st.state.controller_time > 0.0 {
            self.last_stop_time = Some(st.state.controller_time);
        }
        if had {
            st.state.motion = MotionState::Stopped { reason: reason.clone() };
        }
        st.state.last_fault = Some(reason);
    }

    /// Drops a trajectory that cannot start.
    fn refuse(&mut self, id: &str, reason: String) {
        self.motion = Motion::Idle;
        let mut st = lock(&self.status);
        let text = format!("trajectory {id} refused: {reason}");
        st.state.motion = MotionState::Stopped { reason: text.clone() };
        st.state.last_fault = Some(text);
    }

    fn open(&mut self) -> Result<Session, SessionEnd> {
        let mut client = RtdeClient::connect(self.config.rtde_addr, Duration::from_secs(1))?;
        client.negotiate_protocol_version()?;
        let version = client.controller_version()?;
        let rate = self.config.rate_hz.unwrap_or(version.control_rate_hz());
        let mut params = match (self.config.stale_limit, self.realtime) {
            (Some(limit), _) => ProgramParams::for_rate(rate, limit),
            (None, true) => ProgramParams::realtime_priority(rate),
            (None, false) => ProgramParams::normal_priority(rate),
        };
        params.watchdog_hz = self.config.watchdog_hz;
        client.setup_outputs(rate, &OUTPUTS)?;
        let mut input_names = vec![params.sequence_register(), params.mode_register()];
        input_names.extend(params.joint_registers());
        let names: Vec<&str> = input_names.iter().map(String::as_str).collect();
        let inputs = client.setup_inputs(&names)?;
        client.start()?;
        let mut session = Session {
            client,
            inputs,
            params,
            seq: 0,
            program_was_running: false,
            program_state: 0,
            safety_stopped: false,
            stalled: false,
            last_state: Instant::now(),
        };
        self.read_state(&mut session, Some(Duration::from_secs(1)))?;
        lock(&self.status).state.connected = true;
        Ok(session)
    }

    fn upload(&self, session: &Session) -> Result<(), std::io::Error> {
        let text = control_program(&session.params);
        let mut s = TcpStream::connect_timeout(&self.config.script_addr, Duration::from_secs(1))?;
        s.write_all(text.as_bytes())
    }

    /// Applies the newest state package (waiting up to `wait` for one when given); returns
    /// whether one came.
    fn read_state(&self, session: &mut Session, wait: Option<Duration>) -> Result<bool, SessionEnd> {
        let mut packages = session.client.poll_data()?;
        if packages.is_empty()
            && let Some(w) = wait
        {
            packages.push(session.client.receive(w)?);
        }
        let Some(latest) = packages.pop() else { return Ok(false) };
        session.last_state = Instant::now();
        let v = &latest.values;
        let mut st = lock(&self.status);
        let s = &mut st.state;
        s.controller_time = v[0].as_f64().unwrap_or(0.0);
        s.joints = v[1].as_vector6d().unwrap_or_default();
        s.joint_speeds = v[2].as_vector6d().unwrap_or_default();
        s.tcp_pose = v[3].as_vector6d().unwrap_or_default();
        s.safety_status_bits = v[4].as_u32().unwrap_or(0);
        s.robot_status_bits = v[5].as_u32().unwrap_or(0);
        s.runtime_state = v[6].as_u32().unwrap_or(0);
        s.protective_stop = s.safety_status_bits & safety_bits::PROTECTIVE_STOPPED != 0;
        s.emergency_stop =
            s.safety_status_bits & (safety_bits::EMERGENCY_STOPPED | safety_bits::ROBOT_EMERGENCY_STOPPED) != 0;
        let state_register = v[7].as_i32().unwrap_or(0);
        s.program_running = s.runtime_state == runtime_state::PLAYING && state_register > 0;
        if state_register == program_state::HOLDING && session.program_state != program_state::HOLDING {
            s.program_holds += 1;
        }
        session.program_state = state_register;
        Ok(true)
    }

    fn send(&self, session: &mut Session, mode: i32, joints: Joints) -> Result<(), SessionEnd> {
        session.seq = session.seq.wrapping_add(1);
        let mut values = vec![Value::Int32(session.seq), Value::Int32(mode)];
        values.extend(joints.iter().map(|x| Value::Double(*x)));
        session.client.send(&session.inputs, &values)?;
        Ok(())
    }

    fn hold(&self, session: &mut Session) -> Result<(), SessionEnd> {
        let here = lock(&self.status).state.joints;
        self.send(session, mode::HOLD, here)
    }

    fn run_session(&mut self, mut session: Session) -> SessionEnd {
        match self.session_loop(&mut session) {
            Ok(()) => SessionEnd::Stopping,
            Err(e) => e,
        }
    }

    fn session_loop(&mut self, session: &mut Session) -> Result<(), SessionEnd> {
        let dt = session.params.servo_time;
        let mut clock = CycleClock::new(Duration::from_secs_f64(dt));
        loop {
            clock.wait();
            if self.stop.load(Ordering::Acquire) {
                let _ = self.hold(session);
                return Ok(());
            }
            if self.config.record_cycle_times {
                lock(&self.status).cycle_times.push(Instant::now());
            }
            self.take_commands();
            let fresh = self.read_state(session, None)?;
            let since = session.last_state.elapsed();
            if !fresh && since > self.config.state_timeout {
                if !session.stalled {
                    session.stalled = true;
                    self.forget(format!("controller data stalled for {} ms", since.as_millis()));
                }
                if since > self.config.stall_reconnect {
                    return Err(SessionEnd::Stalled(since));
                }
                self.hold(session)?;
                continue;
            }
            session.stalled = false;
            let (safety_stop, running, joints, speeds) = {
                let s = &lock(&self.status).state;
                (s.protective_stop || s.emergency_stop, s.program_running, s.joints, s.joint_speeds)
            };
            if safety_stop && !session.safety_stopped {
                self.forget("safety stop (protective or emergency)".into());
            }
            if session.program_was_running && !running && !safety_stop {
                self.forget("the control program stopped".into());
            }
            session.safety_stopped = safety_stop;
            session.program_was_running = running;
            match self.step_motion(session, fresh, safety_stop, running, &joints, &speeds) {
                Some((m, q)) => self.send(session, m, q)?,
                None => self.hold(session)?,
            }
        }
    }

    /// The package of this cycle for the motion (`None`: hold).
    fn step_motion(
        &mut self,
        session: &mut Session,
        fresh: bool,
        safety_stop: bool,
        running: bool,
        joints: &Joints,
        speeds: &Joints,
    ) -> Option<(i32, Joints)> {
        match &mut self.motion {
            Motion::Idle => None,
            Motion::Pending { path, uploaded } => {
                let id = path.id.clone();
                if safety_stop {
                    self.refuse(&id, "the arm is in a protective or emergency stop".into());
                    return None;
                }
                if !running {
                    match uploaded {
                        None => {
                            *uploaded = Some(Instant::now());
                            if let Err(e) = self.upload(session) {
                                let addr = self.config.script_addr;
                                self.refuse(&id, format!("cannot upload the control program to {addr}: {e}"));
                            }
                        }
                        Some(at) if at.elapsed() > PROGRAM_START_TIMEOUT => {
                            let ms = PROGRAM_START_TIMEOUT.as_millis();
                            self.refuse(&id, format!("the control program did not start within {ms} ms"));
                        }
                        Some(_) => {}
                    }
                    return None;
                }
                if !fresh {
                    return None;
                }
                let start = path.start.joints;
                let tolerance = path.start.tolerance;
                let checked_at = path.start.controller_time;
                if let Some((j, diff)) = (0..6).map(|j| (j, (joints[j] - start[j]).abs())).find(|(_, d)| *d > tolerance)
                {
                    self.refuse(
                        &id,
                        format!(
                            "the arm is at {} but the path starts at {} (joint {j} differs by {diff:.4} rad, tolerance {tolerance} rad)",
                            vector(joints),
                            vector(&start)
                        ),
                    );
                    return None;
                }
                if speeds.iter().any(|v| v.abs() > MOVING) {
                    self.refuse(&id, format!("the arm is moving (joint speeds {} rad/s)", vector(speeds)));
                    return None;
                }
                // The last state before a stop is not after it either.
                if let (Some(stop), Some(at)) = (self.last_stop_time, checked_at)
                    && at <= stop
                {
                    self.refuse(
                        &id,
                        format!("it was checked from the arm's state at {at:.3} s, not after the stop at {stop:.3} s"),
                    );
                    return None;
                }
                let Motion::Pending { path, .. } = std::mem::replace(&mut self.motion, Motion::Idle) else {
                    return None;
                };
                let dt = session.params.servo_time;
                let mut setpoints = Box::new(JointSetpoints::new(*path, dt));
                let q = setpoints.next_joints();
                let (sample, of) = (setpoints.sample(), setpoints.sample_count());
                lock(&self.status).state.motion = MotionState::Moving { waypoint: sample, of };
                self.motion = Motion::Streaming(setpoints);
                Some((mode::SERVO, q))
            }
            Motion::Streaming(setpoints) => {
                let q = setpoints.next_joints();
                let (sample, of) = (setpoints.sample(), setpoints.sample_count());
                lock(&self.status).state.motion = MotionState::Moving { waypoint: sample, of };
                if setpoints.is_done() {
                    let id = setpoints.path().id.clone();
                    self.motion = Motion::Settling { id, end: q, since: Instant::now() };
                }
                Some((mode::SERVO, q))
            }
            Motion::Settling { id, end, since } => {
                let end = *end;
                let arrived = (0..6).all(|j| (joints[j] - end[j]).abs() <= self.config.arrival_tolerance)
                    && speeds.iter().all(|v| v.abs() <= MOVING);
                if arrived && fresh {
                    self.completed += 1;
                    self.motion = Motion::Idle;
                    let mut st = lock(&self.status);
                    st.state.trajectories_completed = self.completed;
                    st.state.motion = MotionState::Idle;
                    return None;
                }
                if since.elapsed() > self.config.settle_timeout {
                    let id = id.clone();
                    let ms = self.config.settle_timeout.as_millis();
                    self.refuse(&id, format!("the arm did not reach the path's end {} within {ms} ms", vector(&end)));
                    return None;
                }
                Some((mode::SERVO, end))
            }
        }
    }

    fn take_commands(&mut self) {
        loop {
            match self.commands.try_recv() {
                Ok(Command::Execute(path)) => {
                    if let Some(current) = self.motion.id() {
                        let current = current.to_string();
                        let mut st = lock(&self.status);
                        st.state.last_fault =
                            Some(format!("trajectory {} refused: trajectory {current} is still running", path.id));
                        continue;
                    }
                    if path.arm_model != self.config.model.name {
                        let reason = format!(
                            "it was checked for a {}, this arm is a {}",
                            path.arm_model, self.config.model.name
                        );
                        self.refuse(&path.id, reason);
                        continue;
                    }
                    if let Some(j) =
                        (0..6).find(|&j| path.limits.max_joint_speed[j] > self.config.model.max_joint_speed[j])
                    {
                        let reason = format!(
                            "its joint {j} speed limit {} rad/s is above the arm's {} rad/s",
                            path.limits.max_joint_speed[j], self.config.model.max_joint_speed[j]
                        );
                        self.refuse(&path.id, reason);
                        continue;
                    }
                    let mut st = lock(&self.status);
                    st.state.trajectory_id = Some(path.id.clone());
                    st.state.motion = MotionState::Moving { waypoint: 0, of: path.path.len() };
                    drop(st);
                    self.motion = Motion::Pending { path, uploaded: None };
                }
                Ok(Command::Hold) => {
                    if !matches!(self.motion, Motion::Idle) {
                        self.forget("hold requested".into());
                    }
                }
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return,
            }
        }
    }
}
