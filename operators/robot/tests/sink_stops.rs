//! No motion after a stop without a new trajectory, for every kind of stop, while the sink is
//! idle (after a trajectory ran to its end) and while it streams. After the stop the sink must
//! forget every target: it commands "hold", does not upload its program again, and the arm's
//! joints stay where the stop left them. Real time against the simulator; every wait is on a
//! condition with a bound of seconds, nothing is timed.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::time::Duration;

use cellflow_robot::kinematics::rotation_vector::isometry_from_ur_pose;
use cellflow_robot::ur_rtde_sink::control_loop::{ControlLoop, SinkConfig};
use cellflow_robot::ur_sim::{Fault, SimClock, SimConfig, UrSim};
use cellflow_schemas::{RobotStateMsg, Trajectory, Waypoint};
use nalgebra::{Point3, Vector3};

const WAIT: Duration = Duration::from_secs(15);

fn rig() -> (UrSim, ControlLoop) {
    let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::RealTime)).unwrap();
    let mut config = SinkConfig::new(sim.rtde_addr(), sim.script_addr());
    config.state_timeout = Duration::from_millis(250);
    config.stall_reconnect = Duration::from_secs(3);
    let control = ControlLoop::start(config).unwrap();
    assert!(control.wait_until(WAIT, |s| s.connected), "the sink never connected: {:?}", control.state());
    (sim, control)
}

fn line_from(state: &RobotStateMsg, direction: Vector3<f64>, length: f64) -> Trajectory {
    let start = isometry_from_ur_pose(&state.tcp_pose).unwrap();
    let steps = (length / 0.005).round() as usize;
    let waypoints = (1..=steps)
        .map(|k| Waypoint {
            position: Point3::from(
                start.translation.vector + direction.normalize() * (length * k as f64 / steps as f64),
            ),
            orientation: start.rotation,
            speed: 0.1,
        })
        .collect();
    Trajectory { waypoints }
}

/// How many times the simulator started the sink's program.
fn uploads(sim: &UrSim) -> usize {
    sim.with_controller(|c| c.log_lines().filter(|l| l.contains("program cellflow_servo started")).count())
}

/// The mode register the sink writes (0 hold, 1 servo), as the controller sees it.
fn commanded_mode(sim: &UrSim) -> i32 {
    sim.with_controller(|c| c.output("input_int_register_25").and_then(|v| v.as_i32()).unwrap_or(-1))
}

fn settled(sim: &UrSim) -> [f64; 6] {
    assert!(sim.wait_until(WAIT, |c| c.joint_speeds() == [0.0; 6]), "the arm never came to rest");
    sim.with_controller(|c| c.joints())
}

/// Runs a 2 cm trajectory to its end.
fn run_one(sim: &UrSim, control: &ControlLoop) {
    let before = control.state().trajectories_completed;
    control.execute(line_from(&control.state(), Vector3::new(0.0, 0.0, -1.0), 0.02));
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed > before), "{:?}", control.state());
    settled(sim);
}

/// Starts a 15 cm trajectory and returns once the arm has moved 1 cm.
fn start_long(control: &ControlLoop) {
    let start = control.state();
    control.execute(line_from(&start, Vector3::new(0.0, 1.0, 0.0), 0.15));
    let moved = |s: &RobotStateMsg| {
        Vector3::new(s.tcp_pose[0] - start.tcp_pose[0], s.tcp_pose[1] - start.tcp_pose[1], 0.0).norm() > 0.01
    };
    assert!(control.wait_until(WAIT, moved), "the arm never moved: {:?}", control.state());
}

fn dashboard(sim: &UrSim, command: &str) -> String {
    let stream = TcpStream::connect(sim.dashboard_addr()).unwrap();
    stream.set_read_timeout(Some(WAIT)).unwrap();
    let mut reader = BufReader::new(stream.try_clone().unwrap());
    let mut line = String::new();
    reader.read_line(&mut line).unwrap();
    writeln!(&stream, "{command}").unwrap();
    line.clear();
    reader.read_line(&mut line).unwrap();
    line.trim().to_string()
}

