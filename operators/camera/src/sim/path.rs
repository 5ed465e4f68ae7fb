//! Camera paths of `camera/sim`: an orbit or a list of waypoints, sampled into
//! world_from_camera poses (camera frame: x right, y down, z forward; world z up).

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

/// How the camera moves over the frames.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum CameraPath {
    /// A circle at a fixed height, looking inward (at the circle's axis) or outward.
    Orbit(Orbit),
    /// Straight segments between waypoints, at constant speed.
    Waypoints(Vec<Waypoint>),
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Orbit {
    pub centre: [f64; 2],
    pub radius: f64,
    pub height: f64,
    /// Downward tilt of the view from horizontal.
    #[serde(default)]
    pub pitch_deg: f64,
    #[serde(default)]
    pub start_deg: f64,
    #[serde(default = "full_turn")]
    pub sweep_deg: f64,
    #[serde(default)]
    pub facing: Facing,
}

fn full_turn() -> f64 {
    360.0
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Facing {
    #[default]
    Inward,
    Outward,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    pub position: [f64; 3],
    pub look_at: [f64; 3],
}

/// A fixed camera pose of a scene (an arm-mounted camera's view, a view from above): where it
/// is, what it looks at, and which world direction is up in the image (default world z, which
/// must then not be the viewing direction).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Viewpoint {
    pub position: [f64; 3],
    pub look_at: [f64; 3],
    #[serde(default)]
    pub up: Option<[f64; 3]>,
}

impl Viewpoint {
    /// The camera pose (world_from_camera); `None` when the view is degenerate.
    pub fn pose(&self) -> Option<Isometry3<f64>> {
        let up = self.up.map_or(Vector3::z(), Vector3::from);
        if !self.position.iter().chain(&self.look_at).chain(up.iter()).all(|v| v.is_finite()) {
            return None;
        }
        look_at_with_up(&Point3::from(self.position), &Point3::from(self.look_at), &up)
    }
}

/// A camera at `eye` looking at `target`, image rows going down (world z up). `None` when the
/// view is vertical or the points coincide.
pub fn look_at(eye: &Point3<f64>, target: &Point3<f64>) -> Option<Isometry3<f64>> {
    look_at_with_up(eye, target, &Vector3::z())
}

/// A camera at `eye` looking at `target` with `up` pointing up the image (rows going down).
/// `None` when `up` is along the view or the points coincide.
pub fn look_at_with_up(eye: &Point3<f64>, target: &Point3<f64>, up: &Vector3<f64>) -> Option<Isometry3<f64>> {
    let forward = (target - eye).try_normalize(1e-9)?;
    let right = forward.cross(up).try_normalize(1e-6)?;
    let down = forward.cross(&right);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Some(Isometry3::from_parts(Translation3::from(eye.coords), UnitQuaternion::from_rotation_matrix(&rotation)))
}

