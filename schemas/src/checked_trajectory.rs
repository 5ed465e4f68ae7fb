//! `cellflow/CheckedTrajectory`: a joint-space path that the safety gate (`robot/safety`) has
//! checked, as a JSON payload of `cellflow/Structured`. Only the gate produces it and an arm
//! driver (`robot/ur-rtde`) takes nothing else, so a graph cannot wire a planner straight to an
//! arm (`cellflow check` refuses `cellflow/Trajectory` on the driver's input).
//!
//! The path is timed joint configurations (radians, base to wrist 3), linear in joint space
//! between samples ([`CheckedTrajectory::joints_at`]): the driver plays them back at its control
//! rate and never plans anything itself, so the arm runs exactly the configurations whose
//! limits and collisions the gate checked. The first sample is the measured state the gate
//! checked from ([`CheckedStart`]); the driver compares the arm's joints with it before the
//! first setpoint and refuses beyond `tolerance`. The message also says for which arm and TCP it
//! was checked, in which frame the TCP poses were, and against which limits.
//!
//! [`CheckedTrajectoryMsg::to_checked`] checks every number and the path's own consistency
//! (times increasing from 0, the first sample at the start, no step faster than the joint speed
//! limits it claims), naming the field that is wrong.

use serde::{Deserialize, Serialize};

use crate::fields::{self, FieldError};

/// Where the start configuration came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartSource {
    /// A `cellflow/RobotState` measured on the arm.
    Measured,
    /// The gate's `start_joints` parameter (no arm state wired to the gate).
    Parameter,
}

/// The joint state a path was checked from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckedStart {
    /// rad, base to wrist 3.
    pub joints: [f64; 6],
    /// The driver refuses the path when any measured joint differs from `joints` by more (rad).
    pub tolerance: f64,
    pub source: StartSource,
    /// Controller time of the measured state (s); absent for a parameter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_time: Option<f64>,
}

/// The limits a path was checked against.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckedLimits {
    /// m/s.
    pub max_tcp_speed: f64,
    /// m/s².
    pub max_tcp_acceleration: f64,
    /// rad/s per joint; no step of the path is faster.
    pub max_joint_speed: [f64; 6],
    /// rad/s².
    pub max_joint_acceleration: f64,
    /// rad between consecutive checked waypoints.
    pub max_joint_step: f64,
    /// TCP box `[xmin, ymin, zmin, xmax, ymax, zmax]` in the base frame (m).
    pub workspace: [f64; 6],
    /// Clearance to the scene's obstacles (m); absent when no scene was checked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision_margin: Option<f64>,
}

/// One sample of the path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointSample {
    /// s from the start of the path.
    pub time: f64,
    /// rad, base to wrist 3.
    pub joints: [f64; 6],
}

/// `cellflow/CheckedTrajectory` on the wire.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckedTrajectoryMsg {
    /// Unique per gate and run (`safety#3`): the driver reports which path it runs.
    pub id: String,
    /// The arm model the kinematics and limits are of (`ur5`).
    pub arm_model: String,
    /// The TCP in the flange frame the gate assumed, URScript pose `[x, y, z, rx, ry, rz]`.
    pub tcp_offset: [f64; 6],
    /// The frame the gate checked TCP poses in: the robot base (`base`).
    pub frame_id: String,
    /// The planner's frame the waypoints came in, and its pose in the base frame (URScript pose):
    /// the one conversion, made by the gate.
    pub source_frame_id: String,
    pub base_from_source: [f64; 6],
    pub start: CheckedStart,
    pub limits: CheckedLimits,
    /// Waypoints of the planned trajectory the path runs through.
    pub waypoint_count: usize,
    pub path: Vec<JointSample>,
}

/// A checked trajectory whose every number is valid (see [`CheckedTrajectoryMsg::to_checked`]).
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedTrajectory {
    pub id: String,
    pub arm_model: String,
    pub start: CheckedStart,
    pub limits: CheckedLimits,
    pub path: Vec<JointSample>,
}

