//! Turns a trajectory of TCP waypoints into one setpoint per controller cycle, within the speed
//! and acceleration limits.
//!
//! The path is the polyline from the arm's pose through every waypoint; position is interpolated
//! linearly and orientation by slerp along each segment. Progress along a segment is measured in
//! a length that covers both: `max(|Δp|, |Δθ|·k)` with `k = max_tcp_speed / max_angular_speed`
//! (m/rad), so a segment that mostly turns the tool is slowed to the angular limit.
//!
//! Speed profile. Segment i is capped at `min(speedᵢ, max_tcp_speed)` (the waypoint's speed is
//! that of the segment ending at it, as in the safety gate). The speed at each junction is at most
//! both neighbours' caps, zero at the start, the end and at stop points (corners sharper than
//! [`crate::safety::STOP_CORNER_DEG`]), and reachable with the acceleration limit from both
//! neighbours (a forward and a backward pass). Each cycle the speed rises by at most `a·dt` and
//! stays below `√(u² + 2a·remaining)` so it can brake to the next junction speed `u`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::safety::STOP_CORNER_DEG;
use cellflow_schemas::Trajectory;

/// Limits the stream respects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamLimits {
    /// m/s.
    pub max_tcp_speed: f64,
    /// m/s².
    pub max_tcp_acceleration: f64,
    /// rad/s.
    pub max_angular_speed: f64,
}

impl Default for StreamLimits {
    fn default() -> StreamLimits {
        StreamLimits { max_tcp_speed: 0.25, max_tcp_acceleration: 1.2, max_angular_speed: 1.0 }
    }
}

#[derive(Clone, Debug)]
struct Segment {
    from: Isometry3<f64>,
    to: Isometry3<f64>,
    length: f64,
    cap: f64,
    /// Index of the waypoint the segment ends at.
    waypoint: usize,
}

/// Why a trajectory cannot be streamed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StreamError {
    #[error("the trajectory has no waypoints")]
    Empty,
    #[error("waypoint {0}: speed must be positive and finite")]
    Speed(usize),
    #[error("limits must be positive and finite")]
    Limits,
}

/// The per-cycle setpoints of one trajectory.
#[derive(Clone, Debug)]
pub struct SetpointStream {
    segments: Vec<Segment>,
    /// Speed at the end of each segment.
    junction: Vec<f64>,
    accel: f64,
    dt: f64,
    index: usize,
    s: f64,
    v: f64,
    waypoints: usize,
}

fn corner_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    if a.norm() < 1e-9 || b.norm() < 1e-9 {
        return 0.0;
    }
    a.angle(b).to_degrees()
}

impl SetpointStream {
    /// Streams `trajectory` (TCP poses in the robot base frame) from the pose `start`, one setpoint
    /// every `dt` seconds.
    pub fn new(
        start: Isometry3<f64>,
        trajectory: &Trajectory,
        limits: StreamLimits,
        dt: f64,
    ) -> Result<SetpointStream, StreamError> {
        if trajectory.waypoints.is_empty() {
            return Err(StreamError::Empty);
        }
        let ok = |x: f64| x.is_finite() && x > 0.0;
        if !(ok(limits.max_tcp_speed) && ok(limits.max_tcp_acceleration) && ok(limits.max_angular_speed) && ok(dt)) {
            return Err(StreamError::Limits);
        }
        let k = limits.max_tcp_speed / limits.max_angular_speed;
        let mut segments = Vec::with_capacity(trajectory.waypoints.len());
        let mut from = start;
        for (i, w) in trajectory.waypoints.iter().enumerate() {
            if !ok(w.speed) {
                return Err(StreamError::Speed(i));
            }
            let to = Isometry3::from_parts(Translation3::from(w.position.coords), w.orientation);
            let dp = (to.translation.vector - from.translation.vector).norm();
            let dtheta = from.rotation.angle_to(&to.rotation);
            let length = dp.max(dtheta * k);
            if length > 1e-9 {
                segments.push(Segment { from, to, length, cap: w.speed.min(limits.max_tcp_speed), waypoint: i });
            }
            from = to;
        }
        let n = segments.len();
        let a = limits.max_tcp_acceleration;
        let mut junction = vec![0.0; n];
        for i in 0..n.saturating_sub(1) {
            let (s0, s1) = (&segments[i], &segments[i + 1]);
            let d0 = s0.to.translation.vector - s0.from.translation.vector;
            let d1 = s1.to.translation.vector - s1.from.translation.vector;
            junction[i] = if corner_deg(&d0, &d1) > STOP_CORNER_DEG { 0.0 } else { s0.cap.min(s1.cap) };
        }
        // Forward: reachable from the previous junction; backward: able to brake to the next.
        let mut prev = 0.0;
        for i in 0..n {
            junction[i] = junction[i].min((prev * prev + 2.0 * a * segments[i].length).sqrt());
            prev = junction[i];
        }
        if n > 0 {
            junction[n - 1] = 0.0;
        }
        for i in (0..n.saturating_sub(1)).rev() {
            junction[i] = junction[i].min((junction[i + 1].powi(2) + 2.0 * a * segments[i + 1].length).sqrt());
        }
        Ok(SetpointStream {
            segments,
            junction,
            accel: a,
            dt,
            index: 0,
            s: 0.0,
            v: 0.0,
            waypoints: trajectory.waypoints.len(),
        })
    }

