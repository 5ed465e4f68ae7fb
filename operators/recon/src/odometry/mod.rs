//! Frame-to-frame RGB-D odometry: dense photometric + geometric alignment on a coarse-to-fine
//! pyramid, solved by Gauss–Newton on se(3) — the odometry of Open3D's reconstruction system
//! (`ComputeRGBDOdometry` with the hybrid Jacobian) that thesis §4.2.1 uses between
//! consecutive frames.
//!
//! - [`OdometryFrame`]: a frame prepared once (pyramid, gradients); it is the source of one
//!   estimate and the target of the next.
//! - [`estimate_motion`]: `target_from_source`, with an [`OdometryResult`] that says how well it
//!   fits (fitness, residuals, convergence) and, when it cannot be trusted, why
//!   ([`OdometryFailure`]).
//! - [`OdometryStatus`] (`status.rs`): the per-frame report `recon/odometry` sends.

mod hybrid_term;
mod pyramid;
mod status;

use nalgebra::{Isometry3, SymmetricEigen};

use crate::Observation;
use crate::se3::exp_twist;
use hybrid_term::normal_equations;
use pyramid::Pyramid;

pub use status::{OdometryStatus, schema_names};

/// Settings of [`estimate_motion`]; defaults are Open3D's `OdometryOption`.
#[derive(Clone, Debug, PartialEq)]
pub struct OdometryOptions {
    /// Gauss–Newton iterations per level, **coarsest level first** (Open3D's order); the number
    /// of entries is the number of pyramid levels.
    pub iterations: Vec<usize>,
    /// Depth outside `[depth_min, depth_max)` (m) is ignored.
    pub depth_min: f64,
    pub depth_max: f64,
    /// A correspondence whose depths differ by more than this (m) is not one (occlusion, edge).
    pub max_depth_diff: f64,
    /// Below this fraction of the source's valid depth pixels finding a correspondence, the
    /// estimate is a failure (too little overlap).
    pub min_fitness: f64,
    /// Below this many correspondences, the estimate is a failure.
    pub min_correspondences: usize,
    /// A level stops iterating when an update is smaller than this (rad and m); the estimate
    /// is `converged` when the last update at the finest level was.
    pub convergence: f64,
    /// The smallest eigenvalue of the Jacobi-scaled `JᵀJ` below which some motion is not
    /// observable (a blank wall constrains only 3 of 6 degrees of freedom).
    pub min_conditioning: f64,
    /// Also estimate the motion the other way round (target as source) and compare: see
    /// [`estimate_motion`]. Costs a second estimate; off = Open3D's one-way odometry.
    pub check_inverse: bool,
    /// How far the two directions may disagree (m, degrees) and still count as one motion.
    pub inverse_tolerance: (f64, f64),
}

impl Default for OdometryOptions {
    fn default() -> OdometryOptions {
        OdometryOptions {
            iterations: vec![20, 10, 5],
            depth_min: 0.3,
            depth_max: 3.0,
            max_depth_diff: 0.07,
            min_fitness: 0.3,
            min_correspondences: 100,
            convergence: 1e-5,
            min_conditioning: 1e-6,
            check_inverse: true,
            inverse_tolerance: (0.02, 1.0),
        }
    }
}

/// Why an option value is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("odometry option `{name}`: {reason}")]
pub struct OdometryOptionsError {
    pub name: &'static str,
    pub reason: String,
}

impl OdometryOptions {
    /// Checks the values (ranges, ordering), naming the first bad one.
    pub fn validate(&self) -> Result<(), OdometryOptionsError> {
        let bad = |name, reason: &str| Err(OdometryOptionsError { name, reason: reason.to_string() });
        if self.iterations.is_empty() || self.iterations.len() > 8 {
            return bad("iterations", "needs 1 to 8 pyramid levels");
        }
        if !(self.depth_min.is_finite() && self.depth_min >= 0.0 && self.depth_max > self.depth_min) {
            return bad("depth_min/depth_max", "needs 0 <= depth_min < depth_max");
        }
        if !(self.max_depth_diff.is_finite() && self.max_depth_diff > 0.0) {
            return bad("max_depth_diff", "must be positive");
        }
        if !(0.0..=1.0).contains(&self.min_fitness) {
            return bad("min_fitness", "must be in [0, 1]");
        }
        if !(self.convergence.is_finite() && self.convergence > 0.0) {
            return bad("convergence", "must be positive");
        }
        if !(self.min_conditioning.is_finite() && self.min_conditioning >= 0.0) {
            return bad("min_conditioning", "must be non-negative");
        }
        let (metres, degrees) = self.inverse_tolerance;
        if !(metres.is_finite() && metres > 0.0 && degrees.is_finite() && degrees > 0.0) {
            return bad("inverse_tolerance", "needs a positive distance and angle");
        }
        Ok(())
    }
}

