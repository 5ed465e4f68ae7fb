//! Forward and analytic inverse kinematics of Universal Robots arms (UR5, UR5e, UR10e) from
//! their standard Denavit–Hartenberg parameters, with joint position and speed limits.
//!
//! Conventions. Joint angles in radians, lengths in metres. [`ArmModel::forward`] gives
//! `base_from_flange`: the tool flange (URScript's TCP with a zero TCP offset) in the robot's
//! base frame, the frame the controller reports `actual_TCP_pose` in. The DH convention is the
//! standard one, Tᵢ = Rz(θᵢ)·Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ), with α = (π/2, 0, 0, π/2, −π/2, 0) and
//! a₁ = a₄ = a₅ = a₆ = d₂ = d₃ = 0, as Universal Robots publishes it.
//!
//! Inverse kinematics. The three parallel middle axes make the UR arm solvable in closed form:
//! the wrist centre p₀₅ = p − d₆·z₆ fixes θ₁ (two shoulder branches), then θ₅ (two wrist
//! branches), θ₆, and a planar two-link problem gives θ₃ (two elbow branches), θ₂ and θ₄: up to
//! eight solutions. Where θ₅ = 0 or π (wrist singularity) θ₆ is free; the caller's hint is used.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Six joint angles (rad): base, shoulder, elbow, wrist 1, wrist 2, wrist 3.
pub type Joints = [f64; 6];

/// Tolerance on the arguments of asin/acos: within this of ±1 they are clamped (a pose exactly
/// at a workspace boundary), beyond it the branch has no solution.
const TRIG_SLACK: f64 = 1e-9;
/// |sin θ₅| below this is the wrist singularity, where θ₆ is taken from the hint.
const WRIST_SINGULAR: f64 = 1e-10;

/// The UR DH lengths (m): d₁ base height, a₂ upper arm, a₃ forearm, d₄ shoulder offset,
/// d₅ wrist 1 → wrist 2, d₆ wrist 2 → flange. a₂ and a₃ are negative in UR's table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhParameters {
    pub d1: f64,
    pub a2: f64,
    pub a3: f64,
    pub d4: f64,
    pub d5: f64,
    pub d6: f64,
}

impl DhParameters {
    const ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];

    fn a(&self) -> [f64; 6] {
        [0.0, self.a2, self.a3, 0.0, 0.0, 0.0]
    }

    fn d(&self) -> [f64; 6] {
        [self.d1, 0.0, 0.0, self.d4, self.d5, self.d6]
    }

    /// Tᵢ₋₁,ᵢ for joint `i` (0-based) at angle `theta`.
    pub fn link_transform(&self, i: usize, theta: f64) -> Matrix4<f64> {
        dh_matrix(theta, self.d()[i], self.a()[i], Self::ALPHA[i])
    }
}

fn dh_matrix(theta: f64, d: f64, a: f64, alpha: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    #[rustfmt::skip]
    let m = Matrix4::new(
        ct, -st * ca,  st * sa, a * ct,
        st,  ct * ca, -ct * sa, a * st,
        0.0,      sa,       ca,      d,
        0.0,     0.0,      0.0,    1.0,
    );
    m
}

/// Inverse of a rigid 4×4 transform.
fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).transpose();
    let t = -r * m.fixed_view::<3, 1>(0, 3);
    let mut inv = Matrix4::identity();
    inv.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    inv.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    inv
}

/// One of the up to eight IK solutions, with the branch it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// Angles wrapped to (−π, π].
    pub joints: Joints,
    /// Bit 0: second shoulder solution; bit 1: negative θ₅ (wrist flipped); bit 2: negative θ₃
    /// (elbow). Stable across poses, so a branch can be followed along a path.
    pub branch: u8,
}

/// A UR arm: its DH lengths and the joint limits a trajectory must respect.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmModel {
    pub name: &'static str,
    pub dh: DhParameters,
    /// Per-joint position limits (rad), `[min, max]`.
    pub joint_limits: [[f64; 2]; 6],
    /// Per-joint speed limits (rad/s).
    pub max_joint_speed: [f64; 6],
}

const DEG: f64 = PI / 180.0;
/// All UR joints of these models turn ±360°.
const FULL_TURN_LIMITS: [[f64; 2]; 6] = [[-TAU, TAU]; 6];

/// UR5 (CB3): DH from Universal Robots' published table; all joints ±360°, 180°/s.
pub const UR5: ArmModel = ArmModel {
    name: "ur5",
    dh: DhParameters { d1: 0.089159, a2: -0.425, a3: -0.39225, d4: 0.10915, d5: 0.09465, d6: 0.0823 },
    joint_limits: FULL_TURN_LIMITS,
    max_joint_speed: [180.0 * DEG; 6],
};