#[derive(Clone, Copy, Debug)]
enum Stop {
    Protective,
    Emergency,
    Program,
    Stall,
    Drop,
}

fn inject(sim: &UrSim, control: &ControlLoop, stop: Stop) {
    match stop {
        Stop::Protective => sim.inject(Fault::ProtectiveStop),
        Stop::Emergency => sim.inject(Fault::EmergencyStop),
        Stop::Program => assert_eq!(dashboard(sim, "stop"), "Stopped"),
        Stop::Stall => {
            sim.inject(Fault::StallData { cycles: 250 });
            assert!(
                control.wait_until(WAIT, |s| s.last_fault.as_deref().is_some_and(|f| f.contains("stalled"))),
                "the sink never saw the stall: {:?}",
                control.state()
            );
        }
        Stop::Drop => {
            let before = control.state().reconnects;
            sim.inject(Fault::DropConnections);
            assert!(control.wait_until(WAIT, |s| s.reconnects > before && s.connected), "{:?}", control.state());
        }
    }
    // The stop is over (cleared, data flowing again, reconnected) when the test goes on.
    if matches!(stop, Stop::Protective | Stop::Emergency) {
        assert!(control.wait_until(WAIT, |s| s.protective_stop || s.emergency_stop), "{:?}", control.state());
        sim.clear_safety_stops();
        assert!(control.wait_until(WAIT, |s| !s.protective_stop && !s.emergency_stop), "{:?}", control.state());
    }
}

/// After the stop: the arm rests, and for well over the sink's re-upload delay nothing moves,
/// the program is not started again and the sink commands "hold".
fn nothing_moves_after(sim: &UrSim, control: &ControlLoop, stop: Stop, uploads_before: usize) {
    let rest = settled(sim);
    for _ in 0..15 {
        std::thread::sleep(Duration::from_millis(100));
        let (q, qd) = sim.with_controller(|c| (c.joints(), c.joint_speeds()));
        assert_eq!(q, rest, "{stop:?}: the arm moved after the stop");
        assert_eq!(qd, [0.0; 6], "{stop:?}: the arm moved after the stop");
    }
    assert_eq!(uploads(sim), uploads_before, "{stop:?}: the program was uploaded again without a new trajectory");
    assert_eq!(commanded_mode(sim), 0, "{stop:?}: the sink still commands servo: {:?}", control.state());
}

/// A new trajectory after the stop runs, from where the arm is now.
fn a_new_trajectory_moves_again(sim: &UrSim, control: &ControlLoop) {
    let rest = sim.with_controller(|c| c.joints());
    run_one(sim, control);
    assert_ne!(sim.with_controller(|c| c.joints()), rest);
}

fn idle_case(stop: Stop) {
    let (sim, control) = rig();
    run_one(&sim, &control);
    let before = uploads(&sim);
    inject(&sim, &control, stop);
    nothing_moves_after(&sim, &control, stop, before);
    a_new_trajectory_moves_again(&sim, &control);
}

fn streaming_case(stop: Stop) {
    let (sim, control) = rig();
    run_one(&sim, &control);
    start_long(&control);
    let before = uploads(&sim);
    inject(&sim, &control, stop);
    nothing_moves_after(&sim, &control, stop, before);
    a_new_trajectory_moves_again(&sim, &control);
}

#[test]
fn idle_protective_stop() {
    idle_case(Stop::Protective);
}

#[test]
fn idle_emergency_stop() {
    idle_case(Stop::Emergency);
}

#[test]
fn idle_program_stop() {
    idle_case(Stop::Program);
}

#[test]
fn idle_stalled_data() {
    idle_case(Stop::Stall);
}

#[test]
fn idle_dropped_connection() {
    idle_case(Stop::Drop);
}

#[test]
fn streaming_protective_stop() {
    streaming_case(Stop::Protective);
}

#[test]
fn streaming_emergency_stop() {
    streaming_case(Stop::Emergency);
}

#[test]
fn streaming_program_stop() {
    streaming_case(Stop::Program);
}

#[test]
fn streaming_stalled_data() {
    streaming_case(Stop::Stall);
}

#[test]
fn streaming_dropped_connection() {
    streaming_case(Stop::Drop);
}
