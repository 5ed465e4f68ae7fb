//! Multiway registration (thesis §4.2.1, "multiway registration could prune erroneous
//! constraints"): a pose graph over frames or fragments, optimised by Levenberg–Marquardt with
//! a line process on the uncertain (loop-closure) edges, as Open3D's
//! `global_optimization` with `GlobalOptimizationLevenbergMarquardt` (Choi, Zhou and Koltun
//! 2015, "Robust reconstruction of indoor scenes").
//!
//! Node `i` holds `world_from_i`. An edge `(s, t)` measures `t_from_s` with a 6×6 information
//! matrix Λ (ordering `[ω; v]`, as [`crate::registration::information_matrix`]). Its residual
//! is `e = chart(T_st⁻¹ · T_t⁻¹ · T_s)` with `chart(T) = [rotation vector; translation]`
//! (zero when the poses agree with the measurement). Uncertain edges carry a weight `l ∈ [0, 1]`
//! and the cost is
//!
//! `Σ_certain eᵀΛe + Σ_uncertain (l eᵀΛe + μ (√l − 1)²)`,
//!
//! whose minimum over `l` is `l = (μ / (μ + eᵀΛe))²`. μ is Open3D's line-process weight:
//! `preference_loop_closure · max_correspondence_distance² · mean_edges √Λ₅₅`. After
//! optimising, uncertain edges with `l` below `edge_prune_threshold` are removed and the graph is
//! optimised again. Node 0 is held fixed (it defines the world frame). Jacobians are central
//! differences of the residual in the left-perturbation `exp(δ) T` — 12 residual evaluations per
//! edge, negligible next to the registrations that produce the edges; the normal equations
//! (dense, 6(N − 1) unknowns) are solved by faer's Cholesky.

use faer::linalg::solvers::Solve;
use nalgebra::{Isometry3, Matrix6, Vector6};

use crate::se3::exp_twist;

/// One constraint between two nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraphEdge {
    pub source: usize,
    pub target: usize,
    /// The measured `target_from_source`.
    pub target_from_source: Isometry3<f64>,
    pub information: Matrix6<f64>,
    /// Loop closures are uncertain: the line process may switch them off.
    pub uncertain: bool,
    /// The line-process weight after optimisation (1 for certain edges).
    pub confidence: f64,
}

impl PoseGraphEdge {
    pub fn new(
        source: usize,
        target: usize,
        target_from_source: Isometry3<f64>,
        information: Matrix6<f64>,
        uncertain: bool,
    ) -> PoseGraphEdge {
        PoseGraphEdge { source, target, target_from_source, information, uncertain, confidence: 1.0 }
    }
}

/// Nodes (`world_from_node`) and edges.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseGraph {
    pub nodes: Vec<Isometry3<f64>>,
    pub edges: Vec<PoseGraphEdge>,
}

/// Settings of [`PoseGraph::optimise`]; defaults as Open3D's `GlobalOptimizationOption` with
/// the system's 0.07 m distance and its within-fragment loop-closure preference of 0.1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphOptions {
    pub max_correspondence_distance: f64,
    pub edge_prune_threshold: f64,
    pub preference_loop_closure: f64,
    pub max_iterations: usize,
}

impl Default for PoseGraphOptions {
    fn default() -> PoseGraphOptions {
        PoseGraphOptions {
            max_correspondence_distance: 0.07,
            edge_prune_threshold: 0.25,
            preference_loop_closure: 0.1,
            max_iterations: 100,
        }
    }
}

/// A graph that cannot be optimised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PoseGraphError {
    /// An edge names a node the graph does not have.
    #[error("edge {edge} joins nodes {from} and {to} but the graph has {nodes} nodes")]
    BadNode { edge: usize, from: usize, to: usize, nodes: usize },
    /// An edge's measurement or information is not finite.
    #[error("edge {edge} ({from} -> {to}) has a non-finite measurement or information")]
    NonFinite { edge: usize, from: usize, to: usize },
}

/// What [`PoseGraph::optimise`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraphReport {
    pub initial_cost: f64,
    pub final_cost: f64,
    pub iterations: usize,
    /// The uncertain edges removed, as (source, target, confidence).
    pub pruned: Vec<(usize, usize, f64)>,
}

