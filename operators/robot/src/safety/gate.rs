//! The safety gate: every trajectory passes it before it reaches a robot.
//!
//! [`SafetyGate::check`] walks the TCP waypoints in order and refuses the whole trajectory at
//! the first waypoint that breaks a rule, naming the waypoint and the reason ([`Refusal`]):
//!
//! 1. the pose is finite and the commanded speed is positive and at most the TCP speed limit;
//! 2. the TCP position lies in the workspace box (robot base frame);
//! 3. the flange pose has an inverse-kinematics solution within the joint limits;
//! 4. branch continuity: the solution nearest the previous configuration (the start joints for
//!    the first waypoint) moves no joint more than `max_joint_step`; a bigger jump means the path
//!    crosses a singularity or the arm would flip to another branch mid-path;
//! 5. joint speeds over each segment are within the model's limits;
//! 6. the TCP acceleration between consecutive moving segments is within the limit;
//! 7. no arm link and no capsule of the held tool comes closer than the margin to an obstacle
//!    of the known scene ([`crate::safety::collision`]), at the waypoint or on the way to it (the joint
//!    segment from the previous configuration, sampled finer than the margin).
//!
//! Timing model. A segment ending at waypoint i takes `length / speedᵢ`; a segment that only
//! turns the tool takes as long as the fastest joint needs at its speed limit; a repeated
//! waypoint takes no time. Acceleration is the change of the TCP velocity vector between two
//! consecutive moving segments over their mean duration. The ramps from rest at the start, to
//! rest at the end, and at a corner sharper than [`STOP_CORNER_DEG`] (a stop point, e.g. the
//! bottom of a hammer stroke before the retreat, or the turn from a free move into the final
//! approach) are the executor's: it comes to rest there and starts again within the
//! acceleration limit, as a `moveL` without blend radius does and as a watchdog stop must.
//!
//! A collision on the way to waypoint i is reported at waypoint i. Self-collision of the arm is
//! not checked.
//!
//! The accepted path is then timed ([`crate::safety::timing`]: ramps from and to rest at the
//! start, the end and the stop points, within the TCP acceleration limit, never faster than the
//! timing above) and sampled every `sample_period` as joint configurations, linear in joint space
//! between the checked ones; every sample step is checked against the joint speed limits and
//! every change of joint velocity against `max_joint_acceleration`. Those samples are what the
//! arm plays back: the arm runs exactly the configurations checked here.

use std::sync::Arc;

use cellflow_schemas::{CheckedLimits, CheckedStart, CheckedTrajectoryMsg, JointSample, Trajectory, Waypoint};
use nalgebra::{Isometry3, Point3, Vector3};

use crate::kinematics::rotation_vector::ur_pose_from_isometry;
use crate::kinematics::{ArmModel, Joints};
use crate::safety::collision::CollisionModel;
use crate::safety::timing::{Segment, TimingError, sample_joints};

/// A waypoint where the path turns by more than this is a stop point (see the module doc).
pub const STOP_CORNER_DEG: f64 = 45.0;

/// An axis-aligned box (m, robot base frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorkspaceBox {
    pub min: Point3<f64>,
    pub max: Point3<f64>,
}

/// A workspace box with an axis whose minimum is not below its maximum (or not finite).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the {axis} minimum {min} m is not below the {axis} maximum {max} m")]
pub struct EmptyWorkspace {
    pub axis: char,
    pub min: f64,
    pub max: f64,
}

