//! Checked reading of the numbers inside structured (JSON) payloads: vectors `[x, y, z]`,
//! directions, quaternions `[x, y, z, w]` (as `cellflow/Pose` orders them) and rigid poses.
//!
//! JSON has no NaN, but a producer can still write a zero-length direction, a zero quaternion or
//! a number that overflows to infinity (`1e999`). Each reader here turns such a value into a
//! [`FieldError`] that names the field (`waypoints[3].orientation_xyzw`), so a bad message is
//! refused where it arrives instead of becoming a NaN downstream.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A field of a structured payload that is not a valid value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FieldError {
    #[error("{field}: not finite")]
    NonFinite { field: String },
    #[error("{field}: zero-length direction or quaternion")]
    ZeroLength { field: String },
    #[error("{field}: {reason}")]
    Invalid { field: String, reason: String },
}

/// A finite number.
pub fn finite(v: f64, field: &str) -> Result<f64, FieldError> {
    if v.is_finite() { Ok(v) } else { Err(FieldError::NonFinite { field: field.to_string() }) }
}

/// A vector of three finite numbers.
pub fn vector(v: [f64; 3], field: &str) -> Result<Vector3<f64>, FieldError> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(Vector3::from(v))
    } else {
        Err(FieldError::NonFinite { field: field.to_string() })
    }
}

/// A point of three finite numbers.
pub fn point(v: [f64; 3], field: &str) -> Result<Point3<f64>, FieldError> {
    vector(v, field).map(Point3::from)
}

/// A direction: finite and not of (almost) zero length; normalised.
pub fn direction(v: [f64; 3], field: &str) -> Result<Unit<Vector3<f64>>, FieldError> {
    Unit::try_new(vector(v, field)?, 1e-12).ok_or_else(|| FieldError::ZeroLength { field: field.to_string() })
}

/// A rotation written `[x, y, z, w]`: finite and not zero; normalised.
pub fn quaternion(q: [f64; 4], field: &str) -> Result<UnitQuaternion<f64>, FieldError> {
    let [x, y, z, w] = q;
    if !q.iter().all(|c| c.is_finite()) {
        return Err(FieldError::NonFinite { field: field.to_string() });
    }
    let q = Quaternion::new(w, x, y, z);
    if q.norm() < 1e-9 {
        return Err(FieldError::ZeroLength { field: field.to_string() });
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// `q` as `[x, y, z, w]`.
pub fn xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.coords;
    [c.x, c.y, c.z, c.w]
}

/// A rigid transform in a structured payload: translation (m) and unit quaternion `[x, y, z, w]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl PoseMsg {
    pub fn from_isometry(pose: &Isometry3<f64>) -> PoseMsg {
        PoseMsg { translation: pose.translation.vector.into(), rotation_xyzw: xyzw(&pose.rotation) }
    }

    /// The transform; `field` names this pose in errors (`contact.tool_pre_contact`).
    pub fn to_isometry(&self, field: &str) -> Result<Isometry3<f64>, FieldError> {
        let t = vector(self.translation, &format!("{field}.translation"))?;
        let r = quaternion(self.rotation_xyzw, &format!("{field}.rotation_xyzw"))?;
        Ok(Isometry3::from_parts(Translation3::from(t), r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_reader_names_the_field() {
        assert_eq!(vector([0.0, f64::INFINITY, 0.0], "a"), Err(FieldError::NonFinite { field: "a".into() }));
        assert_eq!(direction([0.0; 3], "n"), Err(FieldError::ZeroLength { field: "n".into() }));
        assert_eq!(quaternion([0.0; 4], "q"), Err(FieldError::ZeroLength { field: "q".into() }));
        assert_eq!(quaternion([f64::NAN, 0.0, 0.0, 1.0], "q"), Err(FieldError::NonFinite { field: "q".into() }));
        assert_eq!(finite(f64::NEG_INFINITY, "s"), Err(FieldError::NonFinite { field: "s".into() }));
        let bad = PoseMsg { translation: [0.0; 3], rotation_xyzw: [0.0; 4] };
        assert_eq!(bad.to_isometry("p"), Err(FieldError::ZeroLength { field: "p.rotation_xyzw".into() }));
    }

    #[test]
    fn poses_round_trip_and_quaternions_are_normalised() {
        let pose =
            Isometry3::from_parts(Translation3::new(0.1, -0.2, 0.3), UnitQuaternion::from_euler_angles(0.4, -0.5, 0.6));
        let back = PoseMsg::from_isometry(&pose).to_isometry("p").unwrap();
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-12);
        let scaled = quaternion([0.0, 0.0, 0.0, 2.0], "q").unwrap();
        assert!((scaled.coords.norm() - 1.0).abs() < 1e-15);
    }
}
