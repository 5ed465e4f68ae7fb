//! Task-aware trajectories (thesis §5.2.4): the movement affordances `straight` (Algorithm 1,
//! hammering) and `circle` (Algorithm 2, screwing), exactly as the thesis writes them, plus the
//! approach and retreat segments around them and the grasp offset that turns tool poses into
//! TCP poses.
//!
//! Conventions. Every pose here is `world_from_tool`: the pose of the held tool's frame (origin
//! at its contact centre, see `contact_pose`) in the world frame, metres. The thesis gives the
//! target in voxel space (`VoxelToWorld(c_voxel)`) and the distance in centimetres
//! (`cm2index(d, ω)`); here both are already world quantities: the target centre is a world
//! point and the distance is in metres, so `Δp = d·ω̂`.
//!
//! Speed. `v_in` is the thesis' "desired velocity magnitude (default 1)", unitless there; here
//! it is the tool's linear speed along the path in m/s, carried unchanged on every waypoint
//! (the safety gate decides whether it is allowed).

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};

pub use cellflow_api::schemas::{Trajectory, Waypoint};

/// Algorithm 1, line 3: Δs = 5 mm.
pub const STRAIGHT_STEP_M: f64 = 0.005;
/// Algorithm 2, line 2: Δθ = 2°.
pub const CIRCLE_STEP_DEG: f64 = 2.0;
/// Algorithm 2's default total rotation θ_max.
pub const CIRCLE_DEFAULT_ANGLE_DEG: f64 = 30.0;
/// Approach and retreat segments turn the tool at most this much between waypoints.
pub const LINEAR_ANGLE_STEP_DEG: f64 = 2.0;
/// Approach and retreat segments that turn the tool slow down so that it turns at most this
/// fast (rad/s): a fast turn at a 15 cm tool lever swings the wrist joints beyond their limits.
pub const LINEAR_MAX_ANGULAR_SPEED: f64 = 0.5;
/// Step counts are `⌊D/Δs⌋`; a quotient within this of an integer counts as that integer, so
/// that a distance of exactly 2 cm gives 4 steps despite binary rounding (0.02/0.005 ≠ 4 in f64
/// for some inputs). It is 10⁻⁹ of a step: 5 pm.
const STEP_COUNT_SLACK: f64 = 1e-9;

/// The same motion as TCP poses: `world_from_tcp = world_from_tool · tcp_from_tool⁻¹`, where
/// `tcp_from_tool` is the pose of the held tool in the TCP frame (the grasp offset; see
/// [`tcp_from_tool`]). Speeds are kept and from then on read as the TCP's path speed (where the
/// tool turns, its contact point and the TCP travel different distances per step).
pub fn to_tcp(tool_trajectory: &Trajectory, tcp_from_tool: &Isometry3<f64>) -> Trajectory {
    let tool_from_tcp = tcp_from_tool.inverse();
    let waypoints = tool_trajectory
        .waypoints
        .iter()
        .map(|w| {
            let world_from_tcp = w.pose() * tool_from_tcp;
            Waypoint {
                position: Point3::from(world_from_tcp.translation.vector),
                orientation: world_from_tcp.rotation,
                speed: w.speed,
            }
        })
        .collect();
    Trajectory { waypoints }
}

/// The grasp offset: the pose of the tool in the TCP frame, from the TCP and tool poses in the
/// world at the same instant (e.g. when the camera saw the tool in the closed gripper).
pub fn tcp_from_tool(world_from_tcp: &Isometry3<f64>, world_from_tool: &Isometry3<f64>) -> Isometry3<f64> {
    world_from_tcp.inverse() * world_from_tool
}

/// Why a trajectory could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrajectoryError {
    /// An input is NaN or infinite.
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    /// The movement direction ω has zero length.
    #[error("movement direction has zero length")]
    ZeroDirection,
    /// Speeds must be positive (m/s).
    #[error("speed must be positive, got {0} m/s")]
    NonPositiveSpeed(f64),
    /// Algorithm 2 needs at least one 2° step; its final point is W_N.
    #[error("circle angle {0}° is less than one {step}° step", step = CIRCLE_STEP_DEG)]
    AngleBelowOneStep(f64),
}

