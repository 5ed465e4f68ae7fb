//! The structured (JSON) payloads operator families share: `cellflow/Trajectory`,
//! `cellflow/RobotState`, `cellflow/GeometricElements`, `cellflow/SemanticMap` and
//! `cellflow/OccupancyGrid`, each decoded from a `cellflow/Structured` message and put through
//! the checked conversions its consumers run (`to_trajectory`, `PoseMsg::to_isometry`, the
//! `fields` readers, `OccupancyGridMsg::validate` and the map_server files written from it).
//!
//! Checked besides "no panic": whatever a checked conversion accepts is finite, and quaternions
//! and directions come out of unit length (the `fields` contract: a bad number is refused where
//! it arrives, never handed on as NaN or zero); a decoded payload encodes and decodes to itself;
//! a validated grid writes a PGM of exactly its pixels.

use arbitrary::{Arbitrary, Unstructured};
use cellflow_schemas::{
    GeometricElementsMsg, MessageKind, MessageLayout, OccupancyGridMsg, PoseMsg, RobotStateMsg, SemanticMap,
    Structured, StructuredView, TrajectoryMsg, fields, type_names,
};
use nalgebra::UnitQuaternion;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

use super::Target;
use super::engine::kind_of;

pub static TARGET: Target = Target {
    name: "structured_payloads",
    about: "JSON payloads of the shared structured messages, decoded and checked as consumers do",
    seeds,
    dictionary: &[
        "\"frame_id\"",
        "\"waypoints\"",
        "\"orientation_xyzw\"",
        "\"joints\"",
        "\"position\"",
        "\"speed\"",
        "1e308",
        "-1e308",
        "1e999",
        "0.0",
        "-0.0",
        "1e-320",
        "18446744073709551615",
        "-9223372036854775808",
        "null",
        "[]",
        "{}",
    ],
    run,
};

const SCHEMAS: [&str; 5] = [
    type_names::TRAJECTORY,
    type_names::ROBOT_STATE,
    type_names::GEOMETRIC_ELEMENTS,
    type_names::SEMANTIC_MAP,
    type_names::OCCUPANCY_GRID,
];

/// Field names of the payloads, so generated objects hit real fields.
const KEYS: [&str; 40] = [
    "frame_id",
    "waypoints",
    "position",
    "orientation_xyzw",
    "speed",
    "joints",
    "controller_time",
    "connected",
    "program_running",
    "joint_speeds",
    "tcp_pose",
    "safety_status_bits",
    "robot_status_bits",
    "runtime_state",
    "protective_stop",
    "emergency_stop",
    "motion",
    "state",
    "waypoint",
    "of",
    "reason",
    "trajectories_completed",
    "reconnects",
    "last_fault",
    "function",
    "tool",
    "part",
    "centroid",
    "grasp_centroid",
    "axis",
    "faces",
    "normal",
    "point_count",
    "contact_centre",
    "world_from_tcp_observed",
    "contact",
    "translation",
    "rotation_xyzw",
    "objects",
    "pixels",
];

/// A JSON document from `arbitrary`: numbers at their edges, real field names.
#[derive(Arbitrary, Debug)]
enum Json {
    Null,
    Bool(bool),
    Float(f64),
    Int(i64),
    Unsigned(u64),
    Small(u8),
    Text(String),
    Array(Vec<Json>),
    Numbers(Vec<f64>),
    Object(Vec<(u8, Json)>),
}

impl Json {
    fn value(&self, depth: usize) -> Value {
        if depth > 24 {
            return Value::Null;
        }
        match self {
            Json::Null => Value::Null,
            Json::Bool(b) => json!(b),
            // JSON has no NaN or infinity: they are written as the overflowing literal a producer
            // could send.
            Json::Float(f) if f.is_finite() => json!(f),
            Json::Float(_) => Value::Null,
            Json::Int(i) => json!(i),
            Json::Unsigned(u) => json!(u),
            Json::Small(u) => json!(u),
            Json::Text(s) => json!(s),
            Json::Array(items) => Value::Array(items.iter().map(|j| j.value(depth + 1)).collect()),
            Json::Numbers(v) => {
                Value::Array(v.iter().map(|f| if f.is_finite() { json!(f) } else { json!(0) }).collect())
            }
            Json::Object(entries) => Value::Object(
                entries
                    .iter()
                    .map(|(k, v)| (KEYS[usize::from(*k) % KEYS.len()].to_string(), v.value(depth + 1)))
                    .collect(),
            ),
        }
    }
}

