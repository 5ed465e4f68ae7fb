//! The room corner of the odometry and registration tests: a floor, a back wall and a left
//! wall with two boxes standing on the floor, every surface textured (checkers, stripes or
//! per-texel noise) so that photometric and geometric terms have something to lock onto.
//! (Not checkers everywhere: their 24 cm period lets a two-frame odometry step lock onto the
//! wrong square.)
//!
//! World frame: x right, y down, z forward (a first camera's frame); the floor is at y = 1 m,
//! the back wall at z = 2.9 m, the left wall at x = −1.6 m. Depth is exact camera z; as
//! depth16 it is [`DEPTH_SCALE`] units per metre.

use cellflow_camera::sim::{SensorNoise, Solid, Texture};
use cellflow_schemas::Intrinsics;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::TestScene;

/// TUM depth units per metre.
pub const DEPTH_SCALE: f64 = 5000.0;

/// A pinhole camera of `width` × `height` with the TUM field of view (f = 525 at 640 px).
pub fn camera(width: u32, height: u32) -> Intrinsics {
    let f = 525.0 * width as f64 / 640.0;
    Intrinsics { width, height, fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 }
}

/// The room seen through `intrinsics`, with a clean sensor.
pub fn scene(intrinsics: Intrinsics) -> TestScene {
    // Surfaces reach well past what the sweep sees, so no view looks past a wall's edge.
    TestScene::new(intrinsics)
        .object(
            "floor",
            1,
            [150, 140, 120],
            Texture::Checker,
            &[Solid::Box { min: [-1.6, 1.0, -3.0], max: [8.0, 1.2, 2.9] }],
        )
        .object(
            "back wall",
            2,
            [90, 120, 190],
            Texture::Stripes,
            &[Solid::Box { min: [-1.6, -4.0, 2.9], max: [8.0, 1.0, 3.1] }],
        )
        .object(
            "left wall",
            3,
            [180, 170, 90],
            Texture::Stripes,
            &[Solid::Box { min: [-1.8, -4.0, -3.0], max: [-1.6, 1.0, 2.9] }],
        )
        .object(
            "red box",
            4,
            [200, 70, 50],
            Texture::Checker,
            &[Solid::Box { min: [-0.5, 0.3, 1.4], max: [0.1, 1.0, 1.9] }],
        )
        .object(
            "green box",
            5,
            [60, 160, 90],
            Texture::Noise,
            &[Solid::Box { min: [0.4, -0.1, 2.0], max: [0.9, 1.0, 2.5] }],
        )
}

/// A Kinect-like sensor: axial noise σ = 1.5 mm · z² (z in m; about Khoshelham and Elberink's
/// 2012 measurement), 2 % of the depth pixels lost, colour noise σ = 3 levels; seeded.
pub fn kinect_noise(seed: u64) -> SensorNoise {
    SensorNoise {
        depth_scale: DEPTH_SCALE,
        noise_k: 0.0015,
        dropout: 0.02,
        colour_noise: 3.0,
        seed,
        ..Default::default()
    }
}

/// `frames` poses (world_from_camera) of a hand-held sweep: 40 cm sideways, 10 cm forward,
/// yaw from −6° to +6° and a little pitch.
pub fn sweep(frames: usize) -> Vec<Isometry3<f64>> {
    (0..frames)
        .map(|i| {
            let s = if frames > 1 { i as f64 / (frames - 1) as f64 } else { 0.5 };
            let t = Translation3::new(-0.2 + 0.4 * s, 0.02 * (s * 6.0).sin(), 0.1 * s);
            let r = UnitQuaternion::from_euler_angles(
                (2.0 * (s * 4.0).sin()).to_radians(),
                (-6.0 + 12.0 * s).to_radians(),
                0.0,
            );
            Isometry3::from_parts(t, r)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pixel_of_the_sweep_sees_a_surface_within_range() {
        let scene = scene(camera(80, 60));
        for pose in sweep(3) {
            let view = scene.render(&pose);
            assert!(view.depth.iter().all(|&d| d > 0.3 && d < 3.5), "a ray missed the room");
            assert!(view.labels.contains(&4) && view.labels.contains(&5), "both boxes seen");
        }
    }
}
