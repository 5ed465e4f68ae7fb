//! The gate's timing of an accepted path: a speed profile along the checked waypoints, sampled
//! into the timed joint configurations the arm plays back (`cellflow/CheckedTrajectory`).
//!
//! Path coordinate. Segment i (from the previous configuration to waypoint i) has the TCP
//! length the gate measured, or for a segment that only turns the tool the length its nominal
//! duration covers at its speed, so every segment's nominal duration is the one the gate checked
//! joint speeds with. Position along a segment maps to joints linearly (joint-space
//! interpolation between the checked configurations, the segments the collision check swept).
//!
//! Speed profile. Segment i is capped at its waypoint's speed and has its own acceleration (the
//! gate's TCP limit, lowered where the joints would otherwise accelerate too hard). The speed at
//! each junction is at most both neighbours' caps and the junction's own limit (where the joint
//! direction changes), zero at the start, at the end and at stop points (the corners the gate
//! found sharper than [`super::STOP_CORNER_DEG`]), and reachable with the accelerations from both
//! neighbours (a forward and a backward pass). Each sample period the speed rises by at most
//! `aᵢ·dt` and stays low enough to brake in steps of `aᵢ·dt` to the next junction's speed, so no
//! sample moves faster than the gate's timing allowed: a path is never sped up, only ramped.

use cellflow_schemas::JointSample;

use crate::kinematics::Joints;

/// One segment of the path coordinate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Length in the path coordinate (m of TCP travel).
    pub length: f64,
    /// Speed cap (m/s).
    pub cap: f64,
    /// Acceleration along the segment (m/s²).
    pub accel: f64,
    /// Highest speed at the junction before this segment (m/s; infinite when nothing limits it).
    pub junction_limit: f64,
    /// The arm comes to rest before this segment (a stop point).
    pub stop_before: bool,
}

/// Why a path could not be timed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TimingError {
    #[error("the sample period {0} must be positive and finite")]
    Period(f64),
    #[error("segment {0} has a speed cap or an acceleration that is not positive and finite")]
    Cap(usize),
    #[error("the speed profile did not reach the end within {0} samples")]
    TooLong(usize),
}

/// Samples at `dt` along `segments`: for every sample after the start, the segment it lies on
/// and the fraction of that segment done. The last sample is the end of the last segment.
pub fn profile(segments: &[Segment], dt: f64) -> Result<Vec<(usize, f64)>, TimingError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(TimingError::Period(dt));
    }
    let moving: Vec<usize> = (0..segments.len()).filter(|&i| segments[i].length > 1e-12).collect();
    let positive = |x: f64| x.is_finite() && x > 0.0;
    for &i in &moving {
        if !(positive(segments[i].cap) && positive(segments[i].accel) && segments[i].junction_limit >= 0.0) {
            return Err(TimingError::Cap(i));
        }
    }
    let n = moving.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let length = |k: usize| segments[moving[k]].length;
    let cap = |k: usize| segments[moving[k]].cap;
    let accel = |k: usize| segments[moving[k]].accel;
    // Speed at the end of each moving segment: forward (reachable), then backward (brakeable).
    let mut junction = vec![0.0; n];
    for k in 0..n - 1 {
        let between = &segments[moving[k] + 1..=moving[k + 1]];
        let stop = between.iter().any(|s| s.stop_before);
        let limit = between.iter().map(|s| s.junction_limit).fold(f64::INFINITY, f64::min);
        junction[k] = if stop { 0.0 } else { cap(k).min(cap(k + 1)).min(limit) };
    }
    let mut previous: f64 = 0.0;
    for (k, u) in junction.iter_mut().enumerate() {
        *u = u.min((previous * previous + 2.0 * accel(k) * length(k)).sqrt());
        previous = *u;
    }
    junction[n - 1] = 0.0;
    for k in (0..n - 1).rev() {
        junction[k] = junction[k].min((junction[k + 1].powi(2) + 2.0 * accel(k + 1) * length(k + 1)).sqrt());
    }
    // A generous bound on the samples: every segment at its cap, with a ramp from and to rest.
    let nominal: f64 = (0..n).map(|k| length(k) / cap(k) + 2.0 * cap(k) / accel(k)).sum();
    let limit = ((nominal / dt) * 2.0) as usize + 4 * n + 10_000;
    let braking = |k: usize| Braking { step: accel(k) * dt, dt };
    let mut out = Vec::new();
    let (mut k, mut s, mut v) = (0usize, 0.0f64, 0.0f64);
    while k < n {
        if out.len() >= limit {
            return Err(TimingError::TooLong(limit));
        }
        // One speed per sample: at most a·dt above the last one, and within the cap and the
        // braking bound of every segment the sample's distance spans.
        let mut budget = dt;
        let mut speed = v + accel(k) * dt;
        let mut first = true;
        while budget > 0.0 && k < n {
            let remaining = length(k) - s;
            speed = speed.min(cap(k)).min(braking(k).speed(remaining, junction[k]));
            if first {
                v = speed;
                first = false;
            }
            if speed * budget >= remaining - 1e-12 {
                budget -= if speed > 0.0 { (remaining / speed).min(budget) } else { budget };
                k += 1;
                s = 0.0;
            } else {
                s += speed * budget;
                budget = 0.0;
            }
        }
        out.push(if k < n { (moving[k], (s / length(k)).clamp(0.0, 1.0)) } else { (moving[n - 1], 1.0) });
    }
    Ok(out)
}

