//! `robot/safety`: the gate ([`crate::safety`]) as an operator. A trajectory that passes is
//! forwarded on `accepted` as a `cellflow/CheckedTrajectory`: the timed joint path the arm plays
//! back, the start it was checked from, the arm, TCP, frames and limits. A refused one is an
//! error naming the waypoint and the reason (the engine reports it with the node id), and
//! nothing is forwarded. This is the only operator that produces `cellflow/CheckedTrajectory`.
//!
//! Start configuration. With the `state` input wired (the arm driver's `cellflow/RobotState`,
//! through a feedback edge), every trajectory is checked from the arm's measured joints: the
//! gate does not check while it has no state newer than `max_state_age_ms`, or while that
//! state shows the arm moving or stopped by its safety system; it waits up to `state_wait_ms`
//! for one and says so, then refuses. Without it, the `start_joints` parameter is the start,
//! and the message says so (the driver still compares it with the arm before moving).
//!
//! Frames. The trajectory's waypoints are in the planner's frame; `base_from_world` places the
//! robot base in it. The gate converts once, and what it forwards is joint space, in no frame.
//! The scene for the collision check is in the planner's (world) frame.

use std::f64::consts::TAU;
use std::sync::Arc;
use std::time::{Duration, Instant};

use cellflow_api::schemas::{
    CheckedStart, RobotStateMsg, StartSource, Structured, StructuredView, TrajectoryMsg, type_names,
};
use cellflow_api::{
    InitContext, Input, ListLen, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError,
    ParamSpec, ParamType, Params, PortSpec, PortType, PoseConvention, QueuePolicy,
};
use nalgebra::{Isometry3, Point3};

use crate::kinematics::rotation_vector::isometry_from_ur_pose;
use crate::kinematics::{ArmModel, Joints};
use crate::safety::collision::{CapsuleSpec, CollisionModel, Scene};
use crate::safety::{SafetyGate, SafetyLimits, WorkspaceBox};

/// A measured joint speed above this (rad/s) means the arm is moving: no check starts from it.
const MOVING: f64 = 1e-3;

/// The latest usable arm state.
struct Measured {
    joints: Joints,
    controller_time: f64,
    moving: bool,
    safety_stop: bool,
    received: Instant,
}

/// A trajectory waiting for a fresh arm state.
struct Pending {
    msg: TrajectoryMsg,
    timestamp_ns: u64,
    since: Instant,
}

pub struct SafetyOperator {
    gate: SafetyGate,
    node: String,
    start: Joints,
    tolerance: f64,
    state_wired: bool,
    max_state_age: Duration,
    state_wait: Duration,
    measured: Option<Measured>,
    pending: Option<Pending>,
    checked: u64,
}

