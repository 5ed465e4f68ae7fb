//! Both stages of §4.2.1 over a stream of frames, one fragment at a time, as `recon/fragments`
//! runs them (and as a test runs them without the runtime).
//!
//! **Stage 1** ([`FragmentPipeline::add_fragment`]): the caller hands over the frames of one
//! fragment (`frames_per_fragment` of them, or the rest at the end) and the pipeline builds it
//! ([`build_fragment`]). Its first frame is placed by odometry from the previous fragment's
//! last frame (the previous pair's motion first — constant velocity — then the identity), so
//! the fragments join up; the first fragment starts at the first frame's ground-truth pose
//! when it has one and `init_from_ground_truth` is set, else at the identity.
//!
//! **Stage 2** ([`FragmentPipeline::finish`]), with `registration` set: final poses need every
//! fragment, so stage 1 keeps each fragment as a fused cloud in its own frame; at the end the
//! fragments are registered to each other and optimised twice ([`register_fragments`]), and a
//! frame's pose is `world_from_fragment ∘ fragment_from_camera`. A fragment whose registration
//! fails is chained by odometry; when the whole second stage fails, every fragment is.
//! Without `registration`, fragments are chained by odometry and each fragment's poses are
//! final as soon as it is built.
//!
//! Everything the pipeline did is collected in a [`FragmentsReport`] (serde, so it can be
//! written as JSON); [`FragmentSummary`] and [`SecondStageSummary`] say it in short.

use nalgebra::Isometry3;
use serde::Serialize;

use super::first_stage::{FragmentError, FragmentOptions, build_fragment};
use super::fragment_registration::{EdgeKind, FragmentCloud, FragmentRegistrationOptions, register_fragments};
use super::{FRAGMENT_FRAMES, StageProgress};
use crate::Observation;
use crate::odometry::{OdometryError, OdometryFrame, track_motion};

/// Settings of a [`FragmentPipeline`].
#[derive(Clone, Debug, PartialEq)]
pub struct PipelineOptions {
    pub fragment: FragmentOptions,
    /// The second stage; `None` chains the fragments by odometry.
    pub registration: Option<FragmentRegistrationOptions>,
    /// Frames per fragment (L); at least 1.
    pub frames_per_fragment: usize,
    /// Start from the first frame's ground-truth pose when it has one (else the identity).
    pub init_from_ground_truth: bool,
}

impl Default for PipelineOptions {
    fn default() -> PipelineOptions {
        PipelineOptions {
            fragment: FragmentOptions::default(),
            registration: Some(FragmentRegistrationOptions::default()),
            frames_per_fragment: FRAGMENT_FRAMES,
            init_from_ground_truth: true,
        }
    }
}

/// A frame's identity, carried from its message to its pose.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct FrameTag {
    pub index: u64,
    pub timestamp_ns: u64,
    pub frame_id: String,
}

/// A frame's final pose.
#[derive(Clone, Debug, PartialEq)]
pub struct PosedFrame {
    pub tag: FrameTag,
    pub world_from_camera: Isometry3<f64>,
}

/// Why a fragment could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    #[error("fragment {fragment} (frames {first}-{last}): {source}")]
    Fragment { fragment: usize, first: u64, last: u64, source: FragmentError },
    #[error("fragment {fragment} (frames {first}-{last}): {source}")]
    Odometry { fragment: usize, first: u64, last: u64, source: OdometryError },
    #[error("fragment {fragment} (frames {first}-{last}): {source}")]
    Cloud { fragment: usize, first: u64, last: u64, source: crate::ObservationError },
    #[error("{frames} frames but {tags} frame tags")]
    Tags { frames: usize, tags: usize },
}

/// Where the pipeline is: the fragment (`None` in the second stage) and the stage's progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PipelineProgress {
    pub fragment: Option<usize>,
    pub stage: StageProgress,
}

/// Stage 1 of one fragment, in short.
#[derive(Clone, Debug, PartialEq)]
pub struct FragmentSummary {
    pub fragment: usize,
    /// Indices of its first and last frames.
    pub first: u64,
    pub last: u64,
    pub frames: usize,
    pub odometry_failures: usize,
    pub loop_closures: usize,
    pub pruned: usize,
    /// Why the odometry from the previous fragment failed (its first frame then keeps the
    /// previous fragment's last pose).
    pub junction_failure: Option<String>,
    /// The fragment's final poses when chaining; empty when the second stage places them.
    pub posed: Vec<PosedFrame>,
}