/// UR5e: all joints ±360°, 180°/s.
pub const UR5E: ArmModel = ArmModel {
    name: "ur5e",
    dh: DhParameters { d1: 0.1625, a2: -0.425, a3: -0.3922, d4: 0.1333, d5: 0.0997, d6: 0.0996 },
    joint_limits: FULL_TURN_LIMITS,
    max_joint_speed: [180.0 * DEG; 6],
};

/// UR10e: all joints ±360°; base and shoulder 120°/s, the others 180°/s.
pub const UR10E: ArmModel = ArmModel {
    name: "ur10e",
    dh: DhParameters { d1: 0.1807, a2: -0.6127, a3: -0.57155, d4: 0.17415, d5: 0.11985, d6: 0.11655 },
    joint_limits: FULL_TURN_LIMITS,
    max_joint_speed: [120.0 * DEG, 120.0 * DEG, 180.0 * DEG, 180.0 * DEG, 180.0 * DEG, 180.0 * DEG],
};

impl ArmModel {
    pub const ALL: [ArmModel; 3] = [UR5, UR5E, UR10E];

    /// The model called `name` (`ur5`, `ur5e`, `ur10e`).
    pub fn by_name(name: &str) -> Option<ArmModel> {
        ArmModel::ALL.into_iter().find(|m| m.name == name)
    }

    /// `base_from_flange` as a 4×4 matrix: T₀₁·T₁₂·…·T₅₆.
    pub fn forward_matrix(&self, q: &Joints) -> Matrix4<f64> {
        (0..6).fold(Matrix4::identity(), |acc, i| acc * self.dh.link_transform(i, q[i]))
    }

    /// `base_from_flange`.
    /// `base_from_frame_i` for the DH frames i = 0 (base) to 6 (flange): where the links are, for
    /// the collision model.
    pub fn link_frames(&self, q: &Joints) -> [Isometry3<f64>; 7] {
        let mut frames = [Isometry3::identity(); 7];
        let mut m = Matrix4::identity();
        for i in 0..6 {
            m *= self.dh.link_transform(i, q[i]);
            let rotation = Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
            frames[i + 1] = Isometry3::from_parts(
                Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
                UnitQuaternion::from_rotation_matrix(&rotation),
            );
        }
        frames
    }

    pub fn forward(&self, q: &Joints) -> Isometry3<f64> {
        let m = self.forward_matrix(q);
        let rotation = Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
        Isometry3::from_parts(
            Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )
    }

    /// Every joint solution that puts the flange at `base_from_flange` (up to 8; none when the
    /// pose is out of reach). `q6_hint` is used for θ₆ at a wrist singularity, where any θ₆
    /// works with a matching θ₂…θ₄.
    pub fn inverse(&self, base_from_flange: &Isometry3<f64>, q6_hint: f64) -> Vec<IkSolution> {
        self.inverse_matrix(&base_from_flange.to_homogeneous(), q6_hint)
    }

