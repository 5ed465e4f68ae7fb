//! Views of `cellflow-test-support`'s room corner (rendered by `camera::sim`) as the unit
//! tests of odometry, registration and the fragment pipeline take them: depth16 at
//! [`DEPTH_SCALE`] units per metre and RGB, wrapped as an [`Observation`].

use cellflow_schemas::Intrinsics;
pub(crate) use cellflow_test_support::room::{DEPTH_SCALE, camera, sweep};
use cellflow_test_support::room::{kinect_noise, scene};
use nalgebra::Isometry3;

use crate::{ColourPixels, DepthPixels, Observation};

/// One rendered view.
#[derive(Clone, Debug)]
pub(crate) struct View {
    pub intrinsics: Intrinsics,
    pub colour: Vec<[u8; 3]>,
    /// Depth units (1/5000 m); 0 = nothing hit.
    pub depth: Vec<u16>,
}

impl View {
    pub fn observation(&self) -> Observation<'_> {
        Observation {
            intrinsics: self.intrinsics,
            world_from_camera: Isometry3::identity(),
            depth: DepthPixels::Units { pixels: &self.depth, units_per_metre: DEPTH_SCALE },
            colour: Some(ColourPixels::Rgb8(&self.colour)),
            labels: None,
        }
    }
}

/// The exact view of a camera at `world_from_camera`.
pub(crate) fn render(k: Intrinsics, world_from_camera: &Isometry3<f64>) -> View {
    let view = scene(k).render(world_from_camera);
    View { intrinsics: k, depth: view.depth16(DEPTH_SCALE), colour: view.colour }
}

/// Frame `frame` of a sequence through a Kinect-like sensor seeded with `seed`
/// (`cellflow_test_support::room::kinect_noise`).
pub(crate) fn render_noisy(k: Intrinsics, world_from_camera: &Isometry3<f64>, seed: u64, frame: u64) -> View {
    let view = scene(k).with_noise(kinect_noise(seed)).render_noisy(frame, world_from_camera);
    View { intrinsics: k, depth: view.depth16(DEPTH_SCALE), colour: view.colour }
}