impl WorkspaceBox {
    /// The box `[xmin, ymin, zmin, xmax, ymax, zmax]` (m, robot base frame); each minimum must
    /// be below its maximum.
    pub fn from_bounds(bounds: [f64; 6]) -> Result<WorkspaceBox, EmptyWorkspace> {
        let [x0, y0, z0, x1, y1, z1] = bounds;
        for (axis, min, max) in [('x', x0, x1), ('y', y0, y1), ('z', z0, z1)] {
            if !(min < max && min.is_finite() && max.is_finite()) {
                return Err(EmptyWorkspace { axis, min, max });
            }
        }
        Ok(WorkspaceBox { min: Point3::new(x0, y0, z0), max: Point3::new(x1, y1, z1) })
    }

    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// Limits of the gate. Defaults are conservative for a collaborative cell; the controller's own
/// safety limits stay in force beneath them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyLimits {
    /// m/s (UR's collaborative default TCP speed limit is 1.5 m/s; 1 m/s here).
    pub max_tcp_speed: f64,
    /// m/s².
    pub max_tcp_acceleration: f64,
    pub workspace: WorkspaceBox,
    /// rad: the most any joint may move between consecutive waypoints.
    pub max_joint_step: f64,
    /// rad/s²: the largest change of any joint's speed between samples of the timed path.
    pub max_joint_acceleration: f64,
}

impl Default for SafetyLimits {
    fn default() -> SafetyLimits {
        SafetyLimits {
            max_tcp_speed: 1.0,
            max_tcp_acceleration: 2.5,
            workspace: WorkspaceBox { min: Point3::new(-1.0, -1.0, 0.0), max: Point3::new(1.0, 1.0, 1.2) },
            max_joint_step: 0.5,
            max_joint_acceleration: 10.0,
        }
    }
}

/// Why one waypoint is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RefusalReason {
    #[error("the pose is not finite")]
    NonFinite,
    #[error("speed {speed} m/s is not in (0, {limit}] m/s")]
    Speed { speed: f64, limit: f64 },
    #[error("TCP position ({:.4}, {:.4}, {:.4}) m is outside the workspace box", position[0], position[1], position[2])]
    OutsideWorkspace { position: [f64; 3] },
    #[error("the pose is out of the arm's reach (no inverse-kinematics solution)")]
    Unreachable,
    #[error("every inverse-kinematics solution breaks a joint limit (joint {joint} at {value:.4} rad)")]
    JointLimit { joint: usize, value: f64 },
    #[error(
        "joint {joint} would jump {step:.4} rad from the previous waypoint (limit {limit} rad): a singularity or a branch flip"
    )]
    BranchJump { joint: usize, step: f64, limit: f64 },
    #[error("joint {joint} would turn at {speed:.3} rad/s (limit {limit:.3} rad/s)")]
    JointSpeed { joint: usize, speed: f64, limit: f64 },
    #[error("TCP acceleration {acceleration:.3} m/s² exceeds {limit} m/s²")]
    Acceleration { acceleration: f64, limit: f64 },
    #[error("link `{link}` collides with obstacle `{obstacle}` ({distance:.4} m apart, margin {margin} m)")]
    Collision { link: String, obstacle: String, distance: f64, margin: f64 },
    #[error("joint {joint} would accelerate at {acceleration:.3} rad/s² (limit {limit} rad/s²)")]
    JointAcceleration { joint: usize, acceleration: f64, limit: f64 },
    #[error("the path cannot be timed: {0}")]
    Timing(TimingError),
}

/// A refused trajectory: the first waypoint that breaks a rule, and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("trajectory refused at waypoint {waypoint}: {reason}")]
pub struct Refusal {
    /// Index into the trajectory's waypoints.
    pub waypoint: usize,
    pub reason: RefusalReason,
}

/// The joint-space path of an accepted trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct JointPath {
    /// One configuration per waypoint, continuous from the start joints.
    pub joints: Vec<Joints>,
    /// Duration of the segment ending at each waypoint (s), under the gate's timing model.
    pub durations: Vec<f64>,
    /// The segment ending at each waypoint in the path coordinate of the timing.
    pub segments: Vec<Segment>,
    /// The timed path the arm plays back: the start at time 0, then one sample per
    /// [`SafetyGate::sample_period`].
    pub samples: Vec<JointSample>,
}

/// The gate for one arm in one cell.
#[derive(Clone)]
pub struct SafetyGate {
    pub model: ArmModel,
    pub limits: SafetyLimits,
    /// The robot base in the trajectory's frame is `base_from_world⁻¹`.
    pub base_from_world: Isometry3<f64>,
    /// The TCP offset set on the controller: the TCP in the flange frame.
    pub flange_from_tcp: Isometry3<f64>,
    /// The arm, its tool and the scene; `None`: no collision check.
    pub collision: Option<Arc<CollisionModel>>,
    /// Time between samples of the timed path (s).
    pub sample_period: f64,
}

