//! A `camera::sim` scene built in code, and its rendered views.

use std::path::Path;

use cellflow_camera::sim::{
    CameraPath, Lighting, Scene, SceneError, SceneObject, ScenePart, SensorNoise, Solid, Texture, Waypoint,
};
use cellflow_schemas::Intrinsics;
use nalgebra::{Isometry3, Point3};

/// A scene of axis-aligned boxes and upright cylinders, seen through one camera, rendered by
/// `camera::sim`. The world frame is whatever the solids are written in: `camera::sim`
/// assumes z up only for its camera paths and rooms, which a test scene does not use.
#[derive(Clone, Debug)]
pub struct TestScene {
    /// The simulator's scene (its path and frame count are unused).
    pub sim: Scene,
}

/// One rendered view, owning its pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    pub intrinsics: Intrinsics,
    pub world_from_camera: Isometry3<f64>,
    pub colour: Vec<[u8; 3]>,
    /// Camera z (m), 0 where nothing was hit: exact, or the sensor's reading for a noisy view.
    pub depth: Vec<f32>,
    /// Class ids of the exact view (0 = nothing hit).
    pub labels: Vec<u16>,
}

impl View {
    /// The depth as depth16 at `units_per_metre` (TUM: 5000), rounded; 0 where there is no
    /// depth or it does not fit 16 bits.
    pub fn depth16(&self, units_per_metre: f64) -> Vec<u16> {
        self.depth
            .iter()
            .map(|&d| {
                let units = (d as f64 * units_per_metre).round();
                if d > 0.0 && units <= u16::MAX as f64 { units as u16 } else { 0 }
            })
            .collect()
    }

    /// World points of every `step`-th pixel with depth below `max_depth`, keeping `margin`
    /// pixels off the border.
    pub fn surface_points(&self, step: usize, margin: usize, max_depth: f64) -> Vec<Point3<f64>> {
        let k = self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mut out = Vec::new();
        for v in (margin..h - margin).step_by(step) {
            for u in (margin..w - margin).step_by(step) {
                let d = self.depth[v * w + u] as f64;
                if d > 0.0 && d < max_depth {
                    let p = Point3::new((u as f64 - k.cx) / k.fx * d, (v as f64 - k.cy) / k.fy * d, d);
                    out.push(self.world_from_camera * p);
                }
            }
        }
        out
    }
}

impl TestScene {
    /// An empty scene seen through `intrinsics`, with a clean sensor at 5000 depth units per
    /// metre.
    pub fn new(intrinsics: Intrinsics) -> TestScene {
        TestScene {
            sim: Scene {
                name: "test".into(),
                classes: Vec::new(),
                objects: Vec::new(),
                parts: Vec::new(),
                intrinsics,
                frames: 1,
                fps: 30.0,
                path: CameraPath::Waypoints(vec![Waypoint { position: [0.0; 3], look_at: [1.0, 0.0, 0.0] }]),
                noise: SensorNoise::default(),
                lighting: Lighting::default(),
                viewpoints: Default::default(),
            },
        }
    }

    /// A `camera::sim` scene file (`graphs/scenes/*.yaml`): its solids, camera, path and sensor.
    pub fn load(path: &Path) -> Result<TestScene, SceneError> {
        Scene::load(path).map(|sim| TestScene { sim })
    }

    /// The scene at another image size (intrinsics scaled, the field of view kept).
    pub fn with_image_size(self, width: u32, height: u32) -> TestScene {
        TestScene { sim: self.sim.with_image_size(width, height) }
    }

    /// The scene file's camera path sampled at `frames` frames (world_from_camera).
    pub fn trajectory(&self, frames: usize) -> Vec<Isometry3<f64>> {
        self.sim.path.poses(frames)
    }

    /// Adds an object of class id `label` made of `solids`.
    pub fn object(mut self, name: &str, label: u16, colour: [u8; 3], texture: Texture, solids: &[Solid]) -> TestScene {
        let object = self.sim.objects.len();
        let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for solid in solids {
            let (lo, hi) = solid.bounds();
            for k in 0..3 {
                min[k] = min[k].min(lo[k]);
                max[k] = max[k].max(hi[k]);
            }
            self.sim.parts.push(ScenePart { solid: *solid, object });
        }
        self.sim.objects.push(SceneObject { name: name.into(), label, colour, texture, texture_scale: 1.0, min, max });
        self
    }

    /// The same scene seen through another camera.
    pub fn with_intrinsics(&self, intrinsics: Intrinsics) -> TestScene {
        let mut scene = self.clone();
        scene.sim.intrinsics = intrinsics;
        scene
    }

    /// The same scene with another sensor model (for [`TestScene::render_noisy`]).
    pub fn with_noise(mut self, noise: SensorNoise) -> TestScene {
        self.sim.noise = noise;
        self
    }

    pub fn intrinsics(&self) -> Intrinsics {
        self.sim.intrinsics
    }

    pub fn objects(&self) -> &[SceneObject] {
        &self.sim.objects
    }

    /// The exact view of a camera at `world_from_camera`.
    pub fn render(&self, world_from_camera: &Isometry3<f64>) -> View {
        let exact = self.sim.render_exact(world_from_camera);
        View {
            intrinsics: self.sim.intrinsics,
            world_from_camera: *world_from_camera,
            colour: exact.colour.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            depth: exact.depth.iter().map(|&d| d as f32).collect(),
            labels: exact.labels,
        }
    }

