//! Unit quaternion ↔ rotation vector (axis · angle), the orientation format of URScript poses
//! `p[x, y, z, rx, ry, rz]`.
//!
//! Two cases need care. Near the identity the axis is undefined and angle/sin(angle/2) is 0/0;
//! both directions use a Taylor series there, so tiny rotations keep full relative precision
//! and the identity maps to exactly zero. At 180° the quaternion's scalar part is zero and the
//! sign of the axis is arbitrary (r and −r with ‖r‖ = π are the same rotation); the quaternion is
//! first put in the hemisphere w ≥ 0, so the returned angle is in [0, π] and a quaternion a
//! rounding error past 180° comes back as the short rotation, never as a 2π − ε one.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// Below this vector-part norm (quaternion → vector) or angle (vector → quaternion) the series
/// are used; their first omitted terms are O(x⁴) ≈ 10⁻²⁴ relative, far below f64 precision.
const SMALL: f64 = 1e-6;

/// The rotation vector r = θ·â of `q`, with θ ∈ [0, π].
pub fn rotation_vector_from_quaternion(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = q.quaternion();
    // q and −q are the same rotation; w ≥ 0 picks the angle in [0, π].
    let (w, v) = if q.w < 0.0 { (-q.w, -q.imag()) } else { (q.w, q.imag()) };
    let n = v.norm();
    // θ = 2·atan2(‖v‖, w) and r = θ·v/‖v‖; near θ = 0, 2·atan(n/w)/n = (2/w)(1 − n²/(3w²) + …).
    let scale = if n < SMALL { (2.0 / w) * (1.0 - n * n / (3.0 * w * w)) } else { 2.0 * n.atan2(w) / n };
    v * scale
}

/// The unit quaternion of the rotation vector `r` (any length: ‖r‖ > π wraps around).
pub fn quaternion_from_rotation_vector(r: &Vector3<f64>) -> UnitQuaternion<f64> {
    let theta = r.norm();
    // q = (cos θ/2, sin(θ/2)/θ · r); near θ = 0: cos θ/2 ≈ 1 − θ²/8, sin(θ/2)/θ ≈ ½ − θ²/48.
    let (w, scale) = if theta < SMALL {
        (1.0 - theta * theta / 8.0, 0.5 - theta * theta / 48.0)
    } else {
        let (s, c) = (theta / 2.0).sin_cos();
        (c, s / theta)
    };
    UnitQuaternion::from_quaternion(Quaternion::from_parts(w, r * scale))
}