impl Operator for SafetyOperator {
    fn spec() -> OperatorSpec {
        let millis = |max| ParamType::Int { min: Some(0), max: Some(max) };
        OperatorSpec::new(
            "robot/safety",
            OperatorKind::Transform,
            "Checks trajectories from the arm's measured state (reach, workspace, joint, speed and acceleration limits, collisions) and times the joint path the arm runs",
        )
        .input(PortSpec::new("trajectory", PortType::Named(type_names::TRAJECTORY), "TCP waypoints, planner frame"))
        .input(
            PortSpec::new("state", PortType::Named(type_names::ROBOT_STATE), "the arm now: its joints start the check")
                .optional()
                .queue(1, QueuePolicy::DropOldest),
        )
        .output(PortSpec::new(
            "accepted",
            PortType::Named(type_names::CHECKED_TRAJECTORY),
            "the checked, timed joint path, for an arm driver",
        ))
        .param(ParamSpec::with_default("model", ParamType::Choice(&["ur5", "ur5e", "ur10e"]), "ur5", "arm model"))
        .param(ParamSpec::with_default(
            "start_joints",
            ParamType::FloatList { len: ListLen::exactly(6), min: Some(-TAU), max: Some(TAU) },
            [0.0, -1.9, 1.9, -1.57, -1.57, 0.0],
            "joint angles (rad, base to wrist 3) the arm starts from when no `state` input is wired",
        ))
        .param(ParamSpec::with_default(
            "start_tolerance",
            ParamType::Float { min: Some(1e-6), max: Some(0.5) },
            0.01,
            "the driver refuses the path when a measured joint differs from its start by more (rad)",
        ))
        .param(ParamSpec::with_default(
            "max_state_age_ms",
            ParamType::Int { min: Some(1), max: Some(60_000) },
            200i64,
            "check only from an arm state at most this old",
        ))
        .param(ParamSpec::with_default(
            "state_wait_ms",
            millis(600_000),
            5000i64,
            "how long a trajectory waits for a fresh arm state (at rest, no safety stop) before it is refused",
        ))
        .param(ParamSpec::with_default(
            "workspace",
            ParamType::FloatList { len: ListLen::exactly(6), min: None, max: None },
            [-1.0, -1.0, 0.0, 1.0, 1.0, 1.2],
            "TCP workspace box in the base frame: [xmin, ymin, zmin, xmax, ymax, zmax] (m)",
        ))
        .param(ParamSpec::with_default(
            "max_tcp_speed",
            ParamType::Float { min: Some(0.0), max: Some(3.0) },
            1.0,
            "m/s",
        ))
        .param(ParamSpec::with_default(
            "max_tcp_acceleration",
            ParamType::Float { min: Some(1e-3), max: Some(20.0) },
            2.5,
            "m/s²; also the ramps of the timed path",
        ))
        .param(ParamSpec::with_default(
            "max_joint_step",
            ParamType::Float { min: Some(0.0), max: Some(3.2) },
            0.5,
            "largest joint change between waypoints (rad)",
        ))
        .param(ParamSpec::with_default(
            "max_joint_acceleration",
            ParamType::Float { min: Some(1e-3), max: Some(100.0) },
            10.0,
            "largest change of a joint's speed along the timed path (rad/s²)",
        ))
        .param(ParamSpec::with_default(
            "sample_period_ms",
            ParamType::Float { min: Some(1.0), max: Some(100.0) },
            8.0,
            "time between samples of the timed joint path (ms)",
        ))
        .param(ParamSpec::with_default(
            "tcp_offset",
            ParamType::Pose(PoseConvention::XyzRotationVector),
            [0.0; 6],
            "the controller's TCP in the flange frame, as a URScript pose [x, y, z, rx, ry, rz]",
        ))
        .param(ParamSpec::with_default(
            "scene",
            ParamType::Path,
            "",
            "obstacle YAML (boxes, upright cylinders; the camera/sim scene form), world frame; empty: no collision check",
        ))
        .param(ParamSpec::with_default(
            "tool_capsules",
            ParamType::FloatRows { columns: 7, rows: ListLen::any(), min: None, max: None },
            Vec::<Vec<f64>>::new(),
            "the held tool as capsules in the TCP frame, one row [ax, ay, az, bx, by, bz, radius] (m) each",
        ))
        .param(ParamSpec::with_default(
            "collision_margin",
            ParamType::Float { min: Some(0.0), max: Some(0.5) },
            0.01,
            "closer than this to an obstacle is a collision (m)",
        ))
        .param(ParamSpec::with_default(
            "base_from_world",
            ParamType::Pose(PoseConvention::XyzRotationVector),
            [0.0; 6],
            "the world frame in the robot base frame, as a URScript pose [x, y, z, rx, ry, rz]",
        ))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<SafetyOperator, OperatorError> {
        let model_name = params.str("model")?;
        let model = ArmModel::by_name(model_name)
            .ok_or_else(|| invalid("model", format!("`{model_name}` is not ur5, ur5e or ur10e")))?;
        let start: Joints = params.f64_array("start_joints")?;
        if let Some((joint, value)) = model.limit_violation(&start) {
            return Err(invalid("start_joints", format!("joint {joint} at {value} rad is outside its limits")));
        }
        let workspace = WorkspaceBox::from_bounds(params.f64_array("workspace")?)
            .map_err(|e| invalid("workspace", e.to_string()))?;
        let pose = |name: &str| -> Result<Isometry3<f64>, OperatorError> {
            isometry_from_ur_pose(&params.f64_array(name)?).map_err(|e| invalid(name, e.to_string()))
        };
        let limits = SafetyLimits {
            max_tcp_speed: params.f64("max_tcp_speed")?,
            max_tcp_acceleration: params.f64("max_tcp_acceleration")?,
            workspace,
            max_joint_step: params.f64("max_joint_step")?,
            max_joint_acceleration: params.f64("max_joint_acceleration")?,
        };
        let base_from_world = pose("base_from_world")?;
        let flange_from_tcp = pose("tcp_offset")?;
        let tool = capsules(&params.f64_rows("tool_capsules")?)?;
        let collision = match params.opt_path("scene") {
            None => None,
            Some(path) => {
                let scene = Scene::from_file(&path).map_err(|e| invalid("scene", e.to_string()))?;
                let margin = params.f64("collision_margin")?;
                let world_from_base = base_from_world.inverse();
                let collision = CollisionModel::new(model, &scene, tool, world_from_base, flange_from_tcp, margin)
                    .map_err(|e| invalid("scene", e.to_string()))?;
                Some(Arc::new(collision))
            }
        };
        let sample_period = params.f64("sample_period_ms")? / 1000.0;
        let gate = SafetyGate { model, limits, base_from_world, flange_from_tcp, collision, sample_period };
        let millis = |name: &str| -> Result<Duration, OperatorError> {
            Ok(Duration::from_millis(u64::try_from(params.i64(name)?).unwrap_or(0)))
        };
        Ok(SafetyOperator {
            gate,
            node: ctx.node_id.clone(),
            start,
            tolerance: params.f64("start_tolerance")?,
            state_wired: ctx.input_names.iter().any(|n| n == "state"),
            max_state_age: millis("max_state_age_ms")?,
            state_wait: millis("state_wait_ms")?,
            measured: None,
            pending: None,
            checked: 0,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = StructuredView::parse(input.message)?;
        if input.port == "state" {
            let state: RobotStateMsg = view.decode(type_names::ROBOT_STATE)?;
            self.take_state(&state)?;
            return self.check_pending(out);
        }
        let msg: TrajectoryMsg = view.decode(type_names::TRAJECTORY)?;
        if !self.state_wired {
            return self.check(&msg, view.timestamp_ns, None, out);
        }
        if self.pending.is_some() {
            return Err(OperatorError::BadInput(
                "trajectory refused: another one is still waiting for a fresh robot state".into(),
            ));
        }
        self.pending = Some(Pending { msg, timestamp_ns: view.timestamp_ns, since: Instant::now() });
        if let Err(why) = self.usable_state() {
            out.log(
                LogLevel::Info,
                format!("not checking yet: {why}; waiting up to {} ms for one", self.state_wait.as_millis()),
            );
        }
        self.check_pending(out)
    }

    fn on_stop(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        if self.pending.take().is_some() {
            let why = self.usable_state().err().unwrap_or_default();
            out.log(LogLevel::Warn, format!("a trajectory was never checked: {why}"));
        }
        Ok(())
    }
}

impl SafetyOperator {
    /// Keeps a state the arm driver measured (connected, finite, within the joint limits).
    fn take_state(&mut self, state: &RobotStateMsg) -> Result<(), OperatorError> {
        if !state.connected || !state.joints.iter().chain(&state.joint_speeds).all(|q| q.is_finite()) {
            return Ok(());
        }
        if let Some((joint, value)) = self.gate.model.limit_violation(&state.joints) {
            return Err(OperatorError::BadInput(format!(
                "robot state: joint {joint} at {value} rad is outside its limits"
            )));
        }
        self.measured = Some(Measured {
            joints: state.joints,
            controller_time: state.controller_time,
            moving: state.joint_speeds.iter().any(|v| v.abs() > MOVING),
            safety_stop: state.protective_stop || state.emergency_stop,
            received: Instant::now(),
        });
        Ok(())
    }

    /// The measured state a check may start from, or why there is none.
    fn usable_state(&self) -> Result<&Measured, String> {
        let age_limit = self.max_state_age.as_millis();
        let Some(m) = &self.measured else {
            return Err(format!("no robot state on `state` yet (one newer than {age_limit} ms is needed)"));
        };
        let age = m.received.elapsed();
        if age > self.max_state_age {
            return Err(format!("no robot state newer than {age_limit} ms (the last is {} ms old)", age.as_millis()));
        }
        if m.safety_stop {
            return Err("the arm is in a protective or emergency stop".into());
        }
        if m.moving {
            return Err("the arm is moving".into());
        }
        Ok(m)
    }

    /// Checks the waiting trajectory once a usable state is there; refuses it once it has waited
    /// `state_wait`.
    fn check_pending(&mut self, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let Some(since) = self.pending.as_ref().map(|p| p.since) else { return Ok(()) };
        match self.usable_state().map(|m| (m.joints, m.controller_time)) {
            Ok(start) => {
                let Some(p) = self.pending.take() else { return Ok(()) };
                self.check(&p.msg, p.timestamp_ns, Some(start), out)
            }
            Err(why) if since.elapsed() >= self.state_wait => {
                self.pending = None;
                Err(OperatorError::BadInput(format!(
                    "trajectory refused: {why}, after waiting {} ms",
                    self.state_wait.as_millis()
                )))
            }
            Err(_) => Ok(()),
        }
    }

    /// Checks `msg` from the measured `start` (joints, controller time) or, when `None`, from the
    /// `start_joints` parameter; sends what passes.
    fn check(
        &mut self,
        msg: &TrajectoryMsg,
        timestamp_ns: u64,
        measured: Option<(Joints, f64)>,
        out: &mut Outputs<'_>,
    ) -> Result<(), OperatorError> {
        let trajectory = msg.to_trajectory().map_err(|e| OperatorError::BadInput(format!("trajectory: {e}")))?;
        let start = measured.map_or(self.start, |(q, _)| q);
        let path = self.gate.check(&trajectory, &start).map_err(|r| OperatorError::BadInput(r.to_string()))?;
        self.checked += 1;
        let start = CheckedStart {
            joints: start,
            tolerance: self.tolerance,
            source: if measured.is_some() { StartSource::Measured } else { StartSource::Parameter },
            controller_time: measured.map(|(_, t)| t),
        };
        let id = format!("{}#{}", self.node, self.checked);
        let accepted = self.gate.message(id, &msg.frame_id, start, path, trajectory.len());
        out.send("accepted", Structured::encode(type_names::CHECKED_TRAJECTORY, &accepted, timestamp_ns)?)?;
        Ok(())
    }
}

/// One capsule per row `[ax, ay, az, bx, by, bz, radius]`, radius > 0.
fn capsules(rows: &[Vec<f64>]) -> Result<Vec<CapsuleSpec>, OperatorError> {
    rows.iter()
        .enumerate()
        .map(|(i, row)| match row.as_slice() {
            &[ax, ay, az, bx, by, bz, radius] if radius > 0.0 && row.iter().all(|v| v.is_finite()) => {
                Ok(CapsuleSpec { a: Point3::new(ax, ay, az), b: Point3::new(bx, by, bz), radius })
            }
            _ => Err(invalid(
                "tool_capsules",
                format!("capsule {i} {row:?} is not seven finite numbers [ax, ay, az, bx, by, bz, radius > 0]"),
            )),
        })
        .collect()
}

fn invalid(name: &str, reason: String) -> OperatorError {
    OperatorError::Param(ParamError::Invalid { name: name.to_string(), reason })
}

#[cfg(test)]
mod tests {
    use cellflow_api::MessageBuf;
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{CheckedTrajectory, CheckedTrajectoryMsg, RobotStateMsg};
    use nalgebra::{Translation3, Vector3};

    use super::*;
    use crate::kinematics::UR5;
    use crate::test_paths::polyline;

    fn defaults() -> Params {
        SafetyOperator::spec().default_params()
    }

    const HOME: Joints = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0];

    /// A hammering motion as `manipulation/trajectory` plans it for the UR5 at home, holding a
    /// hammer whose face is 15 cm below the TCP and already down, over a nail head 15 cm below
    /// and 10 cm beside the face: a free move to the stand-off 10 cm above the head, the last
    /// 5 cm of approach, the stroke (5 cm gap and 1 cm into the head), and 5 cm back up. The
    /// TCP goes 16 cm down in all.
    fn hammering() -> TrajectoryMsg {
        let home = UR5.forward(&HOME);
        let at = |dx: f64, dz: f64| Translation3::new(dx, 0.0, dz) * home;
        let path = polyline(&home, &[at(0.1, -0.05), at(0.1, -0.1), at(0.1, -0.16), at(0.1, -0.11)], 0.1);
        TrajectoryMsg::from_trajectory("world", &path)
    }

    fn feed(
        op: &mut SafetyOperator,
        rec: &mut RecordingEmitter,
        port: &str,
        message: &MessageBuf,
    ) -> Result<(), OperatorError> {
        let spec = SafetyOperator::spec();
        op.on_input(Input { port, index: usize::from(port == "state"), message }, &mut rec.outputs(&spec))
    }

    fn trajectory_message(msg: &TrajectoryMsg) -> MessageBuf {
        Structured::encode(type_names::TRAJECTORY, msg, 7).unwrap()
    }

    fn run(params: &Params, msg: &TrajectoryMsg) -> (Result<(), OperatorError>, RecordingEmitter) {
        let mut op = SafetyOperator::new(params, &InitContext::new("safety")).unwrap();
        let mut recorder = RecordingEmitter::default();
        let result = feed(&mut op, &mut recorder, "trajectory", &trajectory_message(msg));
        (result, recorder)
    }

    fn accepted(message: &MessageBuf) -> (CheckedTrajectoryMsg, CheckedTrajectory) {
        let msg: CheckedTrajectoryMsg =
            StructuredView::parse(message).unwrap().decode(type_names::CHECKED_TRAJECTORY).unwrap();
        let checked = msg.to_checked().unwrap();
        (msg, checked)
    }

    #[test]
    fn a_planned_hammering_motion_passes_as_a_timed_joint_path() {
        let msg = hammering();
        let (result, recorder) = run(&defaults(), &msg);
        result.unwrap();
        let (wire, checked) = accepted(&recorder.sent[0].1);
        assert_eq!((wire.id.as_str(), wire.arm_model.as_str(), wire.frame_id.as_str()), ("safety#1", "ur5", "base"));
        assert_eq!(wire.source_frame_id, "world");
        assert_eq!(wire.waypoint_count, msg.waypoints.len());
        assert_eq!(checked.start.source, StartSource::Parameter);
        assert_eq!(checked.path[0].joints, HOME);
        // Every waypoint is reached by a sample: the path runs through the checked
        // configurations, and it ends at the last waypoint, at rest.
        for (i, w) in msg.waypoints.iter().enumerate() {
            let nearest = checked
                .path
                .iter()
                .map(|s| (UR5.forward(&s.joints).translation.vector - Vector3::from(w.position)).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(nearest < 2e-3, "waypoint {i} is {nearest} m from every sample");
        }
        let end = UR5.forward(&checked.path.last().unwrap().joints).translation.vector;
        assert!((end - Vector3::from(msg.waypoints.last().unwrap().position)).norm() < 1e-9);
        let n = checked.path.len();
        assert!((checked.path[n - 1].time - checked.path[n - 2].time - 0.008).abs() < 1e-12);
        // 27.2 cm of path at 0.1 m/s take 2.72 s; the ramps at the stops add to that.
        assert!(checked.duration() > 2.72 && checked.duration() < 4.0, "{}", checked.duration());
    }

    #[test]
    fn a_refusal_forwards_nothing_and_names_the_waypoint() {
        // The TCP stays 15 cm above the tool face, which strikes 1 cm into the nail head 15 cm
        // below its starting height: the TCP goes 16 cm down, so a floor 10 cm down is crossed.
        let tcp_z = UR5.forward(&HOME).translation.z;
        let floor = tcp_z - 0.1;
        let params = defaults().with("workspace", [-1.0, -1.0, floor, 1.0, 1.0, 1.2]);
        let (result, recorder) = run(&params, &hammering());
        let err = result.unwrap_err().to_string();
        assert!(err.starts_with("trajectory refused at waypoint "), "{err}");
        assert!(err.contains("outside the workspace box"), "{err}");
        assert!(recorder.sent.is_empty());
    }

    /// The largest change of a joint's speed between samples (rad/s²).
    fn peak_joint_acceleration(path: &CheckedTrajectory) -> f64 {
        let speeds: Vec<Joints> = path
            .path
            .windows(2)
            .map(|w| std::array::from_fn(|j| (w[1].joints[j] - w[0].joints[j]) / (w[1].time - w[0].time)))
            .collect();
        let dt = path.path[1].time - path.path[0].time;
        let mut peak = speeds[0].iter().fold(0.0_f64, |m, v| m.max(v.abs())) / dt;
        for w in speeds.windows(2) {
            peak = (0..6).map(|j| (w[1][j] - w[0][j]).abs() / dt).fold(peak, f64::max);
        }
        peak
    }

    #[test]
    fn a_lower_joint_acceleration_limit_slows_the_ramps_and_holds() {
        let (fast, recorder) = run(&defaults(), &hammering());
        fast.unwrap();
        let (_, fast) = accepted(&recorder.sent[0].1);
        let (slow, recorder) = run(&defaults().with("max_joint_acceleration", 1.0), &hammering());
        slow.unwrap();
        let (_, slow) = accepted(&recorder.sent[0].1);
        assert!(peak_joint_acceleration(&fast) <= 10.0, "{}", peak_joint_acceleration(&fast));
        assert!(peak_joint_acceleration(&slow) <= 1.0, "{}", peak_joint_acceleration(&slow));
        assert!(slow.duration() > fast.duration() + 0.5, "{} vs {}", slow.duration(), fast.duration());
        assert_eq!(slow.path.last().unwrap().joints, fast.path.last().unwrap().joints, "the same path");
    }

    /// A scene file with one 4 cm cube centred `beside` m off (+y) a point 25 cm below the home
    /// TCP and 10 cm towards the nail: in the path of the held hammer when `beside` is 0.
    fn scene_with_cube(dir: &std::path::Path, beside: f64) -> std::path::PathBuf {
        let c = UR5.forward(&HOME).translation.vector;
        let (x, y, z) = (c.x + 0.1, c.y + beside, c.z - 0.25);
        let yaml = format!(
            "objects:\n  - name: cube\n    parts:\n      - box: {{ min: [{}, {}, {}], max: [{}, {}, {}] }}\n",
            x - 0.02,
            y - 0.02,
            z - 0.02,
            x + 0.02,
            y + 0.02,
            z + 0.02
        );
        let path = dir.join(format!("scene_{beside}.yaml"));
        std::fs::write(&path, yaml).unwrap();
        path
    }

    #[test]
    fn the_held_tool_against_the_scene() {
        let dir = tempfile::tempdir().unwrap();
        // The hammer as a 14 cm capsule down the TCP z axis (the flange points down at home).
        let with_scene = |beside: f64| {
            defaults()
                .with("scene", scene_with_cube(dir.path(), beside).to_str().unwrap())
                .with("tool_capsules", vec![vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.14, 0.01]])
        };
        let (result, recorder) = run(&with_scene(0.0), &hammering());
        let err = result.unwrap_err().to_string();
        assert!(err.starts_with("trajectory refused at waypoint "), "{err}");
        assert!(err.contains("link `tool[0]` collides with obstacle `cube`"), "{err}");
        assert!(recorder.sent.is_empty());
        let (result, recorder) = run(&with_scene(0.2), &hammering());
        result.unwrap();
        assert_eq!(recorder.sent.len(), 1);
        assert_eq!(accepted(&recorder.sent[0].1).1.limits.collision_margin, Some(0.01));
        // Without the tool the arm itself stays above the cube (the flange goes 16 cm down).
        let bare = defaults().with("scene", scene_with_cube(dir.path(), 0.0).to_str().unwrap());
        run(&bare, &hammering()).0.unwrap();
    }

    fn state(joints: Joints, controller_time: f64) -> MessageBuf {
        let msg = RobotStateMsg { joints, controller_time, connected: true, ..RobotStateMsg::default() };
        Structured::encode(type_names::ROBOT_STATE, &msg, 1).unwrap()
    }

    fn with_state_input(params: &Params) -> SafetyOperator {
        let ctx = InitContext { node_id: "safety".into(), input_names: vec!["trajectory".into(), "state".into()] };
        SafetyOperator::new(params, &ctx).unwrap()
    }

    #[test]
    fn with_a_state_input_the_check_starts_from_the_measured_joints() {
        let mut op = with_state_input(&defaults());
        let mut rec = RecordingEmitter::default();
        let trajectory = trajectory_message(&hammering());
        // No state yet: the gate waits and says so.
        feed(&mut op, &mut rec, "trajectory", &trajectory).unwrap();
        assert!(rec.sent.is_empty());
        assert!(
            rec.log_lines().iter().any(|l| l.starts_with("not checking yet: no robot state")),
            "{:?}",
            rec.log_lines()
        );
        // A state that is not connected is no measurement.
        let offline = RobotStateMsg { joints: HOME, ..RobotStateMsg::default() };
        feed(&mut op, &mut rec, "state", &Structured::encode(type_names::ROBOT_STATE, &offline, 1).unwrap()).unwrap();
        assert!(rec.sent.is_empty());
        // The arm reports itself at home: the waiting trajectory is checked from there.
        feed(&mut op, &mut rec, "state", &state(HOME, 12.5)).unwrap();
        assert_eq!(rec.sent.len(), 1);
        let (_, checked) = accepted(&rec.sent[0].1);
        assert_eq!(checked.start.source, StartSource::Measured);
        assert_eq!(checked.start.controller_time, Some(12.5));
        assert_eq!(checked.start.joints, HOME);
        // Half a turn away at the base, the first waypoint is a jump: refused.
        let mut turned = HOME;
        turned[0] += 3.0;
        feed(&mut op, &mut rec, "state", &state(turned, 13.0)).unwrap();
        let err = feed(&mut op, &mut rec, "trajectory", &trajectory).unwrap_err().to_string();
        assert!(err.starts_with("trajectory refused at waypoint 0: joint") && err.contains("would jump"), "{err}");
        let mut wild = HOME;
        wild[1] = 9.0;
        assert!(
            feed(&mut op, &mut rec, "state", &state(wild, 14.0))
                .unwrap_err()
                .to_string()
                .contains("outside its limits")
        );
        assert_eq!(rec.sent.len(), 1);
    }

    #[test]
    fn without_a_fresh_state_at_rest_the_gate_refuses_and_says_why() {
        let params = defaults().with("state_wait_ms", 0i64).with("max_state_age_ms", 1i64);
        let mut op = with_state_input(&params);
        let mut rec = RecordingEmitter::default();
        let trajectory = trajectory_message(&hammering());
        let err = feed(&mut op, &mut rec, "trajectory", &trajectory).unwrap_err().to_string();
        assert!(err.contains("no robot state on `state` yet (one newer than 1 ms is needed)"), "{err}");
        feed(&mut op, &mut rec, "state", &state(HOME, 1.0)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
        let err = feed(&mut op, &mut rec, "trajectory", &trajectory).unwrap_err().to_string();
        assert!(err.contains("no robot state newer than 1 ms (the last is"), "{err}");
        // A moving arm is no start either.
        let mut op = with_state_input(&defaults().with("state_wait_ms", 0i64));
        let moving =
            RobotStateMsg { joints: HOME, joint_speeds: [0.1; 6], connected: true, ..RobotStateMsg::default() };
        feed(&mut op, &mut rec, "state", &Structured::encode(type_names::ROBOT_STATE, &moving, 1).unwrap()).unwrap();
        let err = feed(&mut op, &mut rec, "trajectory", &trajectory).unwrap_err().to_string();
        assert!(err.contains("the arm is moving"), "{err}");
        assert!(rec.sent.is_empty());
    }

    #[test]
    fn bad_parameters_are_reported() {
        let new = |params: Params| SafetyOperator::new(&params, &InitContext::new("s")).err().map(|e| e.to_string());
        let err = new(defaults().with("start_joints", [0.0, 1.0, 2.0])).unwrap();
        assert!(err.contains("3 numbers, expected 6"), "{err}");
        let err = new(defaults().with("start_joints", [0.0, -1.9, 1.9, -1.57, -1.57, 7.0])).unwrap();
        assert!(err.contains("joint 5 at 7 rad is outside its limits"), "{err}");
        let err = new(defaults().with("workspace", [1.0, 1.0, 1.0, 0.0, 0.0, 0.0])).unwrap();
        assert!(err.contains("the x minimum 1 m is not below the x maximum 0 m"), "{err}");
        let err = new(defaults().with("tcp_offset", [0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0])).unwrap();
        assert!(err.contains("tcp_offset"), "{err}");
        let err = new(defaults().with("tool_capsules", vec![vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]])).unwrap();
        assert!(err.contains("capsule 0"), "{err}");
        let err = new(defaults().with("tool_capsules", vec![vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0]])).unwrap();
        assert!(err.contains("capsule 0"), "{err}");
        let err = new(defaults().with("scene", "/nonexistent/scene.yaml")).unwrap();
        assert!(err.contains("/nonexistent/scene.yaml"), "{err}");
        // The old comma strings are not lists: the getter says so instead of guessing.
        let err = new(defaults().with("start_joints", "0, -1.9, 1.9, -1.57, -1.57, 0")).unwrap();
        assert!(err.contains("a list"), "{err}");
    }
}
