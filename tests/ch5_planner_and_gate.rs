//! The planner of `manipulation` against the gate of `robot`, without a graph: the two families
//! meet only through `cellflow/Trajectory` (in `schemas`), so what one plans and the other
//! refuses is checked here, where both are in reach.
//!
//! The case pinned: the contact pose takes the smallest rotation that opposes the hammer face
//! to the nail head (`docs/decisions.md`, "contact poses pick the smallest rotation"), which is
//! blind to the arm. Observed with its face down, the hammer's motion passes the gate; observed
//! with its face sideways, the contact turn takes the UR5 wrist through θ₅ = 0, where wrist 3
//! would flip by π, and the gate refuses it.

use cellflow_manipulation::geometry::{
    AffordanceLabel, Confidence, ContactFace, ContactShape, ElementConfidence, ObjectElements,
};
use cellflow_manipulation::task::{TaskParams, plan};
use cellflow_robot::kinematics::{Joints, UR5};
use cellflow_robot::safety::{RefusalReason, SafetyGate, SafetyLimits};
use cellflow_schemas::TrajectoryMsg;
use nalgebra::{Point3, Unit, Vector3};

/// The UR5 at a comfortable home, flange pointing down.
const HOME: Joints = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0];

/// The hammering motion planned for the UR5 at home holding a hammer whose face is 15 cm below
/// the flange, observed with normal `face_normal`, over a nail head 15 cm below and 10 cm beside
/// the face; sent through its wire form as the graph would.
fn planned_hammering(face_normal: [f64; 3]) -> cellflow_schemas::Trajectory {
    let tcp = UR5.forward(&HOME);
    let c = tcp.translation.vector;
    let face_centre = Point3::new(c.x, c.y, c.z - 0.15);
    let nail = Point3::new(c.x + 0.1, c.y, c.z - 0.3);
    let unit = |x, y, z| Unit::new_normalize(Vector3::new(x, y, z));
    let tool = ObjectElements {
        function: AffordanceLabel::Hammer,
        centroid: face_centre,
        grasp_centroid: Some(Point3::new(c.x - 0.1, c.y, c.z - 0.15)),
        axis: unit(1.0, 0.0, 0.0),
        faces: vec![ContactFace {
            centroid: face_centre,
            normal: Unit::new_normalize(Vector3::from(face_normal)),
            point_count: 20,
            confidence: Confidence::given("test face"),
        }],
        contact_centre: face_centre,
        tangent: None,
        tip: None,
        half_width: None,
        shape: ContactShape::Face,
        confidence: ElementConfidence::given(),
    };
    let part = ObjectElements {
        function: AffordanceLabel::Hammer,
        centroid: nail,
        grasp_centroid: None,
        axis: unit(0.0, 0.0, 1.0),
        faces: vec![ContactFace {
            centroid: nail,
            normal: unit(0.0, 0.0, 1.0),
            point_count: 20,
            confidence: Confidence::given("test face"),
        }],
        contact_centre: nail,
        tangent: None,
        tip: None,
        half_width: None,
        shape: ContactShape::Face,
        confidence: ElementConfidence::given(),
    };
    let motion = plan(AffordanceLabel::Hammer, &tool, &part, &tcp, &TaskParams::default()).unwrap();
    let json = serde_json::to_string(&TrajectoryMsg::from_trajectory("world", &motion.tcp_trajectory)).unwrap();
    serde_json::from_str::<TrajectoryMsg>(&json).unwrap().to_trajectory().unwrap()
}

#[test]
fn a_hammer_observed_face_down_is_planned_and_passes_the_gate() {
    let trajectory = planned_hammering([0.0, 0.0, -1.0]);
    let checked = SafetyGate::new(UR5, SafetyLimits::default()).check(&trajectory, &HOME).unwrap();
    assert_eq!(checked.joints.len(), trajectory.len());
    for (q, w) in checked.joints.iter().zip(&trajectory.waypoints) {
        assert!((UR5.forward(q).translation.vector - w.position.coords).norm() < 1e-9);
    }
}

#[test]
fn a_contact_turn_through_the_wrist_singularity_is_refused() {
    // With the face observed sideways (+x), the smallest rotation that points it down turns the
    // flange from vertical to horizontal: wrist 2 passes θ₅ = 0, where wrist 3 flips by π.
    let refusal =
        SafetyGate::new(UR5, SafetyLimits::default()).check(&planned_hammering([1.0, 0.0, 0.0]), &HOME).unwrap_err();
    assert!(matches!(refusal.reason, RefusalReason::BranchJump { joint: 5, .. }), "{refusal}");
    assert!(refusal.to_string().contains("joint 5 would jump"), "{refusal}");
}
