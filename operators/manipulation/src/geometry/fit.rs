//! Robust fits of planes and lines, and the fusion of direction estimates, each with an
//! uncertainty that says how far the estimate can be trusted.
//!
//! The thesis fits a face normal as the smallest-eigenvalue eigenvector of the face's
//! covariance (eq. 5.33) and an axis as the largest (eqs. 5.28–5.30): least squares, so one
//! flying pixel 3 cm off a 1 cm nail head tilts the normal by tens of degrees. Here the same
//! eigenvectors are computed from a *weighted* covariance, the weights coming from iteratively
//! reweighted least squares (IRLS) with Tukey's biweight on the residuals (the scale from their
//! median absolute deviation). With all weights 1 this is eq. 5.28/5.33 exactly; see
//! `docs/decisions.md`, "Robust fits for the key geometric elements".
//!
//! Uncertainties are the standard errors of the fitted direction under the residual scale σ
//! seen in the data: a plane's normal tilts by about σ/√(N·λ) about an in-plane axis with
//! spread λ, a line's direction by σ⊥/√(N·λ∥). They are RMS angles in radians.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Unit, Vector3};

/// Scale floor (m): a fit to points that agree to better than this is not made more certain.
const MIN_SCALE_M: f64 = 5e-5;
/// Tukey's biweight constant for 95 % efficiency under Gaussian noise.
const TUKEY_C: f64 = 4.685;
/// IRLS rounds; the fits converge in a handful.
const ROUNDS: usize = 12;

/// A weighted principal component analysis: eqs. 5.27–5.30 and 5.33 with weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WeightedPca {
    pub centroid: Point3<f64>,
    /// Largest first (m²).
    pub eigenvalues: [f64; 3],
    pub axes: [Unit<Vector3<f64>>; 3],
    /// Σ w.
    pub weight: f64,
}

impl WeightedPca {
    pub fn of(points: &[Point3<f64>], weights: Option<&[f64]>) -> Option<WeightedPca> {
        let w = |i: usize| weights.map_or(1.0, |w| w[i]);
        let total: f64 = (0..points.len()).map(w).sum();
        if points.is_empty() || total <= 1e-12 {
            return None;
        }
        let mut sum = Vector3::zeros();
        for (i, p) in points.iter().enumerate() {
            sum += p.coords * w(i);
        }
        let centroid = Point3::from(sum / total);
        let mut covariance = Matrix3::zeros();
        for (i, p) in points.iter().enumerate() {
            let d = p - centroid;
            covariance += d * d.transpose() * w(i);
        }
        covariance /= total;
        let eigen = SymmetricEigen::new(covariance);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        let eigenvalues = order.map(|i| eigen.eigenvalues[i].max(0.0));
        if eigenvalues[0] < 1e-14 {
            return None;
        }
        let axes = order.map(|i| Unit::new_normalize(eigen.eigenvectors.column(i).into_owned()));
        Some(WeightedPca { centroid, eigenvalues, axes, weight: total })
    }
}

/// Tukey's biweight of a residual `r` at scale `s`.
fn tukey(r: f64, s: f64) -> f64 {
    let u = r / (TUKEY_C * s);
    if u.abs() >= 1.0 { 0.0 } else { (1.0 - u * u).powi(2) }
}

/// The median of `values` (which it reorders); 0 for none.
pub fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// The `q` quantile (0–1) of `values` (which it reorders).
pub fn quantile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let k = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    let (_, m, _) = values.select_nth_unstable_by(k, f64::total_cmp);
    *m
}

/// A plane fitted to points (eqs. 5.31 and 5.33 with robust weights).
#[derive(Clone, Debug, PartialEq)]
pub struct PlaneFit {
    /// The weighted centroid (eq. 5.31).
    pub centroid: Point3<f64>,
    /// Unit normal (eq. 5.33); its sign is arbitrary until oriented.
    pub normal: Unit<Vector3<f64>>,
    /// Robust σ of the point-to-plane residuals (m).
    pub scale: f64,
    /// The in-plane spreads λ₁ ≥ λ₂ of the weighted covariance (m²).
    pub spread: [f64; 2],
    /// The in-plane axes belonging to `spread`.
    pub in_plane: [Unit<Vector3<f64>>; 2],
    /// Σ of the final weights: the number of points the fit rests on.
    pub support: f64,
    /// The final weight of each input point (0 for an outlier).
    pub weights: Vec<f64>,
}

