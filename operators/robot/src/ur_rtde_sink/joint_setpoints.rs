//! A checked joint path played back one setpoint per controller cycle: the path's own timed
//! samples, interpolated linearly in joint space at the control rate. Nothing is planned or
//! re-timed here: the gate timed the path and checked every sample.
//!
//! The playback clock advances by one period per setpoint sent, not with the wall clock, so a
//! late cycle of the sink delays the path instead of skipping part of it.

use cellflow_schemas::CheckedTrajectory;

use crate::kinematics::Joints;

/// The setpoints of one checked trajectory.
#[derive(Clone, Debug)]
pub struct JointSetpoints {
    path: CheckedTrajectory,
    dt: f64,
    /// Setpoints handed out so far.
    sent: u64,
}

impl JointSetpoints {
    /// Plays `path` back at one setpoint every `dt` seconds.
    pub fn new(path: CheckedTrajectory, dt: f64) -> JointSetpoints {
        JointSetpoints { path, dt, sent: 0 }
    }

    pub fn path(&self) -> &CheckedTrajectory {
        &self.path
    }

    fn time(&self) -> f64 {
        self.sent as f64 * self.dt
    }

    /// The last setpoint has been handed out.
    pub fn is_done(&self) -> bool {
        self.time() >= self.path.duration() - 1e-12
    }

    /// The setpoint for the next cycle: the path one period later (its end once done).
    pub fn next_joints(&mut self) -> Joints {
        if !self.is_done() {
            self.sent += 1;
        }
        self.path.joints_at(self.time())
    }

    /// Index of the path sample the last setpoint lies after.
    pub fn sample(&self) -> usize {
        self.path.sample_at(self.time())
    }

    pub fn sample_count(&self) -> usize {
        self.path.path.len()
    }

    /// Where the path ends.
    pub fn end(&self) -> Joints {
        self.path.path.last().map_or(self.path.start.joints, |s| s.joints)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_schemas::{CheckedLimits, CheckedStart, JointSample, StartSource};

    fn path() -> CheckedTrajectory {
        let q = |x: f64| [x, 0.0, 0.0, 0.0, 0.0, 0.0];
        CheckedTrajectory {
            id: "t".into(),
            arm_model: "ur5".into(),
            start: CheckedStart {
                joints: q(0.0),
                tolerance: 0.01,
                source: StartSource::Parameter,
                controller_time: None,
            },
            limits: CheckedLimits {
                max_tcp_speed: 1.0,
                max_tcp_acceleration: 1.0,
                max_joint_speed: [3.0; 6],
                max_joint_acceleration: 10.0,
                max_joint_step: 0.5,
                workspace: [-1.0, -1.0, 0.0, 1.0, 1.0, 1.0],
                collision_margin: None,
            },
            path: vec![
                JointSample { time: 0.0, joints: q(0.0) },
                JointSample { time: 0.008, joints: q(0.008) },
                JointSample { time: 0.016, joints: q(0.024) },
            ],
        }
    }

    #[test]
    fn setpoints_interpolate_the_samples_at_the_control_rate_and_end_at_the_last() {
        let mut s = JointSetpoints::new(path(), 0.002);
        let xs: Vec<f64> = std::iter::from_fn(|| (!s.is_done()).then(|| s.next_joints()[0])).collect();
        let expected = [0.002, 0.004, 0.006, 0.008, 0.012, 0.016, 0.020, 0.024];
        assert_eq!(xs.len(), expected.len());
        for (x, e) in xs.iter().zip(expected) {
            assert!((x - e).abs() < 1e-15, "{xs:?}");
        }
        assert_eq!(s.next_joints(), s.end(), "after the end, the end");
        assert_eq!(s.sample(), 2);
    }

    #[test]
    fn a_slower_controller_takes_every_fourth_sample() {
        let mut s = JointSetpoints::new(path(), 0.008);
        assert_eq!(s.next_joints()[0], 0.008);
        assert_eq!(s.next_joints()[0], 0.024);
        assert!(s.is_done());
    }
}