    /// Frame `frame` of a sequence through the scene's sensor model ([`TestScene::with_noise`]):
    /// depth and colour noise, dropout, quantised to the sensor's depth scale; seeded by the
    /// model's seed and `frame`, so a frame's noise does not depend on the frames before it.
    pub fn render_noisy(&self, frame: u64, world_from_camera: &Isometry3<f64>) -> View {
        let exact = self.sim.render_exact(world_from_camera);
        let mut colour = exact.colour;
        let noise = &self.sim.noise;
        let depth = noise.apply(frame, self.sim.intrinsics.width as usize, &exact.depth, &mut colour);
        View {
            intrinsics: self.sim.intrinsics,
            world_from_camera: *world_from_camera,
            colour: colour.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            depth: depth.iter().map(|&d| (d as f64 / noise.depth_scale) as f32).collect(),
            labels: exact.labels,
        }
    }

    /// Signed distance (m) from `p` to the union of the solids: negative inside one.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.sim.parts.iter().map(|part| signed_distance(&part.solid, p)).fold(f64::INFINITY, f64::min)
    }

    /// Signed distance (m) from `p` to object `object`'s solids.
    pub fn object_distance(&self, object: usize, p: &Point3<f64>) -> f64 {
        self.sim
            .parts
            .iter()
            .filter(|part| part.object == object)
            .map(|part| signed_distance(&part.solid, p))
            .fold(f64::INFINITY, f64::min)
    }

    /// The object whose surface is nearest to `p` (index into [`TestScene::objects`]), and
    /// that distance (unsigned).
    pub fn nearest_object(&self, p: &Point3<f64>) -> (usize, f64) {
        self.sim
            .parts
            .iter()
            .map(|part| (part.object, part.solid.surface_distance(p)))
            .fold((usize::MAX, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
    }
}

/// Whether `p` lies inside `solid` (its surface included).
fn contains(solid: &Solid, p: &Point3<f64>) -> bool {
    match *solid {
        Solid::Box { min, max } => (0..3).all(|k| p[k] >= min[k] && p[k] <= max[k]),
        Solid::Cylinder { centre, radius, z } => {
            (p.x - centre[0]).powi(2) + (p.y - centre[1]).powi(2) <= radius * radius && p.z >= z[0] && p.z <= z[1]
        }
    }
}

/// `camera::sim`'s unsigned surface distance, negative inside.
fn signed_distance(solid: &Solid, p: &Point3<f64>) -> f64 {
    let d = solid.surface_distance(p);
    if contains(solid, p) { -d } else { d }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    fn unit_box() -> TestScene {
        let k = Intrinsics { width: 40, height: 30, fx: 40.0, fy: 40.0, cx: 19.5, cy: 14.5 };
        TestScene::new(k).object(
            "box",
            7,
            [100, 150, 200],
            Texture::Noise,
            &[Solid::Box { min: [-0.5, -0.5, 2.0], max: [0.5, 0.5, 3.0] }],
        )
    }

    #[test]
    fn the_exact_view_sees_the_box_at_its_depth_with_its_label() {
        let view = unit_box().render(&Isometry3::identity());
        let centre = 15 * 40 + 20;
        assert!((view.depth[centre] - 2.0).abs() < 1e-6, "{}", view.depth[centre]);
        assert_eq!(view.labels[centre], 7);
        assert_eq!((view.depth[0], view.labels[0]), (0.0, 0), "the corner ray misses");
        assert_eq!(view.depth16(5000.0)[centre], 10_000);
        let points = view.surface_points(1, 0, 10.0);
        assert!(points.iter().all(|p| (p.z - 2.0).abs() < 1e-5), "every hit is on the front face");
    }

    #[test]
    fn distances_are_signed_and_name_the_nearest_object() {
        let scene = unit_box();
        assert!((scene.signed_distance(&Point3::new(0.0, 0.0, 1.5)) - 0.5).abs() < 1e-12);
        assert!((scene.signed_distance(&Point3::new(0.0, 0.0, 2.25)) + 0.25).abs() < 1e-12);
        assert_eq!(scene.nearest_object(&Point3::new(0.0, 0.0, 1.0)), (0, 1.0));
        assert_eq!(scene.object_distance(0, &Point3::new(0.0, 0.0, 3.5)), 0.5);
    }

    #[test]
    fn a_noisy_view_is_seeded_by_frame_and_keeps_the_true_labels() {
        let noise = SensorNoise { noise_k: 0.002, dropout: 0.1, seed: 3, ..SensorNoise::default() };
        let scene = unit_box().with_noise(noise);
        let pose = Isometry3::translation(0.0, 0.0, -0.5) * Isometry3::rotation(Vector3::y() * 0.01);
        let (a, b) = (scene.render_noisy(4, &pose), scene.render_noisy(4, &pose));
        assert_eq!(a, b, "same seed and frame, same noise");
        assert_ne!(a.depth, scene.render_noisy(5, &pose).depth, "another frame, other noise");
        assert_eq!(a.labels, scene.render(&pose).labels);
        assert!(a.depth.contains(&0.0) && a.depth.iter().any(|&d| d > 2.0));
    }
}