impl PlaneFit {
    /// RMS angular standard error of the normal (rad).
    pub fn normal_sigma(&self) -> f64 {
        let n = self.support.max(1.0);
        let s2 = self.scale * self.scale;
        (s2 / (n * self.spread[0].max(1e-12)) + s2 / (n * self.spread[1].max(1e-12))).sqrt()
    }

    /// Standard error of the normal's tilt towards the in-plane direction `d` (rad): the tilt
    /// towards an in-plane axis of spread λ is σ/√(N·λ).
    pub fn normal_sigma_towards(&self, d: &Vector3<f64>) -> f64 {
        let n = self.support.max(1.0);
        let s2 = self.scale * self.scale;
        let along = |k: usize| self.in_plane[k].dot(d).powi(2);
        let norm = (along(0) + along(1)).max(1e-12);
        (s2 / n * (along(0) / self.spread[0].max(1e-12) + along(1) / self.spread[1].max(1e-12)) / norm).sqrt()
    }

    /// Signed distance of `p` from the plane along the normal.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        (p - self.centroid).dot(&self.normal)
    }
}

/// Fits a plane to `points` by IRLS; `None` for fewer than 3 points or points on a line.
pub fn fit_plane(points: &[Point3<f64>]) -> Option<PlaneFit> {
    fit_plane_near(points, None)
}

/// [`fit_plane`], started from several planes, of which the fit with the smallest residual scale
/// is kept: the least-squares plane, and a plane through the points' coordinate-wise median
/// with normal `hint` (the points' own mean normal), or without a hint one with each principal
/// axis as normal. IRLS is a
/// local method: a thin strip with a few outliers can lead least squares, and IRLS from there,
/// to a plane tilted about the strip's long axis, and a column of flying pixels over a small
/// patch can pull it upright; one of the other starts lies in the true plane's basin.
pub fn fit_plane_near(points: &[Point3<f64>], hint: Option<&Unit<Vector3<f64>>>) -> Option<PlaneFit> {
    if points.len() < 3 {
        return None;
    }
    let pca = WeightedPca::of(points, None)?;
    let mut c = [0.0; 3];
    for (axis, value) in c.iter_mut().enumerate() {
        let mut v: Vec<f64> = points.iter().map(|p| p[axis]).collect();
        *value = median(&mut v);
    }
    let median_point = Point3::from(c);
    // With a hint, the hint is the second start; without one, each principal axis.
    let others: Vec<Unit<Vector3<f64>>> = match hint {
        Some(n) => vec![*n],
        None => pca.axes.to_vec(),
    };
    let starts = std::iter::once((pca.centroid, pca.axes[2])).chain(others.into_iter().map(|n| (median_point, n)));
    starts.filter_map(|(centre, normal)| irls_plane(points, centre, normal)).fold(
        None,
        |best: Option<PlaneFit>, fit| match best {
            Some(b) if b.scale <= fit.scale => Some(b),
            _ => Some(fit),
        },
    )
}