/// Parameters of Algorithm 1 (`straight`, the hammering movement).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StraightMove {
    /// c: target centre, world (m).
    pub target_centre: Point3<f64>,
    /// ω: movement direction (normalised by the algorithm, line 5).
    pub direction: Vector3<f64>,
    /// d: movement distance (m; the thesis writes centimetres in voxel space).
    pub distance: f64,
    /// v_in (m/s).
    pub speed: f64,
}

/// Algorithm 1, Get Straight Trajectory, line by line. `start` is the tool pose (p₀, q₀).
///
/// As the thesis writes it, the steps run from p₀ along ω̂ and the final point is c′ exactly;
/// when c′ − p₀ is not parallel to ω the last step jumps sideways to c′, and when D is a whole
/// number of steps p_N = c′ and the final point repeats it.
pub fn straight(start: &Isometry3<f64>, mv: &StraightMove) -> Result<Trajectory, TrajectoryError> {
    check_pose(start)?;
    check_point(&mv.target_centre, "target centre")?;
    check_vector(&mv.direction, "movement direction")?;
    check_finite(mv.distance, "movement distance")?;
    check_speed(mv.speed)?;
    // 1. Initial state.
    let p0 = Point3::from(start.translation.vector);
    let q0 = start.rotation;
    // 5 (hoisted: line 2 needs the unit direction). u_ω ← ω/‖ω‖.
    let u = Unit::try_new(mv.direction, 1e-12).ok_or(TrajectoryError::ZeroDirection)?;
    // 2. Target: c′ ← c + Δp.
    let target = mv.target_centre + u.into_inner() * mv.distance;
    // 3–4. Δs = 5 mm; D ← ‖c′ − p₀‖; N ← ⌊D/Δs⌋.
    let d = (target - p0).norm();
    let n = step_count(d, STRAIGHT_STEP_M);
    // 6–9. pₙ ← p₀ + n·Δs·u_ω.
    let mut waypoints: Vec<Waypoint> = (1..=n)
        .map(|i| Waypoint {
            position: p0 + u.into_inner() * (i as f64 * STRAIGHT_STEP_M),
            orientation: q0,
            speed: mv.speed,
        })
        .collect();
    // 10. Final point p_f ← c′.
    waypoints.push(Waypoint { position: target, orientation: q0, speed: mv.speed });
    Ok(Trajectory { waypoints })
}

/// Parameters of Algorithm 2 (`circle`, the screwing movement).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CircleMove {
    /// c: circle centre, world (m); only its x and y are used.
    pub centre: Point3<f64>,
    /// θ_max: total rotation, degrees (default 30°).
    pub max_angle_deg: f64,
    /// v_in (m/s).
    pub speed: f64,
}

impl CircleMove {
    pub fn new(centre: Point3<f64>, speed: f64) -> CircleMove {
        CircleMove { centre, max_angle_deg: CIRCLE_DEFAULT_ANGLE_DEG, speed }
    }
}

