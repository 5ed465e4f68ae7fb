//! `robot/safety`: the gate ([`crate::safety`]) as an operator. A trajectory that passes is
//! forwarded on `accepted` with its joint path attached; a refused one is an error naming the
//! waypoint and the reason (the engine reports it with the node id), and nothing is forwarded.
//!
//! Start configuration. The first waypoint is checked against the joints the arm starts from:
//! the latest `cellflow/RobotState` on the optional `state` input when a connected driver or
//! simulator has published one, else the `start_joints` parameter.
//!
//! Collision. With a `scene` file the gate also checks the arm links and the held tool
//! (`tool_capsules`, in the TCP frame) against the scene's obstacles
//! ([`crate::safety::collision`]). The scene is in the trajectory's (world) frame;
//! `base_from_world` places the robot in it.

use std::f64::consts::TAU;
use std::sync::Arc;

use cellflow_api::schemas::{RobotStateMsg, Structured, StructuredView, TrajectoryMsg, type_names};
use cellflow_api::{
    InitContext, Input, ListLen, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType, PoseConvention, QueuePolicy,
};
use nalgebra::{Isometry3, Point3};

use crate::kinematics::rotation_vector::isometry_from_ur_pose;
use crate::kinematics::{ArmModel, Joints};
use crate::safety::collision::{CapsuleSpec, CollisionModel, Scene};
use crate::safety::{SafetyGate, SafetyLimits, WorkspaceBox};

pub struct SafetyOperator {
    gate: SafetyGate,
    start: Joints,
}

