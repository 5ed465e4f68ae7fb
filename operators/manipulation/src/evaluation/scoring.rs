//! Stage scores of one sample (thesis Table 5.4's grasp, contact and operate), from what the
//! back end planned and the ground truth, with the tolerances of 5 mm and 5°.
//!
//! - **grasp**: the tool axis is within 5° of the true handle direction and the grasp point
//!   lies within 5 mm of the true handle;
//! - **contact**: the contact pose, applied to the *true* tool, puts its functional point within
//!   5 mm of the part's true functional point and its functional directions within 5° of where
//!   the task needs them (hammer: striking normal opposite the part axis; spanner: plane normal
//!   along the bolt axis and jaw tangent on one of the hexagon's face pairs; screwdriver: axis
//!   into the screw and blade tangent across the slot);
//! - **operate**: a motion was planned and its movement (Algorithm 1's stroke, Algorithm 2's
//!   turn) follows the true part axis within 5° through the true functional point within 5 mm.
//!
//! Each stage is scored on its own, as Table 5.4 does (a wrong contact can still operate along
//! the right axis).

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use super::tasks::{Sample, Task};
use crate::contact::ContactPose;
use crate::geometry::ObjectElements;
use crate::task::{Action, PlannedMotion};

/// Tolerances of a stage check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    pub distance_m: f64,
    pub angle_deg: f64,
}

impl Default for Tolerance {
    fn default() -> Tolerance {
        Tolerance { distance_m: 0.005, angle_deg: 5.0 }
    }
}

/// The worst error of one stage: a distance (mm) and an angle (degrees); `None` where the
/// stage produced nothing to measure (a refusal).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageError {
    pub mm: f64,
    pub deg: f64,
}

impl StageError {
    pub fn passes(&self, tolerance: &Tolerance) -> bool {
        self.mm <= tolerance.distance_m * 1000.0 && self.deg <= tolerance.angle_deg
    }
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize().dot(&b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The angle between two lines (directions up to sign).
fn line_angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let d = angle_deg(a, b);
    d.min(180.0 - d)
}

fn distance_to_line(p: &Point3<f64>, origin: &Point3<f64>, direction: &Vector3<f64>) -> f64 {
    let d = direction.normalize();
    let v = p - origin;
    (v - d * v.dot(&d)).norm()
}

/// Grasp: the estimated handle direction and grasp point against the truth.
pub fn grasp_error(sample: &Sample, tool: &ObjectElements) -> Option<StageError> {
    let grasp = tool.grasp_centroid?;
    let local = sample.tool.world_from_tool.inverse() * grasp;
    Some(StageError { mm: sample.tool.handle.distance(&local) * 1000.0, deg: angle_deg(&tool.axis, &sample.tool.axis) })
}

/// The rigid motion that takes the observed tool to its pose at contact.
fn contact_motion(tool: &ObjectElements, contact: &ContactPose) -> Isometry3<f64> {
    let observed = Isometry3::from_parts(Translation3::from(tool.contact_centre.coords), UnitQuaternion::identity());
    contact.contact * observed.inverse()
}

/// Contact: the true tool moved by the solved contact, against what the task needs.
pub fn contact_error(sample: &Sample, tool: &ObjectElements, contact: &ContactPose) -> StageError {
    let motion = contact_motion(tool, contact);
    let part = &sample.part;
    match sample.task {
        Task::HammerNail | Task::SpannerNail => sample
            .tool
            .strike_faces
            .iter()
            .map(|(p, n)| StageError {
                mm: ((motion * p) - part.contact).norm() * 1000.0,
                deg: angle_deg(&(motion.rotation * n.into_inner()), &-part.axis.into_inner()),
            })
            .min_by(|a, b| (a.mm / 5.0 + a.deg / 5.0).total_cmp(&(b.mm / 5.0 + b.deg / 5.0)))
            .unwrap_or(StageError { mm: f64::INFINITY, deg: f64::INFINITY }),
        Task::SpannerBolt | Task::ScrewdriverScrew => {
            let Some(screw) = sample.tool.screw else {
                return StageError { mm: f64::INFINITY, deg: f64::INFINITY };
            };
            let mm = ((motion * screw.point) - part.contact).norm() * 1000.0;
            let along = motion.rotation * screw.along_part_axis.into_inner();
            let axis_deg = if sample.task == Task::ScrewdriverScrew {
                angle_deg(&along, &-part.axis.into_inner())
            } else {
                line_angle_deg(&along, &part.axis)
            };
            let tangent = motion.rotation * screw.tangent.into_inner();
            let tangent_deg = part.tangents.iter().map(|t| line_angle_deg(&tangent, t)).fold(f64::INFINITY, f64::min);
            StageError { mm, deg: axis_deg.max(tangent_deg) }
        }
    }
}

/// Operate: the planned movement against the true part axis and functional point.
pub fn operate_error(sample: &Sample, tool: &ObjectElements, motion: &PlannedMotion) -> StageError {
    let part = &sample.part;
    match motion.action {
        Action::Straight { direction, target } => {
            // The true striking point at pre-contact, carried by the stroke's displacement.
            let pre = motion.contact.pre_contact;
            let observed =
                Isometry3::from_parts(Translation3::from(tool.contact_centre.coords), UnitQuaternion::identity());
            let to_pre = pre * observed.inverse();
            let displacement = target - Point3::from(pre.translation.vector);
            let face = sample.tool.strike_faces.iter().map(|(p, _)| to_pre * p).min_by(|a, b| {
                distance_to_line(&part.contact, a, &direction).total_cmp(&distance_to_line(
                    &part.contact,
                    b,
                    &direction,
                ))
            });
            let Some(start) = face else { return StageError { mm: f64::INFINITY, deg: f64::INFINITY } };
            let end = start + displacement;
            let off_line = distance_to_line(&part.contact, &start, &direction) * 1000.0;
            // The stroke must reach the head: its end at or past the head's plane.
            let short = ((end - part.contact).dot(&part.axis) * 1000.0).max(0.0);
            StageError { mm: off_line.max(short), deg: angle_deg(&direction, &-part.axis.into_inner()) }
        }
        Action::Circle { start, end, .. } => {
            // The turn the tool makes: its axis, and the line it turns about, which every point
            // p on it keeps: (I − R)·p = t for the motion end·start⁻¹ = (R, t).
            let turn = end * start.inverse();
            let Some(axis) = turn.rotation.axis() else { return StageError { mm: f64::INFINITY, deg: f64::INFINITY } };
            let fixed = (Matrix3::identity() - turn.rotation.to_rotation_matrix().into_inner())
                .svd(true, true)
                .solve(&turn.translation.vector, 1e-9)
                .map(Point3::from);
            let Ok(on_axis) = fixed else { return StageError { mm: f64::INFINITY, deg: f64::INFINITY } };
            StageError {
                mm: distance_to_line(&part.contact, &on_axis, &axis) * 1000.0,
                deg: line_angle_deg(&axis, &part.axis),
            }
        }
    }
}
