//! Malformed structured payloads of the messages operator families share: `cellflow/Trajectory`,
//! `cellflow/CheckedTrajectory`, `cellflow/RobotState` and `cellflow/GeometricElements`. The JSON is cut at every length, has
//! every byte changed, and has fields replaced by values of the wrong kind or shape. Each must be
//! an error from `StructuredView::decode` or from the checked conversion ([`FieldError`], naming
//! the field) — never a panic, never a NaN handed on.

use cellflow_schemas::affordance::AffordanceLabel;
use cellflow_schemas::{
    CheckedLimits, CheckedStart, CheckedTrajectoryMsg, ContactMsg, FaceMsg, FieldError, GeometricElementsMsg,
    JointSample, MotionState, ObjectElementsMsg, PoseMsg, RobotStateMsg, StartSource, Structured, StructuredView,
    TrajectoryMsg, WaypointMsg, type_names,
};
use serde_json::{Value, json};

fn trajectory() -> TrajectoryMsg {
    let w = |x: f64| WaypointMsg { position: [x, 0.1, 0.2], orientation_xyzw: [0.0, 1.0, 0.0, 0.0], speed: 0.1 };
    TrajectoryMsg {
        frame_id: "world".into(),
        waypoints: vec![w(0.0), w(0.005), w(0.01)],
        joints: Some(vec![[0.0, -1.5, 1.5, -1.5, -1.5, 0.0]; 3]),
    }
}

fn checked_trajectory() -> CheckedTrajectoryMsg {
    let start = [0.0, -1.5, 1.5, -1.5, -1.5, 0.0];
    let at = |k: f64| {
        let mut q = start;
        q[1] += 0.01 * k;
        JointSample { time: 0.008 * k, joints: q }
    };
    CheckedTrajectoryMsg {
        id: "safety#1".into(),
        arm_model: "ur5".into(),
        tcp_offset: [0.0, 0.0, 0.1, 0.0, 0.0, 0.0],
        frame_id: "base".into(),
        source_frame_id: "world".into(),
        base_from_source: [0.0, 0.0, 0.1, 0.0, 0.0, 0.0],
        start: CheckedStart {
            joints: start,
            tolerance: 0.01,
            source: StartSource::Measured,
            controller_time: Some(1.5),
        },
        limits: CheckedLimits {
            max_tcp_speed: 1.0,
            max_tcp_acceleration: 2.5,
            max_joint_speed: [3.0; 6],
            max_joint_acceleration: 10.0,
            max_joint_step: 0.5,
            workspace: [-1.0, -1.0, 0.0, 1.0, 1.0, 1.2],
            collision_margin: Some(0.01),
        },
        waypoint_count: 3,
        path: vec![at(0.0), at(1.0), at(2.0)],
    }
}

fn robot_state() -> RobotStateMsg {
    RobotStateMsg {
        controller_time: 12.5,
        connected: true,
        program_running: true,
        joints: [0.0, -1.5, 1.5, -1.5, -1.5, 0.0],
        motion: MotionState::Moving { waypoint: 3, of: 40 },
        last_fault: Some("controller data stalled for 60ms".into()),
        ..RobotStateMsg::default()
    }
}

fn geometric_elements() -> GeometricElementsMsg {
    let object = |x: f64| ObjectElementsMsg {
        centroid: [x, 0.0, 0.1],
        grasp_centroid: Some([x - 0.1, 0.0, 0.1]),
        axis: [1.0, 0.0, 0.0],
        faces: vec![FaceMsg { centroid: [x + 0.1, 0.0, 0.1], normal: [0.0, 0.0, -1.0], point_count: 25 }],
        contact_centre: [x + 0.1, 0.0, 0.1],
    };
    let pose = |z: f64| PoseMsg { translation: [0.5, 0.0, z], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] };
    GeometricElementsMsg {
        function: AffordanceLabel::Hammer,
        tool: object(0.2),
        part: object(0.5),
        world_from_tcp_observed: pose(0.4),
        contact: Some(ContactMsg { tool_pre_contact: pose(0.15), tool_contact: pose(0.1), tcp_pre_contact: pose(0.3) }),
    }
}

