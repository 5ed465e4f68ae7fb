//! What the sink tests share: a simulator and a sink connected to it in real time, and checked
//! trajectories made the way the graph makes them (the gate, from the arm's measured state).

#![allow(dead_code)] // each test file uses part of it

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use cellflow_robot::kinematics::UR5;
use cellflow_robot::kinematics::rotation_vector::isometry_from_ur_pose;
use cellflow_robot::safety::{SafetyGate, SafetyLimits};
use cellflow_robot::ur_rtde_sink::control_loop::{ControlLoop, SinkConfig};
use cellflow_robot::ur_sim::{SimClock, SimConfig, UrSim};
use cellflow_schemas::{CheckedStart, CheckedTrajectory, RobotStateMsg, StartSource, Trajectory, Waypoint};
use nalgebra::{Point3, Vector3};

pub const WAIT: Duration = Duration::from_secs(15);

/// A real-time simulator and a connected sink with thresholds for a loaded machine: a few missed
/// 2 ms cycles are not a stall here, only a long silence is.
pub fn rig() -> (UrSim, ControlLoop) {
    rig_with(SimConfig::loopback_ephemeral(SimClock::RealTime), |_| {})
}

pub fn rig_with(sim_config: SimConfig, configure: impl FnOnce(&mut SinkConfig)) -> (UrSim, ControlLoop) {
    let sim = UrSim::start(sim_config).unwrap();
    let mut config = SinkConfig::new(sim.rtde_addr(), sim.script_addr());
    config.state_timeout = Duration::from_millis(250);
    config.stall_reconnect = Duration::from_secs(3);
    configure(&mut config);
    let control = ControlLoop::start(config).unwrap();
    assert!(control.wait_until(WAIT, |s| s.connected), "the sink never came up: {:?}", control.state());
    (sim, control)
}

/// A straight TCP line of `length` m along `direction` from the arm's pose in `state`, in 5 mm
/// steps at `speed`, checked by the gate from the measured joints.
pub fn checked_line(state: &RobotStateMsg, direction: Vector3<f64>, length: f64, speed: f64) -> CheckedTrajectory {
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
    check(&Trajectory { waypoints }, state)
}

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// `trajectory` (base frame) checked from the measured state.
pub fn check(trajectory: &Trajectory, state: &RobotStateMsg) -> CheckedTrajectory {
    let gate = SafetyGate::new(UR5, SafetyLimits::default());
    let path = gate.check(trajectory, &state.joints).unwrap_or_else(|r| panic!("the gate refused: {r}"));
    let start = CheckedStart {
        joints: state.joints,
        tolerance: 0.01,
        source: StartSource::Measured,
        controller_time: Some(state.controller_time),
    };
    let id = format!("test#{}", NEXT_ID.fetch_add(1, Ordering::Relaxed));
    gate.message(id, "base", start, path, trajectory.len()).to_checked().unwrap()
}

pub fn distance(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    Vector3::new(a[0] - b[0], a[1] - b[1], a[2] - b[2]).norm()
}

/// The TCP at `target` within a micrometre.
pub fn at(pose: &[f64; 6], target: &Point3<f64>) -> bool {
    (Point3::new(pose[0], pose[1], pose[2]) - target).norm() < 1e-6
}

/// Where a checked line ends, as a TCP position.
pub fn end_position(path: &CheckedTrajectory) -> Point3<f64> {
    Point3::from(UR5.forward(&path.path.last().unwrap().joints).translation.vector)
}

/// The arm stands still: no joint moved over 100 ms and every speed is zero.
pub fn still(sim: &UrSim) -> bool {
    let before = sim.with_controller(|c| c.joints());
    std::thread::sleep(Duration::from_millis(100));
    let (after, speeds) = sim.with_controller(|c| (c.joints(), c.joint_speeds()));
    before == after && speeds == [0.0; 6]
}

/// The arm has come to rest (braking takes a few cycles); its joints then.
pub fn settled(sim: &UrSim) -> [f64; 6] {
    assert!(sim.wait_until(WAIT, |c| c.joint_speeds() == [0.0; 6]), "the arm never came to rest");
    sim.with_controller(|c| c.joints())
}
