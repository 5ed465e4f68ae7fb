//! The pre-contact pose of a held tool for a functional affordance (thesis §5.2.4, Fig. 5.4):
//! the deterministic solver that an LLM's choice of affordance and parameters feeds.
//!
//! - **hammer**: the tool's contact normal is collinear with and opposite to the part's, with
//!   the tool's contact centre on the part's normal line about 5 cm away; a flat tool (both
//!   sides of a spanner's head seen) strikes with the side facing the part;
//! - **screw**: the tool's two contact faces are matched to the part's (their tangents, eq. 5.35,
//!   aligned) and the tool is perpendicular to the part (a spanner's plane across a bolt's
//!   axis) or, for a screwdriver, along it, its tip (not its blade's middle) on the part's
//!   contact centre. Where only one face of a pair was seen (one jaw of a spanner), the other
//!   object's half width places the contact centre.
//!
//! [`check_confidence`] refuses elements whose confidence is below a threshold, naming the
//! element and its evidence; the solvers themselves take the elements as they are.
//!
//! Frames. The tool's elements are measured in the world while it is held; the *tool frame at
//! observation* has the world's axes and its origin at the tool's contact centre. A solution
//! is `world_from_tool` at pre-contact and at contact, and the rigid motion between the
//! observed and the pre-contact tool, which moves the end effector the same way.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::geometry::{Confidence, ContactFace, ContactShape, GeometryError, ObjectElements};

/// Pre-contact distance between the contact faces for hammering (Fig. 5.4(b): about 5 cm).
pub const HAMMER_GAP_M: f64 = 0.05;
/// Pre-contact distance along the part's axis for screwing, before the tool slides on.
pub const SCREW_CLEARANCE_M: f64 = 0.05;

