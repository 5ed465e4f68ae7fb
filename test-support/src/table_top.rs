//! A table-top scene for the TSDF tests: a floor, an upright cylinder and a box standing on
//! it, each with its own class id and colour. World frame: z up, the floor's top at z = 0.

use cellflow_camera::sim::{Solid, Texture};
use cellflow_schemas::Intrinsics;

use crate::TestScene;

/// A small camera (200 × 150, f = 170 px): about 6 mm per pixel at 1 m.
pub const SMALL_CAMERA: Intrinsics = Intrinsics { width: 200, height: 150, fx: 170.0, fy: 170.0, cx: 99.5, cy: 74.5 };

/// The floor: the top of a 20 m × 20 m slab, far wider than any test camera sees.
pub const FLOOR: Solid = Solid::Box { min: [-10.0, -10.0, -1.0], max: [10.0, 10.0, 0.0] };
/// A cylinder 0.2 m in radius and 0.4 m tall.
pub const CYLINDER: Solid = Solid::Cylinder { centre: [1.2, -0.15], radius: 0.2, z: [0.0, 0.4] };
/// A 0.3 m cube.
pub const CUBE: Solid = Solid::Box { min: [1.05, 0.15, 0.0], max: [1.35, 0.45, 0.3] };

/// Class ids of the floor, the cylinder and the cube.
pub const LABELS: [u16; 3] = [1, 10, 30];

/// The floor alone, seen through `intrinsics`.
pub fn floor(intrinsics: Intrinsics) -> TestScene {
    TestScene::new(intrinsics).object("floor", LABELS[0], [120, 120, 120], Texture::Noise, &[FLOOR])
}

/// The floor with the cylinder and the cube on it, seen through [`SMALL_CAMERA`].
pub fn table_top() -> TestScene {
    floor(SMALL_CAMERA).object("cylinder", LABELS[1], [200, 40, 40], Texture::Noise, &[CYLINDER]).object(
        "cube",
        LABELS[2],
        [40, 40, 200],
        Texture::Noise,
        &[CUBE],
    )
}
