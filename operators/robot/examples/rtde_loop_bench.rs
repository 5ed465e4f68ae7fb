//! The `robot/ur-rtde` control loop's period at the controller rate (500 Hz) on loopback against
//! the simulator, while it streams trajectories: p50, p99 and max of |period − 2 ms|.
//!
//! `cargo run --release -p cellflow-robot --example rtde_loop_bench -- --seconds 30`

use std::time::{Duration, Instant};

use cellflow_robot::kinematics::rotation_vector::isometry_from_ur_pose;
use cellflow_robot::ur_rtde_sink::control_loop::{ControlLoop, SinkConfig};
use cellflow_robot::ur_sim::{SimClock, SimConfig, UrSim};
use cellflow_schemas::{Trajectory, Waypoint};
use nalgebra::{Point3, Vector3};

fn main() {
    let mut seconds = 30.0;
    let mut priority: Option<i32> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => {
                seconds = args.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| exit("--seconds needs a number"))
            }
            "--rt-priority" => {
                priority =
                    Some(args.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| exit("--rt-priority needs 1-99")))
            }
            _ => exit(&format!("unknown option {a}")),
        }
    }
    let mut sim_config = SimConfig::loopback_ephemeral(SimClock::RealTime);
    sim_config.realtime_priority = priority;
    let sim = UrSim::start(sim_config).unwrap_or_else(|e| exit(&e.to_string()));
    let mut config = SinkConfig::new(sim.rtde_addr(), sim.script_addr());
    config.record_cycle_times = true;
    config.realtime_priority = priority;
    let control = ControlLoop::start(config).unwrap_or_else(|e| exit(&e.to_string()));
    if !control.wait_until(Duration::from_secs(10), |s| s.connected && s.program_running) {
        exit("the sink did not connect to the simulator");
    }
    control.take_cycle_times();
    let started = Instant::now();
    let mut direction = 1.0;
    let mut completed = 0;
    let mut abandoned = 0;
    while started.elapsed().as_secs_f64() < seconds {
        let state = control.state();
        let start = isometry_from_ur_pose(&state.tcp_pose).unwrap_or_else(|e| exit(&e.to_string()));
        // 10 cm along y and back, in 5 mm steps at 0.2 m/s.
        let waypoints = (1..=20)
            .map(|k| Waypoint {
                position: Point3::from(start.translation.vector + Vector3::new(0.0, direction * 0.005 * k as f64, 0.0)),
                orientation: start.rotation,
                speed: 0.2,
            })
            .collect();
        let before = control.state().trajectories_completed;
        control.execute(Trajectory { waypoints });
        completed += 1;
        // Wait until the loop has taken the command (the state no longer shows the last stop).
        control.wait_until(Duration::from_secs(1), |s| {
            s.trajectories_completed > before || !matches!(s.motion, cellflow_schemas::MotionState::Stopped { .. })
        });
        let left = Duration::from_secs_f64((seconds - started.elapsed().as_secs_f64()).max(0.0));
        // A trajectory abandoned by a stop rule (stalled data on a loaded machine) is counted and
        // replaced by the next one.
        control.wait_until(left, |s| {
            s.trajectories_completed >= completed || matches!(s.motion, cellflow_schemas::MotionState::Stopped { .. })
        });
        let now = control.state();
        if now.trajectories_completed < completed && matches!(now.motion, cellflow_schemas::MotionState::Stopped { .. })
        {
            abandoned += 1;
            completed -= 1;
        }
        direction = -direction;
    }
    let times = control.take_cycle_times();
    let state = control.state();
    drop(control);
    let nominal = 0.002;
    let mut errors: Vec<f64> = times.windows(2).map(|w| ((w[1] - w[0]).as_secs_f64() - nominal).abs() * 1e6).collect();
    if errors.is_empty() {
        exit("no cycles recorded");
    }
    errors.sort_by(f64::total_cmp);
    let pct = |p: f64| errors[((errors.len() - 1) as f64 * p).round() as usize];
    println!(
        "rtde_loop_bench: {} cycles in {:.1} s at 500 Hz, {} trajectories completed, {abandoned} abandoned, {} reconnects",
        times.len(),
        seconds,
        state.trajectories_completed,
        state.reconnects
    );
    if let Some(f) = &state.last_fault {
        println!("last fault: {f}");
    }
    println!(
        "period error |T - 2000 us|: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        pct(0.5),
        pct(0.99),
        errors[errors.len() - 1]
    );
    println!("target p99 <= 200 us: {}", if pct(0.99) <= 200.0 { "met" } else { "NOT met" });
}

fn exit(message: &str) -> ! {
    eprintln!("rtde_loop_bench: {message}");
    std::process::exit(2)
}
