//! `robot/ur-sim`'s engine: a Universal Robots controller simulator with an RTDE server (30004),
//! a dashboard server (29999) and a script port (30003), good enough that SDU's ur_rtde client and
//! the `robot/ur-rtde` sink drive it as they would a real arm.
//!
//! - [`controller`]: the state and one control cycle (UR5 kinematics, joint speed limits,
//!   registers, safety bits, the uploaded program run by the URScript interpreter
//!   [`crate::urscript`], RTDE watchdog, braking);
//! - [`rtde_server`], [`dashboard`], [`script_server`]: the three TCP services.
//!
//! A key design decision: the control cycle is driven from outside the controller. With
//! [`SimClock::RealTime`] a thread runs it at the controller rate; with [`SimClock::Lockstep`]
//! only [`UrSim::step`] does, so tests advance simulated time exactly, whatever the load on the
//! machine. Faults ([`Fault`]) are injected from the handle.

pub mod controller;
pub mod dashboard;
pub mod rtde_server;
pub mod script_server;

use std::f64::consts::FRAC_PI_2;
use std::io::{self, BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::cycle_clock::CycleClock;
use crate::kinematics::{ArmModel, Joints, UR5};
use crate::rtde::protocol::{ControlVersion, ControllerMessage, TextLevel, TextMessage};
use crate::rtde::recipe::Value;
use controller::Controller;
use rtde_server::{InputClaims, Session, lock};

/// Who advances the control cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimClock {
    RealTime,
    Lockstep,
}

/// Everything a simulator starts from.
#[derive(Clone, Debug)]
pub struct SimConfig {
    pub model: ArmModel,
    /// Reported controller version; 5.x runs at 500 Hz, 3.x at 125 Hz.
    pub version: ControlVersion,
    pub start_joints: Joints,
    /// Port 0 picks a free port (tests); the defaults are UR's.
    pub rtde_addr: SocketAddr,
    pub dashboard_addr: SocketAddr,
    pub script_addr: SocketAddr,
    pub clock: SimClock,
    pub serial_number: String,
    /// `SCHED_FIFO` priority of the real-time clock thread (`None`: normal scheduling; refused
    /// without CAP_SYS_NICE, then it runs at normal priority).
    pub realtime_priority: Option<i32>,
}

/// A comfortable start pose of a UR5: elbow up, tool pointing down.
pub const HOME_JOINTS: Joints = [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0];

impl SimConfig {
    /// UR ports on `host`.
    pub fn on_host(host: std::net::IpAddr) -> SimConfig {
        SimConfig {
            model: UR5,
            version: ControlVersion { major: 5, minor: 11, bugfix: 1, build: 108318 },
            start_joints: HOME_JOINTS,
            rtde_addr: SocketAddr::new(host, 30004),
            dashboard_addr: SocketAddr::new(host, 29999),
            script_addr: SocketAddr::new(host, 30003),
            clock: SimClock::RealTime,
            serial_number: "20235500001".into(),
            realtime_priority: None,
        }
    }

    /// Free ports on 127.0.0.1 (what tests use).
    pub fn loopback_ephemeral(clock: SimClock) -> SimConfig {
        let lo = std::net::IpAddr::from([127, 0, 0, 1]);
        SimConfig {
            rtde_addr: SocketAddr::new(lo, 0),
            dashboard_addr: SocketAddr::new(lo, 0),
            script_addr: SocketAddr::new(lo, 0),
            clock,
            ..SimConfig::on_host(lo)
        }
    }
}

/// A fault to inject.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// As if the arm hit something: motion halts, the program stops, the safety bit is set
    /// until cleared ([`UrSim::clear_safety_stops`] or the dashboard's `unlock protective stop`).
    ProtectiveStop,
    EmergencyStop,
    /// Every RTDE connection is closed by the controller.
    DropConnections,
    /// No output data packages for this many cycles (the controller keeps running).
    StallData {
        cycles: u64,
    },
    /// Input data packages are dropped for this many cycles (the client's setpoints never
    /// arrive: the program's stale hold and the RTDE watchdog see silence).
    DropInputs {
        cycles: u64,
    },
}