/// Relative slack on the speed check, for rounding in the gate's own timing.
const SPEED_SLACK: f64 = 1e-6;

impl CheckedTrajectoryMsg {
    /// The path, every number and the path's consistency checked.
    pub fn to_checked(&self) -> Result<CheckedTrajectory, FieldError> {
        let invalid = |field: &str, reason: String| FieldError::Invalid { field: field.to_string(), reason };
        for (field, text) in [("id", &self.id), ("arm_model", &self.arm_model), ("frame_id", &self.frame_id)] {
            if text.is_empty() {
                return Err(invalid(field, "empty".into()));
            }
        }
        all_finite(&self.tcp_offset, "tcp_offset")?;
        all_finite(&self.base_from_source, "base_from_source")?;
        let start = &self.start;
        all_finite(&start.joints, "start.joints")?;
        if fields::finite(start.tolerance, "start.tolerance")? <= 0.0 {
            return Err(invalid("start.tolerance", format!("{} rad is not positive", start.tolerance)));
        }
        if let Some(t) = start.controller_time {
            fields::finite(t, "start.controller_time")?;
        }
        let l = &self.limits;
        for (field, v) in [
            ("limits.max_tcp_speed", l.max_tcp_speed),
            ("limits.max_tcp_acceleration", l.max_tcp_acceleration),
            ("limits.max_joint_acceleration", l.max_joint_acceleration),
            ("limits.max_joint_step", l.max_joint_step),
        ] {
            if fields::finite(v, field)? <= 0.0 {
                return Err(invalid(field, format!("{v} is not positive")));
            }
        }
        all_finite(&l.max_joint_speed, "limits.max_joint_speed")?;
        if let Some(j) = l.max_joint_speed.iter().position(|v| *v <= 0.0) {
            return Err(invalid(
                "limits.max_joint_speed",
                format!("joint {j}: {} rad/s is not positive", l.max_joint_speed[j]),
            ));
        }
        all_finite(&l.workspace, "limits.workspace")?;
        if let Some(m) = l.collision_margin {
            fields::finite(m, "limits.collision_margin")?;
        }
        let Some(first) = self.path.first() else {
            return Err(invalid("path", "no samples".into()));
        };
        if first.time != 0.0 {
            return Err(invalid("path[0].time", format!("{} s; the path starts at 0", first.time)));
        }
        if first.joints != start.joints {
            return Err(invalid("path[0].joints", "differ from start.joints".into()));
        }
        for (i, s) in self.path.iter().enumerate() {
            fields::finite(s.time, &format!("path[{i}].time"))?;
            all_finite(&s.joints, &format!("path[{i}].joints"))?;
        }
        for (i, w) in self.path.windows(2).enumerate() {
            let dt = w[1].time - w[0].time;
            if dt <= 0.0 {
                return Err(invalid(
                    &format!("path[{}].time", i + 1),
                    format!("{} s is not after {} s", w[1].time, w[0].time),
                ));
            }
            for j in 0..6 {
                let speed = (w[1].joints[j] - w[0].joints[j]).abs() / dt;
                if speed > l.max_joint_speed[j] * (1.0 + SPEED_SLACK) {
                    return Err(invalid(
                        &format!("path[{}].joints", i + 1),
                        format!(
                            "joint {j} would turn at {speed:.4} rad/s, over its limit {:.4} rad/s",
                            l.max_joint_speed[j]
                        ),
                    ));
                }
            }
        }
        Ok(CheckedTrajectory {
            id: self.id.clone(),
            arm_model: self.arm_model.clone(),
            start: self.start.clone(),
            limits: self.limits.clone(),
            path: self.path.clone(),
        })
    }
}

fn all_finite(values: &[f64], field: &str) -> Result<(), FieldError> {
    if values.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(FieldError::NonFinite { field: field.to_string() }) }
}