    /// Waypoints of the trajectory.
    pub fn waypoint_count(&self) -> usize {
        self.waypoints
    }

    pub fn is_done(&self) -> bool {
        self.index >= self.segments.len()
    }

    /// Index of the waypoint the current segment ends at (the last one when done).
    pub fn current_waypoint(&self) -> usize {
        self.segments.get(self.index).or(self.segments.last()).map_or(0, |s| s.waypoint)
    }

    /// Current speed along the path (m/s in the length metric).
    pub fn speed(&self) -> f64 {
        self.v
    }

    /// The highest speed from which per-cycle decrements of `a·dt` reach speed `u` within
    /// `remaining`, counting this cycle's own step: with `v = n·a·dt` the distance to a stop is
    /// `a·dt²·n(n+1)/2` (the discrete form of v²/2a, so braking steps are exactly `a·dt`); a
    /// junction speed `u` adds the distance of braking from `u` to rest.
    fn braking_speed(&self, remaining: f64, u: f64) -> f64 {
        let step = self.accel * self.dt;
        let delta = step * self.dt;
        let m = u / step;
        let distance = remaining + delta * m * (m + 1.0) / 2.0;
        let n = (-1.0 + (1.0 + 8.0 * distance / delta).sqrt()) / 2.0;
        n * step
    }