/// The default time between samples of the timed path: 8 ms, one CB3 controller cycle and four
/// e-Series cycles (the arm interpolates linearly in joint space in between).
pub const SAMPLE_PERIOD: f64 = 0.008;

impl SafetyGate {
    pub fn new(model: ArmModel, limits: SafetyLimits) -> SafetyGate {
        SafetyGate {
            model,
            limits,
            base_from_world: Isometry3::identity(),
            flange_from_tcp: Isometry3::identity(),
            collision: None,
            sample_period: SAMPLE_PERIOD,
        }
    }

    /// Checks `trajectory` (TCP poses, world frame) starting from the arm at `start`, and times
    /// the accepted path.
    pub fn check(&self, trajectory: &Trajectory, start: &Joints) -> Result<JointPath, Refusal> {
        let tcp_from_flange = self.flange_from_tcp.inverse();
        let start_tcp = self.model.forward(start) * self.flange_from_tcp;
        let mut previous_joints = *start;
        let mut previous_position = Point3::from(start_tcp.translation.vector);
        let mut previous_velocity: Option<(Vector3<f64>, f64)> = None;
        let mut joints = Vec::with_capacity(trajectory.len());
        let mut durations = Vec::with_capacity(trajectory.len());
        let mut segments = Vec::with_capacity(trajectory.len());
        let mut previous_tangent: Option<Joints> = None;
        for (index, waypoint) in trajectory.waypoints.iter().enumerate() {
            let refuse = |reason| Refusal { waypoint: index, reason };
            let base_from_tcp = self.check_pose(waypoint).map_err(refuse)?;
            let position = Point3::from(base_from_tcp.translation.vector);
            let q = self.solve(&(base_from_tcp * tcp_from_flange), &previous_joints).map_err(refuse)?;

            // 5. Segment timing and joint speeds.
            let step = position - previous_position;
            let length = step.norm();
            let joint_time =
                (0..6).map(|j| (q[j] - previous_joints[j]).abs() / self.model.max_joint_speed[j]).fold(0.0, f64::max);
            let duration = if length > 1e-9 { length / waypoint.speed } else { joint_time };
            if duration > 0.0 {
                for j in 0..6 {
                    let speed = (q[j] - previous_joints[j]).abs() / duration;
                    // The tiny slack absorbs rounding in rotation-only segments timed by this joint.
                    if speed > self.model.max_joint_speed[j] * (1.0 + 1e-9) {
                        return Err(refuse(RefusalReason::JointSpeed {
                            joint: j,
                            speed,
                            limit: self.model.max_joint_speed[j],
                        }));
                    }
                }
            }

            // 6. Acceleration between consecutive moving segments (not across a stop point).
            let mut stop_before = false;
            if length > 1e-9 {
                let velocity = step * (waypoint.speed / length);
                let smooth = |before: &Vector3<f64>| {
                    velocity.dot(before) >= STOP_CORNER_DEG.to_radians().cos() * velocity.norm() * before.norm()
                };
                stop_before = previous_velocity.is_some_and(|(before, _)| !smooth(&before));
                if let Some((before, before_duration)) = previous_velocity
                    && smooth(&before)
                {
                    let acceleration = (velocity - before).norm() / ((duration + before_duration) / 2.0);
                    if acceleration > self.limits.max_tcp_acceleration {
                        return Err(refuse(RefusalReason::Acceleration {
                            acceleration,
                            limit: self.limits.max_tcp_acceleration,
                        }));
                    }
                }
                previous_velocity = Some((velocity, duration));
            }

            // 7. Collision with the scene.
            if let Some(contact) =
                self.collision.as_ref().and_then(|c| c.first_contact_on_segment(&previous_joints, &q))
            {
                return Err(refuse(RefusalReason::Collision {
                    link: contact.link,
                    obstacle: contact.obstacle,
                    distance: contact.distance,
                    margin: self.collision.as_ref().map_or(0.0, |c| c.margin()),
                }));
            }

            // A turn in place covers, at its speed, the distance its duration takes.
            let path_length = if length > 1e-9 { length } else { duration * waypoint.speed };
            segments.push(self.timing_segment(
                &previous_joints,
                &q,
                path_length,
                waypoint.speed,
                stop_before,
                &mut previous_tangent,
            ));
            joints.push(q);
            durations.push(duration);
            previous_joints = q;
            previous_position = position;
        }
        let samples = self.timed(start, &joints, &segments, trajectory.len())?;
        Ok(JointPath { joints, durations, segments, samples })
    }