/// An RGB-D frame prepared for odometry. Building it costs about as much as one iteration;
/// keep it and use it as the target of the next frame.
#[derive(Clone, Debug)]
pub struct OdometryFrame {
    pyramid: Pyramid,
}

impl OdometryFrame {
    /// Prepares `observation` (its pose is not used) with the levels and depth range of
    /// `options`. Fails only when the observation itself is malformed.
    pub fn new(observation: &Observation<'_>, options: &OdometryOptions) -> Result<OdometryFrame, OdometryError> {
        observation.validate()?;
        options.validate()?;
        let range = (options.depth_min as f32, options.depth_max as f32);
        Ok(OdometryFrame {
            pyramid: Pyramid::build(observation, options.iterations.len(), range, options.max_depth_diff as f32),
        })
    }

    /// Pixels with usable depth at full resolution.
    pub fn valid_depth_pixels(&self) -> usize {
        self.pyramid.valid_depth
    }

    fn size(&self) -> (usize, usize) {
        let c = self.pyramid.levels[0].camera;
        (c.width, c.height)
    }
}

/// A frame pair that cannot be aligned at all (as opposed to an alignment that failed).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OdometryError {
    /// The observation is malformed (sizes, intrinsics, pose).
    #[error(transparent)]
    Observation(#[from] crate::ObservationError),
    /// The options are unusable.
    #[error(transparent)]
    Options(#[from] OdometryOptionsError),
    /// Source and target were prepared at different resolutions or with different levels.
    #[error(
        "source is {source_size:?} with {source_levels} levels but target is {target_size:?} with {target_levels} levels"
    )]
    Mismatch { source_size: (usize, usize), source_levels: usize, target_size: (usize, usize), target_levels: usize },
}

/// Why an estimate is not to be trusted. The caller keeps its previous pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OdometryFailure {
    /// The source or target has no depth in range (an all-zero or out-of-range depth image).
    #[error("the {frame} frame has no depth in range")]
    NoDepth { frame: &'static str },
    /// Too few source pixels found a target pixel (little overlap, or lost track).
    #[error(
        "{found} correspondences ({fitness:.3} of the valid pixels); at least {needed} and fitness {min_fitness} needed"
    )]
    TooFewCorrespondences { found: usize, needed: usize, fitness: f64, min_fitness: f64 },
    /// Some motion is unobservable (blank wall, a single plane without texture).
    #[error(
        "the motion is not observable (conditioning {conditioning:.2e} below {threshold:.0e}): textureless or planar view"
    )]
    Degenerate { conditioning: f64, threshold: f64 },
    /// The iteration produced a non-finite motion.
    #[error("Gauss-Newton diverged to a non-finite motion")]
    NonFinite,
    /// Estimated both ways round, the two motions disagree and neither fits clearly better:
    /// at least one of them is a local minimum and there is no telling which.
    #[error(
        "the two directions disagree by {translation:.3} m and {rotation_deg:.2}° with residual costs {cost:.3e} and {inverse_cost:.3e}"
    )]
    Inconsistent { translation: f64, rotation_deg: f64, cost: f64, inverse_cost: f64 },
}