/// Algorithm 2, Get Circle Trajectory, line by line. `start` is the tool pose (p₀, q₀).
///
/// The position turns by +θₙ about the world z axis through c, and the orientation is
/// qₙ = q₀ ⊗ exp(½·[0, 0, −θₙ]): a turn of −θₙ about the tool's own z axis. For a tool whose
/// z axis points down (−z in the world), that is the same +θₙ about the world z axis, so the
/// tool turns rigidly with the circle.
pub fn circle(start: &Isometry3<f64>, mv: &CircleMove) -> Result<Trajectory, TrajectoryError> {
    check_pose(start)?;
    check_point(&mv.centre, "circle centre")?;
    check_finite(mv.max_angle_deg, "circle angle")?;
    check_speed(mv.speed)?;
    // 1. Initial state.
    let p0 = Point3::from(start.translation.vector);
    let q0 = start.rotation;
    // 2–3. Δθ ← 2°; N ← ⌊θ_max/Δθ⌋; ω ← [0, 0, 1] (the rotation matrix below is about it).
    let n = step_count(mv.max_angle_deg, CIRCLE_STEP_DEG);
    if n == 0 {
        return Err(TrajectoryError::AngleBelowOneStep(mv.max_angle_deg));
    }
    // 4. p_z ← p₀,z.
    let pz = p0.z;
    let mut waypoints = Vec::with_capacity(n + 1);
    for i in 1..=n {
        // 6. θₙ ← n·Δθ.
        let theta = (i as f64 * CIRCLE_STEP_DEG).to_radians();
        // 7. δ ← p₀,xy − c_xy.
        let (dx, dy) = (p0.x - mv.centre.x, p0.y - mv.centre.y);
        // 8–9. pₙ,xy ← R(θₙ)·δ + c_xy; pₙ ← [pₙ,x, pₙ,y, p_z].
        let (s, c) = theta.sin_cos();
        let position = Point3::new(c * dx - s * dy + mv.centre.x, s * dx + c * dy + mv.centre.y, pz);
        // 10. q_Δ ← exp(0.5·[0, 0, −θₙ]).
        let q_delta = exp_pure(&(Vector3::new(0.0, 0.0, -theta) * 0.5));
        // 11. qₙ ← q₀ ⊗ q_Δ.
        waypoints.push(Waypoint { position, orientation: q0 * q_delta, speed: mv.speed });
    }
    // 13. Final point p_f ← [p_N,x, p_N,y, p_z] with q_N.
    let last = waypoints[n - 1];
    waypoints.push(Waypoint { position: Point3::new(last.position.x, last.position.y, pz), ..last });
    Ok(Trajectory { waypoints })
}

/// Algorithm 2 about an arbitrary `axis` through `mv.centre`: the thesis' algorithm run in a
/// frame whose z is the axis (its line 3 fixes ω = [0, 0, 1] in the world, for parts standing
/// upright). Lines 7–9 in that frame turn the position by +θₙ about the axis and keep its
/// coordinate along it (line 4's constant p_z). Line 11 turns the orientation about the tool's
/// own z by −θₙ, which for the thesis' end effector pointing down the axis is the same turn
/// +θₙ about the axis in the world; here that world turn is applied to any orientation,
/// qₙ = exp(½θₙ·â) ⊗ q₀, so the tool turns rigidly with the circle whichever way it is held.
/// With `axis` = +z and a tool pointing down this is [`circle`] exactly.
pub fn circle_about(
    start: &Isometry3<f64>,
    mv: &CircleMove,
    axis: &Unit<Vector3<f64>>,
) -> Result<Trajectory, TrajectoryError> {
    check_pose(start)?;
    check_point(&mv.centre, "circle centre")?;
    check_vector(axis, "circle axis")?;
    check_finite(mv.max_angle_deg, "circle angle")?;
    check_speed(mv.speed)?;
    let p0 = Point3::from(start.translation.vector);
    let q0 = start.rotation;
    let n = step_count(mv.max_angle_deg, CIRCLE_STEP_DEG);
    if n == 0 {
        return Err(TrajectoryError::AngleBelowOneStep(mv.max_angle_deg));
    }
    // δ: the start's offset from the axis line (its component along the axis stays, line 4).
    let offset = p0 - mv.centre;
    let along = axis.into_inner() * offset.dot(axis);
    let delta = offset - along;
    let mut waypoints = Vec::with_capacity(n + 1);
    for i in 1..=n {
        let theta = (i as f64 * CIRCLE_STEP_DEG).to_radians();
        let turn = UnitQuaternion::from_axis_angle(axis, theta);
        let position = mv.centre + along + turn * delta;
        waypoints.push(Waypoint { position, orientation: turn * q0, speed: mv.speed });
    }
    let last = waypoints[n - 1];
    waypoints.push(last);
    Ok(Trajectory { waypoints })
}

