//! Test support for cellflow's operator crates: scenes described in code and rendered by
//! `camera::sim` (the project's one scene ray-caster), with their ground truth — poses, exact
//! depth, class labels and distances to the true surfaces.
//!
//! **Architecture invariant:** this crate holds no operators and is only ever a
//! dev-dependency. It depends on `cellflow-camera` (for `camera::sim`) and on no crate whose
//! tests use it, so what it returns is plain data (`Vec<u16>`, `Vec<[u8; 3]>`,
//! [`Intrinsics`]) that the crate under test wraps in its own types.
//!
//! - [`TestScene`] and [`View`] (`scene.rs`): a `camera::sim` scene built in code, rendered
//!   exactly or through the sensor model;
//! - [`room`]: the room corner with two boxes that the odometry and registration tests use
//!   (world y down, as a first camera's frame), and its hand-held sweep;
//! - [`table_top`]: a floor, a cylinder and a box (world z up) for the TSDF tests;
//! - [`look_at`], [`orbit`]: camera poses;
//! - [`Rng`]: seeded uniform and normal numbers.

mod rng;
pub mod room;
mod scene;
pub mod table_top;

pub use cellflow_camera::sim::{SensorNoise, Solid, Texture};
pub use cellflow_schemas::Intrinsics;
pub use rng::Rng;
pub use scene::{TestScene, View};

use nalgebra::{Isometry3, Point3};

/// A camera at `eye` looking at `target`, image rows going down, world z up (`camera::sim`'s
/// convention). Panics on a vertical view: test poses are written by hand.
pub fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
    cellflow_camera::sim::look_at(&eye, &target).expect("a test camera that does not look straight up or down")
}

/// `count` cameras on a full circle of radius `radius` about `target` (world z up),
/// alternating between heights 0.9 m and 0.65 m, all looking at the target.
pub fn orbit(target: Point3<f64>, radius: f64, count: usize) -> Vec<Isometry3<f64>> {
    (0..count)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / count as f64;
            let height = if i % 2 == 0 { 0.9 } else { 0.65 };
            look_at(Point3::new(target.x + radius * a.cos(), target.y + radius * a.sin(), height), target)
        })
        .collect()
}
