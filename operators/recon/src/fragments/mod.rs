//! The fragment pipeline of thesis §4.2.1 (Open3D's reconstruction system: `make_fragments`,
//! `register_fragments`, `refine_registration`).
//!
//! - `first_stage.rs`: [`build_fragment`] — a run of frames becomes one fragment (odometry
//!   edges, keyframe loop closures, multiway registration);
//! - `fragment_registration.rs`: [`register_fragments`] — the second stage, fragments fused
//!   into clouds, registered to each other and optimised twice;
//! - `pose_graph.rs`: [`PoseGraph`] — Levenberg–Marquardt with a line process, for both;
//! - `pipeline.rs`: [`FragmentPipeline`] — both stages over a stream of frames, fragment by
//!   fragment, ending in every frame's `world_from_camera` (what `recon/fragments` runs).

mod first_stage;
mod fragment_registration;
mod pipeline;
mod pose_graph;

pub use first_stage::{FRAGMENT_FRAMES, Fragment, FragmentError, FragmentOptions, build_fragment};
pub use fragment_registration::{
    EdgeKind, FragmentCloud, FragmentPair, FragmentRegistration, FragmentRegistrationError,
    FragmentRegistrationOptions, GlobalRegistration, optimise_fragment_graph, register_fragments,
};
pub use pipeline::{
    CostReport, FragmentEdgeReport, FragmentPipeline, FragmentReport, FragmentSummary, FragmentsReport, FrameTag,
    LoopClosure, PipelineError, PipelineOptions, PipelineProgress, PosedFrame, PrunedEdge, SecondStageReport,
    SecondStageSummary,
};
pub use pose_graph::{PoseGraph, PoseGraphEdge, PoseGraphError, PoseGraphOptions, PoseGraphReport};

/// Where a long step of the pipeline is: `stage` in words (`odometry`, `loop closures`,
/// `pose graph`, `fragment pairs`, ...), `done` of `total` steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StageProgress {
    pub stage: &'static str,
    pub done: usize,
    pub total: usize,
}

impl StageProgress {
    pub fn new(stage: &'static str, done: usize, total: usize) -> StageProgress {
        StageProgress { stage, done, total }
    }
}
