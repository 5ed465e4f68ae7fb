//! The `robot/ur-rtde` control loop against the simulator in real time, with injected faults.
//! Everything waits on conditions with generous bounds (seconds) and never asserts on how long
//! something took, so a loaded machine makes the tests slower, not flaky.

use std::time::Duration;

use cellflow_robot::kinematics::rotation_vector::isometry_from_ur_pose;
use cellflow_robot::ur_rtde_sink::control_loop::{ControlLoop, SinkConfig};
use cellflow_robot::ur_sim::{Fault, SimClock, SimConfig, UrSim};
use cellflow_schemas::{MotionState, RobotStateMsg};
use cellflow_schemas::{Trajectory, Waypoint};
use nalgebra::{Point3, Vector3};

const WAIT: Duration = Duration::from_secs(15);

fn rig() -> (UrSim, ControlLoop) {
    let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::RealTime)).unwrap();
    let mut config = SinkConfig::new(sim.rtde_addr(), sim.script_addr());
    // Loaded CI machines can miss a few 2 ms cycles; only a long silence is a stall here.
    config.state_timeout = Duration::from_millis(250);
    config.stall_reconnect = Duration::from_secs(3);
    let control = ControlLoop::start(config).unwrap();
    assert!(
        control.wait_until(WAIT, |s| s.connected && s.program_running),
        "the sink never came up: {:?}",
        control.state()
    );
    (sim, control)
}

/// A straight line of `length` m along `direction` from the arm's pose, in 5 mm steps at `speed`.
fn line_from(state: &RobotStateMsg, direction: Vector3<f64>, length: f64, speed: f64) -> Trajectory {
    let start = isometry_from_ur_pose(&state.tcp_pose).unwrap();
    let steps = (length / 0.005).round() as usize;
    let waypoints = (1..=steps)
        .map(|k| Waypoint {
            position: Point3::from(
                start.translation.vector + direction.normalize() * (length * k as f64 / steps as f64),
            ),
            orientation: start.rotation,
            speed,
        })
        .collect();
    Trajectory { waypoints }
}

fn distance(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    Vector3::new(a[0] - b[0], a[1] - b[1], a[2] - b[2]).norm()
}

fn at(pose: &[f64; 6], target: &Point3<f64>) -> bool {
    (Point3::new(pose[0], pose[1], pose[2]) - target).norm() < 1e-6
}

fn still(sim: &UrSim) -> bool {
    let before = sim.with_controller(|c| c.joints());
    std::thread::sleep(Duration::from_millis(100));
    let (after, speeds) = sim.with_controller(|c| (c.joints(), c.joint_speeds()));
    before == after && speeds == [0.0; 6]
}

#[test]
fn a_trajectory_is_streamed_to_its_end() {
    let (sim, control) = rig();
    let start = control.state();
    let t = line_from(&start, Vector3::new(0.0, 0.0, -1.0), 0.05, 0.1);
    let target = t.waypoints.last().unwrap().position;
    control.execute(t);
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed == 1), "{:?}", control.state());
    assert!(
        sim.wait_until(WAIT, |c| at(&c.tcp_pose(), &target)),
        "the arm ends where the trajectory says: {:?} vs {target}",
        sim.with_controller(|c| c.tcp_pose())
    );
    assert!(still(&sim));
}

#[test]
fn protective_stop_mid_trajectory_stops_the_sink_and_is_reported() {
    let (sim, control) = rig();
    let start = control.state();
    control.execute(line_from(&start, Vector3::new(0.0, 1.0, 0.0), 0.15, 0.1));
    assert!(
        control.wait_until(WAIT, |s| distance(&s.tcp_pose, &start.tcp_pose) > 0.01),
        "the arm never moved: {:?}",
        control.state()
    );
    sim.inject(Fault::ProtectiveStop);
    assert!(
        control.wait_until(WAIT, |s| s.protective_stop
            && matches!(&s.motion, MotionState::Stopped { reason } if reason.contains("safety stop"))),
        "{:?}",
        control.state()
    );
    assert!(still(&sim), "the arm stands still after the protective stop");
    let state = control.state();
    assert!(state.last_fault.is_some());
    assert_eq!(state.trajectories_completed, 0);
    // Clearing the stop does not resume the abandoned trajectory: the program comes back holding.
    sim.clear_safety_stops();
    assert!(control.wait_until(WAIT, |s| s.program_running && !s.protective_stop), "{:?}", control.state());
    assert!(still(&sim));
}