/// Stage 2, in short.
#[derive(Clone, Debug, PartialEq)]
pub struct SecondStageSummary {
    pub fragments: usize,
    pub frames: usize,
    /// Non-adjacent pairs tried and kept as loop closures.
    pub loop_pairs_tried: usize,
    pub loop_pairs_kept: usize,
    /// Fragments whose registration to their predecessor failed (chained by odometry).
    pub failed: Vec<usize>,
    /// Why the whole second stage failed (every fragment then chained by odometry).
    pub error: Option<String>,
    /// Every frame's final pose, in input order.
    pub posed: Vec<PosedFrame>,
}

/// Everything the pipeline did, for a JSON report.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FragmentsReport {
    pub frames_per_fragment: usize,
    pub fragments: Vec<FragmentReport>,
    pub second_stage: Option<SecondStageReport>,
}

/// Stage 1 of one fragment. Frames are named by their index in the sequence.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FragmentReport {
    pub fragment: usize,
    pub first_frame: u64,
    pub last_frame: u64,
    pub frames: usize,
    /// Frames whose odometry to the previous frame failed.
    pub odometry_failures: Vec<u64>,
    pub junction_failure: Option<String>,
    pub loop_closures: Vec<LoopClosure>,
    /// Global registrations tried where coloured ICP from the chain's guess fell short.
    pub global_registrations: usize,
    /// Loop closures the line process removed.
    pub pruned: Vec<PrunedEdge>,
    pub pose_graph: CostReport,
}

/// A loop closure between two frames (by index) and its coloured-ICP fitness.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LoopClosure {
    pub from: u64,
    pub to: u64,
    pub fitness: f64,
}

/// An edge the line process removed (between frames by index, or between fragments), and its
/// confidence when it was removed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PrunedEdge {
    pub from: u64,
    pub to: u64,
    pub confidence: f64,
}

/// A pose-graph optimisation's cost before and after.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CostReport {
    pub initial: f64,
    pub r#final: f64,
    pub iterations: usize,
}

/// The second stage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SecondStageReport {
    pub fragments: usize,
    pub global_registration: &'static str,
    pub loop_pairs_tried: usize,
    pub loop_pairs_kept: usize,
    pub failed_fragments: Vec<usize>,
    /// Fragment edges the line process removed, in both optimisations.
    pub pruned: Vec<PrunedEdge>,
    /// The first and the refined optimisation.
    pub pose_graphs: Vec<CostReport>,
    /// The final graph's edges and how each was found.
    pub edges: Vec<FragmentEdgeReport>,
    pub error: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FragmentEdgeReport {
    pub source: usize,
    pub target: usize,
    /// `odometry`, `odometry only` (ICP failed) or `loop closure`.
    pub kind: &'static str,
    pub overlap: f64,
}

/// One fragment kept for the second stage: its frames' tags and poses in its own frame, and
/// its fused cloud (the frames' pixels are not needed any more).
struct BuiltFragment {
    tags: Vec<FrameTag>,
    fragment_from_camera: Vec<Isometry3<f64>>,
    cloud: FragmentCloud,
}

/// The previous fragment's last frame: prepared for odometry, its pose (in the world when
/// chaining, in its fragment otherwise) and the motion of its last odometry pair (the
/// constant-velocity guess; `None` for a one-frame fragment).
struct LastFrame {
    frame: OdometryFrame,
    pose: Isometry3<f64>,
    motion: Option<Isometry3<f64>>,
}

/// Both stages of §4.2.1 over a stream of frames (see the module documentation).
pub struct FragmentPipeline {
    options: PipelineOptions,
    last: Option<LastFrame>,
    /// Stage 2: the fragments built so far.
    built: Vec<BuiltFragment>,
    /// Stage 2: `fragment_{s+1}_from_fragment_s` by odometry (None where it failed).
    odometry: Vec<Option<Isometry3<f64>>>,
    /// The pose of the first frame of the sequence.
    world_from_first: Option<Isometry3<f64>>,
    report: FragmentsReport,
}

impl FragmentPipeline {
    pub fn new(mut options: PipelineOptions) -> FragmentPipeline {
        options.frames_per_fragment = options.frames_per_fragment.max(1);
        let report = FragmentsReport { frames_per_fragment: options.frames_per_fragment, ..Default::default() };
        FragmentPipeline {
            options,
            last: None,
            built: Vec::new(),
            odometry: Vec::new(),
            world_from_first: None,
            report,
        }
    }

    pub fn options(&self) -> &PipelineOptions {
        &self.options
    }