/// Why no contact pose could be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ContactPoseError {
    /// The geometric elements lack what this affordance needs (e.g. a tangent: two faces).
    #[error("{object}: {source}")]
    Geometry { object: &'static str, source: GeometryError },
    /// Hammering needs exactly one contact face on each object.
    #[error("{object}: hammering needs one contact face, the elements have {found}")]
    NeedOneFace { object: &'static str, found: usize },
    /// Two directions that must span a frame are parallel (e.g. a tool axis along its tangent).
    #[error("{object}: {first} and {second} are parallel, so they do not fix an orientation")]
    ParallelDirections { object: &'static str, first: &'static str, second: &'static str },
    /// A distance parameter is negative or not finite.
    #[error("{what} must be a finite distance >= 0 m, got {value}")]
    BadDistance { what: &'static str, value: f64 },
    /// An element the contact rests on is not trusted enough.
    #[error("{object} {element}: confidence {value:.2} is below {threshold:.2} ({evidence})")]
    LowConfidence { object: &'static str, element: &'static str, value: f64, threshold: f64, evidence: String },
    /// Only one face of a pair was seen, and the other object gives no width to place it by.
    #[error(
        "{object}: one `{element}` face was seen, and the {other} has no half width to place the contact centre by"
    )]
    NoHalfWidth { object: &'static str, element: &'static str, other: &'static str },
}

/// How the tool stands to the part when screwing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ScrewMode {
    /// The tool's plane (handle axis and tangent) is perpendicular to the part's axis: a
    /// spanner on a bolt head (Fig. 5.4(a)).
    #[default]
    Across,
    /// The tool's axis is collinear with the part's and points into it: a screwdriver in a slot.
    Along,
}

impl ScrewMode {
    /// The names graph parameters use.
    pub const NAMES: [&'static str; 2] = ["across", "along"];

    pub fn from_name(name: &str) -> Option<ScrewMode> {
        match name {
            "across" => Some(ScrewMode::Across),
            "along" => Some(ScrewMode::Along),
            _ => None,
        }
    }
}

/// A solved contact: the tool pose before and at contact, and the motion that brings the tool
/// from where it was observed to pre-contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactPose {
    /// `world_from_tool` at pre-contact (the start of the movement affordance's approach).
    pub pre_contact: Isometry3<f64>,
    /// `world_from_tool` at contact (faces touching / tool slid onto the part).
    pub contact: Isometry3<f64>,
    /// `pre_contact · world_from_tool_observed⁻¹`: the rigid motion applied to the held tool.
    pub motion: Isometry3<f64>,
}

impl ContactPose {
    /// The poses that turn the tool by `rotation` and put its observed point `point` at `pre`,
    /// then at `contact`.
    fn placing(
        tool: &ObjectElements,
        point: Point3<f64>,
        rotation: UnitQuaternion<f64>,
        pre: Point3<f64>,
        contact: Point3<f64>,
    ) -> ContactPose {
        // The tool frame's origin is the observed contact centre; `point` sits R·(point − origin)
        // from it after the turn.
        let offset = rotation * (point - tool.contact_centre);
        ContactPose::new(tool, rotation, pre - offset, contact - offset)
    }

    fn new(
        tool: &ObjectElements,
        rotation: UnitQuaternion<f64>,
        pre: Point3<f64>,
        contact: Point3<f64>,
    ) -> ContactPose {
        let pose = |p: Point3<f64>| Isometry3::from_parts(Translation3::from(p.coords), rotation);
        let pre_contact = pose(pre);
        let observed =
            Isometry3::from_parts(Translation3::from(tool.contact_centre.coords), UnitQuaternion::identity());
        ContactPose { pre_contact, contact: pose(contact), motion: pre_contact * observed.inverse() }
    }

    /// A solution given by its two tool poses (as a `cellflow/GeometricElements` message carries
    /// it); the motion follows from where `tool` was observed.
    pub fn from_tool_poses(tool: &ObjectElements, pre_contact: Isometry3<f64>, contact: Isometry3<f64>) -> ContactPose {
        let observed =
            Isometry3::from_parts(Translation3::from(tool.contact_centre.coords), UnitQuaternion::identity());
        ContactPose { pre_contact, contact, motion: pre_contact * observed.inverse() }
    }

    /// The end-effector (TCP) pose at pre-contact, given the TCP pose when the tool was observed:
    /// the tool is rigid in the hand, so the TCP moves by the same motion.
    pub fn end_effector(&self, world_from_tcp_observed: &Isometry3<f64>) -> Isometry3<f64> {
        self.motion * world_from_tcp_observed
    }

    /// The pose of the tool frame in the TCP frame (the grasp offset) for that same observation.
    pub fn tcp_from_tool(&self, world_from_tcp_observed: &Isometry3<f64>) -> Isometry3<f64> {
        self.end_effector(world_from_tcp_observed).inverse() * self.pre_contact
    }
}

fn check_distance(value: f64, what: &'static str) -> Result<(), ContactPoseError> {
    if value.is_finite() && value >= 0.0 { Ok(()) } else { Err(ContactPoseError::BadDistance { what, value }) }
}

/// The face a tool strikes with: its one face, or of a flat tool's two sides the one facing
/// the part (whose outward normal points most towards the part's contact centre).
pub fn striking_face<'a>(tool: &'a ObjectElements, part: &ObjectElements) -> Result<&'a ContactFace, ContactPoseError> {
    match tool.faces.as_slice() {
        [face] => Ok(face),
        [a, b] if tool.shape == ContactShape::TwoSides => {
            let facing = |f: &ContactFace| f.normal.dot(&(part.contact_centre - f.centroid).normalize());
            Ok(if facing(b) > facing(a) { b } else { a })
        }
        other => Err(ContactPoseError::NeedOneFace { object: "tool", found: other.len() }),
    }
}