    /// The segment from `from` to `to` in the timing's path coordinate. Within a segment the
    /// joints change by `t = Δq / length` per metre, so a path acceleration `a` is a joint
    /// acceleration `a·|t|`; at a junction the joint velocity turns by `u·|Δt|` within about one
    /// sample. The ramps get two thirds of the joint acceleration limit (the last braking step
    /// of a ramp can change the speed by up to two steps, as the distance left is rarely a whole
    /// number of them) and the junction one third, so a sample that straddles a junction during
    /// a ramp stays within it: the segment's acceleration is at most
    /// `max_joint_acceleration / (3·|t|)`, the junction's speed at most
    /// `max_joint_acceleration·dt / (3·|Δt|)` (`|·|` the largest joint).
    fn timing_segment(
        &self,
        from: &Joints,
        to: &Joints,
        length: f64,
        cap: f64,
        stop_before: bool,
        previous_tangent: &mut Option<Joints>,
    ) -> Segment {
        let largest = |v: &Joints| v.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let third = self.limits.max_joint_acceleration / 3.0;
        let mut accel = self.limits.max_tcp_acceleration;
        let mut junction_limit = f64::INFINITY;
        if length > 1e-12 {
            let tangent: Joints = std::array::from_fn(|j| (to[j] - from[j]) / length);
            if largest(&tangent) > 0.0 {
                accel = accel.min(third / largest(&tangent));
            }
            if let Some(before) = previous_tangent {
                let turn: Joints = std::array::from_fn(|j| tangent[j] - before[j]);
                if largest(&turn) > 0.0 {
                    junction_limit = third * self.sample_period / largest(&turn);
                }
            }
            *previous_tangent = Some(tangent);
        }
        Segment { length, cap, accel, junction_limit, stop_before }
    }

    /// The timed samples of the accepted path, each step within the joint speed limits and each
    /// change of joint speed within `max_joint_acceleration`; a violation is reported at the
    /// waypoint the sample lies before.
    fn timed(
        &self,
        start: &Joints,
        joints: &[Joints],
        segments: &[Segment],
        waypoints: usize,
    ) -> Result<Vec<JointSample>, Refusal> {
        let last = waypoints.saturating_sub(1);
        let dt = self.sample_period;
        let (samples, on_the_way_to) = sample_joints(start, joints, segments, dt)
            .map_err(|e| Refusal { waypoint: last, reason: RefusalReason::Timing(e) })?;
        let mut previous_speed = [0.0; 6];
        for (w, &waypoint) in samples.windows(2).zip(&on_the_way_to) {
            let speed: Joints = std::array::from_fn(|j| (w[1].joints[j] - w[0].joints[j]) / dt);
            for j in 0..6 {
                // The tiny slack absorbs rounding of the profile's last partial sample.
                if speed[j].abs() > self.model.max_joint_speed[j] * (1.0 + 1e-9) {
                    let reason = RefusalReason::JointSpeed {
                        joint: j,
                        speed: speed[j].abs(),
                        limit: self.model.max_joint_speed[j],
                    };
                    return Err(Refusal { waypoint, reason });
                }
                let acceleration = (speed[j] - previous_speed[j]).abs() / dt;
                if acceleration > self.limits.max_joint_acceleration {
                    let limit = self.limits.max_joint_acceleration;
                    return Err(Refusal {
                        waypoint,
                        reason: RefusalReason::JointAcceleration { joint: j, acceleration, limit },
                    });
                }
            }
            previous_speed = speed;
        }
        // Coming to rest after the last sample.
        for (j, v) in previous_speed.iter().enumerate() {
            let acceleration = v.abs() / dt;
            if acceleration > self.limits.max_joint_acceleration {
                let limit = self.limits.max_joint_acceleration;
                return Err(Refusal {
                    waypoint: last,
                    reason: RefusalReason::JointAcceleration { joint: j, acceleration, limit },
                });
            }
        }
        Ok(samples)
    }

