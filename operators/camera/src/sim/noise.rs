//! The depth sensor model of `camera/sim`, after structured-light (Kinect-like) sensors:
//! - axial noise growing with the square of the distance, σ(z) = k·z² (Khoshelham & Elberink
//!   2012 measured about k ≈ 1.4·10⁻³ m⁻¹ for the Kinect v1);
//! - pixels that return nothing at random (`dropout`);
//! - holes along depth edges, where the projector's pattern is shadowed or smeared
//!   (`edge_holes`: the chance that a pixel next to a jump of more than `edge_jump` is lost);
//! - the valid range [`depth_min`, `depth_max`];
//! - quantisation to the depth16 scale (`depth_scale` units per metre).
//!
//! Random numbers are a hash of (seed, frame, pixel), so a frame's noise does not depend on
//! how many threads rendered it nor on which frames came before.

use serde::Deserialize;

/// Sensor parameters (the `sensor:` block of a scene file). `Default` is a clean sensor.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorNoise {
    /// Depth units per metre in the depth16 image (TUM: 5000).
    pub depth_scale: f64,
    /// σ = k·z² in metres (z in metres); 0 = no axial noise.
    pub noise_k: f64,
    /// Probability that a pixel has no depth.
    pub dropout: f64,
    /// Probability that a pixel at a depth edge has no depth.
    pub edge_holes: f64,
    /// A depth jump (m) between 4-neighbours that counts as an edge.
    pub edge_jump: f64,
    /// Nearest and farthest depth the sensor returns (m).
    pub depth_min: f64,
    pub depth_max: f64,
    /// Standard deviation of colour noise per channel (0–255 scale).
    pub colour_noise: f64,
    /// Gaussian blur of the colour image (σ in pixels, 0 = sharp), applied before its noise.
    pub blur: f64,
    pub seed: u64,
}

impl Default for SensorNoise {
    fn default() -> SensorNoise {
        SensorNoise {
            depth_scale: cellflow_formats::tum::DEFAULT_DEPTH_SCALE,
            noise_k: 0.0,
            dropout: 0.0,
            edge_holes: 0.0,
            edge_jump: 0.1,
            depth_min: 0.0,
            depth_max: 13.0,
            colour_noise: 0.0,
            blur: 0.0,
            seed: 0,
        }
    }
}

impl SensorNoise {
    /// Checks ranges; the error is (field, reason).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |field: &str, reason: String| Err((field.to_string(), reason));
        if !(self.depth_scale.is_finite() && self.depth_scale > 0.0) {
            return bad("depth_scale", format!("{} is not a positive scale", self.depth_scale));
        }
        for (field, p) in [("dropout", self.dropout), ("edge_holes", self.edge_holes)] {
            if !(0.0..=1.0).contains(&p) {
                return bad(field, format!("{p} is not a probability"));
            }
        }
        for (field, v) in [
            ("noise_k", self.noise_k),
            ("edge_jump", self.edge_jump),
            ("colour_noise", self.colour_noise),
            ("blur", self.blur),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("{v} must be a non-negative number"));
            }
        }
        if !(self.depth_min >= 0.0 && self.depth_min < self.depth_max && self.depth_max.is_finite()) {
            return bad("depth_min/depth_max", format!("need 0 <= {} < {}", self.depth_min, self.depth_max));
        }
        if self.depth_max * self.depth_scale > u16::MAX as f64 {
            return bad(
                "depth_max",
                format!("{} m at {} units/m does not fit 16 bits", self.depth_max, self.depth_scale),
            );
        }
        Ok(())
    }

    /// A clean sensor at the same scale and range (ground-truth renders).
    pub fn clean(&self) -> SensorNoise {
        SensorNoise { noise_k: 0.0, dropout: 0.0, edge_holes: 0.0, colour_noise: 0.0, blur: 0.0, ..*self }
    }

    /// Applies the model to exact depths (`z` in metres, 0 = no hit) of one `width`-wide frame,
    /// returning depth16 units; `colour` gets its noise in place.
    pub fn apply(&self, frame: u64, width: usize, z: &[f64], colour: &mut [u8]) -> Vec<u16> {
        let height = z.len() / width.max(1);
        let mut depth = vec![0u16; z.len()];
        for v in 0..height {
            for u in 0..width {
                let i = v * width + u;
                let d = z[i];
                if d <= 0.0 {
                    continue;
                }
                let mut rng = PixelRng::new(self.seed, frame, i as u64);
                if rng.uniform() < self.dropout {
                    continue;
                }
                if self.edge_holes > 0.0 {
                    let neighbours = [
                        (u > 0).then(|| z[i - 1]),
                        (u + 1 < width).then(|| z[i + 1]),
                        (v > 0).then(|| z[i - width]),
                        (v + 1 < height).then(|| z[i + width]),
                    ];
                    let at_edge = neighbours.iter().flatten().any(|&n| n <= 0.0 || (n - d).abs() > self.edge_jump);
                    if at_edge && rng.uniform() < self.edge_holes {
                        continue;
                    }
                }
                let noisy = d + self.noise_k * d * d * rng.normal();
                if noisy < self.depth_min || noisy >= self.depth_max {
                    continue;
                }
                depth[i] = (noisy * self.depth_scale).round().clamp(1.0, u16::MAX as f64) as u16;
            }
        }
        super::lighting::blur_rgb(colour, width, self.blur);
        if self.colour_noise > 0.0 {
            for (i, c) in colour.iter_mut().enumerate() {
                // A stream apart from the depth's (the high bit of the pixel key).
                let mut rng = PixelRng::new(self.seed, frame, i as u64 | 1 << 63);
                *c = (*c as f64 + self.colour_noise * rng.normal()).round().clamp(0.0, 255.0) as u8;
            }
        }
        depth
    }
}

