//! [`ObjectElements`] to and from their wire form in `cellflow/GeometricElements`
//! ([`cellflow_api::schemas::GeometricElementsMsg`]). Decoding checks every number: a NaN, a
//! zero-length direction or a zero quaternion is a [`FieldError`] naming the field
//! (`tool.faces[0].normal`), not a silent NaN downstream.

use cellflow_api::schemas::fields::{self, FieldError};
use cellflow_api::schemas::{FaceMsg, GeometricElementsMsg, ObjectElementsMsg};
use nalgebra::Isometry3;

use super::{AffordanceLabel, ContactFace, ObjectElements};

impl ObjectElements {
    /// The wire form of these elements.
    pub fn to_msg(&self) -> ObjectElementsMsg {
        ObjectElementsMsg {
            centroid: self.centroid.coords.into(),
            grasp_centroid: self.grasp_centroid.map(|p| p.coords.into()),
            axis: self.axis.into_inner().into(),
            faces: self
                .faces
                .iter()
                .map(|f| FaceMsg {
                    centroid: f.centroid.coords.into(),
                    normal: f.normal.into_inner().into(),
                    point_count: f.point_count,
                })
                .collect(),
            contact_centre: self.contact_centre.coords.into(),
        }
    }

    /// The elements `msg` carries for `function`, every number checked; `field` names the object
    /// in errors (`tool`).
    pub fn from_msg(
        msg: &ObjectElementsMsg,
        function: AffordanceLabel,
        field: &str,
    ) -> Result<ObjectElements, FieldError> {
        if !(1..=2).contains(&msg.faces.len()) {
            return Err(FieldError::Invalid {
                field: format!("{field}.faces"),
                reason: format!("expected 1 or 2 contact faces, found {}", msg.faces.len()),
            });
        }
        let mut faces = Vec::with_capacity(msg.faces.len());
        for (i, f) in msg.faces.iter().enumerate() {
            faces.push(ContactFace {
                centroid: fields::point(f.centroid, &format!("{field}.faces[{i}].centroid"))?,
                normal: fields::direction(f.normal, &format!("{field}.faces[{i}].normal"))?,
                point_count: f.point_count,
            });
        }
        let grasp_centroid = match msg.grasp_centroid {
            Some(g) => Some(fields::point(g, &format!("{field}.grasp_centroid"))?),
            None => None,
        };
        Ok(ObjectElements {
            function,
            centroid: fields::point(msg.centroid, &format!("{field}.centroid"))?,
            grasp_centroid,
            axis: fields::direction(msg.axis, &format!("{field}.axis"))?,
            faces,
            contact_centre: fields::point(msg.contact_centre, &format!("{field}.contact_centre"))?,
        })
    }
}

/// A `cellflow/GeometricElements` message decoded and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneElements {
    pub function: AffordanceLabel,
    pub tool: ObjectElements,
    pub part: ObjectElements,
    /// The TCP when the tool was observed (fixes the grasp offset).
    pub world_from_tcp_observed: Isometry3<f64>,
    /// The tool poses (`world_from_tool`) at pre-contact and at contact, when a contact was
    /// solved upstream (`manipulation/contact-pose`).
    pub contact: Option<(Isometry3<f64>, Isometry3<f64>)>,
}

impl SceneElements {
    pub fn from_msg(msg: &GeometricElementsMsg) -> Result<SceneElements, FieldError> {
        let contact = match &msg.contact {
            Some(c) => Some((
                c.tool_pre_contact.to_isometry("contact.tool_pre_contact")?,
                c.tool_contact.to_isometry("contact.tool_contact")?,
            )),
            None => None,
        };
        Ok(SceneElements {
            function: msg.function,
            tool: ObjectElements::from_msg(&msg.tool, msg.function, "tool")?,
            part: ObjectElements::from_msg(&msg.part, msg.function, "part")?,
            world_from_tcp_observed: msg.world_from_tcp_observed.to_isometry("world_from_tcp_observed")?,
            contact,
        })
    }
}

/// A test fixture shared by the operator tests: a hammer-like tool with one contact face
/// (`tool_normal`) above a part with one upward face, observed TCP beside the tool, timestamp 42.
#[cfg(test)]
pub(crate) fn test_elements(function: AffordanceLabel, tool_normal: [f64; 3]) -> cellflow_api::MessageBuf {
    use cellflow_api::schemas::{PoseMsg, type_names};
    let face = |c: [f64; 3], n: [f64; 3]| FaceMsg { centroid: c, normal: n, point_count: 25 };
    let msg = GeometricElementsMsg {
        function,
        tool: ObjectElementsMsg {
            centroid: [0.2, 0.0, 0.3],
            grasp_centroid: Some([0.15, 0.0, 0.3]),
            axis: [1.0, 0.0, 0.0],
            faces: vec![face([0.32, 0.05, 0.3], tool_normal)],
            contact_centre: [0.32, 0.05, 0.3],
        },
        part: ObjectElementsMsg {
            centroid: [0.5, 0.0, 0.0],
            grasp_centroid: None,
            axis: [0.0, 0.0, 1.0],
            faces: vec![face([0.5, 0.0, 0.02], [0.0, 0.0, 1.0])],
            contact_centre: [0.5, 0.0, 0.02],
        },
        world_from_tcp_observed: PoseMsg { translation: [0.15, 0.0, 0.35], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
        contact: None,
    };
    cellflow_api::schemas::Structured::encode(type_names::GEOMETRIC_ELEMENTS, &msg, 42).unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Unit, Vector3};

    #[test]
    fn elements_round_trip_through_their_wire_form() {
        let elements = ObjectElements {
            function: AffordanceLabel::Screw,
            centroid: Point3::new(0.1, 0.2, 0.3),
            grasp_centroid: Some(Point3::new(0.0, 0.2, 0.3)),
            axis: Unit::new_normalize(Vector3::new(1.0, 0.0, 0.0)),
            faces: vec![
                ContactFace { centroid: Point3::new(0.2, 0.21, 0.3), normal: Vector3::y_axis(), point_count: 9 },
                ContactFace { centroid: Point3::new(0.2, 0.19, 0.3), normal: -Vector3::y_axis(), point_count: 8 },
            ],
            contact_centre: Point3::new(0.2, 0.2, 0.3),
        };
        let back = ObjectElements::from_msg(&elements.to_msg(), AffordanceLabel::Screw, "tool").unwrap();
        assert_eq!(back, elements);
    }

    #[test]
    fn bad_numbers_name_their_field() {
        let mut msg = ObjectElementsMsg {
            centroid: [0.0; 3],
            grasp_centroid: None,
            axis: [0.0, 0.0, f64::NAN],
            faces: vec![FaceMsg { centroid: [0.0; 3], normal: [0.0, 0.0, 1.0], point_count: 3 }],
            contact_centre: [0.0; 3],
        };
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Hammer, "tool").unwrap_err();
        assert_eq!(err, FieldError::NonFinite { field: "tool.axis".into() });
        msg.axis = [0.0, 0.0, 1.0];
        msg.faces[0].normal = [0.0; 3];
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Hammer, "part").unwrap_err();
        assert_eq!(err, FieldError::ZeroLength { field: "part.faces[0].normal".into() });
        msg.faces.clear();
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Hammer, "part").unwrap_err();
        assert!(matches!(err, FieldError::Invalid { ref field, .. } if field == "part.faces"), "{err}");
    }
}
