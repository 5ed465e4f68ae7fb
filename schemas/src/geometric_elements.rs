//! `cellflow/GeometricElements`: the key geometric elements (thesis §5.2.3, eqs. 5.26–5.35) of a
//! held tool and a part for one functional affordance, as a JSON payload of `cellflow/Structured`.
//! `manipulation/geometry` produces it, `manipulation/contact-pose` attaches the contact solution,
//! `manipulation/trajectory` plans from it; an affordance model can produce it as well.
//!
//! Everything is in the world frame; vectors are `[x, y, z]`, poses [`PoseMsg`]. The conversion
//! to the algorithm types checks every number (`cellflow_manipulation::geometry`, with the
//! readers of [`crate::fields`]).
//!
//! Every element may carry a [`ConfidenceMsg`]: how far it can be trusted and the evidence it
//! rests on. A producer that sends none (an older one, a model) is taken at its word.

use serde::{Deserialize, Serialize};

use crate::affordance::AffordanceLabel;
use crate::fields::PoseMsg;

/// How far one element can be trusted: `value` in [0, 1] is the chance that its error is within
/// the element tolerance (5 mm / 5° by default) given its `uncertainty`; `source` says what it was
/// computed from and `points` how many points that was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceMsg {
    pub value: f64,
    pub source: String,
    pub points: usize,
    /// RMS uncertainty: degrees for directions, millimetres for points.
    pub uncertainty: f64,
}

/// One contact face: centroid (eq. 5.31) and outward unit normal (eqs. 5.33, 5.34).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceMsg {
    pub centroid: [f64; 3],
    pub normal: [f64; 3],
    pub point_count: usize,
    /// Confidence in the normal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<ConfidenceMsg>,
}

/// How an object's contact faces hold its contact centre.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactShape {
    /// One face; the contact centre is its centroid (a hammer face, a nail head).
    Face,
    /// Two opposite outer sides of a flat tool, either of which can strike (a spanner's head).
    TwoSides,
    /// Faces that meet at an angle: no single striking face.
    Split,
    /// Two faces either side of the contact centre (eq. 5.32): a jaw, a blade's flats.
    Pair,
    /// Faces around the part's axis (a hexagon head): the centre is where they are equidistant.
    Prism,
    /// One face of a pair was seen: the centre lies the other object's half width in front of it.
    OneSide,
    /// No face resolved: centre and tangent from the extent of the region (a narrow slot).
    Extent,
    /// The thin end of a tool (a flat blade): its tip is the contact point.
    Blade,
}

/// Confidences of an object's elements.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ElementConfidenceMsg {
    pub axis: ConfidenceMsg,
    pub contact_centre: ConfidenceMsg,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tangent: Option<ConfidenceMsg>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<ConfidenceMsg>,
}

/// The elements of one object (a tool or a part).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectElementsMsg {
    /// Centroid of the whole object (eq. 5.27).
    pub centroid: [f64; 3],
    /// Centroid of the `grasp` points, when the object has any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grasp_centroid: Option<[f64; 3]>,
    /// Principal axis (eqs. 5.28–5.30): a tool's from the handle towards the contact area, a
    /// part's out of the part through its functional end.
    pub axis: [f64; 3],
    /// Up to two contact faces (eq. 5.26); none where the region has no resolvable face.
    pub faces: Vec<FaceMsg>,
    /// Midpoint of the contact faces (eq. 5.32).
    pub contact_centre: [f64; 3],
    /// The tangent across the contact faces (eq. 5.35); absent: from the two faces' centroids.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tangent: Option<[f64; 3]>,
    /// The tip of a tool that enters the part along its axis (a screwdriver's blade).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<[f64; 3]>,
    /// The distance from the contact centre to each contact face along the tangent (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub half_width: Option<f64>,
    /// Absent: one face is `face`, two are `pair`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape: Option<ContactShape>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<ElementConfidenceMsg>,
}

/// A solved contact: tool poses (`world_from_tool`) at pre-contact and at contact, and the
/// end-effector (TCP) pose at pre-contact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactMsg {
    pub tool_pre_contact: PoseMsg,
    pub tool_contact: PoseMsg,
    pub tcp_pre_contact: PoseMsg,
}

/// `cellflow/GeometricElements` on the wire: the elements of a held tool and a part for one
/// functional affordance, with the TCP pose at the moment the tool was observed (which fixes
/// the grasp offset). `contact` is set by `manipulation/contact-pose`, absent before it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometricElementsMsg {
    pub function: AffordanceLabel,
    pub tool: ObjectElementsMsg,
    pub part: ObjectElementsMsg,
    pub world_from_tcp_observed: PoseMsg,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<ContactMsg>,
}