/// The outcome of [`estimate_motion`].
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryResult {
    /// Maps source-camera points into the target camera. The initial guess when `failure` is set.
    pub target_from_source: Isometry3<f64>,
    /// Correspondences / valid source depth pixels, at full resolution and the final motion.
    pub fitness: f64,
    pub correspondences: usize,
    /// RMS of the geometric residual `D_t(u) − p_z` over the correspondences (m).
    pub depth_rmse: f64,
    /// RMS of the photometric residual (intensity in [0, 1]).
    pub intensity_rmse: f64,
    /// Whether the last update at the finest level was below `convergence`.
    pub converged: bool,
    /// Gauss–Newton iterations run, all levels together.
    pub iterations: usize,
    /// The smallest eigenvalue of Jacobi-scaled `JᵀJ` at the end (1 = perfectly conditioned).
    pub conditioning: f64,
    /// Mean weighted squared residual `(1 − λ) r_I² + λ r_D²` per correspondence at full
    /// resolution: what Gauss–Newton minimises, comparable between two estimates of one pair.
    pub cost: f64,
    /// With [`OdometryOptions::check_inverse`]: how far the estimate made the other way round
    /// lies from this one (m, degrees), whichever of the two was kept.
    pub inverse_disagreement: Option<(f64, f64)>,
    /// With [`OdometryOptions::check_inverse`]: set when the forward estimate failed (why) and
    /// the reverse one was kept, inverted; fitness, residuals and cost are then the reverse
    /// estimate's.
    pub forward_failure: Option<OdometryFailure>,
    pub failure: Option<OdometryFailure>,
}

impl OdometryResult {
    pub fn is_success(&self) -> bool {
        self.failure.is_none()
    }
}

/// Estimates the rigid motion `target_from_source` between two frames, starting from `initial`
/// (identity for consecutive frames), coarse to fine.
///
/// With [`OdometryOptions::check_inverse`] (the default) the motion is also estimated the other
/// way round, `source_from_target` from `initial⁻¹`. Why: Gauss–Newton from the identity can
/// settle in a local minimum that still passes the fitness test. On the first pair of the slide
/// sequence (`tests/fixtures/slide_sequence`), older → newer, the coarsest level (40×30, where the depth masks leave only
/// ~120 correspondences) took a first step of 19 cm for a 6.7 cm motion and then slid into a
/// 15° roll about the optical axis; fitness 0.47 against 0.54 for the true motion, so the
/// fitness check could not tell. The reverse direction samples the other image and its masks
/// and lands on the true motion. Two estimates that agree (within `inverse_tolerance`) are
/// one motion; when they disagree, the one with the clearly lower residual cost (what Gauss–
/// Newton minimises, per correspondence, at full resolution, at least 20 % lower) is kept, and
/// when neither is clearly lower the pair is an [`OdometryFailure::Inconsistent`] failure.
/// When the forward estimate fails its checks and the reverse one passes them, the reverse one
/// is kept ([`OdometryResult::forward_failure`] says so); when both fail, the forward failure
/// is reported.
pub fn estimate_motion(
    source: &OdometryFrame,
    target: &OdometryFrame,
    initial: &Isometry3<f64>,
    options: &OdometryOptions,
) -> Result<OdometryResult, OdometryError> {
    let forward = estimate_one_way(source, target, initial, options)?;
    if !options.check_inverse {
        return Ok(forward);
    }
    let backward = estimate_one_way(target, source, &initial.inverse(), options)?;
    if backward.failure.is_some() {
        // The reverse could not be made (e.g. the target's overlap is below the fitness bar
        // seen from its side): nothing to compare; the forward estimate stands on its own checks.
        return Ok(OdometryResult { iterations: forward.iterations + backward.iterations, ..forward });
    }
    if let Some(failure) = forward.failure {
        // The forward estimate failed its checks and the reverse one passes the same checks:
        // keep it, inverted. On graphs/data/cell_small (3.6° a frame at 160×120) this is what
        // happens on pairs 15→16, 56→57 and 90→91 from the identity: newer → older ends with
        // fitness 0.18, 0.17, 0.04 (below min_fitness 0.3) while older → newer lands within
        // 1 mm and 0.02° of the true motion with fitness 0.46, 0.70, 0.64. (On 15→16 even the
        // true motion scores only 0.18 newer → older: the fitness test is not symmetric.) Its
        // figures of merit are the reverse estimate's (the target's pixels as the source).
        return Ok(OdometryResult {
            target_from_source: backward.target_from_source.inverse(),
            iterations: forward.iterations + backward.iterations,
            forward_failure: Some(failure),
            ..backward
        });
    }
    let gap = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
        let d = a.inverse() * b;
        (d.translation.vector.norm(), d.rotation.angle().to_degrees())
    };
    let (metres, degrees) = options.inverse_tolerance;
    let agree = |(t, r): (f64, f64)| t <= metres && r <= degrees;
    let disagreement = gap(&forward.target_from_source, &backward.target_from_source.inverse());
    if agree(disagreement) {
        return Ok(OdometryResult { inverse_disagreement: Some(disagreement), ..forward });
    }
    // Compare both in the forward direction: the backward estimate inverted, refined by the
    // finest level only so its cost is measured at a minimum of the forward objective.
    let fine =
        OdometryOptions { iterations: vec![options.iterations[options.iterations.len() - 1]], ..options.clone() };
    let alternative = estimate_one_way(source, target, &backward.target_from_source.inverse(), &fine)?;
    if agree(gap(&forward.target_from_source, &alternative.target_from_source)) {
        // The backward estimate is no minimum of the forward objective: it slides to ours.
        return Ok(OdometryResult { inverse_disagreement: Some(disagreement), ..forward });
    }
    let clearly_lower = |a: &OdometryResult, b: &OdometryResult| a.failure.is_none() && a.cost < 0.8 * b.cost;
    let kept = if clearly_lower(&forward, &alternative) {
        forward
    } else if clearly_lower(&alternative, &forward) {
        OdometryResult { iterations: forward.iterations + backward.iterations + alternative.iterations, ..alternative }
    } else {
        let failure = OdometryFailure::Inconsistent {
            translation: disagreement.0,
            rotation_deg: disagreement.1,
            cost: forward.cost,
            inverse_cost: alternative.cost,
        };
        OdometryResult { target_from_source: *initial, failure: Some(failure), ..forward }
    };
    Ok(OdometryResult { inverse_disagreement: Some(disagreement), ..kept })
}