/// Decodes `json` as the payload of a `schema` message and runs the checked conversions a
/// consumer runs (poses, waypoints). `Ok` only when everything is valid.
fn check(schema: &str, json: &[u8]) -> Result<(), String> {
    let view = StructuredView { schema, json, timestamp_ns: 0 };
    let text = |e: &dyn std::fmt::Display| e.to_string();
    match schema {
        type_names::TRAJECTORY => {
            let t: TrajectoryMsg = view.decode(schema).map_err(|e| text(&e))?;
            t.to_trajectory().map(drop).map_err(|e| text(&e))
        }
        type_names::CHECKED_TRAJECTORY => {
            let t: CheckedTrajectoryMsg = view.decode(schema).map_err(|e| text(&e))?;
            t.to_checked().map(drop).map_err(|e| text(&e))
        }
        type_names::ROBOT_STATE => view.decode::<RobotStateMsg>(schema).map(drop).map_err(|e| text(&e)),
        type_names::GEOMETRIC_ELEMENTS => {
            let m: GeometricElementsMsg = view.decode(schema).map_err(|e| text(&e))?;
            let mut poses = vec![(&m.world_from_tcp_observed, "world_from_tcp_observed")];
            if let Some(c) = &m.contact {
                poses.extend([
                    (&c.tool_pre_contact, "contact.tool_pre_contact"),
                    (&c.tool_contact, "contact.tool_contact"),
                    (&c.tcp_pre_contact, "contact.tcp_pre_contact"),
                ]);
            }
            poses.into_iter().try_for_each(|(p, field)| p.to_isometry(field).map(drop)).map_err(|e| text(&e))
        }
        other => panic!("no sample for {other}"),
    }
}

fn samples() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        (type_names::TRAJECTORY, serde_json::to_vec(&trajectory()).unwrap()),
        (type_names::CHECKED_TRAJECTORY, serde_json::to_vec(&checked_trajectory()).unwrap()),
        (type_names::ROBOT_STATE, serde_json::to_vec(&robot_state()).unwrap()),
        (type_names::GEOMETRIC_ELEMENTS, serde_json::to_vec(&geometric_elements()).unwrap()),
    ]
}

#[test]
fn samples_round_trip() {
    for (schema, json) in samples() {
        check(schema, &json).unwrap_or_else(|e| panic!("{schema}: {e}"));
    }
    let msg = Structured::encode(type_names::TRAJECTORY, &trajectory(), 3).unwrap();
    let back: TrajectoryMsg = StructuredView::parse(&msg).unwrap().decode(type_names::TRAJECTORY).unwrap();
    assert_eq!(back, trajectory());
    let msg = Structured::encode(type_names::CHECKED_TRAJECTORY, &checked_trajectory(), 3).unwrap();
    let back: CheckedTrajectoryMsg =
        StructuredView::parse(&msg).unwrap().decode(type_names::CHECKED_TRAJECTORY).unwrap();
    assert_eq!(back, checked_trajectory());
    let msg = Structured::encode(type_names::ROBOT_STATE, &robot_state(), 3).unwrap();
    let back: RobotStateMsg = StructuredView::parse(&msg).unwrap().decode(type_names::ROBOT_STATE).unwrap();
    assert_eq!(back, robot_state());
    let msg = Structured::encode(type_names::GEOMETRIC_ELEMENTS, &geometric_elements(), 3).unwrap();
    let back: GeometricElementsMsg =
        StructuredView::parse(&msg).unwrap().decode(type_names::GEOMETRIC_ELEMENTS).unwrap();
    assert_eq!(back, geometric_elements());
}

#[test]
fn the_wrong_schema_is_refused() {
    let msg = Structured::encode(type_names::ROBOT_STATE, &robot_state(), 3).unwrap();
    let err = StructuredView::parse(&msg).unwrap().decode::<TrajectoryMsg>(type_names::TRAJECTORY).unwrap_err();
    assert!(err.to_string().contains("cellflow/RobotState"), "{err}");
}

#[test]
fn json_cut_at_every_length_is_an_error() {
    for (schema, json) in samples() {
        for len in 0..json.len() {
            assert!(check(schema, &json[..len]).is_err(), "{schema}: a {len} B prefix was accepted");
        }
    }
}

#[test]
fn no_single_byte_change_panics_a_decoder() {
    let mut accepted = 0;
    for (schema, json) in samples() {
        for at in 0..json.len() {
            for byte in [b'"', b'0', b'-', b'e', b'{', b']', b'n', 0xff] {
                let mut lie = json.clone();
                lie[at] = byte;
                // A change inside a number or a string can still be valid; what matters is that
                // decoding and converting return instead of panicking.
                accepted += usize::from(check(schema, &lie).is_ok());
            }
        }
    }
    assert!(accepted > 0, "some changes (digits in numbers) are valid payloads");
}

/// Replaces the value at `path` (object keys and array indices) in `value`.
fn replace(value: &mut Value, path: &[&str], with: Value) {
    let mut at = value;
    for key in path {
        at = match key.parse::<usize>() {
            Ok(i) => &mut at[i],
            Err(_) => &mut at[*key],
        };
    }
    *at = with;
}