/// The quaternion exponential of the pure quaternion (0, v): (cos‖v‖, sin‖v‖·v/‖v‖).
fn exp_pure(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    let angle = v.norm();
    let scale = if angle < 1e-12 { 1.0 } else { angle.sin() / angle };
    UnitQuaternion::new_unchecked(Quaternion::from_parts(angle.cos(), v * scale))
}

/// A straight segment from `from` to `to` (an approach, a retreat, a free move): evenly spaced
/// waypoints at most 5 mm and 2° apart, orientation interpolated along the shortest rotation,
/// the last waypoint exactly `to`; `from` itself is not included. The speed is `speed`, lowered
/// where needed so that the tool turns no faster than [`LINEAR_MAX_ANGULAR_SPEED`].
pub fn linear(from: &Isometry3<f64>, to: &Isometry3<f64>, speed: f64) -> Result<Trajectory, TrajectoryError> {
    check_pose(from)?;
    check_pose(to)?;
    check_speed(speed)?;
    let p0 = Point3::from(from.translation.vector);
    let p1 = Point3::from(to.translation.vector);
    let relative = from.rotation.inverse() * to.rotation;
    let rotation_vector = relative.scaled_axis();
    let distance = (p1 - p0).norm();
    let linear_steps = (distance / STRAIGHT_STEP_M - STEP_COUNT_SLACK).ceil().max(0.0) as usize;
    let angle_steps = (rotation_vector.norm() / LINEAR_ANGLE_STEP_DEG.to_radians() - STEP_COUNT_SLACK).ceil().max(0.0);
    let n = linear_steps.max(angle_steps as usize).max(1);
    let step_angle = rotation_vector.norm() / n as f64;
    let step_length = distance / n as f64;
    let speed = if step_angle > 0.0 { speed.min(step_length * LINEAR_MAX_ANGULAR_SPEED / step_angle) } else { speed };
    let speed = if speed > 0.0 { speed } else { step_length.max(1e-3) };
    let waypoints = (1..=n)
        .map(|i| {
            if i == n {
                return Waypoint { position: p1, orientation: to.rotation, speed };
            }
            let t = i as f64 / n as f64;
            Waypoint {
                position: p0 + (p1 - p0) * t,
                orientation: from.rotation * UnitQuaternion::from_scaled_axis(rotation_vector * t),
                speed,
            }
        })
        .collect();
    Ok(Trajectory { waypoints })
}

/// The approach to a pre-contact pose: a free straight move from `current` to a stand-off pose
/// `standoff` metres back along `approach_direction` (the direction the tool travels when it
/// finally closes in), then the last straight `standoff` metres to `pre_contact`, both at `speed`.
pub fn approach(
    current: &Isometry3<f64>,
    pre_contact: &Isometry3<f64>,
    approach_direction: &Vector3<f64>,
    standoff: f64,
    speed: f64,
) -> Result<Trajectory, TrajectoryError> {
    check_vector(approach_direction, "approach direction")?;
    check_finite(standoff, "approach stand-off")?;
    let u = Unit::try_new(*approach_direction, 1e-12).ok_or(TrajectoryError::ZeroDirection)?;
    let standoff_pose = Translation3::from(-u.into_inner() * standoff) * pre_contact;
    Ok(linear(current, &standoff_pose, speed)?.then(linear(&standoff_pose, pre_contact, speed)?))
}

/// The retreat after the action: a straight move of `distance` metres along `direction` from
/// `last`, keeping the orientation.
pub fn retreat(
    last: &Isometry3<f64>,
    direction: &Vector3<f64>,
    distance: f64,
    speed: f64,
) -> Result<Trajectory, TrajectoryError> {
    check_vector(direction, "retreat direction")?;
    check_finite(distance, "retreat distance")?;
    let u = Unit::try_new(*direction, 1e-12).ok_or(TrajectoryError::ZeroDirection)?;
    linear(last, &(Translation3::from(u.into_inner() * distance) * last), speed)
}