    /// The message an arm driver takes for `path`, accepted from `start` for a trajectory of
    /// `waypoint_count` waypoints in frame `source_frame_id`: the path in joint space, and the
    /// arm, TCP, frames and limits it was checked for.
    pub fn message(
        &self,
        id: String,
        source_frame_id: &str,
        start: CheckedStart,
        path: JointPath,
        waypoint_count: usize,
    ) -> CheckedTrajectoryMsg {
        let w = &self.limits.workspace;
        CheckedTrajectoryMsg {
            id,
            arm_model: self.model.name.to_string(),
            tcp_offset: ur_pose_from_isometry(&self.flange_from_tcp),
            frame_id: "base".into(),
            source_frame_id: source_frame_id.to_string(),
            base_from_source: ur_pose_from_isometry(&self.base_from_world),
            start,
            limits: CheckedLimits {
                max_tcp_speed: self.limits.max_tcp_speed,
                max_tcp_acceleration: self.limits.max_tcp_acceleration,
                max_joint_speed: self.model.max_joint_speed,
                max_joint_acceleration: self.limits.max_joint_acceleration,
                max_joint_step: self.limits.max_joint_step,
                workspace: [w.min.x, w.min.y, w.min.z, w.max.x, w.max.y, w.max.z],
                collision_margin: self.collision.as_ref().map(|c| c.margin()),
            },
            waypoint_count,
            path: path.samples,
        }
    }

    /// Rules 1 and 2; returns `base_from_tcp`.
    fn check_pose(&self, waypoint: &Waypoint) -> Result<Isometry3<f64>, RefusalReason> {
        let finite = waypoint.position.coords.iter().chain(waypoint.orientation.coords.iter()).all(|v| v.is_finite());
        if !finite {
            return Err(RefusalReason::NonFinite);
        }
        let limit = self.limits.max_tcp_speed;
        if !(waypoint.speed > 0.0 && waypoint.speed <= limit) {
            return Err(RefusalReason::Speed { speed: waypoint.speed, limit });
        }
        let base_from_tcp = self.base_from_world * waypoint.pose();
        let position = Point3::from(base_from_tcp.translation.vector);
        if !self.limits.workspace.contains(&position) {
            return Err(RefusalReason::OutsideWorkspace { position: [position.x, position.y, position.z] });
        }
        Ok(base_from_tcp)
    }