fn irls_plane(points: &[Point3<f64>], centroid: Point3<f64>, normal: Unit<Vector3<f64>>) -> Option<PlaneFit> {
    let mut weights = vec![1.0; points.len()];
    let (mut centre, mut normal) = (centroid, normal);
    let mut pca: Option<WeightedPca> = None;
    let mut residuals = vec![0.0; points.len()];
    for _ in 0..ROUNDS {
        for (r, p) in residuals.iter_mut().zip(points) {
            *r = (p - centre).dot(&normal).abs();
        }
        let mut sorted = residuals.clone();
        let scale = (1.4826 * median(&mut sorted)).max(MIN_SCALE_M);
        for (w, r) in weights.iter_mut().zip(&residuals) {
            *w = tukey(*r, scale);
        }
        let Some(next) = WeightedPca::of(points, Some(&weights)) else { break };
        let moved = (next.centroid - centre).norm() + next.axes[2].cross(&normal).norm() * scale;
        centre = next.centroid;
        normal = next.axes[2];
        pca = Some(next);
        if moved < 1e-3 * scale {
            break;
        }
    }
    let pca = pca?;
    if pca.eigenvalues[1] < 1e-6 * pca.eigenvalues[0] {
        return None;
    }
    // The scale of the final plane's residuals.
    for (r, p) in residuals.iter_mut().zip(points) {
        *r = (p - pca.centroid).dot(&pca.axes[2]).abs();
    }
    let scale = (1.4826 * median(&mut residuals)).max(MIN_SCALE_M);
    Some(PlaneFit {
        centroid: pca.centroid,
        normal: pca.axes[2],
        scale,
        spread: [pca.eigenvalues[0], pca.eigenvalues[1]],
        in_plane: [pca.axes[0], pca.axes[1]],
        support: weights.iter().sum(),
        weights,
    })
}

/// A line fitted to points (eqs. 5.28–5.30 with robust weights).
#[derive(Clone, Debug, PartialEq)]
pub struct LineFit {
    pub centroid: Point3<f64>,
    /// Unit direction; its sign is arbitrary until oriented.
    pub direction: Unit<Vector3<f64>>,
    /// Robust σ of the distances from the line, per perpendicular axis (m).
    pub scale: f64,
    /// Spread along the line (m²) and the larger spread across it.
    pub along: f64,
    pub across: f64,
    pub support: f64,
    pub weights: Vec<f64>,
}

impl LineFit {
    /// RMS angular standard error of the direction (rad).
    pub fn direction_sigma(&self) -> f64 {
        let n = self.support.max(1.0);
        (2.0 * self.scale * self.scale / (n * self.along.max(1e-12))).sqrt()
    }

    /// How many times longer than wide the points are (√ of the spread ratio).
    pub fn elongation(&self) -> f64 {
        (self.along / self.across.max(1e-12)).sqrt()
    }
}

/// Fits a line to `points` by IRLS on the distances from it.
pub fn fit_line(points: &[Point3<f64>]) -> Option<LineFit> {
    if points.len() < 2 {
        return None;
    }
    let mut weights = vec![1.0; points.len()];
    let mut pca = WeightedPca::of(points, None)?;
    let mut scale = MIN_SCALE_M;
    let mut residuals = vec![0.0; points.len()];
    for _ in 0..ROUNDS {
        let d = pca.axes[0];
        for (r, p) in residuals.iter_mut().zip(points) {
            let v = p - pca.centroid;
            *r = (v - d.into_inner() * v.dot(&d)).norm();
        }
        let mut sorted = residuals.clone();
        // The distance from a line under 2-D Gaussian scatter is Rayleigh: median = 1.1774 σ.
        scale = (median(&mut sorted) / 1.1774).max(MIN_SCALE_M);
        for (w, r) in weights.iter_mut().zip(&residuals) {
            *w = tukey(*r, scale * 1.5);
        }
        let Some(next) = WeightedPca::of(points, Some(&weights)) else { break };
        let moved = (next.centroid - pca.centroid).norm() + next.axes[0].cross(&pca.axes[0]).norm() * scale;
        pca = next;
        if moved < 1e-3 * scale {
            break;
        }
    }
    if pca.eigenvalues[0] <= pca.eigenvalues[1] * (1.0 + 1e-6) {
        return None;
    }
    Some(LineFit {
        centroid: pca.centroid,
        direction: pca.axes[0],
        scale,
        along: pca.eigenvalues[0],
        across: pca.eigenvalues[1],
        support: weights.iter().sum(),
        weights,
    })
}

/// One estimate of a direction with its RMS angular uncertainty (rad) and where it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct DirectionEstimate {
    pub direction: Unit<Vector3<f64>>,
    pub sigma: f64,
    pub source: String,
    pub points: usize,
}

