//! The `robot/ur-rtde` control loop's period at the controller rate (500 Hz) on loopback against
//! the simulator, while it runs checked trajectories: the distribution of the period and of its
//! error |T − 2 ms|, the gaps between cycles, and how often the control program held the arm
//! because a setpoint came too late (stale).
//!
//! `cargo run --release -p cellflow-robot --example rtde_loop_bench -- --seconds 30 [--load N]
//! [--rt-priority P] [--stale-ms MS]`
//!
//! `--load N` runs N threads that spin on the CPU beside the loop (on top of whatever else the
//! machine is doing); `--stale-ms` overrides the program's stale-setpoint limit (default: the
//! sink's, 60 ms at normal priority, 2 cycles with real-time priority).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cellflow_robot::kinematics::UR5;
use cellflow_robot::kinematics::rotation_vector::isometry_from_ur_pose;
use cellflow_robot::safety::{SafetyGate, SafetyLimits};
use cellflow_robot::ur_rtde_sink::control_loop::{ControlLoop, SinkConfig};
use cellflow_robot::ur_sim::{SimClock, SimConfig, UrSim};
use cellflow_schemas::{
    CheckedStart, CheckedTrajectory, MotionState, RobotStateMsg, StartSource, Trajectory, Waypoint,
};
use nalgebra::{Point3, Vector3};

