use bytemuck::{Pod, Zeroable};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::wire::{MessageLayout, RawMessage, WireError};
use crate::{MessageBuf, MessageKind};

/// A rigid transform on the wire: translation (m) and unit quaternion (x, y, z, w).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct PoseMeta {
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl Default for PoseMeta {
    fn default() -> PoseMeta {
        PoseMeta::from_isometry(&Isometry3::identity())
    }
}

impl PoseMeta {
    pub fn from_isometry(iso: &Isometry3<f64>) -> PoseMeta {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion().coords; // (i, j, k, w)
        PoseMeta { translation: [t.x, t.y, t.z], rotation_xyzw: [q.x, q.y, q.z, q.w] }
    }

    /// The transform, with the quaternion renormalised; a zero or non-finite quaternion is an error.
    pub fn to_isometry(&self) -> Result<Isometry3<f64>, WireError> {
        let [x, y, z, w] = self.rotation_xyzw;
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        let finite = self.translation.iter().chain(&self.rotation_xyzw).all(|v| v.is_finite());
        // A finite quaternion whose squared norm overflows (components near 1e155 and up) would
        // normalise to zero: refused like a zero one.
        if !finite || !norm.is_finite() || norm < 1e-9 {
            return Err(WireError::Invalid { kind: "pose", what: format!("{self:?} is not a rigid transform") });
        }
        let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let [tx, ty, tz] = self.translation;
        Ok(Isometry3::from_parts(Translation3::new(tx, ty, tz), rotation))
    }
}

/// Builder of `cellflow/Pose` messages: the pose of `child_frame_id` in `frame_id`
/// (`frame_from_child`, e.g. `world_from_camera`). Sections: `[frame_id, child_frame_id]`.
#[derive(Clone, Debug)]
pub struct Pose {
    pub frame_from_child: Isometry3<f64>,
    pub frame_id: String,
    pub child_frame_id: String,
    pub timestamp_ns: u64,
}

impl Pose {
    pub fn build(&self) -> MessageBuf {
        let meta = PoseMeta::from_isometry(&self.frame_from_child);
        MessageLayout::build_from_parts(
            MessageKind::Pose,
            bytemuck::bytes_of(&meta),
            self.timestamp_ns,
            &[self.frame_id.as_bytes(), self.child_frame_id.as_bytes()],
        )
    }
}

/// A checked view of a `cellflow/Pose` message.
#[derive(Clone, Copy, Debug)]
pub struct PoseView<'a> {
    pub frame_id: &'a str,
    pub child_frame_id: &'a str,
    pub timestamp_ns: u64,
    pub frame_from_child: Isometry3<f64>,
}

impl<'a> PoseView<'a> {
    pub fn parse(msg: &'a MessageBuf) -> Result<PoseView<'a>, WireError> {
        let raw = RawMessage::parse(msg.bytes())?;
        let meta: PoseMeta = raw.expect(MessageKind::Pose, 2)?;
        Ok(PoseView {
            frame_id: raw.section_str(0, "pose")?,
            child_frame_id: raw.section_str(1, "pose")?,
            timestamp_ns: raw.timestamp_ns(),
            frame_from_child: meta.to_isometry()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_non_finite_and_overflowing_rotations_are_refused() {
        let meta = |rotation_xyzw| PoseMeta { translation: [0.0; 3], rotation_xyzw };
        assert!(meta([0.0, 0.0, 0.0, 2.0]).to_isometry().is_ok(), "a non-unit quaternion is renormalised");
        for bad in [[0.0; 4], [f64::NAN, 0.0, 0.0, 1.0], [1e200, 0.0, 0.0, 1e200]] {
            assert!(meta(bad).to_isometry().is_err(), "{bad:?}");
        }
    }
}
