//! [`ObjectElements`] to and from their wire form in `cellflow/GeometricElements`
//! ([`cellflow_api::schemas::GeometricElementsMsg`]). Decoding checks every number: a NaN, a
//! zero-length direction or a zero quaternion is a [`FieldError`] naming the field
//! (`tool.faces[0].normal`), not a silent NaN downstream.

use cellflow_api::schemas::fields::{self, FieldError};
use cellflow_api::schemas::{ConfidenceMsg, ElementConfidenceMsg, FaceMsg, GeometricElementsMsg, ObjectElementsMsg};
use nalgebra::Isometry3;

use super::{AffordanceLabel, Confidence, ContactFace, ContactShape, ElementConfidence, ObjectElements};

impl Confidence {
    pub fn to_msg(&self) -> ConfidenceMsg {
        ConfidenceMsg {
            value: self.value,
            source: self.source.clone(),
            points: self.points,
            uncertainty: self.uncertainty,
        }
    }

    /// The confidence `msg` carries, checked: a value in [0, 1] and a finite uncertainty ≥ 0.
    pub fn from_msg(msg: &ConfidenceMsg, field: &str) -> Result<Confidence, FieldError> {
        let value = fields::finite(msg.value, &format!("{field}.value"))?;
        if !(0.0..=1.0).contains(&value) {
            return Err(FieldError::Invalid {
                field: format!("{field}.value"),
                reason: format!("{value} is not in [0, 1]"),
            });
        }
        let uncertainty = fields::finite(msg.uncertainty, &format!("{field}.uncertainty"))?;
        if uncertainty < 0.0 {
            return Err(FieldError::Invalid {
                field: format!("{field}.uncertainty"),
                reason: format!("{uncertainty} is negative"),
            });
        }
        Ok(Confidence { value, source: msg.source.clone(), points: msg.points, uncertainty })
    }
}

