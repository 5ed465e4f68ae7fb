//! The second stage of thesis §4.2.1 (Open3D's `register_fragments` + `refine_registration`):
//! "a similar reconstruction process on these N fragments … fast global registration … ICP
//! registration … multiway registration … applied twice".
//!
//! 1. **Fragment clouds** ([`FragmentCloud`]): every frame of a fragment back-projected with its
//!    optimised pose in the fragment's frame (its first camera), fused as the mean of each
//!    `voxel / 4` cell. (Open3D integrates a TSDF per fragment and samples it; voxel means over
//!    ~100 frames average the depth noise as well, cost one pass over the pixels and need no
//!    TSDF parameters, and the finest registration scale is `voxel / 4` anyway.) Each cell also
//!    keeps the mean direction towards the cameras that saw it, so that estimated normals face
//!    the side the surface was seen from (FPFH depends on the normals' sign).
//! 2. **Pairwise registration**, every pair s < t: adjacent pairs (s, s + 1) by point-to-plane
//!    ICP from the odometry between the last frame of s and the first of s + 1; the others by
//!    global registration ([`GlobalRegistration`]: RANSAC, as Open3D's system, or fast global
//!    registration, as the thesis names) on FPFH features, then point-to-plane ICP. A
//!    non-adjacent pair is kept only when its overlap — correspondences / the smaller cloud,
//!    Open3D's `information[5, 5] / min(|s|, |t|)` — reaches `min_fitness`; it becomes an
//!    uncertain (loop-closure) edge. Open3D's system also drops a global registration that returns
//!    exactly the identity (its failure value); the thesis states only the fitness test, so that
//!    is the only one here (a failed RANSAC or FGR has a low fitness anyway). An adjacent pair
//!    whose ICP does not reach `min_fitness` keeps the odometry as a certain edge and its later
//!    fragment is reported as failed — it is chained by odometry, never dropped.
//! 3. **Multiway registration** over fragments: the pose graph with the line process
//!    ([`super::PoseGraph`], preference 5.0 as Open3D's `preference_loop_closure_registration`).
//! 4. **Refinement**: every edge that survived is registered again by multi-scale point-to-plane
//!    ICP (`voxel`, `voxel / 2`, `voxel / 4`; 50, 30, 14 iterations; the correspondence distance
//!    scaled with the voxel) from its current estimate, and the graph is optimised again,
//!    starting from the first optimisation's poses.
//!
//! A frame's final pose is `world_from_fragment ∘ fragment_from_camera`.

use std::collections::HashMap;

use nalgebra::{Isometry3, Matrix6, Point3, Vector3};

use super::StageProgress;
use super::pose_graph::{PoseGraph, PoseGraphEdge, PoseGraphError, PoseGraphOptions, PoseGraphReport};
use crate::registration::{
    DEFAULT_MAX_CORRESPONDENCE, DEFAULT_VOXEL, FgrOptions, Fpfh, IcpOptions, PointSet, RansacOptions,
    RegistrationError, RegistrationResult, fast_global_registration, fpfh, information_matrix, point_to_plane_icp,
    ransac_global_registration,
};
use crate::{Observation, ObservationError};

/// How non-adjacent fragments are aligned before ICP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GlobalRegistration {
    /// FPFH + RANSAC (Open3D's system default).
    Ransac,
    /// Fast global registration (Zhou, Park and Koltun 2016), as thesis §4.2.1 names it.
    Fgr,
}

impl GlobalRegistration {
    /// `ransac` or `fgr`.
    pub fn parse(name: &str) -> Option<GlobalRegistration> {
        match name {
            "ransac" => Some(GlobalRegistration::Ransac),
            "fgr" => Some(GlobalRegistration::Fgr),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            GlobalRegistration::Ransac => "ransac",
            GlobalRegistration::Fgr => "fgr",
        }
    }
}

