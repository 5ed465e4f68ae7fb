//! The light and the camera's colour response of `camera/sim` (the `lighting:` block of a scene
//! file): one directional light with an ambient floor, then exposure and white-balance gains.
//! The default is the light every scene had before the block existed, so a scene without it
//! renders byte for byte as before.
//!
//! ```yaml
//! lighting: { direction: [0.3, 0.5, 0.81], ambient: 0.7, diffuse: 0.3, exposure: 1.0, white_balance: [1.0, 1.0, 1.0] }
//! ```
//!
//! Shading stays view-independent (|n·l|, no specular term), so a surface point keeps one
//! colour in every frame of a sequence: colour registration needs that, and varying the light
//! *between* sequences is what teaches a segmenter that colour is not the class.

use nalgebra::Vector3;
use serde::Deserialize;

/// A directional light and the camera's gains.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Lighting {
    /// Towards the light (world frame, any length but 0); only its direction matters.
    pub direction: [f64; 3],
    /// Brightness of a face the light grazes.
    pub ambient: f64,
    /// Extra brightness of a face the light hits straight on (shading = ambient + diffuse·|n·l|).
    pub diffuse: f64,
    /// Multiplies every channel (an exposure time or gain).
    pub exposure: f64,
    /// Per-channel gains (R, G, B): a white balance that is off.
    pub white_balance: [f64; 3],
}

impl Default for Lighting {
    fn default() -> Lighting {
        Lighting { direction: [0.3, 0.5, 0.81], ambient: 0.7, diffuse: 0.3, exposure: 1.0, white_balance: [1.0; 3] }
    }
}

impl Lighting {
    /// Checks ranges; the error is (field, reason).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let d = Vector3::from(self.direction);
        if !(d.iter().all(|c| c.is_finite()) && d.norm() > 1e-9) {
            return Err(("direction".into(), format!("{:?} is not a direction", self.direction)));
        }
        for (field, v) in [("ambient", self.ambient), ("diffuse", self.diffuse), ("exposure", self.exposure)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((field.into(), format!("{v} must be a non-negative number")));
            }
        }
        if let Some(g) = self.white_balance.iter().find(|g| !(g.is_finite() && **g >= 0.0)) {
            return Err(("white_balance".into(), format!("gain {g} must be a non-negative number")));
        }
        Ok(())
    }

    /// Unit vector towards the light.
    pub fn unit_direction(&self) -> Vector3<f64> {
        Vector3::from(self.direction).normalize()
    }

    /// The brightness factor of a face with `normal` (unit) under `light` (unit).
    pub fn shading(&self, light: &Vector3<f64>, normal: &Vector3<f64>) -> f64 {
        self.ambient + self.diffuse * normal.dot(light).abs()
    }

    /// The gain of channel `c` (0 = R) after shading.
    pub fn gain(&self, c: usize) -> f64 {
        self.exposure * self.white_balance[c]
    }
}

/// A separable Gaussian blur of packed RGB (`sigma` in pixels; 0 = none), edges clamped: the
/// optics' defocus and motion smear, before the sensor adds its noise.
pub fn blur_rgb(colour: &mut [u8], width: usize, sigma: f64) {
    if sigma <= 0.0 || width == 0 || colour.is_empty() {
        return;
    }
    let height = colour.len() / 3 / width;
    let radius = (3.0 * sigma).ceil() as isize;
    let weights: Vec<f64> = (-radius..=radius).map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let total: f64 = weights.iter().sum();
    let weights: Vec<f64> = weights.iter().map(|w| w / total).collect();
    let source: Vec<f64> = colour.iter().map(|&c| c as f64).collect();
    let mut rows = vec![0.0; source.len()];
    for v in 0..height {
        for u in 0..width {
            for c in 0..3 {
                let mut sum = 0.0;
                for (k, w) in weights.iter().enumerate() {
                    let x = (u as isize + k as isize - radius).clamp(0, width as isize - 1) as usize;
                    sum += w * source[(v * width + x) * 3 + c];
                }
                rows[(v * width + u) * 3 + c] = sum;
            }
        }
    }
    for v in 0..height {
        for u in 0..width {
            for c in 0..3 {
                let mut sum = 0.0;
                for (k, w) in weights.iter().enumerate() {
                    let y = (v as isize + k as isize - radius).clamp(0, height as isize - 1) as usize;
                    sum += w * rows[(y * width + u) * 3 + c];
                }
                colour[(v * width + u) * 3 + c] = sum.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_light_is_the_old_fixed_light() {
        let light = Lighting::default();
        let l = light.unit_direction();
        assert!((l - Vector3::new(0.3, 0.5, 0.81).normalize()).norm() < 1e-15);
        assert_eq!(light.shading(&l, &Vector3::z()), 0.7 + 0.3 * l.z);
        assert_eq!((0..3).map(|c| light.gain(c)).collect::<Vec<_>>(), vec![1.0; 3]);
    }

    #[test]
    fn bad_light_names_its_field() {
        let dark = Lighting { direction: [0.0; 3], ..Lighting::default() };
        assert_eq!(dark.validate().unwrap_err().0, "direction");
        let wb = Lighting { white_balance: [1.0, -0.1, 1.0], ..Lighting::default() };
        assert_eq!(wb.validate().unwrap_err().0, "white_balance");
    }

    #[test]
    fn blur_keeps_flat_images_and_spreads_a_point() {
        let mut flat = vec![90u8; 8 * 6 * 3];
        blur_rgb(&mut flat, 8, 1.5);
        assert!(flat.iter().all(|&c| c == 90), "a flat image stays flat (edges clamped)");
        let mut point = vec![0u8; 9 * 9 * 3];
        point[(4 * 9 + 4) * 3] = 255;
        blur_rgb(&mut point, 9, 1.0);
        let centre = point[(4 * 9 + 4) * 3];
        let neighbour = point[(4 * 9 + 5) * 3];
        assert!(centre < 255 && neighbour > 0 && neighbour < centre, "{centre} {neighbour}");
        assert_eq!(point[(4 * 9 + 4) * 3 + 1], 0, "channels stay apart");
        let mut unchanged = point.clone();
        blur_rgb(&mut unchanged, 9, 0.0);
        assert_eq!(unchanged, point, "sigma 0 is no blur");
    }
}