#[test]
fn fields_of_the_wrong_kind_or_shape_are_errors() {
    let cases: Vec<(&str, Value, &[&str], Value)> = vec![
        (type_names::TRAJECTORY, json!(trajectory()), &["waypoints", "1", "speed"], json!("fast")),
        (type_names::TRAJECTORY, json!(trajectory()), &["waypoints", "1", "position"], json!([0.0, 0.1])),
        (type_names::TRAJECTORY, json!(trajectory()), &["waypoints", "0", "orientation_xyzw"], json!(null)),
        (type_names::TRAJECTORY, json!(trajectory()), &["joints", "2"], json!([0.0, 1.0, 2.0, 3.0, 4.0])),
        (type_names::TRAJECTORY, json!(trajectory()), &["frame_id"], json!(3)),
        (type_names::TRAJECTORY, json!(trajectory()), &["waypoints"], json!({})),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["path", "1", "joints"], json!([0.0, 1.0])),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["path", "1", "time"], json!(0.0)),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["path", "2", "joints", "3"], json!(2.0)),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["path", "0", "joints", "0"], json!(0.5)),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["path"], json!([])),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["start", "tolerance"], json!(-0.1)),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["start", "source"], json!("guessed")),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["limits", "max_joint_speed"], json!([1.0])),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["limits", "max_joint_speed", "1"], json!(0.0)),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["id"], json!("")),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["arm_model"], json!(5)),
        (type_names::CHECKED_TRAJECTORY, json!(checked_trajectory()), &["tcp_offset"], json!([0.0, 0.0, 0.0])),
        (type_names::ROBOT_STATE, json!(robot_state()), &["joints"], json!([0.0, 1.0])),
        (type_names::ROBOT_STATE, json!(robot_state()), &["motion", "state"], json!("flying")),
        (type_names::ROBOT_STATE, json!(robot_state()), &["motion", "waypoint"], json!(-1)),
        (type_names::ROBOT_STATE, json!(robot_state()), &["safety_status_bits"], json!(1.5)),
        (type_names::ROBOT_STATE, json!(robot_state()), &["connected"], json!("yes")),
        (type_names::GEOMETRIC_ELEMENTS, json!(geometric_elements()), &["function"], json!("spanner")),
        (type_names::GEOMETRIC_ELEMENTS, json!(geometric_elements()), &["tool", "faces"], json!([{}])),
        (type_names::GEOMETRIC_ELEMENTS, json!(geometric_elements()), &["part", "axis"], json!([1.0, 0.0])),
        (
            type_names::GEOMETRIC_ELEMENTS,
            json!(geometric_elements()),
            &["contact", "tool_contact", "rotation_xyzw"],
            json!([0.0, 0.0, 0.0, 0.0]),
        ),
        (
            type_names::GEOMETRIC_ELEMENTS,
            json!(geometric_elements()),
            &["world_from_tcp_observed", "translation"],
            json!("origin"),
        ),
    ];
    for (schema, mut value, path, with) in cases {
        replace(&mut value, path, with.clone());
        let json = serde_json::to_vec(&value).unwrap();
        let result = check(schema, &json);
        assert!(result.is_err(), "{schema}: {path:?} = {with} was accepted");
    }
}

#[test]
fn numbers_that_decode_but_are_not_values_name_their_field() {
    // JSON has no NaN, but it can say 1e999 (which serde_json refuses) or a zero quaternion.
    let mut t = json!(trajectory());
    replace(&mut t, &["waypoints", "2", "orientation_xyzw"], json!([0.0, 0.0, 0.0, 0.0]));
    let msg: TrajectoryMsg = serde_json::from_value(t).unwrap();
    assert_eq!(
        msg.to_trajectory().unwrap_err(),
        FieldError::ZeroLength { field: "waypoints[2].orientation_xyzw".into() }
    );
    let huge =
        br#"{"frame_id":"world","waypoints":[{"position":[1e999,0,0],"orientation_xyzw":[0,0,0,1],"speed":0.1}]}"#;
    assert!(check(type_names::TRAJECTORY, huge).is_err());
    let mut g = geometric_elements();
    g.contact.as_mut().unwrap().tool_contact.rotation_xyzw = [0.0; 4];
    let err = g.contact.unwrap().tool_contact.to_isometry("contact.tool_contact").unwrap_err();
    assert_eq!(err, FieldError::ZeroLength { field: "contact.tool_contact.rotation_xyzw".into() });
}