impl Operator for SafetyOperator {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "robot/safety",
            OperatorKind::Transform,
            "Refuses trajectories that are unreachable, leave the workspace, or break joint, speed or acceleration limits",
        )
        .input(PortSpec::new("trajectory", PortType::Named(type_names::TRAJECTORY), "TCP waypoints"))
        .input(
            PortSpec::new("state", PortType::Named(type_names::ROBOT_STATE), "the arm now: its joints start the check")
                .optional()
                .queue(1, QueuePolicy::DropOldest),
        )
        .output(PortSpec::new(
            "accepted",
            PortType::Named(type_names::TRAJECTORY),
            "the same waypoints with their joint path",
        ))
        .param(ParamSpec::with_default("model", ParamType::Choice(&["ur5", "ur5e", "ur10e"]), "ur5", "arm model"))
        .param(ParamSpec::with_default(
            "start_joints",
            ParamType::FloatList { len: ListLen::exactly(6), min: Some(-TAU), max: Some(TAU) },
            [0.0, -1.9, 1.9, -1.57, -1.57, 0.0],
            "joint angles (rad, base to wrist 3) the arm starts from, until a robot state input exists",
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
            ParamType::Float { min: Some(0.0), max: Some(20.0) },
            2.5,
            "m/s²",
        ))
        .param(ParamSpec::with_default(
            "max_joint_step",
            ParamType::Float { min: Some(0.0), max: Some(3.2) },
            0.5,
            "largest joint change between waypoints (rad)",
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

    fn new(params: &Params, _ctx: &InitContext) -> Result<SafetyOperator, OperatorError> {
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
        let gate = SafetyGate { model, limits, base_from_world, flange_from_tcp, collision };
        Ok(SafetyOperator { gate, start })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = StructuredView::parse(input.message)?;
        if input.port == "state" {
            let state: RobotStateMsg = view.decode(type_names::ROBOT_STATE)?;
            if state.connected && state.joints.iter().all(|q| q.is_finite()) {
                if let Some((joint, value)) = self.gate.model.limit_violation(&state.joints) {
                    return Err(OperatorError::BadInput(format!(
                        "robot state: joint {joint} at {value} rad is outside its limits"
                    )));
                }
                self.start = state.joints;
            }
            return Ok(());
        }
        let mut msg: TrajectoryMsg = view.decode(type_names::TRAJECTORY)?;
        let trajectory = msg.to_trajectory().map_err(|e| OperatorError::BadInput(format!("trajectory: {e}")))?;
        let checked = self.gate.check(&trajectory, &self.start).map_err(|r| OperatorError::BadInput(r.to_string()))?;
        msg.joints = Some(checked.joints);
        out.send("accepted", Structured::encode(type_names::TRAJECTORY, &msg, view.timestamp_ns)?)?;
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
    use cellflow_api::schemas::RobotStateMsg;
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

    fn run(params: &Params, msg: &TrajectoryMsg) -> (Result<(), OperatorError>, RecordingEmitter) {
        let mut op = SafetyOperator::new(params, &InitContext::new("safety")).unwrap();
        let spec = SafetyOperator::spec();
        let mut recorder = RecordingEmitter::default();
        let message = Structured::encode(type_names::TRAJECTORY, msg, 7).unwrap();
        let result =
            op.on_input(Input { port: "trajectory", index: 0, message: &message }, &mut recorder.outputs(&spec));
        (result, recorder)
    }

    #[test]
    fn a_planned_hammering_motion_passes_with_its_joint_path() {
        let msg = hammering();
        let (result, recorder) = run(&defaults(), &msg);
        result.unwrap();
        let accepted: TrajectoryMsg =
            StructuredView::parse(&recorder.sent[0].1).unwrap().decode(type_names::TRAJECTORY).unwrap();
        let joints = accepted.joints.unwrap();
        assert_eq!(joints.len(), msg.waypoints.len());
        for (q, w) in joints.iter().zip(&msg.waypoints) {
            let reached = UR5.forward(q).translation.vector;
            assert!((reached - Vector3::from(w.position)).norm() < 1e-9);
        }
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
        // Without the tool the arm itself stays above the cube (the flange goes 16 cm down).
        let bare = defaults().with("scene", scene_with_cube(dir.path(), 0.0).to_str().unwrap());
        run(&bare, &hammering()).0.unwrap();
    }

    #[test]
    fn a_robot_state_replaces_the_start_joints() {
        let mut op = SafetyOperator::new(&defaults(), &InitContext::new("safety")).unwrap();
        let spec = SafetyOperator::spec();
        let mut recorder = RecordingEmitter::default();
        let mut out = recorder.outputs(&spec);
        let msg = hammering();
        let trajectory = Structured::encode(type_names::TRAJECTORY, &msg, 7).unwrap();
        // The arm reports itself half a turn away at the base: the first waypoint is a jump.
        let mut turned = HOME;
        turned[0] += 3.0;
        let state = |joints, connected| RobotStateMsg { joints, connected, ..RobotStateMsg::default() };
        let feed = |op: &mut SafetyOperator, out: &mut Outputs<'_>, port, message: &MessageBuf| {
            op.on_input(Input { port, index: usize::from(port == "state"), message }, out)
        };
        let not_connected = Structured::encode(type_names::ROBOT_STATE, &state(turned, false), 1).unwrap();
        feed(&mut op, &mut out, "state", &not_connected).unwrap();
        feed(&mut op, &mut out, "trajectory", &trajectory).unwrap();
        let turned_state = Structured::encode(type_names::ROBOT_STATE, &state(turned, true), 2).unwrap();
        feed(&mut op, &mut out, "state", &turned_state).unwrap();
        let err = feed(&mut op, &mut out, "trajectory", &trajectory).unwrap_err().to_string();
        assert!(err.starts_with("trajectory refused at waypoint 0: joint") && err.contains("would jump"), "{err}");
        let mut wild = HOME;
        wild[1] = 9.0;
        let bad = Structured::encode(type_names::ROBOT_STATE, &state(wild, true), 3).unwrap();
        assert!(feed(&mut op, &mut out, "state", &bad).unwrap_err().to_string().contains("outside its limits"));
        assert_eq!(recorder.sent.len(), 1, "only the check from the start joints passed");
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
