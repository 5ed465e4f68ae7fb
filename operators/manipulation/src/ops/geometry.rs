//! `manipulation/geometry`: an affordance-labelled point cloud in, the key geometric elements of
//! the tool and the part out (one `cellflow/GeometricElements` per cloud); the algorithm is
//! [`crate::geometry::labelled_cloud`].
//!
//! One `cellflow/PointCloud` carries both objects: the per-point label is
//! `100 · object + affordance` ([`cellflow_api::schemas::affordance`]). Normals come from the
//! cloud when it has them, else they are estimated per object by local PCA over `normal_k`
//! neighbours. The cloud must be in the world frame, the frame of `tcp_observed` (the TCP pose
//! when the cloud was taken, which fixes the grasp offset).

use cellflow_api::schemas::{GeometricElementsMsg, PointCloudView, PoseMsg, Structured, type_names};
use cellflow_api::{
    InitContext, Input, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType, Params,
    PortSpec, PortType, PoseConvention,
};
use nalgebra::Isometry3;

use super::invalid;
use crate::geometry::labelled_cloud::{LabelledCloudOptions, LabelledPoints, tool_and_part_elements};
use crate::geometry::{AffordanceLabel, GeometryOptions};

pub struct GeometryOperator {
    options: LabelledCloudOptions,
    world_from_tcp_observed: Isometry3<f64>,
}