/// A counter-based generator: SplitMix64 steps from a key hashed from (seed, frame, pixel).
struct PixelRng(u64);

impl PixelRng {
    fn new(seed: u64, frame: u64, pixel: u64) -> PixelRng {
        let mut rng = PixelRng(seed ^ 0x5851_F42D_4C95_7F2D);
        rng.0 ^= rng.next().wrapping_add(frame.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        rng.0 ^= rng.next().wrapping_add(pixel.wrapping_mul(0xD1B5_4A32_D192_ED03));
        rng
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axial_noise_follows_k_z_squared_and_is_seeded() {
        let model = SensorNoise { noise_k: 0.002, ..SensorNoise::default() };
        let n = 20_000;
        for z in [1.0, 3.0] {
            let depth = model.apply(0, 200, &vec![z; n], &mut []);
            let metres: Vec<f64> = depth.iter().map(|&d| d as f64 / model.depth_scale).collect();
            let mean = metres.iter().sum::<f64>() / n as f64;
            let sd = (metres.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
            let expected = 0.002 * z * z;
            assert!((mean - z).abs() < 0.1 * expected, "z {z}: mean {mean}");
            assert!((sd / expected - 1.0).abs() < 0.1, "z {z}: sd {sd}, expected {expected}");
        }
        let a = model.apply(3, 200, &vec![2.0; 400], &mut []);
        assert_eq!(a, model.apply(3, 200, &vec![2.0; 400], &mut []), "same seed, same frame: same noise");
        assert_ne!(a, model.apply(4, 200, &vec![2.0; 400], &mut []), "another frame: other noise");
    }

    #[test]
    fn dropout_edges_range_and_quantisation() {
        let model = SensorNoise { dropout: 0.1, ..SensorNoise::default() };
        let depth = model.apply(0, 100, &vec![2.0; 10_000], &mut []);
        let lost = depth.iter().filter(|&&d| d == 0).count() as f64 / 1e4;
        assert!((lost - 0.1).abs() < 0.02, "lost {lost}");
        assert!(depth.iter().all(|&d| d == 0 || d == 10_000), "quantised to 1/5000 m");

        // A step from 1 m to 2 m at column 50: holes only along it.
        let edge = SensorNoise { edge_holes: 1.0, ..SensorNoise::default() };
        let z: Vec<f64> = (0..100 * 10).map(|i| if i % 100 < 50 { 1.0 } else { 2.0 }).collect();
        let depth = edge.apply(0, 100, &z, &mut []);
        for (i, &d) in depth.iter().enumerate() {
            let u = i % 100;
            assert_eq!(d == 0, u == 49 || u == 50, "pixel {i}");
        }
        let range = SensorNoise { depth_min: 0.5, depth_max: 1.5, ..SensorNoise::default() };
        assert_eq!(range.apply(0, 3, &[0.4, 1.0, 1.6], &mut []), vec![0, 5000, 0]);
    }
}
