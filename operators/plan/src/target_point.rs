//! The 3-D point of a plan target (eq. 3.23 gives the pixel; with depth and a camera pose the
//! pixel becomes a point in the world frame): the target's global-image pixel back-projected
//! through the global view's pinhole intrinsics at its measured depth, then moved by
//! `world_from_camera`.

use cellflow_schemas::{Encoding, Intrinsics, RgbdFrameView};
use nalgebra::{Isometry3, Point3};

use crate::plan::{Plan, PlanTarget};

/// Depth of the global view, in metres, with its intrinsics and camera pose.
#[derive(Clone, Debug)]
pub struct GlobalDepth {
    pub intrinsics: Intrinsics,
    /// Row-major metres; 0 or NaN: no measurement.
    pub depth_m: Vec<f32>,
    pub world_from_camera: Isometry3<f64>,
}

impl GlobalDepth {
    /// The depth of an RGB-D frame; `Ok(None)` when it has no camera pose (no world frame).
    pub fn from_rgbd(frame: &RgbdFrameView<'_>) -> Result<Option<GlobalDepth>, String> {
        let Some(world_from_camera) = frame.world_from_camera else { return Ok(None) };
        let depth = &frame.depth;
        let depth_m: Vec<f32> = match depth.encoding() {
            Encoding::Depth16 => {
                let scale = depth.depth_scale() as f32;
                depth.depth16().map_err(|e| e.to_string())?.iter().map(|&v| v as f32 / scale).collect()
            }
            Encoding::Depth32f => depth.depth32f().map_err(|e| e.to_string())?.to_vec(),
            other => return Err(format!("the depth image is {}, not depth16 or depth32f", other.name())),
        };
        Ok(Some(GlobalDepth { intrinsics: frame.intrinsics, depth_m, world_from_camera }))
    }

    /// The world point seen at `image_pixel` (pixel-centre coordinates, as
    /// [`PlanTarget::image_pixel`]), or `None` outside the image or where depth is missing.
    pub fn point(&self, image_pixel: [f64; 2]) -> Option<[f64; 3]> {
        let k = &self.intrinsics;
        let (u, v) = (image_pixel[0] - 0.5, image_pixel[1] - 0.5);
        let (col, row) = (u.round(), v.round());
        if col < 0.0 || row < 0.0 || col >= f64::from(k.width) || row >= f64::from(k.height) {
            return None;
        }
        let z = f64::from(*self.depth_m.get(row as usize * k.width as usize + col as usize)?);
        if !(z.is_finite() && z > 0.0) {
            return None;
        }
        let camera = Point3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
        let world = self.world_from_camera * camera;
        Some([world.x, world.y, world.z])
    }

    /// Fills `point` of every target and destination of `plan` that has depth, when the
    /// global view's marks are of an image of the depth's size; returns how many got one.
    pub fn attach(&self, plan: &mut Plan, global_size: (u32, u32)) -> usize {
        if global_size != (self.intrinsics.width, self.intrinsics.height) {
            return 0;
        }
        let mut filled = 0;
        let mut fill = |target: &mut PlanTarget| {
            target.point = self.point(target.image_pixel);
            filled += usize::from(target.point.is_some());
        };
        for step in &mut plan.steps {
            fill(&mut step.target);
            if let Some(destination) = &mut step.destination {
                fill(destination);
            }
        }
        filled
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Translation3;

    use super::*;

    #[test]
    fn a_pixel_back_projects_through_the_intrinsics_and_the_pose() {
        let intrinsics = Intrinsics { width: 4, height: 2, fx: 2.0, fy: 2.0, cx: 1.5, cy: 0.5 };
        let mut depth_m = vec![2.0f32; 8];
        depth_m[0] = 0.0;
        let depth = GlobalDepth {
            intrinsics,
            depth_m,
            world_from_camera: Isometry3::from_parts(Translation3::new(1.0, 0.0, 0.0), Default::default()),
        };
        // Pixel (3, 1): u = 3, v = 1 → x = (3 - 1.5) * 2 / 2 = 1.5, y = 0.5, z = 2; then +1 in x.
        assert_eq!(depth.point([3.5, 1.5]), Some([2.5, 0.5, 2.0]));
        assert_eq!(depth.point([0.5, 0.5]), None, "no depth at pixel (0, 0)");
        assert_eq!(depth.point([9.0, 0.5]), None, "outside the image");
    }
}