impl CheckedTrajectory {
    /// s from the first sample to the last.
    pub fn duration(&self) -> f64 {
        self.path.last().map_or(0.0, |s| s.time)
    }

    /// The configuration at `t` s: linear in joint space between the samples around it; the
    /// start before 0, the end after the last sample.
    pub fn joints_at(&self, t: f64) -> [f64; 6] {
        let i = self.path.partition_point(|s| s.time <= t);
        match (i.checked_sub(1).and_then(|k| self.path.get(k)), self.path.get(i)) {
            (Some(a), Some(b)) => {
                let f = (t - a.time) / (b.time - a.time);
                std::array::from_fn(|j| a.joints[j] + (b.joints[j] - a.joints[j]) * f)
            }
            (Some(a), None) => a.joints,
            (None, Some(b)) => b.joints,
            (None, None) => self.start.joints,
        }
    }

    /// Index of the sample at or before `t`.
    pub fn sample_at(&self, t: f64) -> usize {
        self.path.partition_point(|s| s.time <= t).saturating_sub(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample() -> CheckedTrajectoryMsg {
        let start = [0.0, -1.5, 1.5, -1.5, -1.5, 0.0];
        let mut end = start;
        end[0] += 0.01;
        CheckedTrajectoryMsg {
            id: "safety#1".into(),
            arm_model: "ur5".into(),
            tcp_offset: [0.0; 6],
            frame_id: "base".into(),
            source_frame_id: "world".into(),
            base_from_source: [0.0; 6],
            start: CheckedStart {
                joints: start,
                tolerance: 0.01,
                source: StartSource::Measured,
                controller_time: Some(3.5),
            },
            limits: CheckedLimits {
                max_tcp_speed: 1.0,
                max_tcp_acceleration: 2.5,
                max_joint_speed: [3.0; 6],
                max_joint_acceleration: 10.0,
                max_joint_step: 0.5,
                workspace: [-1.0, -1.0, 0.0, 1.0, 1.0, 1.2],
                collision_margin: None,
            },
            waypoint_count: 1,
            path: vec![JointSample { time: 0.0, joints: start }, JointSample { time: 0.1, joints: end }],
        }
    }

    #[test]
    fn interpolation_is_linear_in_joint_space() {
        let c = sample().to_checked().unwrap();
        assert_eq!(c.duration(), 0.1);
        let mid = c.joints_at(0.05);
        assert!((mid[0] - 0.005).abs() < 1e-15 && mid[1] == -1.5);
        assert_eq!(c.joints_at(-1.0), c.start.joints);
        assert_eq!(c.joints_at(5.0)[0], 0.01);
        assert_eq!((c.sample_at(0.05), c.sample_at(0.1)), (0, 1));
    }

    #[test]
    fn an_inconsistent_path_names_the_field() {
        let mut m = sample();
        m.path[1].time = 0.0;
        assert!(matches!(m.to_checked(), Err(FieldError::Invalid { field, .. }) if field == "path[1].time"));
        let mut m = sample();
        m.path[1].joints[3] += 1.0; // 1 rad in 0.1 s: 10 rad/s
        let err = m.to_checked().unwrap_err().to_string();
        assert!(err.starts_with("path[1].joints: joint 3 would turn at 10.0000 rad/s"), "{err}");
        let mut m = sample();
        m.path[0].joints[0] = 0.2;
        assert!(m.to_checked().unwrap_err().to_string().contains("differ from start.joints"));
        let mut m = sample();
        m.start.tolerance = 0.0;
        assert!(m.to_checked().unwrap_err().to_string().starts_with("start.tolerance"));
        let mut m = sample();
        m.path.clear();
        assert!(m.to_checked().unwrap_err().to_string().contains("no samples"));
        let mut m = sample();
        m.limits.max_joint_speed[2] = f64::INFINITY;
        assert_eq!(m.to_checked().unwrap_err(), FieldError::NonFinite { field: "limits.max_joint_speed".into() });
    }
}
