//! One tool-use motion, end to end: contact pose ([`crate::contact`]) → approach → movement
//! affordance (Algorithm 1 or 2) → retreat, turned from tool poses into TCP poses with the grasp
//! offset. This is what the `manipulation/trajectory` operator runs per message.
//!
//! The motion starts where the tool was observed (the arm has not moved since), comes to a
//! stand-off `standoff` metres before the pre-contact pose along the direction into the part,
//! and closes in. A straight movement starts at pre-contact (a hammer stroke crosses the gap);
//! a circular one first slides onto the part (pre-contact → contact) and turns there. The
//! retreat leaves straight out of the part.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::contact::{self, ContactPose, ContactPoseError, ScrewMode};
use crate::geometry::message::SceneElements;
use crate::geometry::{AffordanceLabel, ObjectElements};
use crate::trajectory::{self, CircleMove, StraightMove, Trajectory, TrajectoryError};

/// The default limit on a part's tilt from the world's vertical: Algorithms 1 and 2 follow the
/// part's axis up to this, a part tilted further is refused (parts sit tilted by 10° and more).
pub const DEFAULT_MAX_TILT_DEG: f64 = 20.0;
/// The default confidence below which an element refuses the contact.
pub const DEFAULT_MIN_CONFIDENCE: f64 = 0.5;

/// The movement affordance (§5.2.4): `straight` for hammering, `circle` for screwing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Movement {
    Straight,
    Circle,
}

impl Movement {
    /// The thesis' pairing: hammer → straight, screw → circle.
    pub fn for_function(function: AffordanceLabel) -> Movement {
        if function == AffordanceLabel::Screw { Movement::Circle } else { Movement::Straight }
    }

    pub fn from_name(name: &str) -> Option<Movement> {
        match name {
            "straight" => Some(Movement::Straight),
            "circle" => Some(Movement::Circle),
            _ => None,
        }
    }
}

/// Parameters of one motion (m, m/s, degrees).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskParams {
    /// `None`: the thesis' pairing with the function.
    pub movement: Option<Movement>,
    pub screw_mode: ScrewMode,
    /// Pre-contact gap for hammering (≈ 5 cm, Fig. 5.4(b)).
    pub hammer_gap: f64,
    /// Pre-contact clearance along the part axis for screwing.
    pub screw_clearance: f64,
    /// Algorithm 1's d: how far past the part's contact centre the straight stroke aims.
    pub drive_depth: f64,
    /// Algorithm 2's θ_max.
    pub circle_angle_deg: f64,
    /// v_in of the movement.
    pub speed: f64,
    /// Speed of the approach and retreat.
    pub approach_speed: f64,
    /// Length of the final straight approach into pre-contact.
    pub standoff: f64,
    /// Length of the retreat.
    pub retreat: f64,
    /// A part whose axis is tilted more than this (degrees) from the vertical is refused.
    pub max_tilt_deg: f64,
    /// Elements with a lower confidence refuse the contact ([`contact::check_confidence`]).
    pub min_confidence: f64,
}

impl Default for TaskParams {
    fn default() -> TaskParams {
        TaskParams {
            movement: None,
            screw_mode: ScrewMode::Across,
            hammer_gap: contact::HAMMER_GAP_M,
            screw_clearance: contact::SCREW_CLEARANCE_M,
            drive_depth: 0.01,
            circle_angle_deg: trajectory::CIRCLE_DEFAULT_ANGLE_DEG,
            speed: 0.1,
            approach_speed: 0.1,
            standoff: 0.05,
            retreat: 0.05,
            max_tilt_deg: DEFAULT_MAX_TILT_DEG,
            min_confidence: DEFAULT_MIN_CONFIDENCE,
        }
    }
}

/// Why no motion could be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TaskError {
    #[error("contact pose: {0}")]
    ContactPose(#[from] ContactPoseError),
    #[error("trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    /// The movement follows the part's axis only within a tilt limit.
    #[error("the part axis is tilted {tilt_deg:.1}° from the vertical, more than the {max_deg}° the movement follows")]
    PartAxisTilted { tilt_deg: f64, max_deg: f64 },
    #[error("`{0}` has no movement affordance (expected hammer or screw)")]
    NotFunctional(AffordanceLabel),
}

/// The movement affordance as planned: the inputs Algorithm 1 or 2 was run with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    /// Algorithm 1 from the pre-contact pose: steps along `direction`, ending at `target` (c′).
    Straight { direction: Unit<Vector3<f64>>, target: Point3<f64> },
    /// Algorithm 2 at contact about `centre`: the tool poses it starts from and ends at (the
    /// turn they differ by is the one the tool makes).
    Circle { centre: Point3<f64>, start: Isometry3<f64>, end: Isometry3<f64> },
}