/// Hammering: rotate the tool by the smallest rotation that makes its striking face's normal
/// opposite to the part's (`R·n_tool = −n_part`), and place that face's centre `gap` metres out
/// along the part's normal from the part's contact centre. The contact pose is the same at gap 0.
pub fn hammer(tool: &ObjectElements, part: &ObjectElements, gap: f64) -> Result<ContactPose, ContactPoseError> {
    check_distance(gap, "hammer gap")?;
    let tool_face = striking_face(tool, part)?.clone();
    let part_face =
        part.single_face().cloned().ok_or(ContactPoseError::NeedOneFace { object: "part", found: part.faces.len() })?;
    let rotation = smallest_rotation(&tool_face.normal, &-part_face.normal);
    let normal = part_face.normal.into_inner();
    Ok(ContactPose::placing(
        tool,
        tool_face.centroid,
        rotation,
        part.contact_centre + normal * gap,
        part.contact_centre,
    ))
}

/// Screwing: match the tool's two faces to the part's (tangent to tangent, either way round) and
/// set the tool across or along the part's axis (`mode`); the contact points coincide at
/// contact, and pre-contact is `clearance` metres out along the part's axis. The tool's contact
/// point is its tip when it goes along the part (a screwdriver), else its contact centre. Of the
/// orientations that satisfy the constraints (the faces can be matched either way, a spanner
/// can lie either face up), the one with the smallest rotation from the observed tool is taken,
/// the first on a tie.
pub fn screw(
    tool: &ObjectElements,
    part: &ObjectElements,
    mode: ScrewMode,
    clearance: f64,
) -> Result<ContactPose, ContactPoseError> {
    check_distance(clearance, "screw clearance")?;
    let tangent =
        |e: &ObjectElements, object| e.tangent().map_err(|source| ContactPoseError::Geometry { object, source });
    let (tool_tangent, part_tangent) = (tangent(tool, "tool")?, tangent(part, "part")?);
    // Tool frame: x = tangent, z = the axis (or the tool plane's normal), y completes it.
    let tool_axis = perpendicular_part(&tool.axis, &tool_tangent).ok_or(ContactPoseError::ParallelDirections {
        object: "tool",
        first: "axis",
        second: "tangent",
    })?;
    let part_axis = perpendicular_part(&part.axis, &part_tangent).ok_or(ContactPoseError::ParallelDirections {
        object: "part",
        first: "axis",
        second: "tangent",
    })?;
    let tool_frame = match mode {
        // Across: the tool plane (tangent, axis) has normal tangent × axis; it goes onto ±part axis.
        ScrewMode::Across => frame(&tool_tangent, &Unit::new_normalize(tool_tangent.cross(&tool_axis))),
        // Along: the tool axis goes onto −part axis (it points from handle to tip, the part's from
        // its body to its contact area).
        ScrewMode::Along => frame(&tool_tangent, &tool_axis),
    };
    let axis_signs: &[f64] = match mode {
        ScrewMode::Across => &[1.0, -1.0],
        ScrewMode::Along => &[-1.0],
    };
    let mut best: Option<UnitQuaternion<f64>> = None;
    for tangent_sign in [1.0, -1.0] {
        for &axis_sign in axis_signs {
            let target = frame(&(part_tangent.scale(tangent_sign)), &(part_axis.scale(axis_sign)));
            let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                target * tool_frame.transpose(),
            ));
            if best.is_none_or(|b| rotation.angle() < b.angle() - 1e-9) {
                best = Some(rotation);
            }
        }
    }
    let rotation = best.expect("at least one candidate");
    let tool_point = match mode {
        ScrewMode::Along => tool.tip.unwrap_or(tool.contact_centre),
        ScrewMode::Across => contact_point(tool, &tool_tangent, part, "tool", "part", 1.0)?,
    };
    let part_point = contact_point(part, &part_tangent, tool, "part", "tool", -1.0)?;
    let up = part.axis.into_inner();
    Ok(ContactPose::placing(tool, tool_point, rotation, part_point + up * clearance, part_point))
}