/// [`estimate_motion`] from each initial guess in turn until one succeeds: the first success,
/// or the last failure when none does (with the iterations of all tries).
///
/// For a sequence, pass the previous pair's motion first (constant velocity) and the identity
/// second. Why: Gauss–Newton from the identity must cover the whole inter-frame motion; at
/// 3.6° and 3.2 cm a frame (graphs/data/cell_small, 160×120) it ends off the motion in both
/// directions on pair 88→89 (fitness 0.03 and 0.04), while from the previous pair's motion it
/// starts within a fraction of a degree and lands within 1 mm. The identity after it catches a
/// change of pace (a start, a stop) that would mislead the previous motion.
pub fn estimate_motion_from_guesses(
    source: &OdometryFrame,
    target: &OdometryFrame,
    guesses: &[Isometry3<f64>],
    options: &OdometryOptions,
) -> Result<OdometryResult, OdometryError> {
    let first = guesses.first().copied().unwrap_or_else(Isometry3::identity);
    let mut result = estimate_motion(source, target, &first, options)?;
    let mut iterations = result.iterations;
    for guess in guesses.iter().skip(1) {
        if result.is_success() {
            break;
        }
        result = estimate_motion(source, target, guess, options)?;
        iterations += result.iterations;
    }
    Ok(OdometryResult { iterations, ..result })
}

/// The odometry of one pair of a sequence: from `velocity` (the previous pair's
/// `target_from_source`, constant velocity) when there is one, then from the identity
/// ([`estimate_motion_from_guesses`]); from the identity alone when there is none (the first
/// pair, or after a failure).
pub fn track_motion(
    source: &OdometryFrame,
    target: &OdometryFrame,
    velocity: Option<&Isometry3<f64>>,
    options: &OdometryOptions,
) -> Result<OdometryResult, OdometryError> {
    match velocity {
        Some(v) => estimate_motion_from_guesses(source, target, &[*v, Isometry3::identity()], options),
        None => estimate_motion(source, target, &Isometry3::identity(), options),
    }
}