impl CameraPath {
    /// Checks the path; the error is (field, reason).
    pub fn validate(&self) -> Result<(), (String, String)> {
        match self {
            CameraPath::Orbit(o) => {
                if !(o.radius.is_finite() && o.radius >= 0.0) {
                    return Err(("orbit.radius".into(), format!("{} is not a length", o.radius)));
                }
                if o.pitch_deg.is_nan() || o.pitch_deg.abs() >= 89.0 {
                    return Err(("orbit.pitch_deg".into(), format!("{} must be within ±89°", o.pitch_deg)));
                }
                if o.radius == 0.0 && o.facing == Facing::Inward {
                    return Err(("orbit.radius".into(), "an inward orbit needs a radius above 0".into()));
                }
            }
            CameraPath::Waypoints(points) => {
                if points.is_empty() {
                    return Err(("waypoints".into(), "at least one waypoint is needed".into()));
                }
                for (i, w) in points.iter().enumerate() {
                    if look_at(&Point3::from(w.position), &Point3::from(w.look_at)).is_none() {
                        return Err((
                            format!("waypoints[{i}]"),
                            "look_at must differ from position and not be straight above or below".into(),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// The pose at `s` ∈ [0, 1] along the path.
    pub fn pose_at(&self, s: f64) -> Isometry3<f64> {
        match self {
            CameraPath::Orbit(o) => {
                let angle = (o.start_deg + o.sweep_deg * s).to_radians();
                let radial = Vector3::new(angle.cos(), angle.sin(), 0.0);
                let eye = Point3::new(o.centre[0], o.centre[1], o.height) + radial * o.radius;
                let horizontal = if o.facing == Facing::Inward { -radial } else { radial };
                let pitch = o.pitch_deg.to_radians();
                let dir = horizontal * pitch.cos() - Vector3::z() * pitch.sin();
                look_at(&eye, &(eye + dir)).expect("validated: not vertical")
            }
            CameraPath::Waypoints(points) => {
                let at = |w: &Waypoint| (Point3::from(w.position), Point3::from(w.look_at));
                if points.len() == 1 {
                    let (eye, target) = at(&points[0]);
                    return look_at(&eye, &target).expect("validated");
                }
                // Arc length decides the speed; a segment of zero length is skipped.
                let lengths: Vec<f64> = points
                    .windows(2)
                    .map(|w| (Point3::from(w[1].position) - Point3::from(w[0].position)).norm().max(1e-9))
                    .collect();
                let mut remaining = s.clamp(0.0, 1.0) * lengths.iter().sum::<f64>();
                for (i, &len) in lengths.iter().enumerate() {
                    if remaining <= len || i + 1 == lengths.len() {
                        let f = (remaining / len).clamp(0.0, 1.0);
                        let ((e0, t0), (e1, t1)) = (at(&points[i]), at(&points[i + 1]));
                        let eye = e0 + (e1 - e0) * f;
                        let target = t0 + (t1 - t0) * f;
                        return look_at(&eye, &target).or_else(|| look_at(&e0, &t0)).expect("validated end points");
                    }
                    remaining -= len;
                }
                unreachable!("the last segment returns")
            }
        }
    }

    /// `frames` poses from the start to the end of the path.
    pub fn poses(&self, frames: usize) -> Vec<Isometry3<f64>> {
        (0..frames).map(|i| self.pose_at(if frames > 1 { i as f64 / (frames - 1) as f64 } else { 0.0 })).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_puts_the_target_on_the_optical_axis_with_rows_down() {
        let pose = look_at(&Point3::new(1.0, 2.0, 1.5), &Point3::new(4.0, 2.0, 0.5)).unwrap();
        let target_cam = pose.inverse() * Point3::new(4.0, 2.0, 0.5);
        assert!(target_cam.x.abs() < 1e-12 && target_cam.y.abs() < 1e-12 && target_cam.z > 0.0);
        // A point above the target is up in the image (negative y).
        assert!((pose.inverse() * Point3::new(4.0, 2.0, 1.5)).y < 0.0);
    }

    #[test]
    fn orbit_and_waypoints_sample_the_ends() {
        let orbit = CameraPath::Orbit(Orbit {
            centre: [0.0, 0.0],
            radius: 2.0,
            height: 1.0,
            pitch_deg: 0.0,
            start_deg: 0.0,
            sweep_deg: 90.0,
            facing: Facing::Inward,
        });
        let poses = orbit.poses(3);
        assert!((poses[0].translation.vector - Vector3::new(2.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((poses[2].translation.vector - Vector3::new(0.0, 2.0, 1.0)).norm() < 1e-12);
        assert!((poses[1].rotation * Vector3::z() + Vector3::new(1.0, 1.0, 0.0).normalize()).norm() < 1e-9);
        let path = CameraPath::Waypoints(vec![
            Waypoint { position: [0.0, 0.0, 1.0], look_at: [1.0, 0.0, 1.0] },
            Waypoint { position: [1.0, 0.0, 1.0], look_at: [2.0, 0.0, 1.0] },
            Waypoint { position: [1.0, 3.0, 1.0], look_at: [2.0, 3.0, 1.0] },
        ]);
        let poses = path.poses(5);
        assert!((poses[1].translation.vector - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-9, "1/4 of 4 m");
        assert!((poses[4].translation.vector - Vector3::new(1.0, 3.0, 1.0)).norm() < 1e-9);
    }
}