/// Why a simulator could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    #[error("cannot listen on {addr} ({service}): {source}")]
    Bind { service: &'static str, addr: SocketAddr, source: io::Error },
    #[error("cannot start the {0} thread: {1}")]
    Thread(&'static str, io::Error),
}

pub(crate) struct Shared {
    pub controller: Mutex<Controller>,
    /// Notified after every cycle, input package and program change.
    pub changed: Condvar,
    pub sessions: Mutex<Vec<Arc<Session>>>,
    pub input_claims: Mutex<InputClaims>,
    pub stop: AtomicBool,
    pub stall_until: AtomicU64,
    pub inputs_received: AtomicU64,
    next_session: AtomicU64,
    serial_number: String,
    /// Real-time priority of the clock; RTDE connection threads run one below it, because on a
    /// real controller input handling is part of the real-time loop too.
    pub realtime_priority: Option<i32>,
}

/// A running simulator. Dropping it stops every thread and closes every socket.
pub struct UrSim {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    rtde_addr: SocketAddr,
    dashboard_addr: SocketAddr,
    script_addr: SocketAddr,
    clock: SimClock,
}

fn bind(service: &'static str, addr: SocketAddr) -> Result<TcpListener, SimError> {
    let l = TcpListener::bind(addr).map_err(|source| SimError::Bind { service, addr, source })?;
    l.set_nonblocking(true).map_err(|source| SimError::Bind { service, addr, source })?;
    Ok(l)
}

fn spawn(name: &'static str, f: impl FnOnce() + Send + 'static) -> Result<JoinHandle<()>, SimError> {
    std::thread::Builder::new().name(format!("ur-sim-{name}")).spawn(f).map_err(|e| SimError::Thread(name, e))
}

impl UrSim {
    pub fn start(config: SimConfig) -> Result<UrSim, SimError> {
        let rtde = bind("RTDE", config.rtde_addr)?;
        let dashboard = bind("dashboard", config.dashboard_addr)?;
        let script = bind("script", config.script_addr)?;
        let local =
            |l: &TcpListener, service, addr| l.local_addr().map_err(|source| SimError::Bind { service, addr, source });
        let (rtde_addr, dashboard_addr, script_addr) = (
            local(&rtde, "RTDE", config.rtde_addr)?,
            local(&dashboard, "dashboard", config.dashboard_addr)?,
            local(&script, "script", config.script_addr)?,
        );
        let shared = Arc::new(Shared {
            controller: Mutex::new(Controller::new(config.model, config.version, config.start_joints)),
            changed: Condvar::new(),
            sessions: Mutex::new(Vec::new()),
            input_claims: Mutex::new(InputClaims::new()),
            stop: AtomicBool::new(false),
            stall_until: AtomicU64::new(0),
            inputs_received: AtomicU64::new(0),
            next_session: AtomicU64::new(1),
            serial_number: config.serial_number.clone(),
            realtime_priority: config.realtime_priority,
        });
        let mut sim = UrSim {
            shared: shared.clone(),
            threads: Vec::new(),
            rtde_addr,
            dashboard_addr,
            script_addr,
            clock: config.clock,
        };
        let s = shared.clone();
        sim.threads.push(spawn("rtde", move || {
            accept_loop(&s, &rtde, |s, stream| {
                let id = s.next_session.fetch_add(1, Ordering::AcqRel);
                rtde_server::serve(s, stream, id)
            })
        })?);
        let s = shared.clone();
        sim.threads.push(spawn("dashboard", move || accept_loop(&s, &dashboard, serve_dashboard))?);
        let s = shared.clone();
        sim.threads.push(spawn("script", move || accept_loop(&s, &script, script_server::serve))?);
        if config.clock == SimClock::RealTime {
            let s = shared.clone();
            let priority = config.realtime_priority;
            sim.threads.push(spawn("clock", move || {
                if let Some(p) = priority
                    && let Err(e) = crate::cycle_clock::set_realtime_priority(p)
                {
                    lock(&s.controller).note(format!("real-time priority {p} refused ({e})"));
                }
                run_clock(&s)
            })?);
        }
        Ok(sim)
    }

    pub fn rtde_addr(&self) -> SocketAddr {
        self.rtde_addr
    }
    pub fn dashboard_addr(&self) -> SocketAddr {
        self.dashboard_addr
    }
    pub fn script_addr(&self) -> SocketAddr {
        self.script_addr
    }

    /// Runs `n` control cycles now (lockstep simulators only; a real-time one ignores this).
    pub fn step(&self, n: u64) {
        if self.clock == SimClock::Lockstep {
            for _ in 0..n {
                run_cycle(&self.shared);
            }
        }
    }

    pub fn inject(&self, fault: Fault) {
        match fault {
            Fault::ProtectiveStop => lock(&self.shared.controller).set_protective_stop(true),
            Fault::EmergencyStop => lock(&self.shared.controller).set_emergency_stop(true),
            Fault::DropConnections => {
                for s in lock(&self.shared.sessions).iter() {
                    s.close();
                }
            }
            Fault::StallData { cycles } => {
                let now = lock(&self.shared.controller).cycle;
                self.shared.stall_until.store(now + cycles, Ordering::Release);
            }
            Fault::DropInputs { cycles } => lock(&self.shared.controller).ignore_inputs(cycles),
        }
        self.shared.changed.notify_all();
    }

    pub fn clear_safety_stops(&self) {
        let mut c = lock(&self.shared.controller);
        c.set_protective_stop(false);
        c.set_emergency_stop(false);
    }

    /// Reads the controller state.
    pub fn with_controller<R>(&self, f: impl FnOnce(&Controller) -> R) -> R {
        f(&lock(&self.shared.controller))
    }

    /// An operator moves the arm by hand (freedrive), only with no program running and the arm
    /// at rest.
    pub fn move_by_hand(&self, joints: Joints) -> Result<(), String> {
        let result = lock(&self.shared.controller).move_by_hand(joints);
        self.shared.changed.notify_all();
        result
    }

    /// Waits until `condition` holds (checked after every cycle, input and program change), at
    /// most `timeout`; returns whether it held.
    pub fn wait_until(&self, timeout: Duration, mut condition: impl FnMut(&Controller) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        let mut c = lock(&self.shared.controller);
        loop {
            if condition(&c) {
                return true;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            // Bounded waits: a missed notification costs at most 20 ms.
            let (guard, _) = self
                .shared
                .changed
                .wait_timeout(c, left.min(Duration::from_millis(20)))
                .unwrap_or_else(|e| e.into_inner());
            c = guard;
        }
    }

    /// Input data packages applied so far (all connections).
    pub fn inputs_received(&self) -> u64 {
        self.shared.inputs_received.load(Ordering::Acquire)
    }

    /// Waits until at least `count` input packages have been applied; returns whether they were.
    pub fn wait_for_inputs(&self, count: u64, timeout: Duration) -> bool {
        self.wait_until(timeout, |_| self.shared.inputs_received.load(Ordering::Acquire) >= count)
    }

    /// Open RTDE connections.
    pub fn connection_count(&self) -> usize {
        lock(&self.shared.sessions).iter().filter(|s| !s.closed.load(Ordering::Acquire)).count()
    }

    /// RTDE connections accepted since the start.
    pub fn connections_accepted(&self) -> u64 {
        self.shared.next_session.load(Ordering::Acquire) - 1
    }
}

impl Drop for UrSim {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        for s in lock(&self.shared.sessions).iter() {
            s.close();
        }
        self.shared.changed.notify_all();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Accepts connections until the simulator stops; each is served on its own thread.
fn accept_loop(shared: &Arc<Shared>, listener: &TcpListener, serve: fn(Arc<Shared>, TcpStream)) {
    let mut workers: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let s = shared.clone();
                if let Ok(h) = std::thread::Builder::new().name("ur-sim-conn".into()).spawn(move || serve(s, stream)) {
                    workers.push(h);
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(5)),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
        workers.retain(|h| !h.is_finished());
    }
    for h in workers {
        let _ = h.join();
    }
}

fn serve_dashboard(shared: Arc<Shared>, stream: TcpStream) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    let Ok(mut writer) = stream.try_clone() else { return };
    if writeln!(writer, "{}", dashboard::WELCOME).is_err() {
        return;
    }
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    while !shared.stop.load(Ordering::Acquire) {
        match reader.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if line.ends_with('\n') => {
                let (reply, quit) = dashboard::answer(&line, &mut lock(&shared.controller), &shared.serial_number);
                line.clear();
                shared.changed.notify_all();
                if writeln!(writer, "{reply}").is_err() || quit {
                    return;
                }
            }
            Ok(_) => {}
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {}
            Err(_) => return,
        }
    }
}