#[test]
fn a_dropped_connection_reconnects_and_does_not_resume_without_a_new_command() {
    let (sim, control) = rig();
    let start = control.state();
    control.execute(line_from(&start, Vector3::new(1.0, 0.0, 0.0), 0.15, 0.1));
    assert!(control.wait_until(WAIT, |s| distance(&s.tcp_pose, &start.tcp_pose) > 0.01), "{:?}", control.state());
    sim.inject(Fault::DropConnections);
    assert!(
        control.wait_until(WAIT, |s| s.reconnects >= 1 && s.connected && s.program_running),
        "no reconnection: {:?}",
        control.state()
    );
    assert!(
        matches!(&control.state().motion, MotionState::Stopped { reason } if reason.contains("connection lost")),
        "{:?}",
        control.state()
    );
    assert!(still(&sim), "no motion after the reconnection");
    std::thread::sleep(Duration::from_millis(200));
    assert!(still(&sim), "still no motion");
    // A new command moves the arm again, to where it says.
    let here = control.state();
    let t = line_from(&here, Vector3::new(0.0, 0.0, 1.0), 0.03, 0.1);
    let target = t.waypoints.last().unwrap().position;
    control.execute(t);
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed == 1), "{:?}", control.state());
    assert!(sim.wait_until(WAIT, |c| at(&c.tcp_pose(), &target)));
}

#[test]
fn stalled_controller_data_abandons_the_trajectory_and_holds() {
    let (sim, control) = rig();
    let start = control.state();
    control.execute(line_from(&start, Vector3::new(0.0, -1.0, 0.0), 0.15, 0.1));
    assert!(control.wait_until(WAIT, |s| distance(&s.tcp_pose, &start.tcp_pose) > 0.01), "{:?}", control.state());
    // 1 s without state packages (the sink's stall threshold is 250 ms here).
    sim.inject(Fault::StallData { cycles: 500 });
    assert!(
        control
            .wait_until(WAIT, |s| matches!(&s.motion, MotionState::Stopped { reason } if reason.contains("stalled"))),
        "{:?}",
        control.state()
    );
    assert!(sim.wait_until(WAIT, |c| c.joint_speeds() == [0.0; 6]));
    assert!(still(&sim));
}

#[test]
fn a_cb3_controller_is_driven_at_125_hz() {
    let mut config = SimConfig::loopback_ephemeral(SimClock::RealTime);
    config.version = cellflow_robot::rtde::protocol::ControlVersion { major: 3, minor: 15, bugfix: 7, build: 0 };
    let sim = UrSim::start(config).unwrap();
    assert_eq!(sim.with_controller(|c| c.period), 0.008);
    let mut sink = SinkConfig::new(sim.rtde_addr(), sim.script_addr());
    sink.state_timeout = Duration::from_millis(250);
    let control = ControlLoop::start(sink).unwrap();
    assert!(control.wait_until(WAIT, |s| s.connected && s.program_running), "{:?}", control.state());
    // State packages come once per 8 ms controller cycle.
    let t0 = control.state().controller_time;
    assert!(control.wait_until(WAIT, |s| s.controller_time > t0));
    let steps = (control.state().controller_time / 0.008).round();
    assert!((control.state().controller_time - steps * 0.008).abs() < 1e-9);
    let t = line_from(&control.state(), Vector3::new(0.0, 0.0, -1.0), 0.03, 0.1);
    let target = t.waypoints.last().unwrap().position;
    control.execute(t);
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed == 1), "{:?}", control.state());
    assert!(sim.wait_until(WAIT, |c| at(&c.tcp_pose(), &target)));
}
