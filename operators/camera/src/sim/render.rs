//! Ray casting of a [`Scene`]: one exact ray per pixel against every solid, colour from the
//! hit object's texture with view-independent shading (so a surface point has one colour in
//! every frame), depth as camera z, and the class label. Rows are split across threads.

use nalgebra::{Isometry3, Point3, Vector3};

use super::lighting::Lighting;
use super::scene::{Scene, SceneObject, Texture};

/// One rendered view, before the sensor model.
#[derive(Clone, Debug, PartialEq)]
pub struct ExactView {
    /// Packed R G B bytes.
    pub colour: Vec<u8>,
    /// Camera z of the hit (m); 0 where nothing was hit.
    pub depth: Vec<f64>,
    /// Class ids (0 = nothing).
    pub labels: Vec<u16>,
    /// Index into [`Scene::objects`] of the object hit, `u32::MAX` for none.
    pub objects: Vec<u32>,
    /// Index into [`Scene::parts`] of the solid hit, `u32::MAX` for none.
    pub parts: Vec<u32>,
}

/// Texel size of every surface texture.
const TEXEL_M: f64 = 0.02;
/// Checker squares, in texels (24 cm).
const CHECKER_TEXELS: i64 = 12;

fn texel_noise(object: usize, a: f64, b: f64, texel: f64) -> f64 {
    let (i, j) = ((a / texel).floor() as i64, (b / texel).floor() as i64);
    let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (object as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h % 2001) as f64 / 1000.0 - 1.0
}

/// Grid lines: every this many texels (20 cm), one texel wide.
const GRID_TEXELS: i64 = 10;

/// A surface point's colour: the object's base colour times its pattern and the light's
/// shading, plus the texel hash, then the camera's gains.
fn texture_colour(
    o: &SceneObject,
    object: usize,
    lighting: &Lighting,
    surface: [f64; 2],
    normal: &Vector3<f64>,
) -> [u8; 3] {
    let texel = TEXEL_M * o.texture_scale;
    let [a, b] = surface;
    let cell = |x: f64| (x / texel).floor() as i64;
    let (pattern, noise_amplitude) = match o.texture {
        Texture::Noise => (1.0, 22.0),
        Texture::Checker => {
            let on = (cell(a).div_euclid(CHECKER_TEXELS) + cell(b).div_euclid(CHECKER_TEXELS)).rem_euclid(2) == 0;
            (if on { 1.25 } else { 0.6 }, 22.0)
        }
        Texture::Stripes => (0.8 + 0.35 * (a / o.texture_scale * 6.0).sin(), 22.0),
        Texture::Grid => {
            let line = cell(a).rem_euclid(GRID_TEXELS) == 0 || cell(b).rem_euclid(GRID_TEXELS) == 0;
            (if line { 0.45 } else { 1.05 }, 14.0)
        }
        Texture::Plain => (1.0, 6.0),
    };
    let shading = lighting.shading(&lighting.unit_direction(), normal);
    let noise = noise_amplitude * texel_noise(object, a, b, texel);
    let mut out = [0u8; 3];
    for c in 0..3 {
        let value = (o.colour[c] as f64 * pattern * shading + noise) * lighting.gain(c);
        out[c] = value.clamp(0.0, 255.0) as u8;
    }
    out
}

impl Scene {
    /// The exact view of a camera at `world_from_camera`.
    pub fn render_exact(&self, world_from_camera: &Isometry3<f64>) -> ExactView {
        let k = self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mut view = ExactView {
            colour: vec![0; w * h * 3],
            depth: vec![0.0; w * h],
            labels: vec![0; w * h],
            objects: vec![u32::MAX; w * h],
            parts: vec![u32::MAX; w * h],
        };
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(h.max(1));
        let rows_per = h.div_ceil(threads);
        std::thread::scope(|scope| {
            let bands = view
                .colour
                .chunks_mut(rows_per * w * 3)
                .zip(view.depth.chunks_mut(rows_per * w))
                .zip(view.labels.chunks_mut(rows_per * w))
                .zip(view.objects.chunks_mut(rows_per * w))
                .zip(view.parts.chunks_mut(rows_per * w))
                .enumerate();
            for (band, ((((colour, depth), labels), objects), parts)) in bands {
                scope.spawn(move || {
                    for (r, row_depth) in depth.chunks_mut(w).enumerate() {
                        let v = band * rows_per + r;
                        for (u, z) in row_depth.iter_mut().enumerate() {
                            let i = r * w + u;
                            if let Some((t, part, colour_rgb)) = self.cast(world_from_camera, u, v) {
                                let object = self.parts[part].object;
                                *z = t;
                                labels[i] = self.objects[object].label;
                                objects[i] = object as u32;
                                parts[i] = part as u32;
                                colour[i * 3..i * 3 + 3].copy_from_slice(&colour_rgb);
                            }
                        }
                    }
                });
            }
        });
        view
    }

    /// The ray of pixel (u, v): its first hit as (camera z, part, colour).
    fn cast(&self, world_from_camera: &Isometry3<f64>, u: usize, v: usize) -> Option<(f64, usize, [u8; 3])> {
        let k = self.intrinsics;
        // A ray with unit camera z: its parameter is the depth.
        let ray = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
        let dir = world_from_camera.rotation * ray;
        let origin = Point3::from(world_from_camera.translation.vector);
        let mut best: Option<(super::geometry::Hit, usize)> = None;
        for (index, part) in self.parts.iter().enumerate() {
            if let Some(hit) = part.solid.intersect(&origin, &dir)
                && best.is_none_or(|(b, _)| hit.t < b.t)
            {
                best = Some((hit, index));
            }
        }
        let (hit, part) = best?;
        let object = self.parts[part].object;
        let o = &self.objects[object];
        Some((hit.t, part, texture_colour(o, object, &self.lighting, hit.surface, &hit.normal)))
    }
}