/// The first byte picks the schema (its index, mod 5) and the mode: below 128 the rest is the
/// JSON text as it is (the seeds); from 128 `arbitrary` builds a document from the rest.
fn payload_of(data: &[u8]) -> (&'static str, Vec<u8>) {
    let Some((&mode, rest)) = data.split_first() else { return (SCHEMAS[0], Vec::new()) };
    let schema = SCHEMAS[usize::from(mode) % SCHEMAS.len()];
    if mode < 128 {
        return (schema, rest.to_vec());
    }
    let doc = Json::arbitrary_take_rest(Unstructured::new(rest)).unwrap_or(Json::Null);
    (schema, serde_json::to_vec(&doc.value(0)).expect("a JSON value serialises"))
}

fn unit(q: &UnitQuaternion<f64>, field: &str) {
    let n = q.coords.norm();
    assert!(q.coords.iter().all(|c| c.is_finite()) && (n - 1.0).abs() < 1e-9, "{field}: accepted as {q:?}");
}

fn pose(p: &PoseMsg, field: &str) -> Result<(), String> {
    let iso = p.to_isometry(field).map_err(|e| kind_of(&e))?;
    assert!(iso.translation.vector.iter().all(|c| c.is_finite()), "{field}: accepted {iso:?}");
    unit(&iso.rotation, field);
    Ok(())
}

fn direction(v: [f64; 3], field: &str) -> Result<(), String> {
    let d = fields::direction(v, field).map_err(|e| kind_of(&e))?;
    assert!(d.iter().all(|c| c.is_finite()) && (d.norm() - 1.0).abs() < 1e-9, "{field}: accepted as {d:?}");
    Ok(())
}

/// Encodes `value` again and decodes it: the same value (compared as JSON: floats that JSON
/// cannot tell apart are equal).
fn round_trip<T: Serialize + DeserializeOwned>(schema: &str, value: &T) {
    let message = Structured::encode(schema, value, 1).expect("a decoded payload encodes");
    let view = StructuredView::parse(&message).expect("an encoded payload parses");
    let again: T = view.decode(schema).expect("an encoded payload decodes");
    assert_eq!(serde_json::to_value(&again).unwrap(), serde_json::to_value(value).unwrap(), "{schema} round trip");
}

fn check(schema: &'static str, json: &[u8]) -> Result<(), String> {
    // The payload goes in the message as bytes, exactly as a producer would have written them.
    let message = MessageLayout::build_from_parts(MessageKind::Structured, &[], 0, &[schema.as_bytes(), json]);
    let view = StructuredView::parse(&message).expect("a structured message with two sections parses");
    let decoded = |e: cellflow_schemas::WireError| kind_of(&e);
    match schema {
        type_names::TRAJECTORY => {
            let t: TrajectoryMsg = view.decode(schema).map_err(decoded)?;
            round_trip(schema, &t);
            let trajectory = t.to_trajectory().map_err(|e| kind_of(&e))?;
            for (i, w) in trajectory.waypoints.iter().enumerate() {
                assert!(w.position.iter().all(|c| c.is_finite()) && w.speed.is_finite(), "waypoint {i}: {w:?}");
                unit(&w.orientation, &format!("waypoints[{i}].orientation_xyzw"));
            }
            Ok(())
        }
        type_names::ROBOT_STATE => {
            let s: RobotStateMsg = view.decode(schema).map_err(decoded)?;
            round_trip(schema, &s);
            Ok(())
        }
        type_names::GEOMETRIC_ELEMENTS => {
            let m: GeometricElementsMsg = view.decode(schema).map_err(decoded)?;
            round_trip(schema, &m);
            pose(&m.world_from_tcp_observed, "world_from_tcp_observed")?;
            if let Some(c) = &m.contact {
                pose(&c.tool_pre_contact, "contact.tool_pre_contact")?;
                pose(&c.tool_contact, "contact.tool_contact")?;
                pose(&c.tcp_pre_contact, "contact.tcp_pre_contact")?;
            }
            for (name, object) in [("tool", &m.tool), ("part", &m.part)] {
                direction(object.axis, &format!("{name}.axis"))?;
                for (i, f) in object.faces.iter().enumerate() {
                    direction(f.normal, &format!("{name}.faces[{i}].normal"))?;
                }
            }
            Ok(())
        }
        type_names::SEMANTIC_MAP => {
            let m: SemanticMap = view.decode(schema).map_err(decoded)?;
            round_trip(schema, &m);
            Ok(())
        }
        type_names::OCCUPANCY_GRID => {
            let g: OccupancyGridMsg = view.decode(schema).map_err(decoded)?;
            round_trip(schema, &g);
            g.validate().map_err(|e| kind_of(&e))?;
            let pgm = cellflow_formats::ros_map::pgm(&g);
            assert!(pgm.ends_with(&g.pixels) && pgm.len() > g.width * g.height, "the PGM holds the pixels");
            let yaml = cellflow_formats::ros_map::yaml(&g, "map.pgm");
            assert!(yaml.starts_with("image: map.pgm\n"));
            Ok(())
        }
        other => unreachable!("no schema {other}"),
    }
}