/// A planned motion: the contact solution and the TCP trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedMotion {
    pub contact: ContactPose,
    pub action: Action,
    /// `world_from_tcp` waypoints.
    pub tcp_trajectory: Trajectory,
    /// The same motion as tool poses (`world_from_tool`), for display and tests.
    pub tool_trajectory: Trajectory,
}

/// Solves the contact pose of `function` (hammer or screw) with the gaps of `params`: the first
/// half of [`plan`], which `manipulation/contact-pose` runs on its own.
pub fn solve_contact(
    function: AffordanceLabel,
    tool: &ObjectElements,
    part: &ObjectElements,
    params: &TaskParams,
) -> Result<ContactPose, TaskError> {
    if !function.is_functional() {
        return Err(TaskError::NotFunctional(function));
    }
    contact::check_confidence(function, tool, part, params.screw_mode, params.min_confidence)?;
    match function {
        AffordanceLabel::Hammer => Ok(contact::hammer(tool, part, params.hammer_gap)?),
        AffordanceLabel::Screw => Ok(contact::screw(tool, part, params.screw_mode, params.screw_clearance)?),
        other => Err(TaskError::NotFunctional(other)),
    }
}

/// Plans the whole motion for `function` with the tool observed while the TCP was at
/// `world_from_tcp_observed`: [`solve_contact`], then [`plan_from_contact`].
pub fn plan(
    function: AffordanceLabel,
    tool: &ObjectElements,
    part: &ObjectElements,
    world_from_tcp_observed: &Isometry3<f64>,
    params: &TaskParams,
) -> Result<PlannedMotion, TaskError> {
    let contact = solve_contact(function, tool, part, params)?;
    plan_from_contact(function, tool, part, contact, world_from_tcp_observed, params)
}

/// Plans the motion for decoded `cellflow/GeometricElements`: through the contact solved
/// upstream when the message carries one (`manipulation/contact-pose`), else [`plan`] solves it
/// with the gaps of `params`.
pub fn plan_for_elements(elements: &SceneElements, params: &TaskParams) -> Result<PlannedMotion, TaskError> {
    let SceneElements { function, tool, part, world_from_tcp_observed, contact } = elements;
    match contact {
        Some((pre_contact, at_contact)) => {
            let contact = ContactPose::from_tool_poses(tool, *pre_contact, *at_contact);
            plan_from_contact(*function, tool, part, contact, world_from_tcp_observed, params)
        }
        None => plan(*function, tool, part, world_from_tcp_observed, params),
    }
}

