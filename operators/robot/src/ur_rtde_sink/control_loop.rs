//! The sink's real-time side: one thread that owns the RTDE connection, uploads the control
//! program, and every controller cycle reads the arm state and sends one setpoint.
//!
//! Stop rules (each one abandons the current trajectory; motion resumes only with a new one):
//! - a safety bit (protective stop, emergency stop) is set;
//! - the control program is not running (runtime state not PLAYING) while streaming;
//! - no state package for `state_timeout` (stalled data): the sink sends "hold" and, after
//!   `stall_reconnect`, drops the connection;
//! - the connection drops: the sink reconnects with exponential back-off, uploads the program
//!   again and holds.
//!
//! When the sink itself goes quiet, the program holds after two stale cycles and the RTDE
//! watchdog stops it (see [`super::control_program`]).

use std::io::Write;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cellflow_schemas::Trajectory;

use crate::cycle_clock::CycleClock;
use crate::kinematics::rotation_vector::{isometry_from_ur_pose, ur_pose_from_isometry};
use crate::rtde::client::{ClientError, RtdeClient};
use crate::rtde::recipe::{Recipe, Value};
use crate::ur_rtde_sink::control_program::{ProgramParams, control_program, mode};
use crate::ur_rtde_sink::setpoint_stream::{SetpointStream, StreamLimits};
use crate::ur_sim::controller::{runtime_state, safety_bits};
use cellflow_schemas::{MotionState, RobotStateMsg};

/// Everything the control loop needs.
#[derive(Clone, Debug)]
pub struct SinkConfig {
    pub rtde_addr: SocketAddr,
    pub script_addr: SocketAddr,
    /// Control rate (Hz); `None` takes it from the controller version (500 e-Series, 125 CB3).
    pub rate_hz: Option<f64>,
    pub limits: StreamLimits,
    pub watchdog_hz: f64,
    /// No state package for this long: stalled data.
    pub state_timeout: Duration,
    /// Stalled this long: reconnect.
    pub stall_reconnect: Duration,
    pub reconnect_initial: Duration,
    pub reconnect_max: Duration,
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
            limits: StreamLimits::default(),
            watchdog_hz: 10.0,
            state_timeout: Duration::from_millis(50),
            stall_reconnect: Duration::from_millis(1000),
            reconnect_initial: Duration::from_millis(100),
            reconnect_max: Duration::from_secs(2),
            record_cycle_times: false,
            realtime_priority: None,
        }
    }
}

enum Command {
    Execute(Trajectory),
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
            Worker { config, commands: rx, status: s, stop: st, stream: None, resting_pose: None, completed: 0 }.run()
        })?;
        Ok(ControlLoop { commands: tx, status, stop, thread: Some(thread) })
    }

    /// Streams `trajectory` (TCP poses in the robot base frame), replacing any current one.
    pub fn execute(&self, trajectory: Trajectory) {
        let _ = self.commands.send(Command::Execute(trajectory));
    }

    /// Abandons the current trajectory and holds.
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
    #[error("cannot upload the control program to {addr}: {source}")]
    Upload { addr: SocketAddr, source: std::io::Error },
    #[error("the control program did not start within {} ms", .0.as_millis())]
    ProgramDidNotStart(Duration),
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

struct Worker {
    config: SinkConfig,
    commands: Receiver<Command>,
    status: Arc<Mutex<Status>>,
    stop: Arc<AtomicBool>,
    stream: Option<SetpointStream>,
    /// The end pose of the last completed trajectory: the arm keeps servoing to it (so the final
    /// setpoint is never cut short by a hold). Cleared by every stop rule: then the arm holds
    /// where it is.
    resting_pose: Option<[f64; 6]>,
    completed: u64,
}

struct Session {
    client: RtdeClient,
    inputs: Recipe,
    params: ProgramParams,
    seq: i32,
    /// Latest TCP pose reported.
    tcp: [f64; 6],
    last_state: Instant,
    /// When the program was last uploaded (for re-uploads after it stopped).
    uploaded: Instant,
}

impl Worker {
    fn run(mut self) {
        if let Some(p) = self.config.realtime_priority
            && let Err(e) = crate::cycle_clock::set_realtime_priority(p)
        {
            lock(&self.status).state.last_fault =
                Some(format!("real-time priority {p} refused ({e}); running at normal priority"));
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
                    self.abandon(format!("connection lost: {end}"));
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

    /// Drops the current trajectory and records why.
    fn abandon(&mut self, reason: String) {
        self.resting_pose = None;
        let mut st = lock(&self.status);
        if self.stream.take().is_some() {
            st.state.motion = MotionState::Stopped { reason: reason.clone() };
        }
        st.state.last_fault = Some(reason);
    }

    fn open(&mut self) -> Result<Session, SessionEnd> {
        let mut client = RtdeClient::connect(self.config.rtde_addr, Duration::from_secs(1))?;
        client.negotiate_protocol_version()?;
        let version = client.controller_version()?;
        let rate = self.config.rate_hz.unwrap_or(version.control_rate_hz());
        let mut params = ProgramParams::for_rate(rate);
        params.watchdog_hz = self.config.watchdog_hz;
        client.setup_outputs(rate, &OUTPUTS)?;
        let mut input_names = vec![params.sequence_register(), params.mode_register()];
        input_names.extend(params.pose_registers());
        let names: Vec<&str> = input_names.iter().map(String::as_str).collect();
        let inputs = client.setup_inputs(&names)?;
        client.start()?;
        let now = Instant::now();
        let mut session = Session { client, inputs, params, seq: 0, tcp: [0.0; 6], last_state: now, uploaded: now };
        // Read the first state, then upload the program and wait (feeding the watchdog) until it runs.
        self.read_state(&mut session, Some(Duration::from_secs(1)))?;
        self.upload(&session)?;
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            self.send(&mut session, mode::HOLD)?;
            std::thread::sleep(Duration::from_secs_f64(1.0 / rate));
            self.read_state(&mut session, None)?;
            if lock(&self.status).state.program_running {
                break;
            }
            if Instant::now() > deadline {
                return Err(SessionEnd::ProgramDidNotStart(Duration::from_secs(2)));
            }
            if self.stop.load(Ordering::Acquire) {
                return Err(SessionEnd::Stopping);
            }
        }
        lock(&self.status).state.connected = true;
        Ok(session)
    }

    fn upload(&self, session: &Session) -> Result<(), SessionEnd> {
        let addr = self.config.script_addr;
        let text = control_program(&session.params);
        let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(1))
            .map_err(|source| SessionEnd::Upload { addr, source })?;
        s.write_all(text.as_bytes()).map_err(|source| SessionEnd::Upload { addr, source })?;
        Ok(())
    }