fn optional_confidence(msg: Option<&ConfidenceMsg>, field: &str) -> Result<Option<Confidence>, FieldError> {
    msg.map(|c| Confidence::from_msg(c, field)).transpose()
}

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
                    confidence: Some(f.confidence.to_msg()),
                })
                .collect(),
            contact_centre: self.contact_centre.coords.into(),
            tangent: self.tangent.map(|t| t.into_inner().into()),
            tip: self.tip.map(|p| p.coords.into()),
            half_width: self.half_width,
            shape: Some(self.shape),
            confidence: Some(ElementConfidenceMsg {
                axis: self.confidence.axis.to_msg(),
                contact_centre: self.confidence.contact_centre.to_msg(),
                tangent: self.confidence.tangent.as_ref().map(Confidence::to_msg),
                tip: self.confidence.tip.as_ref().map(Confidence::to_msg),
            }),
        }
    }

    /// The elements `msg` carries for `function`, every number checked; `field` names the object
    /// in errors (`tool`).
    pub fn from_msg(
        msg: &ObjectElementsMsg,
        function: AffordanceLabel,
        field: &str,
    ) -> Result<ObjectElements, FieldError> {
        let shape = msg.shape.unwrap_or(if msg.faces.len() == 2 { ContactShape::Pair } else { ContactShape::Face });
        let faceless = matches!(shape, ContactShape::Extent | ContactShape::Blade);
        if msg.faces.len() > 2 || (msg.faces.is_empty() && !faceless) {
            return Err(FieldError::Invalid {
                field: format!("{field}.faces"),
                reason: format!("expected 1 or 2 contact faces, found {}", msg.faces.len()),
            });
        }
        let mut faces = Vec::with_capacity(msg.faces.len());
        for (i, f) in msg.faces.iter().enumerate() {
            let at = |name: &str| format!("{field}.faces[{i}].{name}");
            faces.push(ContactFace {
                centroid: fields::point(f.centroid, &at("centroid"))?,
                normal: fields::direction(f.normal, &at("normal"))?,
                point_count: f.point_count,
                confidence: optional_confidence(f.confidence.as_ref(), &at("confidence"))?
                    .unwrap_or_else(|| Confidence::given("message")),
            });
        }
        let grasp_centroid = match msg.grasp_centroid {
            Some(g) => Some(fields::point(g, &format!("{field}.grasp_centroid"))?),
            None => None,
        };
        let confidence = match &msg.confidence {
            Some(c) => ElementConfidence {
                axis: Confidence::from_msg(&c.axis, &format!("{field}.confidence.axis"))?,
                contact_centre: Confidence::from_msg(&c.contact_centre, &format!("{field}.confidence.contact_centre"))?,
                tangent: optional_confidence(c.tangent.as_ref(), &format!("{field}.confidence.tangent"))?,
                tip: optional_confidence(c.tip.as_ref(), &format!("{field}.confidence.tip"))?,
            },
            None => ElementConfidence::given(),
        };
        let half_width = match msg.half_width {
            Some(h) => {
                let h = fields::finite(h, &format!("{field}.half_width"))?;
                if h < 0.0 {
                    return Err(FieldError::Invalid {
                        field: format!("{field}.half_width"),
                        reason: format!("{h} m is negative"),
                    });
                }
                Some(h)
            }
            None => None,
        };
        Ok(ObjectElements {
            function,
            centroid: fields::point(msg.centroid, &format!("{field}.centroid"))?,
            grasp_centroid,
            axis: fields::direction(msg.axis, &format!("{field}.axis"))?,
            faces,
            contact_centre: fields::point(msg.contact_centre, &format!("{field}.contact_centre"))?,
            tangent: msg.tangent.map(|t| fields::direction(t, &format!("{field}.tangent"))).transpose()?,
            tip: msg.tip.map(|t| fields::point(t, &format!("{field}.tip"))).transpose()?,
            half_width,
            shape,
            confidence,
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
    let face = |c: [f64; 3], n: [f64; 3]| FaceMsg { centroid: c, normal: n, point_count: 25, confidence: None };
    let msg = GeometricElementsMsg {
        function,
        tool: ObjectElementsMsg {
            centroid: [0.2, 0.0, 0.3],
            grasp_centroid: Some([0.15, 0.0, 0.3]),
            axis: [1.0, 0.0, 0.0],
            faces: vec![face([0.32, 0.05, 0.3], tool_normal)],
            contact_centre: [0.32, 0.05, 0.3],
            tangent: None,
            tip: None,
            half_width: None,
            shape: None,
            confidence: None,
        },
        part: ObjectElementsMsg {
            centroid: [0.5, 0.0, 0.0],
            grasp_centroid: None,
            axis: [0.0, 0.0, 1.0],
            faces: vec![face([0.5, 0.0, 0.02], [0.0, 0.0, 1.0])],
            contact_centre: [0.5, 0.0, 0.02],
            tangent: None,
            tip: None,
            half_width: None,
            shape: None,
            confidence: None,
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
        let mut elements = ObjectElements::from_faces(
            AffordanceLabel::Screw,
            Point3::new(0.1, 0.2, 0.3),
            Some(Point3::new(0.0, 0.2, 0.3)),
            Unit::new_normalize(Vector3::new(1.0, 0.0, 0.0)),
            vec![
                ContactFace::new(Point3::new(0.2, 0.21, 0.3), Vector3::y_axis(), 9),
                ContactFace::new(Point3::new(0.2, 0.19, 0.3), -Vector3::y_axis(), 8),
            ],
        );
        assert_eq!(elements.contact_centre, Point3::new(0.2, 0.2, 0.3));
        elements.tangent = Some(Vector3::y_axis());
        elements.tip = Some(Point3::new(0.25, 0.2, 0.3));
        elements.half_width = Some(0.01);
        elements.confidence.tangent =
            Some(Confidence { value: 0.9, source: "face pair centroids".into(), points: 17, uncertainty: 2.5 });
        let back = ObjectElements::from_msg(&elements.to_msg(), AffordanceLabel::Screw, "tool").unwrap();
        assert_eq!(back, elements);
    }

    #[test]
    fn bad_numbers_name_their_field() {
        let mut msg = ObjectElementsMsg {
            centroid: [0.0; 3],
            grasp_centroid: None,
            axis: [0.0, 0.0, f64::NAN],
            faces: vec![FaceMsg { centroid: [0.0; 3], normal: [0.0, 0.0, 1.0], point_count: 3, confidence: None }],
            contact_centre: [0.0; 3],
            tangent: None,
            tip: None,
            half_width: None,
            shape: None,
            confidence: None,
        };
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Hammer, "tool").unwrap_err();
        assert_eq!(err, FieldError::NonFinite { field: "tool.axis".into() });
        msg.axis = [0.0, 0.0, 1.0];
        msg.faces[0].normal = [0.0; 3];
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Hammer, "part").unwrap_err();
        assert_eq!(err, FieldError::ZeroLength { field: "part.faces[0].normal".into() });
        msg.faces[0].normal = [0.0, 0.0, 1.0];
        msg.faces[0].confidence =
            Some(ConfidenceMsg { value: 1.5, source: "face plane".into(), points: 3, uncertainty: 1.0 });
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Hammer, "part").unwrap_err();
        assert!(
            matches!(err, FieldError::Invalid { ref field, .. } if field == "part.faces[0].confidence.value"),
            "{err}"
        );
        msg.faces.clear();
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Hammer, "part").unwrap_err();
        assert!(matches!(err, FieldError::Invalid { ref field, .. } if field == "part.faces"), "{err}");
        // A faceless region is fine where its shape says so (a slot seen only as an extent).
        msg.shape = Some(ContactShape::Extent);
        msg.tangent = Some([1.0, 0.0, 0.0]);
        assert!(ObjectElements::from_msg(&msg, AffordanceLabel::Screw, "part").is_ok());
        msg.half_width = Some(-0.01);
        let err = ObjectElements::from_msg(&msg, AffordanceLabel::Screw, "part").unwrap_err();
        assert!(matches!(err, FieldError::Invalid { ref field, .. } if field == "part.half_width"), "{err}");
    }
}
