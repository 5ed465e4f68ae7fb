//! TCP paths for the tests of the gate and its operator, written out here rather than planned
//! (the planners live in another family): straight lines in 5 mm steps, the step Algorithm 1 of
//! the thesis uses, and a downward stroke shaped like its output.

use cellflow_schemas::{Trajectory, Waypoint};
use nalgebra::{Isometry3, Point3, Vector3};

/// Waypoint spacing (m).
pub const STEP: f64 = 0.005;

/// From `from` (not included) to `to` (the last waypoint) in equal steps of at most [`STEP`],
/// the orientation turned along the shortest rotation, all at `speed`.
pub fn line(from: &Isometry3<f64>, to: &Isometry3<f64>, speed: f64) -> Trajectory {
    let distance = (to.translation.vector - from.translation.vector).norm();
    let n = ((distance / STEP - 1e-9).ceil() as usize).max(1);
    let waypoints = (1..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let pose = if i == n { *to } else { from.lerp_slerp(to, t) };
            Waypoint { position: Point3::from(pose.translation.vector), orientation: pose.rotation, speed }
        })
        .collect();
    Trajectory { waypoints }
}

/// Straight down from `start` by `depth`, keeping the orientation, as Algorithm 1 steps it:
/// ⌊depth/Δs⌋ steps of Δs = 5 mm, then the end point itself (repeated when `depth` is a whole
/// number of steps).
pub fn stroke(start: &Isometry3<f64>, depth: f64, speed: f64) -> Trajectory {
    let steps = (depth / STEP + 1e-9).floor() as usize;
    let down = |d: f64| Waypoint {
        position: Point3::from(start.translation.vector - Vector3::z() * d),
        orientation: start.rotation,
        speed,
    };
    let mut waypoints: Vec<Waypoint> = (1..=steps).map(|i| down(i as f64 * STEP)).collect();
    waypoints.push(down(depth));
    Trajectory { waypoints }
}

/// Straight lines through `poses` in turn, starting at `start`.
pub fn polyline(start: &Isometry3<f64>, poses: &[Isometry3<f64>], speed: f64) -> Trajectory {
    let mut from = *start;
    let mut path = Trajectory::default();
    for to in poses {
        path = path.then(line(&from, to, speed));
        from = *to;
    }
    path
}
