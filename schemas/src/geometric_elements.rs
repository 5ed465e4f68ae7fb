//! `cellflow/GeometricElements`: the key geometric elements (thesis §5.2.3, eqs. 5.26–5.35) of a
//! held tool and a part for one functional affordance, as a JSON payload of `cellflow/Structured`.
//! `manipulation/geometry` produces it, `manipulation/contact-pose` attaches the contact solution,
//! `manipulation/trajectory` plans from it; an affordance model can produce it as well.
//!
//! Everything is in the world frame; vectors are `[x, y, z]`, poses [`PoseMsg`]. The conversion
//! to the algorithm types checks every number (`cellflow_manipulation::geometry`, with the
//! readers of [`crate::fields`]).

use serde::{Deserialize, Serialize};

use crate::affordance::AffordanceLabel;
use crate::fields::PoseMsg;

/// One contact face: centroid (eq. 5.31) and outward unit normal (eqs. 5.33, 5.34).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceMsg {
    pub centroid: [f64; 3],
    pub normal: [f64; 3],
    pub point_count: usize,
}

/// The elements of one object (a tool or a part).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectElementsMsg {
    /// Centroid of the whole object (eq. 5.27).
    pub centroid: [f64; 3],
    /// Centroid of the `grasp` points, when the object has any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grasp_centroid: Option<[f64; 3]>,
    /// Principal axis (eqs. 5.28–5.30), from the handle towards the contact area.
    pub axis: [f64; 3],
    /// One or two contact faces (eq. 5.26).
    pub faces: Vec<FaceMsg>,
    /// Midpoint of the contact faces (eq. 5.32).
    pub contact_centre: [f64; 3],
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
