//! `cellflow/Trajectory`: TCP waypoints Wᵢ = [pᵢ qᵢ vᵢ] (thesis Algorithms 1 and 2), as a JSON
//! payload of `cellflow/Structured`. Planners (`manipulation/trajectory`) produce it and the
//! safety gate (`robot/safety`) checks it; what reaches an arm driver is the gate's
//! `cellflow/CheckedTrajectory`, never this.
//!
//! [`Trajectory`] is the decoded value, in nalgebra types; [`TrajectoryMsg`] is the wire form,
//! with vectors `[x, y, z]` and quaternions `[x, y, z, w]` so that any language reads it.
//! [`TrajectoryMsg::to_trajectory`] checks every number ([`FieldError`] names the field).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::fields::{self, FieldError};

/// One trajectory waypoint Wᵢ = [pᵢ qᵢ vᵢ].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    /// pᵢ, metres in the trajectory's frame.
    pub position: Point3<f64>,
    /// qᵢ, unit quaternion.
    pub orientation: UnitQuaternion<f64>,
    /// vᵢ: the speed of the segment ending here, m/s.
    pub speed: f64,
}

impl Waypoint {
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.position.coords), self.orientation)
    }
}

/// An ordered list of waypoints, all in one frame. The start pose itself is not a waypoint
/// (Algorithms 1 and 2 add W₁ … W_N, not p₀).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    pub waypoints: Vec<Waypoint>,
}

impl Trajectory {
    pub fn len(&self) -> usize {
        self.waypoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.waypoints.is_empty()
    }

    pub fn last_pose(&self) -> Option<Isometry3<f64>> {
        self.waypoints.last().map(Waypoint::pose)
    }

    /// This trajectory followed by `next`.
    pub fn then(mut self, next: Trajectory) -> Trajectory {
        self.waypoints.extend(next.waypoints);
        self
    }
}

/// One waypoint on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WaypointMsg {
    pub position: [f64; 3],
    pub orientation_xyzw: [f64; 4],
    /// m/s.
    pub speed: f64,
}

/// `cellflow/Trajectory` on the wire: TCP waypoints in `frame_id`; `joints`, when present, are
/// configurations a producer suggests (one per waypoint, radians, base to wrist 3): the gate
/// solves its own and does not read them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryMsg {
    pub frame_id: String,
    pub waypoints: Vec<WaypointMsg>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<Vec<[f64; 6]>>,
}

impl TrajectoryMsg {
    pub fn from_trajectory(frame_id: &str, t: &Trajectory) -> TrajectoryMsg {
        TrajectoryMsg {
            frame_id: frame_id.to_string(),
            waypoints: t
                .waypoints
                .iter()
                .map(|w| WaypointMsg {
                    position: w.position.coords.into(),
                    orientation_xyzw: fields::xyzw(&w.orientation),
                    speed: w.speed,
                })
                .collect(),
            joints: None,
        }
    }

    /// The waypoints, every number checked. Whether a speed is allowed is the gate's question;
    /// here it only has to be a number.
    pub fn to_trajectory(&self) -> Result<Trajectory, FieldError> {
        let mut waypoints = Vec::with_capacity(self.waypoints.len());
        for (i, w) in self.waypoints.iter().enumerate() {
            waypoints.push(Waypoint {
                position: fields::point(w.position, &format!("waypoints[{i}].position"))?,
                orientation: fields::quaternion(w.orientation_xyzw, &format!("waypoints[{i}].orientation_xyzw"))?,
                speed: fields::finite(w.speed, &format!("waypoints[{i}].speed"))?,
            });
        }
        Ok(Trajectory { waypoints })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectory_round_trips_through_json() {
        let t = Trajectory {
            waypoints: vec![Waypoint {
                position: Point3::new(0.1, 0.2, 0.3),
                orientation: UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
                speed: 0.25,
            }],
        };
        let json = serde_json::to_string(&TrajectoryMsg::from_trajectory("world", &t)).unwrap();
        let back: TrajectoryMsg = serde_json::from_str(&json).unwrap();
        let decoded = back.to_trajectory().unwrap();
        assert_eq!(back.frame_id, "world");
        assert!((decoded.waypoints[0].position - t.waypoints[0].position).norm() < 1e-15);
        assert!(decoded.waypoints[0].orientation.angle_to(&t.waypoints[0].orientation) < 1e-12);
        assert!(!json.contains("joints"));
    }

    #[test]
    fn bad_numbers_name_their_field() {
        let good = WaypointMsg { position: [0.0; 3], orientation_xyzw: [0.0, 0.0, 0.0, 1.0], speed: 0.1 };
        let mut msg = TrajectoryMsg {
            frame_id: "world".into(),
            waypoints: vec![good, WaypointMsg { orientation_xyzw: [0.0; 4], ..good }],
            joints: None,
        };
        let err = msg.to_trajectory().unwrap_err();
        assert_eq!(err, FieldError::ZeroLength { field: "waypoints[1].orientation_xyzw".into() });
        msg.waypoints[1] = WaypointMsg { speed: f64::INFINITY, ..good };
        assert_eq!(msg.to_trajectory().unwrap_err(), FieldError::NonFinite { field: "waypoints[1].speed".into() });
    }
}