/// A URScript pose `p[x, y, z, rx, ry, rz]`: position (m) and rotation vector (rad).
pub fn ur_pose_from_isometry(pose: &Isometry3<f64>) -> [f64; 6] {
    let t = pose.translation.vector;
    let r = rotation_vector_from_quaternion(&pose.rotation);
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

/// Why six numbers are not a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UrPoseError {
    #[error("pose component {index} ({name}) is not finite: {value}")]
    NonFinite { index: usize, name: &'static str, value: f64 },
}

/// The rigid transform of a URScript pose `[x, y, z, rx, ry, rz]`.
pub fn isometry_from_ur_pose(pose: &[f64; 6]) -> Result<Isometry3<f64>, UrPoseError> {
    const NAMES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];
    if let Some(index) = pose.iter().position(|v| !v.is_finite()) {
        return Err(UrPoseError::NonFinite { index, name: NAMES[index], value: pose[index] });
    }
    let [x, y, z, rx, ry, rz] = *pose;
    Ok(Isometry3::from_parts(Translation3::new(x, y, z), quaternion_from_rotation_vector(&Vector3::new(rx, ry, rz))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::SplitMix64;
    use nalgebra::{Matrix3, Rotation3, Unit};
    use std::f64::consts::PI;

    /// Distance between two rotations (q ~ −q).
    fn rotation_distance(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        let (a, b) = (a.quaternion().coords, b.quaternion().coords);
        (a - b).norm().min((a + b).norm())
    }

    fn random_axis(rng: &mut SplitMix64) -> Unit<Vector3<f64>> {
        loop {
            let v = Vector3::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
            if let Some(u) = Unit::try_new(v, 1e-3) {
                return u;
            }
        }
    }

    #[test]
    fn identity_is_the_zero_vector_both_ways() {
        assert_eq!(rotation_vector_from_quaternion(&UnitQuaternion::identity()), Vector3::zeros());
        assert_eq!(quaternion_from_rotation_vector(&Vector3::zeros()), UnitQuaternion::identity());
        // −identity is the identity too.
        let minus = UnitQuaternion::new_unchecked(Quaternion::new(-1.0, 0.0, 0.0, 0.0));
        assert_eq!(rotation_vector_from_quaternion(&minus), Vector3::zeros());
    }

    #[test]
    fn known_rotations_by_hand() {
        // 90° about z: q = (cos 45°, 0, 0, sin 45°) ↔ r = (0, 0, π/2).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = UnitQuaternion::new_unchecked(Quaternion::new(h, 0.0, 0.0, h));
        assert!((rotation_vector_from_quaternion(&q) - Vector3::new(0.0, 0.0, PI / 2.0)).norm() < 1e-15);
        assert!(rotation_distance(&quaternion_from_rotation_vector(&Vector3::new(0.0, 0.0, PI / 2.0)), &q) < 1e-15);
        // A tool pointing straight down (180° about x): q = (0, 1, 0, 0) ↔ r = (π, 0, 0).
        let down = UnitQuaternion::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0));
        assert!((rotation_vector_from_quaternion(&down) - Vector3::new(PI, 0.0, 0.0)).norm() < 1e-15);
        // The same pose from its rotation matrix diag(1, −1, −1), as a controller would report it.
        let m = Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)));
        let r = rotation_vector_from_quaternion(&UnitQuaternion::from_rotation_matrix(&m));
        assert!((r.norm() - PI).abs() < 1e-12 && (r.x.abs() - PI).abs() < 1e-12, "{r:?}");
    }

    #[test]
    fn round_trips_on_random_rotations_including_near_0_and_180_degrees() {
        let mut rng = SplitMix64::new(0x0f_1a7);
        let angles = |rng: &mut SplitMix64| -> [f64; 8] {
            [rng.uniform(0.0, PI), 1e-12, 1e-7, 2e-6, PI - 1e-7, PI - 1e-12, PI, rng.uniform(0.0, 1e-5)]
        };
        for _ in 0..2000 {
            let axis = random_axis(&mut rng);
            for angle in angles(&mut rng) {
                let r = axis.into_inner() * angle;
                let q = quaternion_from_rotation_vector(&r);
                // Against nalgebra's axis-angle constructor.
                let reference = UnitQuaternion::from_axis_angle(&axis, angle);
                assert!(rotation_distance(&q, &reference) < 1e-15, "angle {angle}");
                let back = rotation_vector_from_quaternion(&q);
                if angle < PI - 1e-9 {
                    // Below 180° the vector itself comes back, with relative precision even for tiny ones.
                    assert!((back - r).norm() <= 4e-15 * angle, "angle {angle}: {r:?} -> {back:?}");
                } else {
                    // At 180° ±r are both right: the angle is π and the rotation is the same.
                    assert!((back.norm() - angle).abs() < 1e-12, "angle {angle}: |{back:?}|");
                    assert!(back.cross(&r).norm() < 1e-9 * PI);
                }
                assert!(rotation_distance(&quaternion_from_rotation_vector(&back), &q) < 1e-15);
                // The negated quaternion is the same rotation and gives the same angle.
                let minus = UnitQuaternion::new_unchecked(-q.into_inner());
                assert!((rotation_vector_from_quaternion(&minus).norm() - back.norm()).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_quaternion_just_past_180_degrees_comes_back_short() {
        // 180° + 1e-6 about y: the rotation vector is 180° − 1e-6 about −y.
        let angle = PI + 1e-6;
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle);
        let r = rotation_vector_from_quaternion(&q);
        assert!((r - Vector3::new(0.0, -(PI - 1e-6), 0.0)).norm() < 1e-12, "{r:?}");
    }

    #[test]
    fn long_rotation_vectors_wrap() {
        // ‖r‖ = 3π/2 about z is the same rotation as −π/2 about z.
        let q = quaternion_from_rotation_vector(&Vector3::new(0.0, 0.0, 1.5 * PI));
        let r = rotation_vector_from_quaternion(&q);
        assert!((r - Vector3::new(0.0, 0.0, -PI / 2.0)).norm() < 1e-12, "{r:?}");
    }

    #[test]
    fn ur_poses_round_trip_and_reject_nan() {
        let pose = [0.4, -0.1, 0.3, PI, 0.0, 0.0];
        let iso = isometry_from_ur_pose(&pose).unwrap();
        let back = ur_pose_from_isometry(&iso);
        for (a, b) in pose.iter().zip(back) {
            assert!((a - b).abs() < 1e-12, "{pose:?} -> {back:?}");
        }
        let err = isometry_from_ur_pose(&[0.0, 0.0, 0.0, 0.0, f64::NAN, 0.0]).unwrap_err();
        assert!(matches!(err, UrPoseError::NonFinite { index: 4, name: "ry", .. }));
    }

    #[test]
    fn half_turn_orientations_reach_urscript_as_rotation_vectors_of_length_pi() {
        // Tool pointing down: 180° about x, the most common TCP orientation of all.
        for axis in [Vector3::x_axis(), Vector3::y_axis(), nalgebra::Unit::new_normalize(Vector3::new(1.0, 1.0, 0.0))] {
            let q = UnitQuaternion::from_axis_angle(&axis, PI);
            let pose = ur_pose_from_isometry(&Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.3), q));
            let r = Vector3::new(pose[3], pose[4], pose[5]);
            assert!((r.norm() - PI).abs() < 1e-12, "{r}");
            assert!((r.normalize().dot(&axis).abs() - 1.0).abs() < 1e-12);
            let back = isometry_from_ur_pose(&pose).unwrap();
            assert!(back.rotation.angle_to(&q) < 1e-12);
            // A hair past 180° (w < 0) comes back as the short rotation, not 2π − ε.
            let past = UnitQuaternion::from_axis_angle(&axis, PI + 1e-9);
            let p = ur_pose_from_isometry(&Isometry3::from_parts(Translation3::identity(), past));
            assert!(Vector3::new(p[3], p[4], p[5]).norm() <= PI + 1e-12);
        }
    }
}