/// ⌊x/step⌋ with the rounding slack of [`STEP_COUNT_SLACK`]; 0 for negative x.
fn step_count(x: f64, step: f64) -> usize {
    (x / step + STEP_COUNT_SLACK).floor().max(0.0) as usize
}

fn check_finite(x: f64, what: &'static str) -> Result<(), TrajectoryError> {
    if x.is_finite() { Ok(()) } else { Err(TrajectoryError::NonFinite(what)) }
}

fn check_vector(v: &Vector3<f64>, what: &'static str) -> Result<(), TrajectoryError> {
    if v.iter().all(|c| c.is_finite()) { Ok(()) } else { Err(TrajectoryError::NonFinite(what)) }
}

fn check_point(p: &Point3<f64>, what: &'static str) -> Result<(), TrajectoryError> {
    check_vector(&p.coords, what)
}

fn check_pose(pose: &Isometry3<f64>) -> Result<(), TrajectoryError> {
    check_vector(&pose.translation.vector, "start position")?;
    if pose.rotation.coords.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(TrajectoryError::NonFinite("start orientation"))
    }
}

fn check_speed(speed: f64) -> Result<(), TrajectoryError> {
    check_finite(speed, "speed")?;
    if speed > 0.0 { Ok(()) } else { Err(TrajectoryError::NonPositiveSpeed(speed)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOL: f64 = 1e-12;

    fn pose(p: [f64; 3], q_wxyz: [f64; 4]) -> Isometry3<f64> {
        let [w, x, y, z] = q_wxyz;
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }

    fn assert_point(actual: &Point3<f64>, expected: [f64; 3]) {
        let e = Point3::from(expected);
        assert!((actual - e).norm() < TOL, "expected {e:?}, got {actual:?}");
    }

    /// Compares as rotations (q and −q are the same rotation).
    fn assert_quat(actual: &UnitQuaternion<f64>, expected_wxyz: [f64; 4]) {
        let [w, x, y, z] = expected_wxyz;
        let e = Quaternion::new(w, x, y, z);
        let a = actual.quaternion();
        let d = (a.coords - e.coords).norm().min((a.coords + e.coords).norm());
        assert!(d < TOL, "expected {e:?}, got {a:?}");
    }

    /// Tool pointing down: 180° about x.
    const DOWN: [f64; 4] = [0.0, 1.0, 0.0, 0.0];

    #[test]
    fn straight_follows_algorithm_1() {
        // p₀ = (0.4, 0.1, 0.3); c = (0.4, 0.1, 0.28); ω = −z; d = 2 mm → c′ = (0.4, 0.1, 0.278).
        // D = 0.022, N = ⌊4.4⌋ = 4: z = 0.295, 0.290, 0.285, 0.280, then c′ exactly.
        let start = pose([0.4, 0.1, 0.3], DOWN);
        let mv = StraightMove {
            target_centre: Point3::new(0.4, 0.1, 0.28),
            direction: Vector3::new(0.0, 0.0, -1.0),
            distance: 0.002,
            speed: 0.5,
        };
        let t = straight(&start, &mv).unwrap();
        let expected_z = [0.295, 0.290, 0.285, 0.280, 0.278];
        assert_eq!(t.len(), expected_z.len());
        for (w, z) in t.waypoints.iter().zip(expected_z) {
            assert_point(&w.position, [0.4, 0.1, z]);
            assert_quat(&w.orientation, DOWN);
            assert_eq!(w.speed, 0.5);
        }
        // The final point is c′ bit for bit, not p₀ + D·ω̂.
        assert_eq!(t.waypoints[4].position, Point3::new(0.4, 0.1, 0.28) + Vector3::new(0.0, 0.0, -0.002));
    }

    #[test]
    fn straight_steps_along_omega_then_jumps_to_the_target() {
        // p₀ = (0, 0, 0.1); c = (0.01, 0, 0); ω = (0, 0, −2) → ω̂ = −z; d = 0.01 → c′ = (0.01, 0, −0.01).
        // D = √(0.01² + 0.11²) = 0.110454 → N = 22; p₂₂ = (0, 0, 0.1 − 22·0.005) = (0, 0, −0.01).
        let start = pose([0.0, 0.0, 0.1], [1.0, 0.0, 0.0, 0.0]);
        let mv = StraightMove {
            target_centre: Point3::new(0.01, 0.0, 0.0),
            direction: Vector3::new(0.0, 0.0, -2.0),
            distance: 0.01,
            speed: 1.0,
        };
        let t = straight(&start, &mv).unwrap();
        assert_eq!(t.len(), 23);
        assert_point(&t.waypoints[0].position, [0.0, 0.0, 0.095]);
        assert_point(&t.waypoints[10].position, [0.0, 0.0, 0.045]);
        assert_point(&t.waypoints[21].position, [0.0, 0.0, -0.01]);
        assert_point(&t.waypoints[22].position, [0.01, 0.0, -0.01]);
    }

    #[test]
    fn straight_with_a_whole_number_of_steps_repeats_the_final_point() {
        // D = 0.02 exactly → N = 4 (despite binary rounding); p₄ = c′, then c′ again.
        let start = pose([0.0, 0.0, 0.02], [1.0, 0.0, 0.0, 0.0]);
        let mv = StraightMove {
            target_centre: Point3::new(0.0, 0.0, 0.0),
            direction: Vector3::new(0.0, 0.0, -1.0),
            distance: 0.0,
            speed: 1.0,
        };
        let t = straight(&start, &mv).unwrap();
        let expected_z = [0.015, 0.010, 0.005, 0.0, 0.0];
        assert_eq!(t.len(), 5);
        for (w, z) in t.waypoints.iter().zip(expected_z) {
            assert_point(&w.position, [0.0, 0.0, z]);
        }
    }

    #[test]
    fn circle_follows_algorithm_2_with_identity_orientation() {
        // p₀ = (0.5, 0, 0.2), c = (0.4, 0, 0.1) (its z is unused), θ_max = 30° → N = 15, δ = (0.1, 0).
        // pₙ = (0.4 + 0.1·cos 2n°, 0.1·sin 2n°, 0.2); qₙ = exp(½[0,0,−θₙ]) = (cos θₙ/2, 0, 0, −sin θₙ/2).
        let start = pose([0.5, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0]);
        let t = circle(&start, &CircleMove::new(Point3::new(0.4, 0.0, 0.1), 0.05)).unwrap();
        assert_eq!(t.len(), 16);
        // n = 1: cos 2° = 0.9993908270190958, sin 2° = 0.03489949670250097,
        // cos 1° = 0.9998476951563913, sin 1° = 0.01745240643728351.
        assert_point(&t.waypoints[0].position, [0.49993908270190958, 0.003489949670250097, 0.2]);
        assert_quat(&t.waypoints[0].orientation, [0.9998476951563913, 0.0, 0.0, -0.01745240643728351]);
        // n = 15: cos 30° = 0.8660254037844387, sin 30° = 0.5; cos 15° = 0.9659258262890683,
        // sin 15° = 0.25881904510252074.
        assert_point(&t.waypoints[14].position, [0.48660254037844387, 0.05, 0.2]);
        assert_quat(&t.waypoints[14].orientation, [0.9659258262890683, 0.0, 0.0, -0.25881904510252074]);
        // Final point: p_N with q_N.
        assert_point(&t.waypoints[15].position, [0.48660254037844387, 0.05, 0.2]);
        assert_quat(&t.waypoints[15].orientation, [0.9659258262890683, 0.0, 0.0, -0.25881904510252074]);
        assert!(t.waypoints.iter().all(|w| w.speed == 0.05));
    }

    #[test]
    fn circle_turns_a_downward_tool_with_the_circle() {
        // q₀ = (0, 1, 0, 0) (tool z down). q₀ ⊗ (c, 0, 0, −s) = (0, c, s, 0) with c = cos θ/2,
        // s = sin θ/2, which is Rz(+θ)·q₀: the tool turns +θ about world z, like the position.
        let start = pose([0.4, 0.1, 0.2], DOWN);
        let mv = CircleMove { centre: Point3::new(0.4, 0.0, 0.0), max_angle_deg: 10.0, speed: 0.05 };
        let t = circle(&start, &mv).unwrap();
        assert_eq!(t.len(), 6);
        // n = 5, θ = 10°: δ = (0, 0.1) → p = (0.4 − 0.1·sin 10°, 0.1·cos 10°, 0.2) with
        // sin 10° = 0.17364817766693033, cos 10° = 0.984807753012208; cos 5° = 0.9961946980917455,
        // sin 5° = 0.08715574274765817.
        assert_point(&t.waypoints[4].position, [0.38263518223330697, 0.0984807753012208, 0.2]);
        assert_quat(&t.waypoints[4].orientation, [0.0, 0.9961946980917455, 0.08715574274765817, 0.0]);
    }

    #[test]
    fn circle_about_the_vertical_is_algorithm_2_for_a_downward_tool() {
        let start = pose([0.4, 0.1, 0.2], DOWN);
        let mv = CircleMove { centre: Point3::new(0.4, 0.0, 0.0), max_angle_deg: 10.0, speed: 0.05 };
        let literal = circle(&start, &mv).unwrap();
        let about = circle_about(&start, &mv, &Vector3::z_axis()).unwrap();
        assert_eq!(literal.len(), about.len());
        for (a, b) in literal.waypoints.iter().zip(&about.waypoints) {
            assert!((a.position - b.position).norm() < TOL);
            assert!(a.orientation.angle_to(&b.orientation) < 1e-12);
        }
    }

    #[test]
    fn circle_about_a_tilted_axis_turns_the_tool_rigidly_about_it() {
        // A part axis 15° off the vertical; the tool held any way, 2 cm off the axis line and
        // 3 cm along it. Every waypoint is the start turned by θₙ about that line.
        let axis = Unit::new_normalize(Vector3::new(15f64.to_radians().sin(), 0.0, 15f64.to_radians().cos()));
        let centre = Point3::new(0.5, 0.1, 0.02);
        let side = axis.cross(&Vector3::y()).normalize();
        let p0 = centre + axis.into_inner() * 0.03 + side * 0.02;
        let q0 = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let start = Isometry3::from_parts(Translation3::from(p0.coords), q0);
        let mv = CircleMove { centre, max_angle_deg: 30.0, speed: 0.05 };
        let t = circle_about(&start, &mv, &axis).unwrap();
        assert_eq!(t.len(), 16);
        for (i, w) in t.waypoints.iter().take(15).enumerate() {
            let turn = UnitQuaternion::from_axis_angle(&axis, ((i + 1) as f64 * 2.0).to_radians());
            assert!((w.position - (centre + turn * (p0 - centre))).norm() < TOL);
            assert!(w.orientation.angle_to(&(turn * q0)) < 1e-12);
        }
        assert_eq!(t.waypoints[15].position, t.waypoints[14].position);
    }

    #[test]
    fn circle_step_count_and_bad_input() {
        let start = pose([0.5, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0]);
        let centre = Point3::new(0.4, 0.0, 0.0);
        // θ_max = 5° → N = ⌊2.5⌋ = 2 → 3 waypoints; 1.5° → no step at all.
        let mv = CircleMove { centre, max_angle_deg: 5.0, speed: 0.1 };
        assert_eq!(circle(&start, &mv).unwrap().len(), 3);
        let mv = CircleMove { centre, max_angle_deg: 1.5, speed: 0.1 };
        assert_eq!(circle(&start, &mv).unwrap_err(), TrajectoryError::AngleBelowOneStep(1.5));
        let mv = CircleMove { centre, max_angle_deg: 30.0, speed: 0.0 };
        assert_eq!(circle(&start, &mv).unwrap_err(), TrajectoryError::NonPositiveSpeed(0.0));
        let mv = CircleMove { centre: Point3::new(f64::NAN, 0.0, 0.0), max_angle_deg: 30.0, speed: 0.1 };
        assert_eq!(circle(&start, &mv).unwrap_err(), TrajectoryError::NonFinite("circle centre"));
        let mv = StraightMove { target_centre: centre, direction: Vector3::zeros(), distance: 0.01, speed: 0.1 };
        assert_eq!(straight(&start, &mv).unwrap_err(), TrajectoryError::ZeroDirection);
    }

    #[test]
    fn linear_segments_are_evenly_spaced_and_end_exactly() {
        // 12 mm → ⌈2.4⌉ = 3 steps of 4 mm.
        let from = pose([0.0, 0.0, 0.0], DOWN);
        let to = pose([0.012, 0.0, 0.0], DOWN);
        let t = linear(&from, &to, 0.1).unwrap();
        let expected_x = [0.004, 0.008, 0.012];
        assert_eq!(t.len(), 3);
        for (w, x) in t.waypoints.iter().zip(expected_x) {
            assert_point(&w.position, [x, 0.0, 0.0]);
            assert_quat(&w.orientation, DOWN);
        }
        // A pure 10° turn about z → 5 steps of 2°: (cos 1°, 0, 0, sin 1°) first.
        let turned = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 10f64.to_radians()),
        );
        let t = linear(&Isometry3::identity(), &turned, 0.1).unwrap();
        assert_eq!(t.len(), 5);
        assert_quat(&t.waypoints[0].orientation, [0.9998476951563913, 0.0, 0.0, 0.01745240643728351]);
        assert_point(&t.waypoints[0].position, [0.0, 0.0, 0.0]);
    }

    #[test]
    fn approach_and_retreat() {
        // Pre-contact at (0.4, 0, 0.1), approaching downwards (−z) from 3 cm above; the robot is at
        // (0.4, 0, 0.14): 1 cm down to the stand-off (2 steps), then 3 cm to pre-contact (6 steps).
        let current = pose([0.4, 0.0, 0.14], DOWN);
        let pre = pose([0.4, 0.0, 0.1], DOWN);
        let t = approach(&current, &pre, &Vector3::new(0.0, 0.0, -1.0), 0.03, 0.2).unwrap();
        assert_eq!(t.len(), 8);
        assert_point(&t.waypoints[1].position, [0.4, 0.0, 0.13]);
        assert_point(&t.waypoints[7].position, [0.4, 0.0, 0.1]);
        let r = retreat(&pre, &Vector3::new(0.0, 0.0, 2.0), 0.05, 0.2).unwrap();
        assert_eq!(r.len(), 10);
        assert_point(&r.waypoints[9].position, [0.4, 0.0, 0.15]);
    }

    #[test]
    fn grasp_offset_maps_tool_poses_to_tcp_poses() {
        // The tool's frame sits 10 cm along the TCP's z axis; with the tool pointing down at
        // (0.5, 0, 0.2), the TCP is 10 cm above it at (0.5, 0, 0.3) with the same orientation.
        let world_from_tcp = pose([0.5, 0.0, 0.3], DOWN);
        let world_from_tool = pose([0.5, 0.0, 0.2], DOWN);
        let offset = tcp_from_tool(&world_from_tcp, &world_from_tool);
        assert!((offset.translation.vector - Vector3::new(0.0, 0.0, 0.1)).norm() < TOL);
        assert!(offset.rotation.angle() < TOL);
        let tool_path = Trajectory {
            waypoints: vec![Waypoint {
                position: Point3::new(0.5, 0.0, 0.2),
                orientation: world_from_tool.rotation,
                speed: 0.3,
            }],
        };
        let tcp_path = to_tcp(&tool_path, &offset);
        assert_point(&tcp_path.waypoints[0].position, [0.5, 0.0, 0.3]);
        assert_quat(&tcp_path.waypoints[0].orientation, DOWN);
        assert_eq!(tcp_path.waypoints[0].speed, 0.3);
    }
}