    /// The setpoint for the next cycle; after the end, the final pose.
    pub fn next_pose(&mut self) -> Option<Isometry3<f64>> {
        let last = self.segments.last()?.to;
        // One speed per cycle: at most a·dt above the last one, and within the cap and braking
        // bound of every segment the cycle's distance spans (a cycle may cross a junction).
        let mut budget = self.dt;
        let mut v = self.v + self.accel * self.dt;
        let mut first = true;
        while budget > 0.0 && self.index < self.segments.len() {
            let seg = &self.segments[self.index];
            let remaining = seg.length - self.s;
            let u = self.junction[self.index];
            v = v.min(seg.cap).min(self.braking_speed(remaining, u));
            if first {
                self.v = v;
                first = false;
            }
            if v * budget >= remaining - 1e-12 {
                budget -= if v > 0.0 { (remaining / v).min(budget) } else { budget };
                self.index += 1;
                self.s = 0.0;
                if self.index == self.segments.len() {
                    self.v = 0.0;
                }
            } else {
                self.s += v * budget;
                budget = 0.0;
            }
        }
        let Some(seg) = self.segments.get(self.index) else { return Some(last) };
        let f = (self.s / seg.length).clamp(0.0, 1.0);
        let p = seg.from.translation.vector.lerp(&seg.to.translation.vector, f);
        let r: UnitQuaternion<f64> = seg.from.rotation.slerp(&seg.to.rotation, f);
        Some(Isometry3::from_parts(Translation3::from(p), r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_schemas::Waypoint;
    use nalgebra::Point3;

    fn wp(x: f64, y: f64, z: f64, speed: f64) -> Waypoint {
        Waypoint { position: Point3::new(x, y, z), orientation: UnitQuaternion::identity(), speed }
    }

    fn run(stream: &mut SetpointStream) -> Vec<Isometry3<f64>> {
        let mut out = Vec::new();
        for _ in 0..100_000 {
            if stream.is_done() {
                break;
            }
            out.push(stream.next_pose().unwrap());
        }
        assert!(stream.is_done(), "the stream never ended");
        out
    }

    #[test]
    fn a_straight_line_respects_speed_and_acceleration_and_ends_exactly() {
        let limits = StreamLimits { max_tcp_speed: 0.2, max_tcp_acceleration: 1.0, max_angular_speed: 1.0 };
        let t = Trajectory { waypoints: vec![wp(0.1, 0.0, 0.0, 0.1), wp(0.2, 0.0, 0.0, 0.5)] };
        let dt = 0.002;
        let mut s = SetpointStream::new(Isometry3::identity(), &t, limits, dt).unwrap();
        let poses = run(&mut s);
        let xs: Vec<f64> = std::iter::once(0.0).chain(poses.iter().map(|p| p.translation.x)).collect();
        let v: Vec<f64> = xs.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
        // The last two cycles end the motion part way through a period (the distance left is
        // rarely a whole number of braking steps); every other cycle keeps the limit exactly.
        let n = v.len();
        for (i, w) in v[..n - 2].windows(2).enumerate() {
            assert!(w[1] >= -1e-12, "cycle {i}: backwards");
            assert!((w[1] - w[0]).abs() / dt <= 1.0 + 1e-6, "cycle {i}: acceleration {}", (w[1] - w[0]) / dt);
        }
        // Segment 1 capped by its waypoint's speed (0.1), segment 2 by the limit (0.2).
        let v_max_first = v.iter().zip(&xs).filter(|(_, x)| **x < 0.09).map(|(v, _)| *v).fold(0.0, f64::max);
        assert!(v_max_first <= 0.1 + 1e-9, "{v_max_first}");
        assert!(v.iter().cloned().fold(0.0, f64::max) <= 0.2 + 1e-9);
        assert!((poses.last().unwrap().translation.x - 0.2).abs() < 1e-12);
    }

    #[test]
    fn a_sharp_corner_is_a_stop_point() {
        let limits = StreamLimits::default();
        let t = Trajectory { waypoints: vec![wp(0.05, 0.0, 0.0, 0.2), wp(0.05, 0.05, 0.0, 0.2)] };
        let dt = 0.002;
        let mut s = SetpointStream::new(Isometry3::identity(), &t, limits, dt).unwrap();
        let poses = run(&mut s);
        // Near the corner (0.05, 0) the speed drops to about one acceleration step.
        let slowest_near_corner = poses
            .windows(2)
            .filter(|w| (w[0].translation.vector - Vector3::new(0.05, 0.0, 0.0)).norm() < 0.001)
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm() / dt)
            .fold(f64::INFINITY, f64::min);
        assert!(slowest_near_corner < 0.01, "{slowest_near_corner}");
    }

    #[test]
    fn pure_rotation_is_limited_by_the_angular_speed() {
        let limits = StreamLimits { max_tcp_speed: 0.25, max_tcp_acceleration: 10.0, max_angular_speed: 0.5 };
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0);
        let t = Trajectory { waypoints: vec![Waypoint { position: Point3::origin(), orientation: turn, speed: 0.25 }] };
        let dt = 0.002;
        let mut s = SetpointStream::new(Isometry3::identity(), &t, limits, dt).unwrap();
        let poses = run(&mut s);
        let max_rate = poses.windows(2).map(|w| w[0].rotation.angle_to(&w[1].rotation) / dt).fold(0.0, f64::max);
        assert!(max_rate <= 0.5 + 1e-6, "{max_rate} rad/s");
        assert!(poses.last().unwrap().rotation.angle_to(&turn) < 1e-12);
    }

    #[test]
    fn bad_input_is_refused() {
        let limits = StreamLimits::default();
        assert_eq!(
            SetpointStream::new(Isometry3::identity(), &Trajectory { waypoints: vec![] }, limits, 0.002).unwrap_err(),
            StreamError::Empty
        );
        let t = Trajectory { waypoints: vec![wp(0.1, 0.0, 0.0, 0.0)] };
        assert_eq!(SetpointStream::new(Isometry3::identity(), &t, limits, 0.002).unwrap_err(), StreamError::Speed(0));
    }
}