/// Braking in exact steps of `a·dt` per sample.
struct Braking {
    step: f64,
    dt: f64,
}

impl Braking {
    /// The highest speed from which per-sample decrements of `a·dt` reach speed `u` within
    /// `remaining`, counting this sample's own step: with `v = n·a·dt` the distance to rest is
    /// `a·dt²·n(n+1)/2` (the discrete form of v²/2a); a junction speed `u` adds the distance of
    /// braking from `u` to rest.
    fn speed(&self, remaining: f64, u: f64) -> f64 {
        let delta = self.step * self.dt;
        let m = u / self.step;
        let distance = remaining.max(0.0) + delta * m * (m + 1.0) / 2.0;
        let n = (-1.0 + (1.0 + 8.0 * distance / delta).sqrt()) / 2.0;
        n * self.step
    }
}

/// The timed joint path through `joints` (one configuration per segment end) from `start`:
/// sample 0 is `start` at time 0, then one sample every `dt` placed by [`profile`]. Also, for
/// every sample after the first, the segment (waypoint) it lies on.
pub fn sample_joints(
    start: &Joints,
    joints: &[Joints],
    segments: &[Segment],
    dt: f64,
) -> Result<(Vec<JointSample>, Vec<usize>), TimingError> {
    let placed = profile(segments, dt)?;
    let mut samples = Vec::with_capacity(placed.len() + 1);
    samples.push(JointSample { time: 0.0, joints: *start });
    let mut on = Vec::with_capacity(placed.len());
    for (k, (i, f)) in placed.into_iter().enumerate() {
        let from = if i == 0 { start } else { &joints[i - 1] };
        let to = &joints[i];
        let q: Joints = std::array::from_fn(|j| from[j] + (to[j] - from[j]) * f);
        samples.push(JointSample { time: (k + 1) as f64 * dt, joints: q });
        on.push(i);
    }
    Ok((samples, on))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segment(length: f64, cap: f64, accel: f64, stop_before: bool) -> Segment {
        Segment { length, cap, accel, junction_limit: f64::INFINITY, stop_before }
    }

    fn run(segments: &[Segment], dt: f64) -> Vec<f64> {
        // Distance along the path at each sample, from the segment and fraction.
        let starts: Vec<f64> = segments
            .iter()
            .scan(0.0, |acc, s| {
                let at = *acc;
                *acc += s.length;
                Some(at)
            })
            .collect();
        std::iter::once(0.0)
            .chain(profile(segments, dt).unwrap().into_iter().map(|(i, f)| starts[i] + f * segments[i].length))
            .collect()
    }

    #[test]
    fn a_line_keeps_its_caps_and_ramps_within_the_acceleration() {
        let segments = [segment(0.1, 0.1, 1.0, false), segment(0.1, 0.2, 1.0, false)];
        let dt = 0.008;
        let s = run(&segments, dt);
        let v: Vec<f64> = s.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
        let n = v.len();
        // The last two samples end part way through a period; all others keep the limits.
        for w in v[..n - 2].windows(2) {
            assert!(w[1] >= -1e-12 && (w[1] - w[0]).abs() <= 1.0 * dt + 1e-9, "{w:?}");
        }
        for (x, speed) in s.iter().zip(&v) {
            let cap = if *x < 0.1 - 1e-9 { 0.1 } else { 0.2 };
            assert!(*speed <= cap + 1e-9, "{speed} at {x}");
        }
        assert!((s[s.len() - 1] - 0.2).abs() < 1e-12);
    }

    #[test]
    fn the_arm_rests_at_a_stop_point() {
        let segments = [segment(0.05, 0.2, 1.2, false), segment(0.05, 0.2, 1.2, true)];
        let dt = 0.002;
        let s = run(&segments, dt);
        let slowest = s
            .windows(2)
            .filter(|w| (w[0] - 0.05).abs() < 0.001)
            .map(|w| (w[1] - w[0]) / dt)
            .fold(f64::INFINITY, f64::min);
        assert!(slowest <= 1.2 * dt + 1e-9, "{slowest} m/s at the stop point");
    }

    #[test]
    fn a_junction_limit_and_a_slower_segment_are_kept() {
        let mut second = segment(0.05, 0.2, 0.2, false);
        second.junction_limit = 0.05;
        let segments = [segment(0.05, 0.2, 1.2, false), second];
        let dt = 0.002;
        let s = run(&segments, dt);
        let v: Vec<f64> = s.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
        let at_junction = s.iter().zip(&v).filter(|(x, _)| (**x - 0.05).abs() < 1e-4).map(|(_, v)| *v);
        // Braking ends exactly at the junction, so a sample just before it is a little faster.
        assert!(at_junction.fold(0.0, f64::max) <= 0.06);
        // After the junction the speed rises at no more than 0.2 m/s² (per sample, 0.0004 m/s).
        let after: Vec<f64> = s.iter().zip(&v).filter(|(x, _)| **x > 0.05).map(|(_, v)| *v).collect();
        for w in after.windows(2) {
            assert!(w[1] - w[0] <= 0.2 * dt + 1e-9, "{w:?}");
        }
    }

    #[test]
    fn joints_are_interpolated_between_the_checked_configurations() {
        let start = [0.0; 6];
        let joints = [[0.1, 0.0, 0.0, 0.0, 0.0, 0.0], [0.1, 0.2, 0.0, 0.0, 0.0, 0.0]];
        let segments = [segment(0.01, 0.1, 1.0, false), segment(0.01, 0.1, 1.0, true)];
        let (samples, on) = sample_joints(&start, &joints, &segments, 0.008).unwrap();
        assert_eq!(on.len() + 1, samples.len());
        assert!(on.windows(2).all(|w| w[0] <= w[1]) && on.last() == Some(&1));
        assert_eq!(samples[0], JointSample { time: 0.0, joints: start });
        assert_eq!(samples.last().unwrap().joints, joints[1]);
        for s in &samples {
            // On the first segment only joint 0 moves, on the second only joint 1.
            assert!(s.joints[1] == 0.0 || (s.joints[0] - 0.1).abs() < 1e-15, "{s:?}");
        }
        for w in samples.windows(2) {
            assert!((w[1].time - w[0].time - 0.008).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        assert_eq!(profile(&[segment(0.01, 0.0, 1.0, false)], 0.008), Err(TimingError::Cap(0)));
        assert_eq!(profile(&[segment(0.01, 0.1, 0.0, false)], 0.008), Err(TimingError::Cap(0)));
        assert!(matches!(profile(&[segment(0.01, 0.1, 1.0, false)], 0.0), Err(TimingError::Period(_))));
        assert_eq!(profile(&[], 0.008), Ok(vec![]));
    }
}