    /// [`ArmModel::inverse`] of a 4×4 pose matrix.
    pub fn inverse_matrix(&self, t: &Matrix4<f64>, q6_hint: f64) -> Vec<IkSolution> {
        let DhParameters { a2, a3, d4, d6, .. } = self.dh;
        let col = |j: usize| Vector3::new(t[(0, j)], t[(1, j)], t[(2, j)]);
        let (x6, y6, z6, p) = (col(0), col(1), col(2), col(3));
        if !t.iter().all(|v| v.is_finite()) {
            return vec![];
        }
        let mut solutions = Vec::with_capacity(8);
        // Wrist centre: p₀₅ = p − d₆·z₆. Its component along z₁ = (sin θ₁, −cos θ₁, 0) is d₄.
        let p05 = p - z6 * d6;
        let r = p05.x.hypot(p05.y);
        let Some(shoulder) = clamped(d4 / r).map(f64::asin) else {
            return solutions; // inside the cylinder of radius d₄ around the base axis
        };
        let phi = p05.y.atan2(p05.x);
        for (shoulder_bit, theta1) in [(0u8, phi + shoulder), (1, phi + PI - shoulder)] {
            let (s1, c1) = theta1.sin_cos();
            // z₆·z₁ = cos θ₅ and p·z₁ = d₄ + d₆ cos θ₅.
            let Some(c5) = clamped((p.x * s1 - p.y * c1 - d4) / d6) else { continue };
            for (wrist_bit, theta5) in [(0u8, c5.acos()), (2, -c5.acos())] {
                let s5 = theta5.sin();
                // z₁ in the flange frame is (s₅ c₆, −s₅ s₆, c₅).
                let theta6 = if s5.abs() < WRIST_SINGULAR {
                    q6_hint
                } else {
                    ((-y6.x * s1 + y6.y * c1) / s5).atan2((x6.x * s1 - x6.y * c1) / s5)
                };
                // T₁₄ = T₀₁⁻¹ · T₀₆ · T₅₆⁻¹ · T₄₅⁻¹: the planar 3R chain θ₂, θ₃, θ₄.
                let t14 = rigid_inverse(&self.dh.link_transform(0, theta1))
                    * t
                    * rigid_inverse(&self.dh.link_transform(5, theta6))
                    * rigid_inverse(&self.dh.link_transform(4, theta5));
                let (px, py) = (t14[(0, 3)], t14[(1, 3)]);
                let Some(c3) = clamped((px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)) else { continue };
                for (elbow_bit, theta3) in [(0u8, c3.acos()), (4, -c3.acos())] {
                    let theta2 = py.atan2(px) - (a3 * theta3.sin()).atan2(a2 + a3 * theta3.cos());
                    let theta234 = t14[(1, 0)].atan2(t14[(0, 0)]);
                    let theta4 = theta234 - theta2 - theta3;
                    solutions.push(IkSolution {
                        joints: [theta1, theta2, theta3, theta4, theta5, theta6].map(wrap_to_pi),
                        branch: shoulder_bit | wrist_bit | elbow_bit,
                    });
                }
            }
        }
        solutions
    }

    /// The first joint outside its position limit, with its value.
    pub fn limit_violation(&self, q: &Joints) -> Option<(usize, f64)> {
        q.iter()
            .enumerate()
            .find(|&(i, v)| *v < self.joint_limits[i][0] || *v > self.joint_limits[i][1])
            .map(|(i, v)| (i, *v))
    }

    /// The representation of `q` (each joint shifted by whole turns) nearest to `reference`
    /// within the joint limits, or `None` if some joint has no representation within them.
    pub fn nearest_equivalent(&self, q: &Joints, reference: &Joints) -> Option<Joints> {
        let mut out = [0.0; 6];
        for i in 0..6 {
            let [lo, hi] = self.joint_limits[i];
            let turns = ((reference[i] - q[i]) / TAU).round();
            let candidates = [turns - 1.0, turns, turns + 1.0].map(|k| q[i] + k * TAU);
            out[i] = candidates
                .into_iter()
                .filter(|v| *v >= lo && *v <= hi)
                .min_by(|a, b| (a - reference[i]).abs().total_cmp(&(b - reference[i]).abs()))?;
        }
        Some(out)
    }
}

/// `Some(x)` clamped to [−1, 1] when |x| ≤ 1 + slack, `None` beyond (no real angle).
fn clamped(x: f64) -> Option<f64> {
    (x.is_finite() && x.abs() <= 1.0 + TRIG_SLACK).then(|| x.clamp(-1.0, 1.0))
}