    /// Fragments built so far.
    pub fn fragments(&self) -> usize {
        self.report.fragments.len()
    }

    /// What the pipeline did so far.
    pub fn report(&self) -> &FragmentsReport {
        &self.report
    }

    /// Stage 1 on one fragment's frames (consecutive, `tags[i]` naming `frames[i]`);
    /// `first_ground_truth` is the first frame's ground-truth pose, if it has one.
    pub fn add_fragment(
        &mut self,
        frames: &[Observation<'_>],
        tags: Vec<FrameTag>,
        first_ground_truth: Option<Isometry3<f64>>,
        progress: &mut dyn FnMut(PipelineProgress),
    ) -> Result<FragmentSummary, PipelineError> {
        if frames.len() != tags.len() || frames.is_empty() {
            return Err(PipelineError::Tags { frames: frames.len(), tags: tags.len() });
        }
        let k = self.report.fragments.len();
        let (first, last) = (tags[0].index, tags[tags.len() - 1].index);
        let odometry_options = &self.options.fragment.odometry;
        let odometry_error = |source| PipelineError::Odometry { fragment: k, first, last, source };
        if self.world_from_first.is_none() {
            self.world_from_first = Some(match first_ground_truth {
                Some(truth) if self.options.init_from_ground_truth => truth,
                _ => Isometry3::identity(),
            });
        }
        // The odometry from the previous fragment's last frame to this one's first:
        // (last_from_first when it succeeded, last_from_first as estimated).
        let first_frame = OdometryFrame::new(&frames[0], odometry_options).map_err(odometry_error)?;
        let mut junction_failure = None;
        let from_previous = match &self.last {
            Some(previous) => {
                // As inside a fragment: the previous pair's motion first, then the identity.
                let r = track_motion(&first_frame, &previous.frame, previous.motion.as_ref(), odometry_options)
                    .map_err(odometry_error)?;
                junction_failure = r.failure.as_ref().map(|reason| reason.to_string());
                Some((r.is_success().then_some(r.target_from_source), r.target_from_source))
            }
            None => None,
        };
        drop(first_frame);
        let chaining = self.options.registration.is_none();
        // Chaining places the fragment in the world; stage 2 builds it in its own frame.
        let start = match (chaining, &self.last, &from_previous) {
            (true, Some(previous), Some((_, motion))) => previous.pose * motion,
            (true, _, _) => self.world_from_first.unwrap_or_else(Isometry3::identity),
            (false, _, _) => Isometry3::identity(),
        };
        let fragment = build_fragment(frames, start, &self.options.fragment, &mut |stage| {
            progress(PipelineProgress { fragment: Some(k), stage })
        })
        .map_err(|source| PipelineError::Fragment { fragment: k, first, last, source })?;

        let poses = &fragment.world_from_camera;
        let last_pose = *poses.last().expect("a fragment has frames");
        // target_from_source of the last pair (source = the newer frame), as odometry reports it.
        let motion = match poses.len() {
            n if n >= 2 => Some(poses[n - 2].inverse() * poses[n - 1]),
            _ => None,
        };
        let last_frame =
            OdometryFrame::new(frames.last().expect("non-empty"), odometry_options).map_err(odometry_error)?;
        self.last = Some(LastFrame { frame: last_frame, pose: last_pose, motion });

        let index = |i: usize| tags[i].index;
        self.report.fragments.push(FragmentReport {
            fragment: k,
            first_frame: first,
            last_frame: last,
            frames: frames.len(),
            odometry_failures: fragment.odometry_failures.iter().map(|&i| index(i)).collect(),
            junction_failure: junction_failure.clone(),
            loop_closures: fragment
                .loop_closures
                .iter()
                .map(|&(a, b, fitness)| LoopClosure { from: index(a), to: index(b), fitness })
                .collect(),
            global_registrations: fragment.global_registrations,
            pruned: fragment
                .report
                .pruned
                .iter()
                .map(|&(a, b, confidence)| PrunedEdge { from: index(a), to: index(b), confidence })
                .collect(),
            pose_graph: CostReport {
                initial: fragment.report.initial_cost,
                r#final: fragment.report.final_cost,
                iterations: fragment.report.iterations,
            },
        });
        let mut summary = FragmentSummary {
            fragment: k,
            first,
            last,
            frames: frames.len(),
            odometry_failures: fragment.odometry_failures.len(),
            loop_closures: fragment.loop_closures.len(),
            pruned: fragment.report.pruned.len(),
            junction_failure,
            posed: Vec::new(),
        };
        match &self.options.registration {
            None => {
                summary.posed = tags
                    .into_iter()
                    .zip(fragment.world_from_camera)
                    .map(|(tag, world_from_camera)| PosedFrame { tag, world_from_camera })
                    .collect();
            }
            Some(registration) => {
                let cloud = FragmentCloud::fuse(
                    frames,
                    &fragment.world_from_camera,
                    registration.voxel / 4.0,
                    registration.depth_min,
                    registration.depth_max,
                )
                .map_err(|source| PipelineError::Cloud { fragment: k, first, last, source })?;
                if let (Some(previous), Some((motion, _))) = (self.built.last(), from_previous) {
                    // fragment_{k}_from_fragment_{k-1} = (fragment_{k-1}_from_last · last_from_first)⁻¹.
                    let previous_last = *previous.fragment_from_camera.last().expect("non-empty fragment");
                    self.odometry.push(motion.map(|m| (previous_last * m).inverse()));
                }
                self.built.push(BuiltFragment { tags, fragment_from_camera: fragment.world_from_camera, cloud });
            }
        }
        Ok(summary)
    }

    /// Stage 2 on every fragment built (see the module documentation); `None` when there is no
    /// second stage or no fragment. A failing registration is not an error: it is reported and
    /// the fragments are chained by odometry.
    pub fn finish(&mut self, progress: &mut dyn FnMut(PipelineProgress)) -> Option<SecondStageSummary> {
        let options = self.options.registration.clone()?;
        let built = std::mem::take(&mut self.built);
        let odometry = std::mem::take(&mut self.odometry);
        if built.is_empty() {
            return None;
        }
        let world_from_first = self.world_from_first.unwrap_or_else(Isometry3::identity);
        let clouds: Vec<FragmentCloud> = built.iter().map(|f| f.cloud.clone()).collect();
        let mut report = SecondStageReport {
            fragments: built.len(),
            global_registration: options.global_registration.name(),
            loop_pairs_tried: 0,
            loop_pairs_kept: 0,
            failed_fragments: Vec::new(),
            pruned: Vec::new(),
            pose_graphs: Vec::new(),
            edges: Vec::new(),
            error: None,
        };
        let result = register_fragments(&clouds, &odometry, world_from_first, &options, &mut |stage| {
            progress(PipelineProgress { fragment: None, stage })
        });
        let world_from_fragment = match result {
            Ok(result) => {
                report.loop_pairs_tried = result.loop_pairs_tried;
                report.loop_pairs_kept = result.loop_pairs_kept;
                report.failed_fragments = result.failed.clone();
                report.pruned = result
                    .pruned
                    .iter()
                    .map(|&(s, t, confidence)| PrunedEdge { from: s as u64, to: t as u64, confidence })
                    .collect();
                report.pose_graphs = result
                    .reports
                    .iter()
                    .map(|r| CostReport { initial: r.initial_cost, r#final: r.final_cost, iterations: r.iterations })
                    .collect();
                report.edges = result
                    .edges
                    .iter()
                    .map(|e| FragmentEdgeReport {
                        source: e.source,
                        target: e.target,
                        kind: match e.kind {
                            EdgeKind::Odometry => "odometry",
                            EdgeKind::OdometryOnly => "odometry only",
                            EdgeKind::LoopClosure => "loop closure",
                        },
                        overlap: e.overlap,
                    })
                    .collect();
                result.world_from_fragment
            }
            Err(e) => {
                report.error = Some(e.to_string());
                let mut chained = vec![world_from_first];
                for s in 0..built.len() - 1 {
                    let motion = odometry.get(s).copied().flatten().unwrap_or_else(Isometry3::identity);
                    chained.push(chained[s] * motion.inverse());
                }
                chained
            }
        };
        let mut posed = Vec::new();
        for (fragment, world_from_fragment) in built.into_iter().zip(&world_from_fragment) {
            for (tag, pose) in fragment.tags.into_iter().zip(&fragment.fragment_from_camera) {
                posed.push(PosedFrame { tag, world_from_camera: world_from_fragment * pose });
            }
        }
        let summary = SecondStageSummary {
            fragments: report.fragments,
            frames: posed.len(),
            loop_pairs_tried: report.loop_pairs_tried,
            loop_pairs_kept: report.loop_pairs_kept,
            failed: report.failed_fragments.clone(),
            error: report.error.clone(),
            posed,
        };
        self.report.second_stage = Some(report);
        Some(summary)
    }
}