    /// Rules 3 and 4: the IK solution nearest `previous`, shifted by whole turns into the limits.
    fn solve(&self, base_from_flange: &Isometry3<f64>, previous: &Joints) -> Result<Joints, RefusalReason> {
        let solutions = self.model.inverse(base_from_flange, previous[5]);
        let Some(first) = solutions.first() else {
            return Err(RefusalReason::Unreachable);
        };
        let largest_step = |q: &Joints| {
            (0..6).map(|j| (j, (q[j] - previous[j]).abs())).fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
        };
        let best = solutions
            .iter()
            .filter_map(|s| self.model.nearest_equivalent(&s.joints, previous))
            .min_by(|a, b| largest_step(a).1.total_cmp(&largest_step(b).1));
        let Some(q) = best else {
            let (joint, value) = self.model.limit_violation(&first.joints).unwrap_or((0, first.joints[0]));
            return Err(RefusalReason::JointLimit { joint, value });
        };
        let (joint, step) = largest_step(&q);
        if step > self.limits.max_joint_step {
            return Err(RefusalReason::BranchJump { joint, step, limit: self.limits.max_joint_step });
        }
        Ok(q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{UR5, wrap_to_pi};
    use crate::safety::collision::Scene;
    use crate::test_paths::line;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A comfortable UR5 configuration with the flange pointing down in front of the robot.
    const HOME: Joints = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0];

    fn gate() -> SafetyGate {
        SafetyGate::new(UR5, SafetyLimits::default())
    }

    fn home_pose() -> Isometry3<f64> {
        UR5.forward(&HOME)
    }

    fn stroke(depth: f64, speed: f64) -> Trajectory {
        crate::test_paths::stroke(&home_pose(), depth, speed)
    }

    #[test]
    fn a_straight_stroke_passes_with_a_continuous_joint_path() {
        let t = stroke(0.05, 0.1);
        let checked = gate().check(&t, &HOME).unwrap();
        assert_eq!(checked.joints.len(), t.len());
        let mut previous = HOME;
        for (q, w) in checked.joints.iter().zip(&t.waypoints) {
            let reached = UR5.forward(q);
            assert!((reached.translation.vector - w.position.coords).norm() < 1e-9);
            assert!(reached.rotation.angle_to(&w.orientation) < 1e-9);
            assert!((0..6).all(|j| (q[j] - previous[j]).abs() < 0.05), "{q:?} after {previous:?}");
            previous = *q;
        }
        // 5 mm at 0.1 m/s: 50 ms per step; the repeated final point takes no time.
        assert!((checked.durations[0] - 0.05).abs() < 1e-9);
        assert_eq!(*checked.durations.last().unwrap(), 0.0);
    }

    #[test]
    fn leaving_the_workspace_names_the_first_waypoint_outside() {
        // Allow only 2 cm below the home height.
        let mut limits = SafetyLimits::default();
        limits.workspace.min.z = home_pose().translation.z - 0.02;
        let refusal = SafetyGate::new(UR5, limits).check(&stroke(0.05, 0.1), &HOME).unwrap_err();
        // Waypoints are 5 mm apart: the 5th (index 4) is 2.5 cm down, the first below 2 cm.
        assert_eq!(refusal.waypoint, 4);
        assert!(matches!(refusal.reason, RefusalReason::OutsideWorkspace { .. }), "{refusal}");
    }

    #[test]
    fn unreachable_and_too_fast_waypoints_are_refused() {
        // Straight out from home, radially away from the base axis, 0.6 m further: beyond the
        // UR5's 0.85 m reach (the workspace box is widened so that reach is what fails).
        let home = home_pose();
        let outward = Vector3::new(home.translation.x, home.translation.y, 0.0).normalize();
        let far = Translation3::from(outward * 0.6) * home;
        let limits = SafetyLimits {
            workspace: WorkspaceBox { min: Point3::new(-2.0, -2.0, -2.0), max: Point3::new(2.0, 2.0, 2.0) },
            ..SafetyLimits::default()
        };
        let gate_wide = SafetyGate::new(UR5, limits);
        let jump = Trajectory {
            waypoints: vec![Waypoint {
                position: Point3::from(far.translation.vector),
                orientation: far.rotation,
                speed: 0.2,
            }],
        };
        assert_eq!(
            gate_wide.check(&jump, &HOME).unwrap_err(),
            Refusal { waypoint: 0, reason: RefusalReason::Unreachable }
        );
        // Walking there in 5 mm steps, the elbow speeds up as the arm stretches towards its
        // singularity and breaks its speed limit before the reach runs out.
        let refusal = gate_wide.check(&line(&home, &far, 0.2), &HOME).unwrap_err();
        assert!(matches!(refusal.reason, RefusalReason::JointSpeed { joint: 2, .. }), "{refusal}");
        let refusal = gate().check(&stroke(0.05, 1.5), &HOME).unwrap_err();
        assert_eq!(refusal, Refusal { waypoint: 0, reason: RefusalReason::Speed { speed: 1.5, limit: 1.0 } });
    }

    #[test]
    fn a_speed_jump_is_an_acceleration_refusal() {
        let mut t = stroke(0.05, 0.1);
        t.waypoints[3].speed = 0.5;
        // Segments 2 → 3: velocity 0.1 → 0.5 m/s down over (0.05 s + 0.01 s)/2: 13.3 m/s².
        let refusal = gate().check(&t, &HOME).unwrap_err();
        assert_eq!(refusal.waypoint, 3);
        match refusal.reason {
            RefusalReason::Acceleration { acceleration, .. } => assert!((acceleration - 0.4 / 0.03).abs() < 1e-6),
            other => panic!("{other}"),
        }
    }

    #[test]
    fn a_reversal_is_a_stop_not_an_acceleration() {
        // Down 2 cm and straight back up at 0.1 m/s.
        let down = stroke(0.02, 0.1);
        let bottom = down.last_pose().unwrap();
        let t = down.then(line(&bottom, &home_pose(), 0.1));
        assert!(gate().check(&t, &HOME).is_ok());
    }

    #[test]
    fn a_jump_in_joint_space_is_refused() {
        // The first waypoint is home turned 1 rad about the base axis: joint 0 would jump 1 rad.
        let turned = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0))
            * home_pose();
        let t = Trajectory {
            waypoints: vec![Waypoint {
                position: Point3::from(turned.translation.vector),
                orientation: turned.rotation,
                speed: 0.1,
            }],
        };
        let refusal = gate().check(&t, &HOME).unwrap_err();
        match refusal.reason {
            RefusalReason::BranchJump { joint: 0, step, .. } => assert!((step - 1.0).abs() < 1e-9),
            other => panic!("{other}"),
        }
    }

    #[test]
    fn a_fast_wrist_turn_on_a_short_move_breaks_the_joint_speed() {
        // Wrist 3 turns 0.4 rad while the TCP moves 5 mm at 0.25 m/s (20 ms): 20 rad/s.
        let mut q = HOME;
        q[5] += 0.4;
        let pose =
            Isometry3::from_parts(Translation3::new(0.0, 0.0, -0.005), UnitQuaternion::identity()) * UR5.forward(&q);
        let t = Trajectory {
            waypoints: vec![Waypoint {
                position: Point3::from(pose.translation.vector),
                orientation: pose.rotation,
                speed: 0.25,
            }],
        };
        let refusal = gate().check(&t, &HOME).unwrap_err();
        assert!(matches!(refusal.reason, RefusalReason::JointSpeed { joint: 5, .. }), "{refusal}");
        // The same turn in place is timed by the joint limit and passes.
        let in_place = UR5.forward(&q);
        let t = Trajectory {
            waypoints: vec![Waypoint {
                position: Point3::from(in_place.translation.vector),
                orientation: in_place.rotation,
                speed: 0.25,
            }],
        };
        let checked = gate().check(&t, &HOME).unwrap();
        assert!((wrap_to_pi(checked.joints[0][5] - q[5])).abs() < 1e-9);
        assert!((checked.durations[0] - 0.4 / UR5.max_joint_speed[5]).abs() < 1e-9);
    }

    /// The gate with a box 10.25 cm below the home TCP, `beside` metres off to the side (−y, away
    /// from the arm), and a 1 cm margin.
    fn gate_with_box(beside: f64) -> SafetyGate {
        let tcp = home_pose().translation.vector;
        let (x, y, z) = (tcp.x, tcp.y - beside, tcp.z - 0.1025);
        let yaml = format!(
            "objects:\n  - name: fixture\n    parts:\n      - box: {{ min: [{}, {}, {}], max: [{}, {}, {}] }}\n",
            x - 0.05,
            y - 0.05,
            z - 0.1,
            x + 0.05,
            y + 0.05,
            z
        );
        let scene = Scene::from_yaml(&yaml, "test").unwrap();
        let model =
            CollisionModel::new(UR5, &scene, vec![], Isometry3::identity(), Isometry3::identity(), 0.01).unwrap();
        SafetyGate { collision: Some(Arc::new(model)), ..gate() }
    }

    #[test]
    fn a_stroke_into_a_box_is_refused_at_the_first_waypoint_too_close_and_one_beside_it_passes() {
        let t = stroke(0.15, 0.1);
        // The flange end of wrist 3 (radius 4.5 cm) plus the 1 cm margin reach 5.5 cm below the
        // flange: the box top 10.25 cm down is reached after 4.75 cm, on the way to the 10th
        // waypoint (5 cm).
        let refusal = gate_with_box(0.0).check(&t, &HOME).unwrap_err();
        assert_eq!(refusal.waypoint, 9, "{refusal}");
        match &refusal.reason {
            RefusalReason::Collision { link, obstacle, distance, .. } => {
                assert_eq!((link.as_str(), obstacle.as_str()), ("wrist_3", "fixture"));
                // Found on the way from waypoint 8 (1 cm clear) to 9 (7.5 mm): just inside the margin.
                assert!(*distance < 0.01 && *distance >= 0.0075 - 1e-4, "{distance}");
            }
            other => panic!("{other}"),
        }
        assert!(
            refusal.to_string().starts_with("trajectory refused at waypoint 9: link `wrist_3` collides"),
            "{refusal}"
        );
        // 20 cm to the side the same stroke is clear.
        let checked = gate_with_box(0.2).check(&t, &HOME).unwrap();
        assert_eq!(checked.joints.len(), t.len());
    }

    #[test]
    fn a_wall_between_two_clear_waypoints_is_found_on_the_way() {
        // One 20 cm move sideways (−y, away from the arm) through a 1 cm wall halfway, as high as
        // the flange end of wrist 3 (the forearm passes 2.7 cm above it); both end
        // configurations are 5 cm clear of it.
        let home = home_pose();
        let target = Translation3::new(0.0, -0.2, 0.0) * home;
        let t = Trajectory {
            waypoints: vec![
                Waypoint { position: Point3::from(home.translation.vector), orientation: home.rotation, speed: 0.1 },
                Waypoint {
                    position: Point3::from(target.translation.vector),
                    orientation: target.rotation,
                    speed: 0.1,
                },
            ],
        };
        let wall_at = |dy: f64| {
            let c = home.translation.vector;
            let yaml = format!(
                "objects:\n  - name: wall\n    parts:\n      - box: {{ min: [{}, {}, {}], max: [{}, {}, {}] }}\n",
                c.x - 0.1,
                c.y - dy - 0.005,
                c.z - 0.1,
                c.x + 0.1,
                c.y - dy + 0.005,
                c.z + 0.01
            );
            let scene = Scene::from_yaml(&yaml, "test").unwrap();
            let model =
                CollisionModel::new(UR5, &scene, vec![], Isometry3::identity(), Isometry3::identity(), 0.01).unwrap();
            SafetyGate { collision: Some(Arc::new(model)), ..gate() }
        };
        let free = gate().check(&t, &HOME).unwrap();
        let blocked = wall_at(0.1);
        let model = blocked.collision.as_ref().unwrap();
        assert_eq!(model.first_contact(&free.joints[0]), None);
        assert_eq!(model.first_contact(&free.joints[1]), None);
        let refusal = blocked.check(&t, &HOME).unwrap_err();
        assert_eq!(refusal.waypoint, 1, "{refusal}");
        assert!(
            matches!(&refusal.reason, RefusalReason::Collision { obstacle, .. } if obstacle == "wall"),
            "{refusal}"
        );
        // The same wall beyond the target is not in the way.
        wall_at(0.35).check(&t, &HOME).unwrap();
    }

    #[test]
    fn a_workspace_box_needs_each_minimum_below_its_maximum() {
        let b = WorkspaceBox::from_bounds([-1.0, -1.0, 0.0, 1.0, 1.0, 1.2]).unwrap();
        assert_eq!(b, SafetyLimits::default().workspace);
        let err = WorkspaceBox::from_bounds([-1.0, 1.0, 0.0, 1.0, 1.0, 1.2]).unwrap_err();
        assert_eq!(err.to_string(), "the y minimum 1 m is not below the y maximum 1 m");
        assert!(WorkspaceBox::from_bounds([0.0, 0.0, 0.0, 1.0, 1.0, f64::INFINITY]).is_err());
    }

    #[test]
    fn refusals_read_well() {
        let r = Refusal { waypoint: 7, reason: RefusalReason::Unreachable };
        assert_eq!(
            r.to_string(),
            "trajectory refused at waypoint 7: the pose is out of the arm's reach (no inverse-kinematics solution)"
        );
    }
}