/// Settings of [`register_fragments`]; defaults are Open3D's reconstruction system (voxel 0.05 m,
/// 0.07 m correspondences, fitness 0.3, loop-closure preference 5.0 between fragments, RANSAC).
/// Builder style: `FragmentRegistrationOptions::default().voxel(0.03).global_registration(GlobalRegistration::Fgr)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FragmentRegistrationOptions {
    /// Registration voxel (m): the coarse scale; clouds are fused at `voxel / 4`.
    pub voxel: f64,
    /// ICP correspondence distance at `voxel` (m); scaled with the voxel at finer scales.
    pub max_correspondence_distance: f64,
    /// A pair below this overlap is not an edge.
    pub min_fitness: f64,
    pub global_registration: GlobalRegistration,
    /// The line-process preference of the fragment pose graph.
    pub preference_loop_closure: f64,
    /// ICP iterations at `voxel`, `voxel / 2`, `voxel / 4` in the refinement.
    pub refine_iterations: [usize; 3],
    /// ICP iterations of the first pairwise registration (at `voxel`).
    pub icp_iterations: usize,
    pub ransac: RansacOptions,
    pub fgr: FgrOptions,
    /// Depth used when fusing fragment clouds (m).
    pub depth_min: f64,
    pub depth_max: f64,
}

impl Default for FragmentRegistrationOptions {
    fn default() -> FragmentRegistrationOptions {
        FragmentRegistrationOptions {
            voxel: DEFAULT_VOXEL,
            max_correspondence_distance: DEFAULT_MAX_CORRESPONDENCE,
            min_fitness: 0.3,
            global_registration: GlobalRegistration::Ransac,
            preference_loop_closure: 5.0,
            refine_iterations: [50, 30, 14],
            icp_iterations: 50,
            // Open3D's register_fragments: global registration at 1.4 × voxel.
            ransac: RansacOptions { max_correspondence_distance: 1.4 * DEFAULT_VOXEL, ..RansacOptions::default() },
            fgr: FgrOptions { max_correspondence_distance: 1.4 * DEFAULT_VOXEL, ..FgrOptions::default() },
            depth_min: 0.3,
            depth_max: 3.0,
        }
    }
}

impl FragmentRegistrationOptions {
    /// Sets the voxel and, as Open3D derives them, the global registrations' distance (1.4 ×).
    pub fn voxel(mut self, voxel: f64) -> Self {
        self.voxel = voxel;
        self.ransac.max_correspondence_distance = 1.4 * voxel;
        self.fgr.max_correspondence_distance = 1.4 * voxel;
        self
    }

    pub fn max_correspondence_distance(mut self, distance: f64) -> Self {
        self.max_correspondence_distance = distance;
        self
    }

    pub fn min_fitness(mut self, fitness: f64) -> Self {
        self.min_fitness = fitness;
        self
    }

    pub fn global_registration(mut self, method: GlobalRegistration) -> Self {
        self.global_registration = method;
        self
    }

    pub fn preference_loop_closure(mut self, preference: f64) -> Self {
        self.preference_loop_closure = preference;
        self
    }

    pub fn ransac(mut self, ransac: RansacOptions) -> Self {
        self.ransac = ransac;
        self
    }

    pub fn depth_range(mut self, min: f64, max: f64) -> Self {
        self.depth_min = min;
        self.depth_max = max;
        self
    }

    fn validate(&self) -> Result<(), FragmentRegistrationError> {
        let bad = |name, reason: &str| Err(FragmentRegistrationError::BadOption { name, reason: reason.to_string() });
        for (name, v) in [("voxel", self.voxel), ("max_correspondence_distance", self.max_correspondence_distance)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, "must be a positive distance");
            }
        }
        if !(0.0..=1.0).contains(&self.min_fitness) {
            return bad("min_fitness", "must be in [0, 1]");
        }
        if !(self.preference_loop_closure.is_finite() && self.preference_loop_closure > 0.0) {
            return bad("preference_loop_closure", "must be positive");
        }
        if !(self.depth_min >= 0.0 && self.depth_max > self.depth_min) {
            return bad("depth_min/depth_max", "needs 0 <= depth_min < depth_max");
        }
        Ok(())
    }

    /// The pose-graph settings between fragments (distance and preference from these options).
    pub fn pose_graph(&self) -> PoseGraphOptions {
        PoseGraphOptions {
            max_correspondence_distance: self.max_correspondence_distance,
            preference_loop_closure: self.preference_loop_closure,
            ..PoseGraphOptions::default()
        }
    }
}