fn run(data: &[u8]) -> String {
    let (schema, json) = payload_of(data);
    match check(schema, &json) {
        Ok(()) => format!("{schema} ok"),
        Err(kind) => format!("{schema} {kind}"),
    }
}

fn seeds() -> Vec<Vec<u8>> {
    let pose = json!({"translation": [0.5, 0.0, 0.4], "rotation_xyzw": [0.0, 0.0, 0.0, 1.0]});
    let object = |x: f64| {
        json!({
            "centroid": [x, 0.0, 0.1], "grasp_centroid": [x - 0.1, 0.0, 0.1], "axis": [1.0, 0.0, 0.0],
            "faces": [{"centroid": [x + 0.1, 0.0, 0.1], "normal": [0.0, 0.0, -1.0], "point_count": 25}],
            "contact_centre": [x + 0.1, 0.0, 0.1]
        })
    };
    let docs: [(usize, Value); 5] = [
        (
            0,
            json!({"frame_id": "world", "waypoints": [
                {"position": [0.0, 0.1, 0.2], "orientation_xyzw": [0.0, 1.0, 0.0, 0.0], "speed": 0.1},
                {"position": [0.005, 0.1, 0.2], "orientation_xyzw": [0.0, 1.0, 0.0, 0.0], "speed": 0.1}],
                "joints": [[0.0, -1.5, 1.5, -1.5, -1.5, 0.0], [0.0, -1.5, 1.5, -1.5, -1.5, 0.0]]}),
        ),
        (
            1,
            serde_json::to_value(RobotStateMsg { last_fault: Some("stalled".into()), ..RobotStateMsg::default() })
                .unwrap(),
        ),
        (
            2,
            json!({"function": "hammer", "tool": object(0.2), "part": object(0.5), "world_from_tcp_observed": pose,
                "contact": {"tool_pre_contact": pose, "tool_contact": pose, "tcp_pre_contact": pose}}),
        ),
        (
            3,
            json!({"frame_id": "world", "objects": [{"label": 7, "class": "chair", "instance": 1,
                "centre": [1.0, 2.0, 0.25], "min": [0.8, 1.8, 0.0], "max": [1.2, 2.2, 0.5], "vertex_count": 420}]}),
        ),
        (
            4,
            json!({"width": 2, "height": 2, "resolution": 0.05, "origin": [-1.0, 2.5, 0.0], "negate": 0,
                "occupied_thresh": 0.65, "free_thresh": 0.196, "floor_height": 0.0, "robot_diameter": 0.6,
                "pixels": [0, 254, 205, 0]}),
        ),
    ];
    docs.into_iter().map(|(i, doc)| [vec![i as u8], serde_json::to_vec(&doc).unwrap()].concat()).collect()
}