    /// Applies the newest state package (waiting up to `wait` for one when given).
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
        s.program_running = s.runtime_state == runtime_state::PLAYING && v[7].as_i32().unwrap_or(0) > 0;
        session.tcp = s.tcp_pose;
        Ok(true)
    }

    fn send(&self, session: &mut Session, mode: i32) -> Result<(), SessionEnd> {
        self.send_pose(session, mode, session.tcp)
    }

    fn send_pose(&self, session: &mut Session, mode: i32, pose: [f64; 6]) -> Result<(), SessionEnd> {
        session.seq = session.seq.wrapping_add(1);
        let mut values = vec![Value::Int32(session.seq), Value::Int32(mode)];
        values.extend(pose.iter().map(|x| Value::Double(*x)));
        session.client.send(&session.inputs, &values)?;
        Ok(())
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
        self.resting_pose = None;
        loop {
            clock.wait();
            if self.stop.load(Ordering::Acquire) {
                let _ = self.send(session, mode::HOLD);
                return Ok(());
            }
            if self.config.record_cycle_times {
                lock(&self.status).cycle_times.push(Instant::now());
            }
            self.take_commands(session, dt);
            let fresh = self.read_state(session, None)?;
            let since = session.last_state.elapsed();
            if !fresh && since > self.config.state_timeout {
                if self.stream.is_some() {
                    self.abandon(format!("controller data stalled for {} ms", since.as_millis()));
                }
                if since > self.config.stall_reconnect {
                    return Err(SessionEnd::Stalled(since));
                }
            }
            let (safety_stop, program_running) = {
                let s = &lock(&self.status).state;
                (s.protective_stop || s.emergency_stop, s.program_running)
            };
            if safety_stop && self.stream.is_some() {
                let waypoint = self.stream.as_ref().map_or(0, SetpointStream::current_waypoint);
                self.abandon(format!("safety stop (protective or emergency) at waypoint {waypoint}"));
            }
            if !program_running {
                if self.stream.is_some() {
                    self.abandon("the control program stopped".into());
                }
                // Start it again once the safety stop is cleared; it comes up holding.
                if !safety_stop && session.uploaded.elapsed() > Duration::from_millis(500) {
                    session.uploaded = Instant::now();
                    self.upload(session)?;
                }
            }
            let setpoint = match &mut self.stream {
                Some(stream) => {
                    let pose = stream.next_pose().map(|p| ur_pose_from_isometry(&p));
                    let waypoint = stream.current_waypoint();
                    let of = stream_len(stream);
                    let done = stream.is_done();
                    lock(&self.status).state.motion = MotionState::Moving { waypoint, of };
                    if done {
                        self.stream = None;
                        self.completed += 1;
                        let mut st = lock(&self.status);
                        st.state.trajectories_completed = self.completed;
                        st.state.motion = MotionState::Idle;
                    }
                    pose
                }
                None => None,
            };
            match setpoint {
                Some(pose) => {
                    if self.stream.is_none() {
                        self.resting_pose = Some(pose);
                    }
                    self.send_pose(session, mode::SERVO, pose)?;
                }
                None => match self.resting_pose {
                    Some(pose) => self.send_pose(session, mode::SERVO, pose)?,
                    None => self.send(session, mode::HOLD)?,
                },
            }
        }
    }

    fn take_commands(&mut self, session: &Session, dt: f64) {
        loop {
            match self.commands.try_recv() {
                Ok(Command::Execute(t)) => {
                    let start = match isometry_from_ur_pose(&session.tcp) {
                        Ok(p) => p,
                        Err(e) => {
                            self.abandon(format!("the arm's pose is not usable: {e}"));
                            continue;
                        }
                    };
                    match SetpointStream::new(start, &t, self.config.limits, dt) {
                        Ok(s) => {
                            self.stream = Some(s);
                            let mut st = lock(&self.status);
                            st.state.motion = MotionState::Moving { waypoint: 0, of: t.waypoints.len() };
                        }
                        Err(e) => self.abandon(format!("trajectory refused: {e}")),
                    }
                }
                Ok(Command::Hold) => self.abandon("hold requested".into()),
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return,
            }
        }
    }
}

fn stream_len(stream: &SetpointStream) -> usize {
    stream.waypoint_count()
}