/// Where an object makes the contact. Its contact centre, except where only one face of a pair
/// was seen ([`ContactShape::OneSide`]): then the centre is the `other` object's half width off
/// that face along the tangent, in front of it for a jaw's inner face (`inward` = 1, the face
/// looks at the centre), behind it for a head's outer face (`inward` = −1).
fn contact_point(
    e: &ObjectElements,
    tangent: &Unit<Vector3<f64>>,
    other: &ObjectElements,
    object: &'static str,
    other_name: &'static str,
    inward: f64,
) -> Result<Point3<f64>, ContactPoseError> {
    if e.shape != ContactShape::OneSide {
        return Ok(e.contact_centre);
    }
    let face = e.faces.first().ok_or(ContactPoseError::NeedOneFace { object, found: 0 })?;
    let half = other.half_width.ok_or(ContactPoseError::NoHalfWidth {
        object,
        element: e.function.name(),
        other: other_name,
    })?;
    let towards = crate::geometry::orient(*tangent, &face.normal);
    Ok(face.centroid + towards.into_inner() * (inward * half))
}

/// What the contact for `function` rests on, each refused below `threshold`: the faces, axes,
/// tangents, contact centres and tip the solver uses, with the unit of each uncertainty.
pub fn check_confidence(
    function: crate::geometry::AffordanceLabel,
    tool: &ObjectElements,
    part: &ObjectElements,
    mode: ScrewMode,
    threshold: f64,
) -> Result<(), ContactPoseError> {
    let check = |object: &'static str, element: &'static str, c: Option<&Confidence>, unit: &str| match c {
        Some(c) if c.value < threshold => Err(ContactPoseError::LowConfidence {
            object,
            element,
            value: c.value,
            threshold,
            evidence: c.evidence(unit),
        }),
        _ => Ok(()),
    };
    if function == crate::geometry::AffordanceLabel::Hammer {
        if let Ok(face) = striking_face(tool, part) {
            check("tool", "striking face normal", Some(&face.confidence), "°")?;
        }
        if let Some(face) = part.single_face() {
            check("part", "face normal", Some(&face.confidence), "°")?;
        }
        check("part", "contact centre", Some(&part.confidence.contact_centre), " mm")?;
        return check("tool", "contact centre", Some(&tool.confidence.contact_centre), " mm");
    }
    check("tool", "tangent", tool.confidence.tangent.as_ref(), "°")?;
    check("part", "tangent", part.confidence.tangent.as_ref(), "°")?;
    check("tool", "axis", Some(&tool.confidence.axis), "°")?;
    check("part", "axis", Some(&part.confidence.axis), "°")?;
    match (mode, tool.tip.is_some()) {
        (ScrewMode::Along, true) => check("tool", "tip", tool.confidence.tip.as_ref(), " mm")?,
        _ => check("tool", "contact centre", Some(&tool.confidence.contact_centre), " mm")?,
    }
    check("part", "contact centre", Some(&part.confidence.contact_centre), " mm")
}

/// The component of `v` perpendicular to `reference`, normalised; `None` if `v` is along it.
fn perpendicular_part(v: &Unit<Vector3<f64>>, reference: &Unit<Vector3<f64>>) -> Option<Unit<Vector3<f64>>> {
    let rest = v.into_inner() - reference.into_inner() * v.dot(reference);
    Unit::try_new(rest, 1e-6)
}

/// The rotation matrix with columns x, z × x, z for orthonormal x and z.
fn frame(x: &Vector3<f64>, z: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::from_columns(&[*x, z.cross(x), *z])
}