/// One Gauss–Newton estimate of `target_from_source`, coarse to fine.
fn estimate_one_way(
    source: &OdometryFrame,
    target: &OdometryFrame,
    initial: &Isometry3<f64>,
    options: &OdometryOptions,
) -> Result<OdometryResult, OdometryError> {
    options.validate()?;
    let (ls, lt) = (source.pyramid.levels.len(), target.pyramid.levels.len());
    if source.size() != target.size() || ls != lt {
        return Err(OdometryError::Mismatch {
            source_size: source.size(),
            source_levels: ls,
            target_size: target.size(),
            target_levels: lt,
        });
    }
    let failed = |failure| OdometryResult {
        target_from_source: *initial,
        fitness: 0.0,
        correspondences: 0,
        depth_rmse: 0.0,
        intensity_rmse: 0.0,
        converged: false,
        iterations: 0,
        conditioning: 0.0,
        cost: 0.0,
        inverse_disagreement: None,
        forward_failure: None,
        failure: Some(failure),
    };
    if source.pyramid.valid_depth == 0 {
        return Ok(failed(OdometryFailure::NoDepth { frame: "source" }));
    }
    if target.pyramid.valid_depth == 0 {
        return Ok(failed(OdometryFailure::NoDepth { frame: "target" }));
    }

    let mut motion = *initial;
    let mut iterations = 0;
    let mut converged = false;
    // Open3D's list is coarsest first; the pyramid is finest first. Levels the image was too
    // small for are skipped (their iterations with them).
    let counts = &options.iterations;
    for level in (0..ls).rev() {
        let count = counts[counts.len() - 1 - level.min(counts.len() - 1)];
        let (s, t) = (&source.pyramid.levels[level], &target.pyramid.levels[level]);
        converged = false;
        for _ in 0..count {
            let system = normal_equations(s, t, &motion, options.max_depth_diff);
            if system.correspondences < 6 {
                break;
            }
            let Some(step) = system.jtj.cholesky().map(|c| c.solve(&-system.jtr)) else { break };
            if !step.iter().all(|x| x.is_finite()) {
                return Ok(failed(OdometryFailure::NonFinite));
            }
            iterations += 1;
            motion = exp_twist(&step) * motion;
            if step.fixed_rows::<3>(0).norm() < options.convergence
                && step.fixed_rows::<3>(3).norm() < options.convergence
            {
                converged = true;
                break;
            }
        }
    }

    // The figures of merit, at full resolution and the returned motion.
    let system =
        normal_equations(&source.pyramid.levels[0], &target.pyramid.levels[0], &motion, options.max_depth_diff);
    let n = system.correspondences;
    let fitness = n as f64 / source.pyramid.valid_depth as f64;
    let conditioning = scaled_min_eigenvalue(&system.jtj);
    let rms = |sq: f64| if n > 0 { (sq / n as f64).sqrt() } else { 0.0 };
    let failure = if !(motion.translation.vector.iter().all(|x| x.is_finite())) {
        Some(OdometryFailure::NonFinite)
    } else if n < options.min_correspondences || fitness < options.min_fitness {
        Some(OdometryFailure::TooFewCorrespondences {
            found: n,
            needed: options.min_correspondences,
            fitness,
            min_fitness: options.min_fitness,
        })
    } else if conditioning < options.min_conditioning {
        Some(OdometryFailure::Degenerate { conditioning, threshold: options.min_conditioning })
    } else {
        None
    };
    Ok(OdometryResult {
        target_from_source: if failure.is_some() { *initial } else { motion },
        fitness,
        correspondences: n,
        depth_rmse: rms(system.depth_squared),
        intensity_rmse: rms(system.intensity_squared),
        converged,
        iterations,
        conditioning,
        cost: if n > 0 {
            ((1.0 - hybrid_term::LAMBDA_DEPTH) * system.intensity_squared
                + hybrid_term::LAMBDA_DEPTH * system.depth_squared)
                / n as f64
        } else {
            0.0
        },
        inverse_disagreement: None,
        forward_failure: None,
        failure,
    })
}

/// The smallest eigenvalue of `D H D` with `D = diag(H)^(−1/2)`: unit-free (rad vs m), 0 when a
/// direction of motion has no information at all.
fn scaled_min_eigenvalue(h: &nalgebra::Matrix6<f64>) -> f64 {
    let diag = h.diagonal();
    if diag.iter().any(|&d| d.is_nan() || d <= 1e-300) {
        return 0.0;
    }
    let scale = diag.map(|d| 1.0 / d.sqrt());
    let scaled = nalgebra::Matrix6::from_fn(|i, j| h[(i, j)] * scale[i] * scale[j]);
    SymmetricEigen::new(scaled).eigenvalues.min().max(0.0)
}

#[cfg(test)]
mod tests;
