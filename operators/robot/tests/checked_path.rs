//! The arm runs what the gate checked, from where it really is: `robot/safety` → `robot/ur-rtde`
//! → `robot/ur-sim`, operators driven by the test harness, the simulator in real time.
//!
//! - The planner's frame is not the robot base: the gate converts once, and the arm ends at the
//!   gate's own last joint configuration.
//! - A path checked from another configuration than the arm's is refused before the first
//!   setpoint, with both joint vectors named, and the arm does not move.

use std::time::{Duration, Instant};

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{
    CheckedTrajectoryMsg, MessageBuf, RobotStateMsg, Structured, StructuredView, TrajectoryMsg, type_names,
};
use cellflow_api::{InitContext, Input, Operator, Params, SourceState};
use cellflow_robot::kinematics::{Joints, UR5};
use cellflow_robot::ops::safety::SafetyOperator;
use cellflow_robot::ops::ur_rtde::UrRtdeSink;
use cellflow_robot::ur_sim::{HOME_JOINTS, SimClock, SimConfig, UrSim};
use cellflow_schemas::{MotionState, Trajectory, Waypoint};
use nalgebra::{Isometry3, Point3, Translation3};

const WAIT: Duration = Duration::from_secs(20);

/// A 3 cm line straight down from `from` (world frame), in 5 mm steps at 0.1 m/s.
fn down_from(from: &Isometry3<f64>) -> TrajectoryMsg {
    let waypoints = (1..=6)
        .map(|k| {
            let p = Translation3::new(0.0, 0.0, -0.005 * k as f64) * from;
            Waypoint { position: Point3::from(p.translation.vector), orientation: p.rotation, speed: 0.1 }
        })
        .collect();
    TrajectoryMsg::from_trajectory("world", &Trajectory { waypoints })
}

/// Runs the gate on `trajectory`; returns what it accepted.
fn check(params: Params, trajectory: &TrajectoryMsg) -> MessageBuf {
    let spec = SafetyOperator::spec();
    let mut gate = SafetyOperator::new(&params, &InitContext::new("safety")).unwrap();
    let mut recorder = RecordingEmitter::default();
    let message = Structured::encode(type_names::TRAJECTORY, trajectory, 1).unwrap();
    gate.on_input(Input { port: "trajectory", index: 0, message: &message }, &mut recorder.outputs(&spec))
        .unwrap_or_else(|e| panic!("the gate refused: {e}"));
    recorder.sent.pop().expect("accepted").1
}

/// The last joint configuration of the path the gate accepted.
fn checked_end_joints(accepted: &MessageBuf) -> Joints {
    let msg: CheckedTrajectoryMsg =
        StructuredView::parse(accepted).unwrap().decode(type_names::CHECKED_TRAJECTORY).unwrap();
    msg.to_checked().unwrap().path.last().unwrap().joints
}

fn gate_params() -> Params {
    SafetyOperator::spec().default_params().with("start_joints", HOME_JOINTS.to_vec())
}

struct Arm {
    sink: UrRtdeSink,
    recorder: RecordingEmitter,
}

impl Arm {
    fn new(sim: &UrSim) -> Arm {
        let params = UrRtdeSink::spec()
            .default_params()
            .with("rtde_port", i64::from(sim.rtde_addr().port()))
            .with("script_port", i64::from(sim.script_addr().port()))
            .with("finish_after", 1i64);
        Arm { sink: UrRtdeSink::new(&params, &InitContext::new("arm")).unwrap(), recorder: RecordingEmitter::default() }
    }

    fn give(&mut self, message: &MessageBuf) {
        let spec = UrRtdeSink::spec();
        self.sink.on_input(Input { port: "trajectory", index: 0, message }, &mut self.recorder.outputs(&spec)).unwrap();
    }

    /// Polls (paced) until the node finishes or `until` holds on a published state.
    fn run_until(&mut self, mut until: impl FnMut(&RobotStateMsg) -> bool) -> RobotStateMsg {
        let spec = UrRtdeSink::spec();
        let deadline = Instant::now() + WAIT;
        loop {
            let state = self.sink.poll_source(&mut self.recorder.outputs(&spec)).unwrap();
            let last: RobotStateMsg = StructuredView::parse(&self.recorder.sent.last().unwrap().1)
                .unwrap()
                .decode(type_names::ROBOT_STATE)
                .unwrap();
            if state == SourceState::Done || until(&last) {
                return last;
            }
            assert!(Instant::now() < deadline, "the sink neither finished nor got there: {last:?}");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

fn max_diff(a: &Joints, b: &Joints) -> f64 {
    (0..6).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

#[test]
fn with_the_world_frame_off_the_base_the_arm_ends_at_the_checked_joints() {
    let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::RealTime)).unwrap();
    // The world origin is 10 cm below the robot base: p_base = p_world + (0, 0, 0.1).
    let base_from_world = [0.0, 0.0, 0.1, 0.0, 0.0, 0.0];
    let home_in_world = Translation3::new(0.0, 0.0, -0.1) * UR5.forward(&HOME_JOINTS);
    let accepted = check(gate_params().with("base_from_world", base_from_world.to_vec()), &down_from(&home_in_world));
    let end = checked_end_joints(&accepted);
    let mut arm = Arm::new(&sim);
    arm.give(&accepted);
    let last = arm.run_until(|_| false);
    assert_eq!(last.trajectories_completed, 1, "{last:?}");
    let reached = sim.with_controller(|c| c.joints());
    assert!(max_diff(&reached, &end) < 1e-6, "the arm is at {reached:?}, the gate checked {end:?}");
}

#[test]
fn a_path_checked_from_another_configuration_is_refused_and_the_arm_stays() {
    let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::RealTime)).unwrap();
    // The gate believes the arm is at its default start joints; the simulated arm is at home.
    let believed: Joints = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0];
    let params = SafetyOperator::spec().default_params().with("start_joints", believed.to_vec());
    let accepted = check(params, &down_from(&UR5.forward(&believed)));
    let mut arm = Arm::new(&sim);
    arm.give(&accepted);
    let last = arm.run_until(|s| matches!(s.motion, MotionState::Stopped { .. }) || s.trajectories_completed > 0);
    let MotionState::Stopped { reason } = &last.motion else { panic!("the sink streamed it: {last:?}") };
    assert!(reason.contains("start"), "{reason}");
    assert!(reason.contains("-1.9") && reason.contains("-1.5708"), "both joint vectors are named: {reason}");
    std::thread::sleep(Duration::from_millis(300));
    let q = sim.with_controller(|c| c.joints());
    assert!(max_diff(&q, &HOME_JOINTS) < 1e-12, "the arm moved to {q:?}");
}
