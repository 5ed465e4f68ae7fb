//! `cellflow/OdometryStatus`: how the estimate of one frame went, as `recon/odometry` reports it.

use serde::{Deserialize, Serialize};

use super::OdometryResult;

/// Schema names of this module's structured messages.
pub mod schema_names {
    pub const ODOMETRY_STATUS: &str = "cellflow/OdometryStatus";
}

/// The JSON payload of `cellflow/OdometryStatus`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OdometryStatus {
    /// The frame's index in its sequence.
    pub frame: u64,
    /// False when the estimate failed and the previous pose was kept.
    pub ok: bool,
    /// Fraction of valid depth pixels with a correspondence (1 for the first frame).
    pub fitness: f64,
    /// RMS geometric residual (m) at the estimate.
    pub depth_rmse: f64,
    pub intensity_rmse: f64,
    pub converged: bool,
    pub iterations: usize,
    /// Why the estimate failed, in words; absent on success.
    pub failure: Option<String>,
}

impl OdometryStatus {
    /// The status of frame `frame` estimated as `result`.
    pub fn of(frame: u64, result: &OdometryResult) -> OdometryStatus {
        OdometryStatus {
            frame,
            ok: result.is_success(),
            fitness: result.fitness,
            depth_rmse: result.depth_rmse,
            intensity_rmse: result.intensity_rmse,
            converged: result.converged,
            iterations: result.iterations,
            failure: result.failure.as_ref().map(|f| f.to_string()),
        }
    }

    /// The status of a sequence's first frame (or the first with depth): it defines the world
    /// frame, nothing is estimated; without depth in range it is a failure.
    pub fn first(frame: u64, has_depth: bool) -> OdometryStatus {
        OdometryStatus {
            frame,
            ok: has_depth,
            fitness: 1.0,
            depth_rmse: 0.0,
            intensity_rmse: 0.0,
            converged: true,
            iterations: 0,
            failure: (!has_depth).then(|| "the frame has no depth in range".to_string()),
        }
    }
}