impl Operator for GeometryOperator {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "manipulation/geometry",
            OperatorKind::Transform,
            "Key geometric elements (thesis eqs. 5.26-5.35) of a held tool and a part from an affordance-labelled cloud",
        )
        .input(PortSpec::new(
            "cloud",
            PortType::Named(type_names::POINT_CLOUD),
            "world frame; label = 100·object (0 tool, 1 part) + affordance (0 none, 1 grasp, 2 hammer, 3 screw)",
        ))
        .output(PortSpec::new(
            "elements",
            PortType::Named(type_names::GEOMETRIC_ELEMENTS),
            "tool and part elements",
        ))
        .param(ParamSpec::with_default(
            "function",
            ParamType::Choice(&["hammer", "screw"]),
            "hammer",
            "the functional affordance whose points form the contact faces",
        ))
        .param(ParamSpec::with_default(
            "face_angle_deg",
            ParamType::Float { min: Some(1.0), max: Some(179.0) },
            30.0,
            "θ_threshold of eq. 5.26: clusters whose fitted planes are further apart are two faces (degrees)",
        ))
        .param(ParamSpec::with_default(
            "min_face_points",
            ParamType::Int { min: Some(3), max: None },
            3i64,
            "smallest normal cluster that counts as a face",
        ))
        .param(ParamSpec::with_default(
            "normal_k",
            ParamType::Int { min: Some(3), max: Some(100) },
            10i64,
            "neighbours for normal estimation when the cloud has no normals",
        ))
        .param(ParamSpec::with_default(
            "tcp_observed",
            ParamType::Pose(PoseConvention::XyzQuaternion),
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            "TCP pose (world) when the cloud was taken: [x, y, z, qx, qy, qz, qw] (m, unit quaternion)",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<GeometryOperator, OperatorError> {
        let function = params.str("function")?;
        let function = AffordanceLabel::from_name(function)
            .filter(|f| f.is_functional())
            .ok_or_else(|| invalid("function", format!("`{function}` is not hammer or screw")))?;
        let mut geometry = GeometryOptions::new(function);
        geometry.face_angle_threshold = params.f64("face_angle_deg")?.to_radians();
        geometry.min_face_points = params.i64("min_face_points")?.max(3) as usize;
        let [x, y, z, qx, qy, qz, qw] = params.f64_array::<7>("tcp_observed")?;
        let tcp_observed = PoseMsg { translation: [x, y, z], rotation_xyzw: [qx, qy, qz, qw] };
        Ok(GeometryOperator {
            options: LabelledCloudOptions { geometry, normal_k: params.i64("normal_k")?.max(3) as usize },
            world_from_tcp_observed: tcp_observed
                .to_isometry("tcp_observed")
                .map_err(|e| invalid("tcp_observed", e.to_string()))?,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let cloud = PointCloudView::parse(input.message)?;
        let points = LabelledPoints { xyz: cloud.xyz, normal: cloud.normal, label: cloud.label };
        let (tool, part) =
            tool_and_part_elements(&points, &self.options).map_err(|e| OperatorError::BadInput(e.to_string()))?;
        let msg = GeometricElementsMsg {
            function: self.options.geometry.function,
            tool: tool.to_msg(),
            part: part.to_msg(),
            world_from_tcp_observed: PoseMsg::from_isometry(&self.world_from_tcp_observed),
            contact: None,
        };
        out.send("elements", Structured::encode(type_names::GEOMETRIC_ELEMENTS, &msg, cloud.timestamp_ns)?)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::affordance::{ObjectRole, PART_LABEL_OFFSET, encode_label};
    use cellflow_api::schemas::{PointCloud, StructuredView};
    use nalgebra::Vector3;

    use super::*;

    /// A hammer (handle along x, a square striking face looking down at x = 0.3) and a nail
    /// (a shaft along z under a square head looking up at x = 0.5), with or without normals.
    fn hammer_and_nail() -> (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<u16>) {
        let (mut xyz, mut normal, mut label) = (vec![], vec![], vec![]);
        let mut add = |p: [f32; 3], n: [f32; 3], l: u16| {
            xyz.push(p);
            normal.push(n);
            label.push(l);
        };
        for i in 0..20 {
            for j in 0..3 {
                // Handle: a thin strip, grasp.
                add(
                    [0.01 * i as f32, 0.004 * j as f32, 0.3],
                    [0.0, 0.0, 1.0],
                    encode_label(ObjectRole::Tool, AffordanceLabel::Grasp),
                );
            }
        }
        for i in 0..5 {
            for j in 0..5 {
                let (u, v) = (0.005 * i as f32 - 0.01, 0.005 * j as f32 - 0.01);
                add([0.3 + u, v, 0.28], [0.0, 0.0, -1.0], encode_label(ObjectRole::Tool, AffordanceLabel::Hammer));
                add([0.5 + u, v, 0.05], [0.0, 0.0, 1.0], encode_label(ObjectRole::Part, AffordanceLabel::Hammer));
            }
        }
        for k in 0..10 {
            let z = 0.005 * k as f32;
            add([0.5, 0.0, z], [1.0, 0.0, 0.0], encode_label(ObjectRole::Part, AffordanceLabel::None));
            add([0.502, 0.0, z], [1.0, 0.0, 0.0], encode_label(ObjectRole::Part, AffordanceLabel::None));
        }
        (xyz, normal, label)
    }

    fn run(message: &cellflow_api::MessageBuf) -> Result<GeometricElementsMsg, OperatorError> {
        let spec = GeometryOperator::spec();
        let mut op = GeometryOperator::new(&spec.default_params(), &InitContext::new("geometry")).unwrap();
        let mut rec = RecordingEmitter::default();
        op.on_input(Input { port: "cloud", index: 0, message }, &mut rec.outputs(&spec))?;
        assert_eq!(rec.sent.len(), 1);
        let view = StructuredView::parse(&rec.sent[0].1).unwrap();
        assert_eq!(view.timestamp_ns, 9);
        Ok(view.decode(type_names::GEOMETRIC_ELEMENTS).unwrap())
    }

    #[test]
    fn a_labelled_cloud_gives_tool_and_part_elements() {
        let (xyz, normal, label) = hammer_and_nail();
        let msg = PointCloud::from_slices("world", 9, &xyz, None, Some(&normal), Some(&label)).unwrap();
        let e = run(&msg).unwrap();
        assert_eq!(e.function, AffordanceLabel::Hammer);
        let close = |a: [f64; 3], b: [f64; 3]| (Vector3::from(a) - Vector3::from(b)).norm() < 1e-6;
        assert_eq!(e.tool.faces.len(), 1);
        assert!(close(e.tool.faces[0].normal, [0.0, 0.0, -1.0]), "{:?}", e.tool.faces[0]);
        assert!(close(e.tool.contact_centre, [0.3, 0.0, 0.28]), "{:?}", e.tool.contact_centre);
        // The handle points from the grasp towards the face: +x.
        assert!(close(e.tool.axis, [1.0, 0.0, 0.0]), "{:?}", e.tool.axis);
        assert!(close(e.part.faces[0].normal, [0.0, 0.0, 1.0]));
        assert!(close(e.part.contact_centre, [0.5, 0.0, 0.05]));
        assert!(e.contact.is_none());
    }

    #[test]
    fn without_normals_they_are_estimated() {
        let (xyz, _, label) = hammer_and_nail();
        let msg = PointCloud::from_slices("world", 9, &xyz, None, None, Some(&label)).unwrap();
        let e = run(&msg).unwrap();
        // The estimated face normals point away from each object's centroid: down, and up.
        assert!(e.tool.faces[0].normal[2] < -0.99, "{:?}", e.tool.faces[0]);
        assert!(e.part.faces[0].normal[2] > 0.99, "{:?}", e.part.faces[0]);
    }

    #[test]
    fn bad_clouds_are_errors_naming_the_problem() {
        let (xyz, normal, mut label) = hammer_and_nail();
        let unlabelled = PointCloud::from_slices("world", 9, &xyz, None, Some(&normal), None).unwrap();
        assert!(run(&unlabelled).unwrap_err().to_string().contains("no per-point labels"));
        label[4] = 250;
        let bad = PointCloud::from_slices("world", 9, &xyz, None, Some(&normal), Some(&label)).unwrap();
        let err = run(&bad).unwrap_err().to_string();
        assert!(err.contains("point 4 has label 250"), "{err}");
        // Only tool points: the part is missing.
        let tool_only: Vec<usize> = (0..xyz.len()).filter(|&i| label[i] < PART_LABEL_OFFSET && i != 4).collect();
        let pick = |v: &[[f32; 3]]| tool_only.iter().map(|&i| v[i]).collect::<Vec<_>>();
        let labels: Vec<u16> = tool_only.iter().map(|&i| label[i]).collect();
        let msg = PointCloud::from_slices("world", 9, &pick(&xyz), None, Some(&pick(&normal)), Some(&labels)).unwrap();
        assert!(run(&msg).unwrap_err().to_string().contains("no part points"));
        // A part without hammer points: the geometry error names the object.
        let no_face: Vec<u16> = label
            .iter()
            .map(|&l| {
                if l == 102 {
                    100
                } else if l == 250 {
                    1
                } else {
                    l
                }
            })
            .collect();
        let msg = PointCloud::from_slices("world", 9, &xyz, None, Some(&normal), Some(&no_face)).unwrap();
        let err = run(&msg).unwrap_err().to_string();
        assert!(err.starts_with("part: `hammer` points"), "{err}");
    }

    #[test]
    fn the_observed_tcp_is_a_typed_pose() {
        let spec = GeometryOperator::spec();
        let at = |pose: &[f64]| spec.default_params().with("tcp_observed", pose.to_vec());
        let op = GeometryOperator::new(&at(&[0.1, 0.2, 0.3, 0.0, 0.0, 1.0, 0.0]), &InitContext::new("g")).unwrap();
        assert!((op.world_from_tcp_observed.translation.vector - Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-15);
        assert!((op.world_from_tcp_observed.rotation.angle() - std::f64::consts::PI).abs() < 1e-12);
        let err = GeometryOperator::new(&at(&[1.0, 2.0, 3.0]), &InitContext::new("g")).err().unwrap();
        assert!(err.to_string().contains("3 numbers, expected 7"), "{err}");
        let err = GeometryOperator::new(&at(&[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0]), &InitContext::new("g")).err();
        assert!(err.unwrap().to_string().contains("tcp_observed.rotation_xyzw"));
        let text = spec.default_params().with("tcp_observed", "0, 0, 0, 0, 0, 0, 1");
        assert!(GeometryOperator::new(&text, &InitContext::new("g")).is_err(), "a comma string is not a pose");
    }
}