fn run_clock(shared: &Arc<Shared>) {
    let period = Duration::from_secs_f64(lock(&shared.controller).period);
    let mut clock = CycleClock::new(period);
    while !shared.stop.load(Ordering::Acquire) {
        clock.wait();
        run_cycle(shared);
    }
}

/// One control cycle and the output packages that fall due.
fn run_cycle(shared: &Shared) {
    let sessions: Vec<Arc<Session>> = lock(&shared.sessions).clone();
    let mut packets: Vec<(Arc<Session>, Vec<u8>)> = Vec::new();
    {
        let mut c = lock(&shared.controller);
        c.cycle();
        let stalled = c.cycle < shared.stall_until.load(Ordering::Acquire);
        let texts = c.take_texts();
        for s in sessions.iter().filter(|s| s.started.load(Ordering::Acquire)) {
            for t in &texts {
                let msg = TextMessage { message: t.clone(), source: "ur-sim".into(), level: TextLevel::Info };
                packets.push((s.clone(), ControllerMessage::Text(msg).encode()));
            }
            if stalled {
                continue;
            }
            for sub in lock(&s.outputs).iter().filter(|o| c.cycle.is_multiple_of(o.every)) {
                let values: Vec<Value> = sub
                    .recipe
                    .names
                    .iter()
                    .zip(&sub.recipe.types)
                    .map(|(n, t)| c.output(n).unwrap_or(t.zero()))
                    .collect();
                if let Ok(mut payload) = sub.recipe.pack(&values) {
                    let recipe = payload.remove(0);
                    packets.push((s.clone(), ControllerMessage::Data { recipe, values: payload }.encode()));
                }
            }
        }
    }
    shared.changed.notify_all();
    for (s, bytes) in packets {
        s.send_if_started(&bytes);
    }
}