/// Why the second stage could not run. (A pair that does not register is not an error: it is
/// reported in [`FragmentRegistration`].)
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FragmentRegistrationError {
    #[error("fragment registration option `{name}`: {reason}")]
    BadOption { name: &'static str, reason: String },
    /// The odometry list does not match the fragments (one motion per adjacent pair).
    #[error("{fragments} fragments need {} adjacent motions, got {motions}", fragments.saturating_sub(1))]
    Odometry { fragments: usize, motions: usize },
    #[error("registering fragments {source_fragment} and {target_fragment}: {error}")]
    Registration { source_fragment: usize, target_fragment: usize, error: RegistrationError },
    #[error(transparent)]
    PoseGraph(#[from] PoseGraphError),
}

/// A fragment fused into one point cloud in its own frame (see the module documentation).
#[derive(Clone, Debug, Default)]
pub struct FragmentCloud {
    /// Cell means at `voxel / 4`, with colours; `normals` holds the mean unit direction towards
    /// the cameras that saw each cell (not a surface normal).
    fused: PointSet,
}

/// Per fused cell: Σ points, Σ view directions, Σ colours, count.
type CellSum = (Vector3<f64>, Vector3<f64>, [f64; 3], usize);

impl FragmentCloud {
    /// Fuses `frames` with their poses `fragment_from_camera` at cells of `cell` metres, keeping
    /// depth in `[depth_min, depth_max)`.
    pub fn fuse(
        frames: &[Observation<'_>],
        fragment_from_camera: &[Isometry3<f64>],
        cell: f64,
        depth_min: f64,
        depth_max: f64,
    ) -> Result<FragmentCloud, ObservationError> {
        let mut index: HashMap<[i64; 3], usize> = HashMap::new();
        let mut sums: Vec<CellSum> = Vec::new();
        for (frame, pose) in frames.iter().zip(fragment_from_camera) {
            let points = PointSet::from_observation(frame, depth_min, depth_max)?;
            let centre = Point3::from(pose.translation.vector);
            for (k, p) in points.points.iter().enumerate() {
                let p = pose * p;
                let key = [0, 1, 2].map(|a| (p[a] / cell).floor() as i64);
                let slot = *index.entry(key).or_insert_with(|| {
                    sums.push((Vector3::zeros(), Vector3::zeros(), [0.0; 3], 0));
                    sums.len() - 1
                });
                let s = &mut sums[slot];
                s.0 += p.coords;
                s.1 += (centre - p).try_normalize(1e-12).unwrap_or_else(Vector3::zeros);
                if let Some(c) = points.colours.get(k) {
                    for a in 0..3 {
                        s.2[a] += c[a] as f64;
                    }
                }
                s.3 += 1;
            }
        }
        let mut fused = PointSet::default();
        let coloured = frames.iter().all(|f| f.colour.is_some());
        for (p, v, c, n) in sums {
            let n = n as f64;
            fused.points.push(Point3::from(p / n));
            fused.normals.push(v.try_normalize(1e-12).unwrap_or(Vector3::z()));
            if coloured {
                fused.colours.push(c.map(|x| (x / n) as f32));
            }
        }
        Ok(FragmentCloud { fused })
    }

    pub fn len(&self) -> usize {
        self.fused.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fused.is_empty()
    }

    /// The fused points (cells of `voxel / 4`).
    pub fn points(&self) -> &[Point3<f64>] {
        &self.fused.points
    }

    /// The cloud at `voxel` with surface normals (radius 2 × voxel, 30 neighbours, Open3D's
    /// preprocessing), each turned towards the cameras that saw it.
    pub fn at_voxel(&self, voxel: f64) -> PointSet {
        let mut cloud = self.fused.voxel_down_sample(voxel);
        let towards = std::mem::take(&mut cloud.normals);
        cloud.estimate_normals(2.0 * voxel, 30, &Point3::origin());
        for (n, v) in cloud.normals.iter_mut().zip(&towards) {
            if n.dot(v) < 0.0 {
                *n = -*n;
            }
        }
        cloud
    }
}

/// How an edge of the fragment graph was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EdgeKind {
    /// Adjacent fragments, ICP from the odometry.
    Odometry,
    /// Adjacent fragments whose ICP failed: the odometry itself.
    OdometryOnly,
    /// Non-adjacent fragments, global registration + ICP (an uncertain edge).
    LoopClosure,
}

/// One registered fragment pair.
#[derive(Clone, Debug, PartialEq)]
pub struct FragmentPair {
    pub source: usize,
    pub target: usize,
    pub kind: EdgeKind,
    pub target_from_source: Isometry3<f64>,
    /// Correspondences / the smaller cloud (Open3D's overlap test).
    pub overlap: f64,
    pub inlier_rmse: f64,
}

/// What [`register_fragments`] did.
#[derive(Clone, Debug)]
pub struct FragmentRegistration {
    /// Optimised `world_from_fragment` (fragment 0 at `world_from_first`).
    pub world_from_fragment: Vec<Isometry3<f64>>,
    /// The odometry chain before registration.
    pub chained: Vec<Isometry3<f64>>,
    /// The edges of the final graph, refined.
    pub edges: Vec<FragmentPair>,
    /// Non-adjacent pairs tried and how many passed the overlap test.
    pub loop_pairs_tried: usize,
    pub loop_pairs_kept: usize,
    /// Fragments whose registration to their predecessor failed (chained by odometry).
    pub failed: Vec<usize>,
    /// Edges removed by the line process, (source, target, weight), in both optimisations.
    pub pruned: Vec<(usize, usize, f64)>,
    /// The two multiway optimisations.
    pub reports: Vec<PoseGraphReport>,
    /// The final pose graph (nodes = `world_from_fragment`).
    pub graph: PoseGraph,
}

/// One fragment at the three ICP scales and, when needed, its FPFH at the coarse one.
struct Prepared {
    scales: [PointSet; 3],
    features: Option<Fpfh>,
}

fn overlap(result: &RegistrationResult, source: &PointSet, target: &PointSet) -> f64 {
    result.correspondences as f64 / source.len().min(target.len()).max(1) as f64
}

/// Registers fragments to each other and optimises their poses (the module's steps 2–4).
/// `odometry[s]` is the motion `fragment_{s+1}_from_fragment_s` (None where the odometry
/// between them failed: the identity is tried and the pair relies on ICP). `progress` hears
/// the stages: `fragment pairs` (pairwise registration), `fragment pose graph` (iterations),
/// `refining fragment pairs` (edges), `refined fragment pose graph`.
pub fn register_fragments(
    clouds: &[FragmentCloud],
    odometry: &[Option<Isometry3<f64>>],
    world_from_first: Isometry3<f64>,
    options: &FragmentRegistrationOptions,
    progress: &mut dyn FnMut(StageProgress),
) -> Result<FragmentRegistration, FragmentRegistrationError> {
    options.validate()?;
    let n = clouds.len();
    if odometry.len() != n.saturating_sub(1) {
        return Err(FragmentRegistrationError::Odometry { fragments: n, motions: odometry.len() });
    }
    let v = options.voxel;
    let d = options.max_correspondence_distance;
    let err =
        |s, t| move |error| FragmentRegistrationError::Registration { source_fragment: s, target_fragment: t, error };
    let mut prepared: Vec<Prepared> = clouds
        .iter()
        .map(|c| Prepared { scales: [v, v / 2.0, v / 4.0].map(|x| c.at_voxel(x)), features: None })
        .collect();
    if n >= 3 {
        for (k, p) in prepared.iter_mut().enumerate() {
            if !p.scales[0].is_empty() {
                p.features = Some(fpfh(&p.scales[0], 5.0 * v, 100).map_err(err(k, k))?);
            }
        }
    }

    // The odometry chain: world_from_{s+1} = world_from_s · (s+1_from_s)⁻¹.
    let mut chained = vec![world_from_first];
    for s in 0..n.saturating_sub(1) {
        let motion = odometry[s].unwrap_or_else(Isometry3::identity);
        chained.push(chained[s] * motion.inverse());
    }

    // 2. Pairwise registration.
    let total = n * n.saturating_sub(1) / 2;
    let mut done = 0;
    let mut pairs = Vec::new();
    let mut failed = Vec::new();
    let (mut loop_pairs_tried, mut loop_pairs_kept) = (0, 0);
    let icp =
        IcpOptions { max_correspondence_distance: d, max_iterations: options.icp_iterations, ..IcpOptions::default() };
    for s in 0..n {
        for t in s + 1..n {
            progress(StageProgress::new("fragment pairs", done, total));
            done += 1;
            let (source, target) = (&prepared[s].scales[0], &prepared[t].scales[0]);
            let usable = !source.is_empty() && !target.is_empty();
            if t == s + 1 {
                let guess = odometry[s].unwrap_or_else(Isometry3::identity);
                let refined = if usable {
                    Some(point_to_plane_icp(source, target, &guess, &icp).map_err(err(s, t))?)
                } else {
                    None
                };
                let pair = match refined {
                    Some(r) if overlap(&r, source, target) >= options.min_fitness => FragmentPair {
                        source: s,
                        target: t,
                        kind: EdgeKind::Odometry,
                        target_from_source: r.target_from_source,
                        overlap: overlap(&r, source, target),
                        inlier_rmse: r.inlier_rmse,
                    },
                    other => {
                        failed.push(t);
                        FragmentPair {
                            source: s,
                            target: t,
                            kind: EdgeKind::OdometryOnly,
                            target_from_source: guess,
                            overlap: other.map_or(0.0, |r| overlap(&r, source, target)),
                            inlier_rmse: other.map_or(0.0, |r| r.inlier_rmse),
                        }
                    }
                };
                pairs.push(pair);
                continue;
            }
            if !usable {
                continue;
            }
            loop_pairs_tried += 1;
            let (fs, ft) = match (&prepared[s].features, &prepared[t].features) {
                (Some(a), Some(b)) => (a, b),
                _ => continue,
            };
            let coarse = match options.global_registration {
                GlobalRegistration::Ransac => ransac_global_registration(source, target, fs, ft, &options.ransac),
                GlobalRegistration::Fgr => fast_global_registration(source, target, fs, ft, &options.fgr),
            }
            .map_err(err(s, t))?;
            let refined = point_to_plane_icp(source, target, &coarse.target_from_source, &icp).map_err(err(s, t))?;
            let o = overlap(&refined, source, target);
            if o >= options.min_fitness {
                loop_pairs_kept += 1;
                pairs.push(FragmentPair {
                    source: s,
                    target: t,
                    kind: EdgeKind::LoopClosure,
                    target_from_source: refined.target_from_source,
                    overlap: o,
                    inlier_rmse: refined.inlier_rmse,
                });
            }
        }
    }
    progress(StageProgress::new("fragment pairs", done, total));

    // 3. Multiway registration.
    let mut graph = PoseGraph { nodes: chained.clone(), edges: Vec::new() };
    for pair in &pairs {
        let info = edge_information(&prepared, pair, 0, d).map_err(err(pair.source, pair.target))?;
        graph.edges.push(PoseGraphEdge::new(
            pair.source,
            pair.target,
            pair.target_from_source,
            info,
            pair.kind == EdgeKind::LoopClosure,
        ));
    }
    let mut reports = vec![optimise_with_progress(&mut graph, options, "fragment pose graph", progress)?];
    let mut pruned = reports[0].pruned.clone();
    pairs.retain(|p| !pruned.iter().any(|q| (q.0, q.1) == (p.source, p.target)));

    // 4. Refinement: multi-scale ICP on the surviving edges, then multiway again.
    let total = pairs.len();
    for (k, pair) in pairs.iter_mut().enumerate() {
        progress(StageProgress::new("refining fragment pairs", k, total));
        if pair.kind == EdgeKind::OdometryOnly {
            continue;
        }
        let mut transform = pair.target_from_source;
        let mut last = None;
        for (scale, &iterations) in options.refine_iterations.iter().enumerate() {
            let (source, target) = (&prepared[pair.source].scales[scale], &prepared[pair.target].scales[scale]);
            let distance = d / (1 << scale) as f64;
            let o = IcpOptions {
                max_correspondence_distance: distance,
                max_iterations: iterations,
                ..IcpOptions::default()
            };
            let r = point_to_plane_icp(source, target, &transform, &o).map_err(err(pair.source, pair.target))?;
            transform = r.target_from_source;
            last = Some((r, scale));
        }
        if let Some((r, scale)) = last {
            let (source, target) = (&prepared[pair.source].scales[scale], &prepared[pair.target].scales[scale]);
            // A refinement that loses the overlap (it slid off at a finer scale) keeps the coarse answer.
            if overlap(&r, source, target) >= options.min_fitness {
                pair.target_from_source = transform;
                pair.overlap = overlap(&r, source, target);
                pair.inlier_rmse = r.inlier_rmse;
            }
        }
    }
    progress(StageProgress::new("refining fragment pairs", total, total));
    let finest = options.refine_iterations.len() - 1;
    let mut refined_graph = PoseGraph { nodes: graph.nodes.clone(), edges: Vec::new() };
    for pair in &pairs {
        let (scale, distance) =
            if pair.kind == EdgeKind::OdometryOnly { (0, d) } else { (finest, d / (1 << finest) as f64) };
        let info = edge_information(&prepared, pair, scale, distance).map_err(err(pair.source, pair.target))?;
        refined_graph.edges.push(PoseGraphEdge::new(
            pair.source,
            pair.target,
            pair.target_from_source,
            info,
            pair.kind == EdgeKind::LoopClosure,
        ));
    }
    reports.push(optimise_with_progress(&mut refined_graph, options, "refined fragment pose graph", progress)?);
    pruned.extend(reports[1].pruned.iter().copied());
    pairs.retain(|p| !reports[1].pruned.iter().any(|q| (q.0, q.1) == (p.source, p.target)));
    Ok(FragmentRegistration {
        world_from_fragment: refined_graph.nodes.clone(),
        chained,
        edges: pairs,
        loop_pairs_tried,
        loop_pairs_kept,
        failed,
        pruned,
        reports,
        graph: refined_graph,
    })
}

/// The edge's information matrix at one scale. An odometry-only edge (ICP failed) that has no
/// correspondences at all gets a negligible information, so the graph stays connected and the
/// other edges decide.
fn edge_information(
    prepared: &[Prepared],
    pair: &FragmentPair,
    scale: usize,
    distance: f64,
) -> Result<Matrix6<f64>, RegistrationError> {
    let (source, target) = (&prepared[pair.source].scales[scale], &prepared[pair.target].scales[scale]);
    if source.is_empty() || target.is_empty() {
        return Ok(Matrix6::identity() * 1e-6);
    }
    let info = information_matrix(source, target, distance, &pair.target_from_source)?;
    Ok(if info[(5, 5)] < 1.0 { Matrix6::identity() * 1e-6 } else { info })
}

/// Multiway registration of a fragment graph with these options' line-process settings.
pub fn optimise_fragment_graph(
    graph: &mut PoseGraph,
    options: &FragmentRegistrationOptions,
) -> Result<PoseGraphReport, FragmentRegistrationError> {
    Ok(graph.optimise(&options.pose_graph())?)
}

fn optimise_with_progress(
    graph: &mut PoseGraph,
    options: &FragmentRegistrationOptions,
    stage: &'static str,
    progress: &mut dyn FnMut(StageProgress),
) -> Result<PoseGraphReport, FragmentRegistrationError> {
    Ok(graph.optimise_with_progress(&options.pose_graph(), &mut |done, total| {
        progress(StageProgress::new(stage, done, total))
    })?)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion};

    use super::*;
    use crate::test_views::{View, camera, render, sweep};

    const FRAGMENTS: usize = 3;
    const PER_FRAGMENT: usize = 10;

    /// Three fragments of a 30-frame sweep with exact poses inside each fragment, and the
    /// motions between fragments with an error of 3 cm and 1.5° each, the drift that chaining
    /// fragments by odometry accumulates.
    struct Sequence {
        truth: Vec<Isometry3<f64>>,
        clouds: Vec<FragmentCloud>,
        fragment_from_camera: Vec<Vec<Isometry3<f64>>>,
        odometry: Vec<Option<Isometry3<f64>>>,
    }

    fn sequence() -> Sequence {
        let truth = sweep(FRAGMENTS * PER_FRAGMENT);
        let views: Vec<View> = truth.iter().map(|p| render(camera(160, 120), p)).collect();
        let mut clouds = Vec::new();
        let mut fragment_from_camera = Vec::new();
        for f in 0..FRAGMENTS {
            let range = f * PER_FRAGMENT..(f + 1) * PER_FRAGMENT;
            let first = truth[range.start];
            let poses: Vec<Isometry3<f64>> = truth[range.clone()].iter().map(|p| first.inverse() * p).collect();
            let frames: Vec<Observation> = views[range].iter().map(View::observation).collect();
            clouds.push(FragmentCloud::fuse(&frames, &poses, DEFAULT_VOXEL / 4.0, 0.3, 3.0).unwrap());
            fragment_from_camera.push(poses);
        }
        let error = Isometry3::from_parts(
            Translation3::new(0.03, -0.01, 0.01),
            UnitQuaternion::from_euler_angles(0.0, 0.026, 0.0),
        );
        let odometry = (0..FRAGMENTS - 1)
            .map(|f| Some(truth[(f + 1) * PER_FRAGMENT].inverse() * truth[f * PER_FRAGMENT] * error))
            .collect();
        Sequence { truth, clouds, fragment_from_camera, odometry }
    }

    /// RMS translation error of every frame placed by `world_from_fragment`.
    fn ate(sequence: &Sequence, world_from_fragment: &[Isometry3<f64>]) -> f64 {
        let mut sq = 0.0;
        for (f, poses) in sequence.fragment_from_camera.iter().enumerate() {
            for (k, pose) in poses.iter().enumerate() {
                let estimate = world_from_fragment[f] * pose;
                sq += (estimate.translation.vector - sequence.truth[f * PER_FRAGMENT + k].translation.vector)
                    .norm_squared();
            }
        }
        (sq / sequence.truth.len() as f64).sqrt()
    }

    /// Open3D's system defaults (RANSAC for the non-adjacent pair).
    fn options() -> FragmentRegistrationOptions {
        FragmentRegistrationOptions::default()
    }

    #[test]
    #[cfg_attr(
        debug_assertions,
        ignore = "a minute or more unoptimised (fusing, normals and ICP at 1.25 cm); run with --release"
    )]
    fn drifting_fragments_are_pulled_back_close_to_ground_truth() {
        let sequence = sequence();
        let mut stages = Vec::new();
        let result =
            register_fragments(&sequence.clouds, &sequence.odometry, sequence.truth[0], &options(), &mut |s| {
                stages.push(s)
            })
            .unwrap();
        let (before, after) = (ate(&sequence, &result.chained), ate(&sequence, &result.world_from_fragment));
        eprintln!(
            "stage 2: ATE chained {:.1} mm -> registered {:.2} mm; loop pairs {} kept of {}; edges {:?}; pruned {:?}",
            before * 1e3,
            after * 1e3,
            result.loop_pairs_kept,
            result.loop_pairs_tried,
            result.edges.iter().map(|e| (e.source, e.target, e.kind, e.overlap)).collect::<Vec<_>>(),
            result.pruned
        );
        assert!(before > 0.02, "the injected drift: {before}");
        assert!(after < 0.005, "{before} -> {after}");
        assert!(result.failed.is_empty(), "{:?}", result.failed);
        assert_eq!(result.loop_pairs_tried, 1);
        assert_eq!(result.edges.len(), 3, "(0,1), (1,2) and the loop closure (0,2): {:?}", result.edges);
        assert_eq!(result.world_from_fragment[0], sequence.truth[0]);
        assert_eq!(stages.first(), Some(&StageProgress::new("fragment pairs", 0, 3)));
        let last = stages.last().expect("stages reported");
        assert_eq!((last.stage, last.done), ("refined fragment pose graph", last.total));
    }

    #[test]
    #[cfg_attr(
        debug_assertions,
        ignore = "a minute or more unoptimised (fusing, normals and ICP at 1.25 cm); run with --release"
    )]
    fn a_wrong_fragment_edge_is_pruned_by_the_line_process() {
        let sequence = sequence();
        let result =
            register_fragments(&sequence.clouds, &sequence.odometry, sequence.truth[0], &options(), &mut |_| {})
                .unwrap();
        let mut graph = result.graph.clone();
        // A confident claim that fragment 2 sits 25 cm and 10° away from where it is.
        let truth_0_from_2 = sequence.truth[0].inverse() * sequence.truth[2 * PER_FRAGMENT];
        let wrong = truth_0_from_2
            * Isometry3::from_parts(
                Translation3::new(0.25, 0.0, -0.1),
                UnitQuaternion::from_euler_angles(0.0, 0.17, 0.0),
            );
        // As confident as the registration between fragments 0 and 1.
        let information = graph.edges[0].information;
        graph.edges.push(PoseGraphEdge::new(2, 0, wrong, information, true));
        let report = optimise_fragment_graph(&mut graph, &options()).unwrap();
        eprintln!("wrong edge: {report:?}");
        assert!(report.pruned.iter().any(|p| (p.0, p.1) == (2, 0)), "{report:?}");
        assert!(ate(&sequence, &graph.nodes) < 0.005, "{}", ate(&sequence, &graph.nodes));
    }

    #[test]
    #[cfg_attr(
        debug_assertions,
        ignore = "a minute or more unoptimised (fusing, normals and ICP at 1.25 cm); run with --release"
    )]
    fn a_fragment_without_depth_is_chained_by_odometry_not_a_panic() {
        let mut sequence = sequence();
        sequence.clouds[1] = FragmentCloud::default();
        let result =
            register_fragments(&sequence.clouds, &sequence.odometry, sequence.truth[0], &options(), &mut |_| {})
                .unwrap();
        assert_eq!(result.failed, vec![1, 2], "both of fragment 1's adjacent pairs fail");
        assert!(result.world_from_fragment.iter().all(|p| p.translation.vector.iter().all(|x| x.is_finite())));
        // Fragment 2 is placed by its loop closure to fragment 0 when one is found, else by the
        // odometry chain: never further off than chaining.
        let off =
            |p: &Isometry3<f64>| (p.translation.vector - sequence.truth[2 * PER_FRAGMENT].translation.vector).norm();
        let (registered, chained) = (off(&result.world_from_fragment[2]), off(&result.chained[2]));
        eprintln!("fragment 2 with fragment 1 empty: {registered} m off (chained {chained} m)");
        assert!(registered <= chained + 1e-3, "{registered} vs {chained}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let cloud = FragmentCloud::default();
        let r = register_fragments(&[cloud.clone(), cloud], &[], Isometry3::identity(), &options(), &mut |_| {});
        assert!(matches!(r, Err(FragmentRegistrationError::Odometry { fragments: 2, motions: 0 })), "{r:?}");
        let r = register_fragments(&[], &[], Isometry3::identity(), &options().voxel(-1.0), &mut |_| {});
        assert!(matches!(r, Err(FragmentRegistrationError::BadOption { name: "voxel", .. })), "{r:?}");
    }
}