/// The smallest rotation taking unit `from` onto unit `to`, including the antiparallel case
/// (a half turn about an axis perpendicular to `from`).
pub fn smallest_rotation(from: &Unit<Vector3<f64>>, to: &Unit<Vector3<f64>>) -> UnitQuaternion<f64> {
    let cross = from.cross(to);
    let dot = from.dot(to).clamp(-1.0, 1.0);
    match Unit::try_new(cross, 1e-12) {
        Some(axis) => UnitQuaternion::from_axis_angle(&axis, cross.norm().atan2(dot)),
        None if dot > 0.0 => UnitQuaternion::identity(),
        None => {
            // Any axis perpendicular to `from`: cross it with the world axis it is least along.
            let least = if from.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(from.cross(&least)), std::f64::consts::PI)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::AffordanceLabel;

    const TOL: f64 = 1e-12;

    fn unit(x: f64, y: f64, z: f64) -> Unit<Vector3<f64>> {
        Unit::new_normalize(Vector3::new(x, y, z))
    }

    fn face(c: [f64; 3], n: Unit<Vector3<f64>>) -> ContactFace {
        ContactFace::new(Point3::from(c), n, 25)
    }

    fn elements(function: AffordanceLabel, axis: Unit<Vector3<f64>>, faces: Vec<ContactFace>) -> ObjectElements {
        let centre = match faces.as_slice() {
            [a, b] => Point3::from((a.centroid.coords + b.centroid.coords) / 2.0),
            _ => faces[0].centroid,
        };
        ObjectElements::from_faces(function, centre, None, axis, faces)
    }

    fn assert_quat(actual: &UnitQuaternion<f64>, wxyz: [f64; 4]) {
        let e = nalgebra::Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
        let a = actual.quaternion();
        let d = (a.coords - e.coords).norm().min((a.coords + e.coords).norm());
        assert!(d < TOL, "expected {e:?}, got {a:?}");
    }

    fn assert_point(actual: &Isometry3<f64>, p: [f64; 3]) {
        assert!((actual.translation.vector - Vector3::from(p)).norm() < TOL, "expected {p:?}, got {actual:?}");
    }

    #[test]
    fn hammer_face_is_opposite_to_the_nail_head_5_cm_above() {
        // Tool: a hammer lying along +x, its face at (0.32, 0.05, 0) facing +y. Part: a nail head
        // at (0.5, 0, 0.02) facing +z. R·(+y) = −z: the smallest such rotation is −90° about x,
        // quaternion (cos 45°, −sin 45°, 0, 0); the face centre goes to (0.5, 0, 0.02 + 0.05).
        let tool =
            elements(AffordanceLabel::Hammer, unit(1.0, 0.0, 0.0), vec![face([0.32, 0.05, 0.0], unit(0.0, 1.0, 0.0))]);
        let part =
            elements(AffordanceLabel::Hammer, unit(0.0, 0.0, 1.0), vec![face([0.5, 0.0, 0.02], unit(0.0, 0.0, 1.0))]);
        let pose = hammer(&tool, &part, HAMMER_GAP_M).unwrap();
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert_quat(&pose.pre_contact.rotation, [h, -h, 0.0, 0.0]);
        assert_point(&pose.pre_contact, [0.5, 0.0, 0.07]);
        assert_point(&pose.contact, [0.5, 0.0, 0.02]);
        // The defining properties: collinear, opposite normals; 5 cm apart along the part normal.
        let moved_normal = pose.pre_contact.rotation * tool.faces[0].normal;
        assert!((moved_normal.into_inner() + part.faces[0].normal.into_inner()).norm() < TOL);
        // The motion carries the observed tool face centre to the pre-contact position.
        let moved_centre = pose.motion * tool.contact_centre;
        assert!((moved_centre - Point3::new(0.5, 0.0, 0.07)).norm() < TOL);
    }

    #[test]
    fn end_effector_moves_with_the_tool() {
        let tool =
            elements(AffordanceLabel::Hammer, unit(1.0, 0.0, 0.0), vec![face([0.32, 0.05, 0.0], unit(0.0, 1.0, 0.0))]);
        let part =
            elements(AffordanceLabel::Hammer, unit(0.0, 0.0, 1.0), vec![face([0.5, 0.0, 0.02], unit(0.0, 0.0, 1.0))]);
        let pose = hammer(&tool, &part, HAMMER_GAP_M).unwrap();
        // The TCP held the hammer 0.2 m behind its face along −x, gripper pointing down.
        let tcp_observed = Isometry3::from_parts(
            Translation3::new(0.12, 0.05, 0.0),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        );
        let tcp_pre = pose.end_effector(&tcp_observed);
        // Tool-in-hand offset is the same before and after the motion.
        let before = tcp_observed.inverse()
            * Isometry3::from_parts(Translation3::new(0.32, 0.05, 0.0), UnitQuaternion::identity());
        let after = pose.tcp_from_tool(&tcp_observed);
        assert!((before.translation.vector - after.translation.vector).norm() < TOL);
        assert!(before.rotation.angle_to(&after.rotation) < 1e-9);
        // −90° about x maps the offset (−0.2, 0, 0) to itself: the TCP sits 0.2 m along −x.
        assert_point(&tcp_pre, [0.3, 0.0, 0.07]);
    }

    #[test]
    fn hammer_needs_single_faces_and_a_sane_gap() {
        let one = elements(AffordanceLabel::Hammer, unit(1.0, 0.0, 0.0), vec![face([0.0; 3], unit(0.0, 1.0, 0.0))]);
        let two = elements(
            AffordanceLabel::Hammer,
            unit(1.0, 0.0, 0.0),
            vec![face([0.0, 0.0, 0.01], unit(0.0, 0.0, 1.0)), face([0.0, 0.0, -0.01], unit(0.0, 0.0, -1.0))],
        );
        assert_eq!(hammer(&two, &one, 0.05).unwrap_err(), ContactPoseError::NeedOneFace { object: "tool", found: 2 });
        assert!(matches!(hammer(&one, &one, -0.01), Err(ContactPoseError::BadDistance { .. })));
        // Antiparallel normals already: no rotation needed.
        let down = elements(AffordanceLabel::Hammer, unit(1.0, 0.0, 0.0), vec![face([0.0; 3], unit(0.0, -1.0, 0.0))]);
        assert!(hammer(&down, &one, 0.05).unwrap().pre_contact.rotation.angle() < TOL);
        // Parallel normals: a half turn.
        assert!((hammer(&one, &one, 0.05).unwrap().pre_contact.rotation.angle() - std::f64::consts::PI).abs() < TOL);
    }

    /// A spanner lying flat (plane z = 0), handle towards −x from jaws at (0.2, 0, 0) whose faces
    /// face ±y: tangent ±y, axis +x (handle to jaws).
    fn spanner() -> ObjectElements {
        elements(
            AffordanceLabel::Screw,
            unit(1.0, 0.0, 0.0),
            vec![face([0.2, 0.012, 0.0], unit(0.0, -1.0, 0.0)), face([0.2, -0.012, 0.0], unit(0.0, 1.0, 0.0))],
        )
    }

    /// A bolt standing at (0.5, 0.1) with its head centre at z = 0.03, axis +z, head flats facing
    /// ±(cos 30°, sin 30°, 0).
    fn bolt() -> ObjectElements {
        let (c, s) = (30f64.to_radians().cos(), 0.5);
        elements(
            AffordanceLabel::Screw,
            unit(0.0, 0.0, 1.0),
            vec![
                face([0.5 + 0.01 * c, 0.1 + 0.01 * s, 0.03], unit(c, s, 0.0)),
                face([0.5 - 0.01 * c, 0.1 - 0.01 * s, 0.03], unit(-c, -s, 0.0)),
            ],
        )
    }

    #[test]
    fn spanner_goes_across_the_bolt() {
        // Tangents: tool +y (from face 1 at y = +0.012 to face 2), part +(cos 30°, sin 30°, 0). The
        // spanner plane (normal ±z) is already across the bolt axis, so only a turn about z is
        // needed: +y → +(cos 30°, sin 30°) is −60°, +y → −(cos 30°, sin 30°) is +120°; the
        // smaller wins: quaternion (cos 30°, 0, 0, −sin 30°). Pre-contact 5 cm above the head.
        let pose = screw(&spanner(), &bolt(), ScrewMode::Across, SCREW_CLEARANCE_M).unwrap();
        assert_quat(&pose.pre_contact.rotation, [0.8660254037844387, 0.0, 0.0, -0.5]);
        assert_point(&pose.pre_contact, [0.5, 0.1, 0.08]);
        assert_point(&pose.contact, [0.5, 0.1, 0.03]);
        // Defining properties: tangents collinear, handle perpendicular to the bolt axis.
        let r = pose.contact.rotation;
        let t_tool = r * spanner().tangent().unwrap();
        assert!(t_tool.cross(&bolt().tangent().unwrap()).norm() < TOL);
        assert!((r * spanner().axis).dot(&bolt().axis).abs() < TOL);
    }

    #[test]
    fn spanner_held_upright_is_laid_across_the_bolt() {
        // The spanner observed standing in the plane y = 0 (jaw faces ±z, handle +x): tangent ±z.
        let upright = elements(
            AffordanceLabel::Screw,
            unit(1.0, 0.0, 0.0),
            vec![face([0.2, 0.0, 0.012], unit(0.0, 0.0, -1.0)), face([0.2, 0.0, -0.012], unit(0.0, 0.0, 1.0))],
        );
        let pose = screw(&upright, &bolt(), ScrewMode::Across, SCREW_CLEARANCE_M).unwrap();
        let r = pose.contact.rotation;
        assert!((r * upright.tangent().unwrap()).cross(&bolt().tangent().unwrap()).norm() < 1e-9);
        assert!((r * upright.axis).dot(&bolt().axis).abs() < 1e-9);
    }

    #[test]
    fn screwdriver_goes_along_the_screw() {
        // A screwdriver pointing down (axis −z, handle to tip), blade flats facing ±x (tangent +x);
        // a slotted screw with axis +z and slot walls facing ±(cos 30°, sin 30°, 0). The tool axis
        // already points into the screw; the tangent turns +30° about z: (cos 15°, 0, 0, sin 15°).
        let driver = elements(
            AffordanceLabel::Screw,
            unit(0.0, 0.0, -1.0),
            vec![face([0.002, 0.0, 0.0], unit(1.0, 0.0, 0.0)), face([-0.002, 0.0, 0.0], unit(-1.0, 0.0, 0.0))],
        );
        let pose = screw(&driver, &bolt(), ScrewMode::Along, 0.02).unwrap();
        assert_quat(&pose.pre_contact.rotation, [0.9659258262890683, 0.0, 0.0, 0.25881904510252074]);
        assert_point(&pose.pre_contact, [0.5, 0.1, 0.05]);
    }

    #[test]
    fn screw_needs_two_faces_and_a_frame() {
        let one = elements(AffordanceLabel::Screw, unit(0.0, 0.0, 1.0), vec![face([0.0; 3], unit(0.0, 0.0, 1.0))]);
        let err = screw(&spanner(), &one, ScrewMode::Across, 0.05).unwrap_err();
        assert!(
            matches!(
                err,
                ContactPoseError::Geometry { object: "part", source: GeometryError::NeedTwoFaces { found: 1, .. } }
            ),
            "{err}"
        );
        // A tool whose axis lies along its tangent fixes no plane.
        let mut bad = spanner();
        bad.axis = unit(0.0, 1.0, 0.0);
        let err = screw(&bad, &bolt(), ScrewMode::Across, 0.05).unwrap_err();
        assert!(matches!(err, ContactPoseError::ParallelDirections { object: "tool", .. }), "{err}");
    }

    #[test]
    fn smallest_rotation_handles_every_case() {
        for (a, b) in [
            (unit(1.0, 0.0, 0.0), unit(0.0, 1.0, 0.0)),
            (unit(1.0, 2.0, 3.0), unit(-3.0, 0.5, 1.0)),
            (unit(1.0, 0.0, 0.0), unit(-1.0, 0.0, 0.0)),
            (unit(0.0, 0.0, 1.0), unit(0.0, 0.0, -1.0)),
            (unit(0.3, 0.4, 0.5), unit(0.3, 0.4, 0.5)),
        ] {
            let r = smallest_rotation(&a, &b);
            assert!(((r * a).into_inner() - b.into_inner()).norm() < 1e-12, "{a:?} -> {b:?}");
            assert!((r.angle() - a.cross(&b).norm().atan2(a.dot(&b))).abs() < 1e-12);
        }
    }
}
