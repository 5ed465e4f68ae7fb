//! No motion after a stop without a new trajectory, for every kind of stop, while the sink is
//! idle (after a trajectory ran to its end) and while it streams. After the stop the sink must
//! forget every target: it commands "hold", does not upload its program again, and the arm's
//! joints stay where the stop left them. Real time against the simulator; every wait is on a
//! condition with a bound of seconds, nothing is timed.

mod support;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::time::Duration;

use cellflow_robot::ur_rtde_sink::control_loop::ControlLoop;
use cellflow_robot::ur_sim::{Fault, UrSim};
use cellflow_schemas::{CheckedTrajectory, MotionState, RobotStateMsg};
use nalgebra::Vector3;
use support::{WAIT, checked_line, rig, settled};

/// How many times the simulator started the sink's program.
fn uploads(sim: &UrSim) -> usize {
    sim.with_controller(|c| c.log_lines().filter(|l| l.contains("program cellflow_servo started")).count())
}

/// The mode register the sink writes (0 hold, 1 servo), as the controller sees it.
fn commanded_mode(sim: &UrSim) -> i32 {
    sim.with_controller(|c| c.output("input_int_register_25").and_then(|v| v.as_i32()).unwrap_or(-1))
}

/// Runs a 2 cm trajectory to its end.
fn run_one(sim: &UrSim, control: &ControlLoop) {
    let before = control.state().trajectories_completed;
    control.execute(checked_line(&control.state(), Vector3::new(0.0, 0.0, -1.0), 0.02, 0.1));
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed > before), "{:?}", control.state());
    settled(sim);
}

/// Starts a 15 cm trajectory and returns once the arm has moved 1 cm.
fn start_long(control: &ControlLoop) {
    let start = control.state();
    control.execute(checked_line(&start, Vector3::new(0.0, 1.0, 0.0), 0.15, 0.1));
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

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stop {
    Protective,
    Emergency,
    Program,
    Stall,
    Drop,
    /// The controller gets no setpoints: the program holds, then its RTDE watchdog ends it.
    Watchdog,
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
        Stop::Watchdog => {
            sim.inject(Fault::DropInputs { cycles: 250 });
            assert!(
                sim.wait_until(WAIT, |c| c.log_lines().any(|l| l.contains("RTDE watchdog"))),
                "the watchdog never tripped"
            );
            assert!(
                control.wait_until(WAIT, |s| s.last_fault.as_deref() == Some("the control program stopped")),
                "{:?}",
                control.state()
            );
        }
    }
    // The stop is over (cleared, data flowing again, reconnected) when the test goes on.
    if matches!(stop, Stop::Protective | Stop::Emergency) {
        assert!(control.wait_until(WAIT, |s| s.protective_stop || s.emergency_stop), "{:?}", control.state());
        sim.clear_safety_stops();
        assert!(control.wait_until(WAIT, |s| !s.protective_stop && !s.emergency_stop), "{:?}", control.state());
    }
}

/// After the stop: the arm rests, and for well over the old re-upload delay nothing moves, the
/// program is not started again and the sink commands "hold". Where the stop left no program
/// running, an operator then moves the arm by hand (freedrive), and it stays where they put it:
/// the sink does not servo back to a target it had before the stop.
fn nothing_moves_after(sim: &UrSim, control: &ControlLoop, stop: Stop, uploads_before: usize) {
    let mut rest = settled(sim);
    let check = |rest: [f64; 6]| {
        for _ in 0..8 {
            std::thread::sleep(Duration::from_millis(100));
            let (q, qd) = sim.with_controller(|c| (c.joints(), c.joint_speeds()));
            assert_eq!(q, rest, "{stop:?}: the arm moved after the stop");
            assert_eq!(qd, [0.0; 6], "{stop:?}: the arm moved after the stop");
        }
    };
    check(rest);
    if sim.with_controller(|c| !c.is_program_running()) {
        rest[0] += 0.05;
        sim.move_by_hand(rest).unwrap();
        check(rest);
    }
    assert_eq!(uploads(sim), uploads_before, "{stop:?}: the program was uploaded again without a new trajectory");
    assert_eq!(commanded_mode(sim), 0, "{stop:?}: the sink still commands servo: {:?}", control.state());
}

/// A trajectory checked before the stop is refused after it, and the arm stays; one checked from
/// where the arm is now runs.
fn only_a_trajectory_checked_after_the_stop_moves(sim: &UrSim, control: &ControlLoop, before_stop: CheckedTrajectory) {
    let rest = sim.with_controller(|c| c.joints());
    let old_id = before_stop.id.clone();
    control.execute(before_stop);
    assert!(
        control.wait_until(WAIT, |s| matches!(&s.motion, MotionState::Stopped { reason }
            if reason.starts_with(&format!("trajectory {old_id} refused")))),
        "{:?}",
        control.state()
    );
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(sim.with_controller(|c| c.joints()), rest, "a trajectory from before the stop moved the arm");
    run_one(sim, control);
    assert_ne!(sim.with_controller(|c| c.joints()), rest);
}

fn idle_case(stop: Stop) {
    let (sim, control) = rig();
    run_one(&sim, &control);
    let before_stop = checked_line(&control.state(), Vector3::new(0.0, 0.0, 1.0), 0.02, 0.1);
    let before = uploads(&sim);
    inject(&sim, &control, stop);
    nothing_moves_after(&sim, &control, stop, before);
    only_a_trajectory_checked_after_the_stop_moves(&sim, &control, before_stop);
}

fn streaming_case(stop: Stop) {
    let (sim, control) = rig();
    run_one(&sim, &control);
    let before_stop = checked_line(&control.state(), Vector3::new(0.0, 0.0, 1.0), 0.02, 0.1);
    start_long(&control);
    let before = uploads(&sim);
    inject(&sim, &control, stop);
    nothing_moves_after(&sim, &control, stop, before);
    only_a_trajectory_checked_after_the_stop_moves(&sim, &control, before_stop);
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
fn idle_watchdog_trip() {
    idle_case(Stop::Watchdog);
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

#[test]
fn streaming_watchdog_trip() {
    streaming_case(Stop::Watchdog);
}