/// `[rotation vector; translation]` of a transform.
fn chart(t: &Isometry3<f64>) -> Vector6<f64> {
    let w = t.rotation.scaled_axis();
    let v = t.translation.vector;
    Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

fn residual(edge: &PoseGraphEdge, nodes: &[Isometry3<f64>]) -> Vector6<f64> {
    chart(&(edge.target_from_source.inverse() * nodes[edge.target].inverse() * nodes[edge.source]))
}

impl PoseGraph {
    fn check(&self) -> Result<(), PoseGraphError> {
        for (i, e) in self.edges.iter().enumerate() {
            if e.source >= self.nodes.len() || e.target >= self.nodes.len() {
                return Err(PoseGraphError::BadNode { edge: i, from: e.source, to: e.target, nodes: self.nodes.len() });
            }
            let finite = e.information.iter().all(|x| x.is_finite())
                && e.target_from_source.translation.vector.iter().all(|x| x.is_finite())
                && e.target_from_source.rotation.coords.iter().all(|x| x.is_finite());
            if !finite {
                return Err(PoseGraphError::NonFinite { edge: i, from: e.source, to: e.target });
            }
        }
        Ok(())
    }

    /// Open3D's line-process weight μ.
    fn line_process_weight(&self, options: &PoseGraphOptions) -> f64 {
        if self.edges.is_empty() {
            return 0.0;
        }
        let mean =
            self.edges.iter().map(|e| e.information[(5, 5)].max(0.0).sqrt()).sum::<f64>() / self.edges.len() as f64;
        options.preference_loop_closure * options.max_correspondence_distance.powi(2) * mean
    }

    /// The total cost with the line-process weights set to their optimum for these nodes.
    fn cost(&self, nodes: &[Isometry3<f64>], mu: f64) -> f64 {
        self.edges
            .iter()
            .map(|e| {
                let r = residual(e, nodes);
                let q = (r.transpose() * e.information * r)[0];
                if e.uncertain {
                    let l = (mu / (mu + q)).powi(2);
                    l * q + mu * (l.sqrt() - 1.0).powi(2)
                } else {
                    q
                }
            })
            .sum()
    }

    /// Levenberg–Marquardt with the line process; returns the initial and final cost and the
    /// iterations. `iteration()` is called after each one.
    fn run(&mut self, options: &PoseGraphOptions, mu: f64, iteration: &mut dyn FnMut()) -> (f64, f64, usize) {
        let n = self.nodes.len();
        let initial = self.cost(&self.nodes, mu);
        if n < 2 || self.edges.is_empty() {
            return (initial, initial, 0);
        }
        let unknowns = 6 * (n - 1);
        let mut cost = initial;
        let mut lambda = 1e-4;
        let mut iterations = 0;
        let h_step = 1e-6;
        for _ in 0..options.max_iterations {
            iterations += 1;
            iteration();
            let mut h = vec![0.0; unknowns * unknowns];
            let mut b = vec![0.0; unknowns];
            for e in &self.edges {
                let r = residual(e, &self.nodes);
                let weight = if e.uncertain {
                    let q = (r.transpose() * e.information * r)[0];
                    (mu / (mu + q)).powi(2)
                } else {
                    1.0
                };
                // ∂e/∂δ for the two nodes (node 0 is fixed), by central differences.
                let mut blocks: Vec<(usize, Matrix6<f64>)> = Vec::new();
                for node in [e.source, e.target] {
                    if node == 0 {
                        continue;
                    }
                    let mut jac = Matrix6::zeros();
                    for k in 0..6 {
                        let mut delta = Vector6::zeros();
                        delta[k] = h_step;
                        let mut plus = self.nodes.clone();
                        plus[node] = exp_twist(&delta) * self.nodes[node];
                        let mut minus = self.nodes.clone();
                        minus[node] = exp_twist(&-delta) * self.nodes[node];
                        jac.set_column(k, &((residual(e, &plus) - residual(e, &minus)) / (2.0 * h_step)));
                    }
                    blocks.push((node - 1, jac));
                }
                let wl = e.information * weight;
                for (a, ja) in &blocks {
                    let g = ja.transpose() * wl * r;
                    for i in 0..6 {
                        b[6 * a + i] += g[i];
                    }
                    for (c, jc) in &blocks {
                        let block = ja.transpose() * wl * jc;
                        for i in 0..6 {
                            for j in 0..6 {
                                h[(6 * a + i) * unknowns + 6 * c + j] += block[(i, j)];
                            }
                        }
                    }
                }
            }
            let mut improved = false;
            for _ in 0..10 {
                let damped = faer::Mat::<f64>::from_fn(unknowns, unknowns, |i, j| {
                    let v = h[i * unknowns + j];
                    if i == j { v + lambda * (v.abs() + 1e-9) } else { v }
                });
                let Ok(llt) = damped.llt(faer::Side::Lower) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut step = faer::Mat::<f64>::from_fn(unknowns, 1, |i, _| -b[i]);
                llt.solve_in_place(step.as_mut());
                let mut trial = self.nodes.clone();
                for (node, pose) in trial.iter_mut().enumerate().skip(1) {
                    let d = Vector6::from_fn(|k, _| step[(6 * (node - 1) + k, 0)]);
                    *pose = exp_twist(&d) * *pose;
                }
                let trial_cost = self.cost(&trial, mu);
                if trial_cost.is_finite() && trial_cost < cost {
                    let relative = (cost - trial_cost) / cost.max(1e-300);
                    self.nodes = trial;
                    cost = trial_cost;
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = relative > 1e-9;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        for e in &mut self.edges {
            e.confidence = if e.uncertain {
                let r = residual(e, &self.nodes);
                let q = (r.transpose() * e.information * r)[0];
                (mu / (mu + q)).powi(2)
            } else {
                1.0
            };
        }
        (initial, cost, iterations)
    }

    /// Optimises the node poses, prunes the uncertain edges the line process switched off and
    /// optimises again (Open3D's two passes).
    pub fn optimise(&mut self, options: &PoseGraphOptions) -> Result<PoseGraphReport, PoseGraphError> {
        self.optimise_with_progress(options, &mut |_, _| {})
    }

    /// [`PoseGraph::optimise`], calling `progress(done, total)` after each Levenberg–Marquardt
    /// iteration: `total` is the most both passes may take, and the last call has
    /// `done == total`, however early the passes converged.
    pub fn optimise_with_progress(
        &mut self,
        options: &PoseGraphOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<PoseGraphReport, PoseGraphError> {
        self.check()?;
        let total = 2 * options.max_iterations;
        let mut done = 0;
        progress(0, total);
        let mut step = || {
            done += 1;
            progress(done.min(total), total);
        };
        let mu = self.line_process_weight(options);
        let (initial_cost, _, first) = self.run(options, mu, &mut step);
        let mut pruned = Vec::new();
        self.edges.retain(|e| {
            let keep = !e.uncertain || e.confidence >= options.edge_prune_threshold;
            if !keep {
                pruned.push((e.source, e.target, e.confidence));
            }
            keep
        });
        let mu = self.line_process_weight(options);
        let (_, final_cost, second) = self.run(options, mu, &mut step);
        progress(total, total);
        Ok(PoseGraphReport { initial_cost, final_cost, iterations: first + second, pruned })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
    }

    /// A loop of 8 nodes on a 1 m circle; odometry with a small bias (2 mm, 0.1° per step), one good loop closure 7 → 0 and
    /// one wrong loop closure 4 → 0 (claiming node 4 sits on node 0).
    fn loop_graph() -> (PoseGraph, Vec<Isometry3<f64>>) {
        let truth: Vec<Isometry3<f64>> = (0..8)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 8.0;
                pose(a.cos(), a.sin(), a + std::f64::consts::FRAC_PI_2)
            })
            .collect();
        let info = Matrix6::identity() * 1000.0;
        let bias = pose(0.002, -0.001, 0.002);
        let mut graph = PoseGraph { nodes: vec![truth[0]], edges: vec![] };
        for i in 0..7 {
            let measured = truth[i + 1].inverse() * truth[i] * bias;
            graph.edges.push(PoseGraphEdge::new(i, i + 1, measured, info, false));
            let next = graph.nodes[i] * measured.inverse();
            graph.nodes.push(next);
        }
        graph.edges.push(PoseGraphEdge::new(7, 0, truth[0].inverse() * truth[7], info, true));
        graph.edges.push(PoseGraphEdge::new(4, 0, Isometry3::identity(), info, true));
        (graph, truth)
    }

    fn max_error(nodes: &[Isometry3<f64>], truth: &[Isometry3<f64>]) -> f64 {
        nodes.iter().zip(truth).map(|(a, b)| (a.translation.vector - b.translation.vector).norm()).fold(0.0, f64::max)
    }

    #[test]
    fn a_loop_closure_removes_drift_and_a_wrong_one_is_pruned() {
        let (mut graph, truth) = loop_graph();
        let before = max_error(&graph.nodes, &truth);
        // Open3D's preference between fragments (5); information 1000 ~ 1000 correspondences.
        let options = PoseGraphOptions { preference_loop_closure: 5.0, ..PoseGraphOptions::default() };
        let report = graph.optimise(&options).unwrap();
        let after = max_error(&graph.nodes, &truth);
        eprintln!("pose graph: drift {before:.4} m -> {after:.4} m, {report:?}");
        assert_eq!(report.pruned.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>(), vec![(4, 0)], "{report:?}");
        assert!(after < before / 3.0, "{before} -> {after}");
        assert!(report.final_cost < report.initial_cost);
        assert_eq!(graph.nodes[0], truth[0], "node 0 is fixed");
    }

    #[test]
    fn consistent_edges_leave_exact_poses_alone() {
        let (mut graph, truth) = loop_graph();
        graph.edges.truncate(8);
        for (i, e) in graph.edges.iter_mut().enumerate().take(7) {
            e.target_from_source = truth[i + 1].inverse() * truth[i];
        }
        graph.nodes = truth.clone();
        graph.optimise(&PoseGraphOptions::default()).unwrap();
        assert!(max_error(&graph.nodes, &truth) < 1e-9);
    }

    #[test]
    fn an_edge_to_a_missing_node_is_an_error() {
        let mut graph = PoseGraph { nodes: vec![Isometry3::identity()], edges: vec![] };
        graph.edges.push(PoseGraphEdge::new(0, 3, Isometry3::identity(), Matrix6::identity(), false));
        assert!(matches!(graph.optimise(&PoseGraphOptions::default()), Err(PoseGraphError::BadNode { .. })));
    }
}