fn main() {
    let mut seconds = 30.0;
    let mut priority: Option<i32> = None;
    let mut load = 0usize;
    let mut stale_ms: Option<u64> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| exit(&format!("{a} needs a value")));
        match a.as_str() {
            "--seconds" => seconds = value().parse().unwrap_or_else(|_| exit("--seconds needs a number")),
            "--rt-priority" => priority = Some(value().parse().unwrap_or_else(|_| exit("--rt-priority needs 1-99"))),
            "--load" => load = value().parse().unwrap_or_else(|_| exit("--load needs a thread count")),
            "--stale-ms" => stale_ms = Some(value().parse().unwrap_or_else(|_| exit("--stale-ms needs milliseconds"))),
            _ => exit(&format!("unknown option {a}")),
        }
    }
    let stop_load = Arc::new(AtomicBool::new(false));
    let burners: Vec<_> = (0..load.min(64))
        .map(|_| {
            let stop = stop_load.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    let mut sim_config = SimConfig::loopback_ephemeral(SimClock::RealTime);
    sim_config.realtime_priority = priority;
    let sim = UrSim::start(sim_config).unwrap_or_else(|e| exit(&e.to_string()));
    let mut config = SinkConfig::new(sim.rtde_addr(), sim.script_addr());
    config.record_cycle_times = true;
    config.realtime_priority = priority;
    config.stale_limit = stale_ms.map(Duration::from_millis);
    // Only a long silence is a stall here: the benchmark measures the gaps, it should not
    // abandon trajectories because of them.
    config.state_timeout = Duration::from_millis(500);
    config.stall_reconnect = Duration::from_secs(5);
    let control = ControlLoop::start(config).unwrap_or_else(|e| exit(&e.to_string()));
    if !control.wait_until(Duration::from_secs(10), |s| s.connected) {
        exit("the sink did not connect to the simulator");
    }
    control.take_cycle_times();
    let started = Instant::now();
    let mut direction = 1.0;
    let mut sent = 0u64;
    let mut refused = 0u64;
    let mut abandoned = 0u64;
    while started.elapsed().as_secs_f64() < seconds {
        let state = control.state();
        let trajectory = ten_cm_along_y(&state, direction);
        let before = state.trajectories_completed;
        control.execute(trajectory);
        sent += 1;
        let left = Duration::from_secs_f64((seconds - started.elapsed().as_secs_f64()).max(0.0) + 5.0);
        // Done, or dropped by a stop rule or the start check (counted, then the next one).
        control.wait_until(Duration::from_millis(200), |s| {
            !matches!(s.motion, MotionState::Idle | MotionState::Stopped { .. })
        });
        control
            .wait_until(left, |s| s.trajectories_completed > before || matches!(s.motion, MotionState::Stopped { .. }));
        match control.state().motion {
            MotionState::Stopped { reason } if reason.contains("refused") => refused += 1,
            MotionState::Stopped { .. } => abandoned += 1,
            _ => {}
        }
        direction = -direction;
    }
    let times = control.take_cycle_times();
    let state = control.state();
    drop(control);
    stop_load.store(true, Ordering::Relaxed);
    for b in burners {
        let _ = b.join();
    }
    let nominal = 2000.0;
    let mut periods: Vec<f64> = times.windows(2).map(|w| (w[1] - w[0]).as_secs_f64() * 1e6).collect();
    if periods.is_empty() {
        exit("no cycles recorded");
    }
    let mut errors: Vec<f64> = periods.iter().map(|p| (p - nominal).abs()).collect();
    periods.sort_by(f64::total_cmp);
    errors.sort_by(f64::total_cmp);
    let pct = |v: &[f64], p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    println!(
        "rtde_loop_bench: {} cycles in {seconds:.1} s at 500 Hz, priority {}, load threads {load}",
        times.len(),
        priority.map_or("normal".to_string(), |p| format!("SCHED_FIFO {p}"))
    );
    println!(
        "trajectories: {sent} sent, {} completed, {refused} refused at the start, {abandoned} abandoned; {} reconnects",
        state.trajectories_completed, state.reconnects
    );
    if let Some(f) = &state.last_fault {
        println!("last fault: {f}");
    }
    println!(
        "period T: p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, p99.99 {:.1} us, max {:.1} us",
        pct(&periods, 0.5),
        pct(&periods, 0.99),
        pct(&periods, 0.999),
        pct(&periods, 0.9999),
        periods[periods.len() - 1]
    );
    println!(
        "period error |T - 2000 us|: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        pct(&errors, 0.5),
        pct(&errors, 0.99),
        errors[errors.len() - 1]
    );
    let over = |ms: f64| periods.iter().filter(|p| **p > ms * 1000.0).count();
    println!(
        "gaps over 4 ms: {}, over 10 ms: {}, over 20 ms: {}, over 40 ms: {}, over 60 ms: {}",
        over(4.0),
        over(10.0),
        over(20.0),
        over(40.0),
        over(60.0)
    );
    println!("program holds (stale setpoints): {}", state.program_holds);
    println!("target p99 error <= 200 us: {}", if pct(&errors, 0.99) <= 200.0 { "met" } else { "NOT met" });
}

/// 10 cm along ±y from the arm's pose, in 5 mm steps at 0.2 m/s, checked by the gate from the
/// measured state as the graph does.
fn ten_cm_along_y(state: &RobotStateMsg, direction: f64) -> CheckedTrajectory {
    let start = isometry_from_ur_pose(&state.tcp_pose).unwrap_or_else(|e| exit(&e.to_string()));
    let waypoints = (1..=20)
        .map(|k| Waypoint {
            position: Point3::from(start.translation.vector + Vector3::new(0.0, direction * 0.005 * k as f64, 0.0)),
            orientation: start.rotation,
            speed: 0.2,
        })
        .collect();
    let trajectory = Trajectory { waypoints };
    let gate = SafetyGate::new(UR5, SafetyLimits::default());
    let path = gate.check(&trajectory, &state.joints).unwrap_or_else(|r| exit(&r.to_string()));
    let start = CheckedStart {
        joints: state.joints,
        tolerance: 0.01,
        source: StartSource::Measured,
        controller_time: Some(state.controller_time),
    };
    let id = format!("bench#{}", state.trajectories_completed + 1);
    gate.message(id, "base", start, path, trajectory.len()).to_checked().unwrap_or_else(|e| exit(&e.to_string()))
}

fn exit(message: &str) -> ! {
    eprintln!("rtde_loop_bench: {message}");
    std::process::exit(2)
}