/// Plans the motion through a given contact solution (e.g. one `manipulation/contact-pose`
/// solved): approach, movement affordance, retreat, as TCP poses.
pub fn plan_from_contact(
    function: AffordanceLabel,
    tool: &ObjectElements,
    part: &ObjectElements,
    contact: ContactPose,
    world_from_tcp_observed: &Isometry3<f64>,
    params: &TaskParams,
) -> Result<PlannedMotion, TaskError> {
    // The drive direction is into the part along its axis, for both movements; a part tilted
    // beyond the limit is refused rather than followed.
    if !function.is_functional() {
        return Err(TaskError::NotFunctional(function));
    }
    let tilt_deg = part.axis.z.clamp(-1.0, 1.0).acos().to_degrees();
    if !(tilt_deg <= params.max_tilt_deg) {
        return Err(TaskError::PartAxisTilted { tilt_deg, max_deg: params.max_tilt_deg });
    }
    let into_part = -part.axis.into_inner();
    let observed_tool =
        Isometry3::from_parts(Translation3::from(tool.contact_centre.coords), UnitQuaternion::identity());
    let approach =
        trajectory::approach(&observed_tool, &contact.pre_contact, &into_part, params.standoff, params.approach_speed)?;
    let movement = params.movement.unwrap_or(Movement::for_function(function));
    let (planned, action) = match movement {
        Movement::Straight => {
            let stroke = StraightMove {
                target_centre: part.contact_centre,
                direction: into_part,
                distance: params.drive_depth,
                speed: params.speed,
            };
            let path = trajectory::straight(&contact.pre_contact, &stroke)?;
            let direction = Unit::try_new(into_part, 1e-12).ok_or(TrajectoryError::ZeroDirection)?;
            (
                Action::Straight {
                    direction,
                    target: part.contact_centre + direction.into_inner() * params.drive_depth,
                },
                path,
            )
        }
        Movement::Circle => {
            let slide_on = trajectory::linear(&contact.pre_contact, &contact.contact, params.approach_speed)?;
            let turn =
                CircleMove { centre: part.contact_centre, max_angle_deg: params.circle_angle_deg, speed: params.speed };
            let path = trajectory::circle_about(&contact.contact, &turn, &part.axis)?;
            let end = path.last_pose().unwrap_or(contact.contact);
            (Action::Circle { centre: part.contact_centre, start: contact.contact, end }, slide_on.then(path))
        }
    };
    let last = action.last_pose().unwrap_or(contact.pre_contact);
    let out: Vector3<f64> = -into_part;
    let retreat = trajectory::retreat(&last, &out, params.retreat, params.approach_speed)?;
    let tool_trajectory = approach.then(action).then(retreat);
    let tcp_from_tool = trajectory::tcp_from_tool(world_from_tcp_observed, &observed_tool);
    Ok(PlannedMotion {
        contact,
        action: planned,
        tcp_trajectory: trajectory::to_tcp(&tool_trajectory, &tcp_from_tool),
        tool_trajectory,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ContactFace;
    use nalgebra::{Point3, Unit};

    fn unit(x: f64, y: f64, z: f64) -> Unit<Vector3<f64>> {
        Unit::new_normalize(Vector3::new(x, y, z))
    }

    fn hammer_and_nail() -> (ObjectElements, ObjectElements) {
        let face = |c: [f64; 3], n| ContactFace::new(Point3::from(c), n, 25);
        let tool = ObjectElements::from_faces(
            AffordanceLabel::Hammer,
            Point3::new(0.2, 0.0, 0.3),
            Some(Point3::new(0.15, 0.0, 0.3)),
            unit(1.0, 0.0, 0.0),
            vec![face([0.32, 0.05, 0.3], unit(0.0, 1.0, 0.0))],
        );
        let part = ObjectElements::from_faces(
            AffordanceLabel::Hammer,
            Point3::new(0.5, 0.0, 0.0),
            None,
            unit(0.0, 0.0, 1.0),
            vec![face([0.5, 0.0, 0.02], unit(0.0, 0.0, 1.0))],
        );
        (tool, part)
    }

    #[test]
    fn hammering_strokes_down_through_the_nail_head_and_retreats() {
        let (tool, part) = hammer_and_nail();
        let tcp = Isometry3::from_parts(Translation3::new(0.15, 0.0, 0.35), UnitQuaternion::identity());
        let motion = plan(AffordanceLabel::Hammer, &tool, &part, &tcp, &TaskParams::default()).unwrap();
        let tool_path = &motion.tool_trajectory.waypoints;
        // The stroke starts 5 cm above the head; Algorithm 1 ends 1 cm into it: (0.5, 0, 0.01).
        let deepest = tool_path.iter().map(|w| w.position.z).fold(f64::INFINITY, f64::min);
        assert!((deepest - 0.01).abs() < 1e-12);
        assert!(tool_path.iter().any(|w| (w.position - Point3::new(0.5, 0.0, 0.07)).norm() < 1e-12));
        // Ends 5 cm back out above the deepest point.
        assert!((tool_path.last().unwrap().position - Point3::new(0.5, 0.0, 0.06)).norm() < 1e-12);
        // Tool and TCP stay rigidly together: the offset is constant along the path.
        let offset = |i: usize| motion.tcp_trajectory.waypoints[i].pose().inverse() * tool_path[i].pose();
        let first = offset(0);
        for i in 0..tool_path.len() {
            let o = offset(i);
            assert!((o.translation.vector - first.translation.vector).norm() < 1e-12);
        }
    }

    #[test]
    fn a_part_tilted_beyond_the_limit_is_refused() {
        let (tool, mut part) = hammer_and_nail();
        // 26.6° from the vertical, beyond the default 20°.
        part.axis = unit(0.0, 0.5, 1.0);
        let params = TaskParams { movement: Some(Movement::Circle), ..TaskParams::default() };
        let err = plan(AffordanceLabel::Hammer, &tool, &part, &Isometry3::identity(), &params).unwrap_err();
        assert!(matches!(err, TaskError::PartAxisTilted { max_deg: 20.0, .. }), "{err}");
        let lenient = TaskParams { max_tilt_deg: 30.0, ..params };
        assert!(plan(AffordanceLabel::Hammer, &tool, &part, &Isometry3::identity(), &lenient).is_ok());
        let err = plan(AffordanceLabel::Grasp, &tool, &part, &Isometry3::identity(), &params).unwrap_err();
        assert_eq!(err, TaskError::NotFunctional(AffordanceLabel::Grasp));
    }
}