/// Wraps an angle to (−π, π].
pub fn wrap_to_pi(angle: f64) -> f64 {
    let wrapped = angle - TAU * (angle / TAU).round();
    if wrapped <= -PI { wrapped + TAU } else { wrapped }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::SplitMix64;

    /// Largest entry of |a − b|.
    fn max_diff(a: &Matrix4<f64>, b: &Matrix4<f64>) -> f64 {
        (a - b).abs().max()
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        wrap_to_pi(a - b).abs()
    }

    #[test]
    fn ur5_zero_pose_matches_the_dh_table_by_hand() {
        // At q = 0 the arm is stretched along −x: x = a₂ + a₃, y = −(d₄ + d₆), z = d₁ − d₅; the
        // flange z axis points along −y.
        let m = UR5.forward_matrix(&[0.0; 6]);
        let expected = Vector3::new(-0.425 - 0.39225, -(0.10915 + 0.0823), 0.089159 - 0.09465);
        assert!((m.fixed_view::<3, 1>(0, 3) - expected).norm() < 1e-12, "{m}");
        assert!((m.fixed_view::<3, 1>(0, 2) - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn inverse_kinematics_round_trips_on_random_poses_for_every_model() {
        let mut rng = SplitMix64::new(0x5eed_0005);
        for model in ArmModel::ALL {
            let mut total_solutions = 0;
            let mut worst: f64 = 0.0;
            for sample in 0..1000 {
                let q: Joints = std::array::from_fn(|_| rng.uniform(-PI, PI));
                let target = model.forward_matrix(&q);
                let solutions = model.inverse_matrix(&target, q[5]);
                assert!(!solutions.is_empty(), "{}: sample {sample}: no solution for q = {q:?}", model.name);
                total_solutions += solutions.len();
                for s in &solutions {
                    let err = max_diff(&model.forward_matrix(&s.joints), &target);
                    worst = worst.max(err);
                    assert!(
                        err < 1e-9,
                        "{}: sample {sample}, branch {}: FK(IK(T)) off by {err:e}",
                        model.name,
                        s.branch
                    );
                }
                // One of the branches is the configuration the pose came from.
                let found = solutions.iter().any(|s| (0..6).all(|i| angle_diff(s.joints[i], q[i]) < 1e-6));
                assert!(found, "{}: sample {sample}: q = {q:?} is not among {solutions:?}", model.name);
                let mut branches: Vec<u8> = solutions.iter().map(|s| s.branch).collect();
                branches.sort_unstable();
                branches.dedup();
                assert_eq!(branches.len(), solutions.len(), "branch ids are distinct");
            }
            eprintln!("{}: worst FK(IK(T)) error {worst:e}, {total_solutions} solutions", model.name);
            // Most random poses have all eight branches.
            assert!(total_solutions > 1000 * 6, "{}: only {total_solutions} solutions", model.name);
        }
    }

    #[test]
    fn wrist_singularity_uses_the_hint() {
        // θ₅ = 0: z₆ is parallel to z₁ and θ₆ trades off against θ₂ + θ₃ + θ₄.
        let q = [0.3, -1.2, 1.0, -0.5, 0.0, 0.7];
        let target = UR5.forward_matrix(&q);
        for hint in [0.7, -2.0] {
            let solutions = UR5.inverse_matrix(&target, hint);
            assert!(!solutions.is_empty());
            for s in &solutions {
                assert!(max_diff(&UR5.forward_matrix(&s.joints), &target) < 1e-9);
            }
            assert!(solutions.iter().any(|s| angle_diff(s.joints[5], hint) < 1e-12));
        }
    }

    #[test]
    fn unreachable_poses_have_no_solution() {
        let far = Isometry3::translation(2.0, 0.0, 0.3);
        assert!(UR5.inverse(&far, 0.0).is_empty());
        // The wrist centre on the base axis (closer than d₄): no shoulder angle works.
        let inside = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.5 - UR5.dh.d6), UnitQuaternion::identity());
        assert!(UR5.inverse(&inside, 0.0).is_empty());
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.0);
        assert!(UR5.inverse(&nan, 0.0).is_empty());
    }

    #[test]
    fn isometry_inverse_agrees_with_the_matrix_one() {
        let q = [0.1, -1.0, 1.4, -1.9, -1.57, 0.2];
        let pose = UR5E.forward(&q);
        let solutions = UR5E.inverse(&pose, 0.0);
        assert_eq!(solutions.len(), 8);
        for s in solutions {
            assert!(max_diff(&UR5E.forward_matrix(&s.joints), &pose.to_homogeneous()) < 1e-9);
        }
    }

    #[test]
    fn joint_limits_and_equivalents() {
        assert_eq!(UR5.limit_violation(&[0.0, 0.0, 7.0, 0.0, 0.0, 0.0]), Some((2, 7.0)));
        assert_eq!(UR5.limit_violation(&[TAU, -TAU, 0.0, 0.0, 0.0, 0.0]), None);
        // 3.0 rad near a reference of −3.2 is better written 3.0 − 2π = −3.2832.
        let q = UR5.nearest_equivalent(&[3.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[-3.2, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        assert!((q[0] - (3.0 - TAU)).abs() < 1e-12);
        // Near a reference of 6.0 it is 3.0 + 2π = 9.28, outside ±2π, so 3.0 stays.
        let q = UR5.nearest_equivalent(&[3.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[6.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        assert!((q[0] - 3.0).abs() < 1e-12);
        assert_eq!(ArmModel::by_name("ur10e").map(|m| m.name), Some("ur10e"));
        assert!(ArmModel::by_name("ur3").is_none());
    }

    #[test]
    fn wrapping() {
        assert_eq!(wrap_to_pi(PI), PI);
        assert!((wrap_to_pi(-PI) - PI).abs() < 1e-15);
        assert!((wrap_to_pi(3.0 * PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_to_pi(0.5) - 0.5).abs() < 1e-15);
    }
}