/// Inverse-variance fusion of estimates of one line (signs aligned to the most certain one).
/// An estimate further from the most certain than three combined σ (and 3°) is left out as
/// inconsistent. `None` for no estimates.
pub fn fuse_directions(estimates: &[DirectionEstimate]) -> Option<DirectionEstimate> {
    let best = estimates.iter().min_by(|a, b| a.sigma.total_cmp(&b.sigma))?;
    let mut sum = Vector3::zeros();
    let mut information = 0.0;
    let mut sources: Vec<&str> = Vec::new();
    let mut points = 0;
    for e in estimates {
        let aligned = if e.direction.dot(&best.direction) < 0.0 { -e.direction } else { e.direction };
        let angle = aligned.dot(&best.direction).clamp(-1.0, 1.0).acos();
        let gate = (3.0 * (e.sigma.powi(2) + best.sigma.powi(2)).sqrt()).max(3f64.to_radians());
        if angle > gate {
            continue;
        }
        let w = 1.0 / e.sigma.max(1e-6).powi(2);
        sum += aligned.into_inner() * w;
        information += w;
        sources.push(&e.source);
        points += e.points;
    }
    let direction = Unit::try_new(sum, 1e-12)?;
    Some(DirectionEstimate { direction, sigma: 1.0 / information.sqrt(), source: sources.join(" + "), points })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::random::Rng;

    #[test]
    fn a_robust_plane_ignores_flying_pixels() {
        let mut rng = Rng::new(3);
        let mut points: Vec<Point3<f64>> = (0..400)
            .map(|_| Point3::new(rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005), 0.001 * rng.normal()))
            .collect();
        // 5 % outliers 1–3 cm above one corner.
        for _ in 0..20 {
            points.push(Point3::new(0.004, 0.004, rng.uniform(0.01, 0.03)));
        }
        let plain = WeightedPca::of(&points, None).unwrap();
        let robust = fit_plane(&points).unwrap();
        let tilt = |n: &Unit<Vector3<f64>>| n.z.abs().acos().to_degrees();
        assert!(tilt(&plain.axes[2]) > 20.0, "least squares is pulled over: {}", tilt(&plain.axes[2]));
        // Within 3 σ of the fit's own normal uncertainty (about 1.4°, checked below).
        assert!(tilt(&robust.normal) < 3.0 * robust.normal_sigma().to_degrees(), "{}", tilt(&robust.normal));
        assert!((robust.scale - 0.001).abs() < 0.0003, "{}", robust.scale);
        // σ/√(N·λ) for N = 400, λ = (1 cm)²/12 per axis: about 1.4°; a 1-σ bound holds loosely.
        let sigma = robust.normal_sigma().to_degrees();
        assert!((0.8..2.5).contains(&sigma), "{sigma}");
        assert!(robust.weights[400..].iter().all(|w| *w == 0.0));
    }

    #[test]
    fn a_line_fit_and_fusion() {
        let mut rng = Rng::new(4);
        let points: Vec<Point3<f64>> =
            (0..200).map(|_| Point3::new(0.001 * rng.normal(), 0.001 * rng.normal(), rng.uniform(0.0, 0.04))).collect();
        let line = fit_line(&points).unwrap();
        assert!(line.direction.z.abs() > 0.999 && line.elongation() > 5.0);
        let a = DirectionEstimate { direction: Vector3::z_axis(), sigma: 0.02, source: "a".into(), points: 10 };
        let b = DirectionEstimate {
            direction: Unit::new_normalize(Vector3::new(0.02, 0.0, -1.0)),
            sigma: 0.02,
            source: "b".into(),
            points: 10,
        };
        let far = DirectionEstimate { direction: Vector3::x_axis(), sigma: 0.05, source: "far".into(), points: 10 };
        let fused = fuse_directions(&[a, b, far]).unwrap();
        assert_eq!(fused.source, "a + b");
        assert!((fused.sigma - 0.02 / 2f64.sqrt()).abs() < 1e-12);
        assert!((fused.direction.x - (-0.01)).abs() < 1e-3, "{:?}", fused.direction);
    }
}
