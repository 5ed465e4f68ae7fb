//! Exact nearest neighbours in FPFH feature space: for every query histogram, the index of
//! the candidate histogram at the smallest squared Euclidean distance — the feature matching
//! of RANSAC and FGR (thesis §4.2.1, Open3D's `KDTreeFlann` search on 33-D features).
//!
//! Brute force, because 33-D k-d trees prune little on these clouds; what makes it fast is
//! the layout. The candidates are packed into panels of [`LANES`] histograms stored bin-major
//! (`panel[bin][lane]`), so one bin of 16 candidates is one contiguous vector, and
//! [`ROWS`] queries are scanned against each panel at once with one accumulator per
//! (query, lane). LLVM turns that body into 16-lane (AVX-512) or 2 × 8-lane (AVX2) code; the
//! same body without target features is the portable fallback.
//!
//! Every lane computes `Σ_b (g_b − h_b)²` with the scalar brute force's IEEE operations in the
//! scalar brute force's order (bin 0 first, no FMA), and minima are kept with a strict `<` in
//! increasing candidate order (ties across lanes go to the smaller index), so the answers are
//! bit-for-bit those of the scalar loop, ties and non-finite values included: with no
//! candidates, or no finite distance, a query gets index 0, as before.

use rayon::prelude::*;

use super::FPFH_BINS;

/// Candidates per panel: one AVX-512 vector of f32.
const LANES: usize = 16;
/// Queries scanned together against one panel (accumulators live in registers).
const ROWS: usize = 4;
/// Queries per rayon task.
const ROWS_PER_TASK: usize = 64;
/// Panels scanned by all of a task's queries before moving on: 64 × 16 candidates × 132 B
/// ≈ 135 KiB, so a block stays in L2 while the task's 64 queries pass over it.
const PANELS_PER_BLOCK: usize = 64;

type Histogram = [f32; FPFH_BINS];
/// `LANES` candidate histograms, bin-major.
type Panel = [[f32; LANES]; FPFH_BINS];

/// For each of `queries`, the index of its nearest histogram in `candidates` (see the module
/// docs for ties and the empty case).
pub(crate) fn nearest_neighbours(queries: &[Histogram], candidates: &[Histogram]) -> Vec<usize> {
    let panels = pack(candidates);
    let kernel = Kernel::detect();
    let mut out = vec![0usize; queries.len()];
    out.par_chunks_mut(ROWS_PER_TASK).zip(queries.par_chunks(ROWS_PER_TASK)).for_each(|(out, queries)| {
        kernel.run(queries, &panels, out);
    });
    out
}

/// Candidates packed into panels; the tail of the last panel is `+∞`, whose distance to any
/// finite query is `+∞` and never wins the strict `<`.
fn pack(candidates: &[Histogram]) -> Vec<Panel> {
    candidates
        .chunks(LANES)
        .map(|chunk| {
            let mut panel = [[f32::INFINITY; LANES]; FPFH_BINS];
            for (lane, h) in chunk.iter().enumerate() {
                for (bin, &value) in h.iter().enumerate() {
                    panel[bin][lane] = value;
                }
            }
            panel
        })
        .collect()
}

/// Which compilation of [`scan_task`] this CPU runs (checked once per call).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kernel {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Kernel {
    fn detect() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return Kernel::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") {
                return Kernel::Avx2;
            }
        }
        Kernel::Portable
    }

    fn run(self, queries: &[Histogram], panels: &[Panel], out: &mut [usize]) {
        match self {
            Kernel::Portable => scan_task(queries, panels, out),
            // SAFETY: `detect` picks these only when the CPU reports the feature.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { scan_task_avx2(queries, panels, out) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { scan_task_avx512(queries, panels, out) },
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn scan_task_avx2(queries: &[Histogram], panels: &[Panel], out: &mut [usize]) {
    scan_task(queries, panels, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn scan_task_avx512(queries: &[Histogram], panels: &[Panel], out: &mut [usize]) {
    scan_task(queries, panels, out)
}

/// Per (query, lane): the smallest distance seen in that lane and its candidate index.
#[derive(Clone, Copy)]
struct LaneBest {
    distance: [[f32; LANES]; ROWS],
    index: [[u32; LANES]; ROWS],
}

/// The nearest candidate of each query of one task (at most `ROWS_PER_TASK` queries), blocked
/// over panels for cache reuse.
#[inline(always)]
fn scan_task(queries: &[Histogram], panels: &[Panel], out: &mut [usize]) {
    // Queries in groups of ROWS; the last group is padded with copies of its last query,
    // whose answers are dropped.
    let groups: Vec<[Histogram; ROWS]> =
        queries.chunks(ROWS).map(|chunk| std::array::from_fn(|r| chunk[r.min(chunk.len() - 1)])).collect();
    let mut best = vec![LaneBest { distance: [[f32::INFINITY; LANES]; ROWS], index: [[0; LANES]; ROWS] }; groups.len()];
    for (block_index, block) in panels.chunks(PANELS_PER_BLOCK).enumerate() {
        let first_panel = block_index * PANELS_PER_BLOCK;
        for (rows, best) in groups.iter().zip(best.iter_mut()) {
            scan_block(rows, block, first_panel, best);
        }
    }
    for (group, (best, out)) in best.iter().zip(out.chunks_mut(ROWS)).enumerate() {
        debug_assert!(group * ROWS < queries.len());
        for (r, out) in out.iter_mut().enumerate() {
            *out = reduce_lanes(&best.distance[r], &best.index[r]);
        }
    }
}

/// Scans `ROWS` queries against consecutive panels, the first being panel `first_panel`.
/// (Index loops over fixed-size arrays: the shape LLVM unrolls and vectorises.)
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn scan_block(rows: &[Histogram; ROWS], block: &[Panel], first_panel: usize, best: &mut LaneBest) {
    let lane_offsets: [u32; LANES] = std::array::from_fn(|l| l as u32);
    for (p, panel) in block.iter().enumerate() {
        let mut sum = [[0.0f32; LANES]; ROWS];
        // Bin 0 first, one add per bin: the scalar loop's order, so the same rounding.
        for bin in 0..FPFH_BINS {
            let g = &panel[bin];
            for r in 0..ROWS {
                let h = rows[r][bin];
                for l in 0..LANES {
                    let d = g[l] - h;
                    sum[r][l] += d * d;
                }
            }
        }
        // Branch-free selects on copies, so that LLVM keeps them as vector compares and blends.
        let base = ((first_panel + p) * LANES) as u32;
        for r in 0..ROWS {
            let (distance, index) = (best.distance[r], best.index[r]);
            let mut new_distance = [0.0f32; LANES];
            let mut new_index = [0u32; LANES];
            for l in 0..LANES {
                let closer = sum[r][l] < distance[l];
                new_distance[l] = if closer { sum[r][l] } else { distance[l] };
                new_index[l] = if closer { base + lane_offsets[l] } else { index[l] };
            }
            best.distance[r] = new_distance;
            best.index[r] = new_index;
        }
    }
}

/// The smallest of one query's lane minima; ties go to the smaller candidate index (each lane
/// already holds its first minimum), which makes the answer the scalar loop's first minimum.
fn reduce_lanes(distance: &[f32; LANES], index: &[u32; LANES]) -> usize {
    let mut best = (distance[0], index[0]);
    for l in 1..LANES {
        let (d, i) = (distance[l], index[l]);
        if d < best.0 || (d == best.0 && i < best.1) {
            best = (d, i);
        }
    }
    // A lane never holds NaN (it fails the strict `<`), and one that never saw a finite
    // distance holds (∞, 0): if no lane did, the answer is 0, as the scalar loop's.
    best.1 as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registration::test_clouds::{room_cloud, view_cloud};
    use crate::registration::{PointSet, fpfh};
    use cellflow_test_support::Rng as Noise;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    /// The matcher this module replaces: the test oracle.
    fn brute_force(queries: &[Histogram], candidates: &[Histogram]) -> Vec<usize> {
        queries
            .par_iter()
            .map(|h| {
                let mut best = (f32::INFINITY, 0);
                for (j, g) in candidates.iter().enumerate() {
                    let d: f32 = h.iter().zip(g).map(|(x, y)| (x - y) * (x - y)).sum();
                    if d < best.0 {
                        best = (d, j);
                    }
                }
                best.1
            })
            .collect()
    }

    fn random_histograms(noise: &mut Noise, n: usize) -> Vec<Histogram> {
        (0..n).map(|_| std::array::from_fn(|_| (noise.uniform() * 100.0) as f32)).collect()
    }

    fn every_kernel() -> Vec<Kernel> {
        let mut kernels = vec![Kernel::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                kernels.push(Kernel::Avx2);
            }
            if std::is_x86_feature_detected!("avx512f") {
                kernels.push(Kernel::Avx512);
            }
        }
        kernels
    }

    fn with_kernel(kernel: Kernel, queries: &[Histogram], candidates: &[Histogram]) -> Vec<usize> {
        let panels = pack(candidates);
        let mut out = vec![usize::MAX; queries.len()];
        for (out, queries) in out.chunks_mut(ROWS_PER_TASK).zip(queries.chunks(ROWS_PER_TASK)) {
            kernel.run(queries, &panels, out);
        }
        out
    }

    fn squared_distance(a: &Histogram, b: &Histogram) -> f64 {
        a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum()
    }

    /// Every kernel gives the oracle's indices exactly; and, in exact (f64) arithmetic, each
    /// answer is as near as the true nearest within f32 rounding.
    fn assert_matches_oracle(queries: &[Histogram], candidates: &[Histogram], what: &str) {
        let expected = brute_force(queries, candidates);
        for kernel in every_kernel() {
            let got = with_kernel(kernel, queries, candidates);
            assert_eq!(got.len(), queries.len(), "{what}, {kernel:?}");
            for (i, (&g, &e)) in got.iter().zip(&expected).enumerate() {
                assert_eq!(g, e, "{what}, {kernel:?}: query {i}");
            }
        }
        assert_eq!(nearest_neighbours(queries, candidates), expected, "{what}, dispatched");
        for (q, &j) in queries.iter().zip(&expected).take(200) {
            let exact_min = candidates.iter().map(|c| squared_distance(q, c)).fold(f64::INFINITY, f64::min);
            let got = squared_distance(q, &candidates[j]);
            assert!(got <= exact_min * (1.0 + 1e-5) + 1e-9, "{what}: {got} vs exact minimum {exact_min}");
        }
    }

    #[test]
    fn random_features_of_uneven_sizes_match_the_brute_force_exactly() {
        let mut noise = Noise(7);
        for (n, m) in [(1, 1), (3, 17), (64, 16), (65, 15), (130, 1000), (257, 33), (1000, 130)] {
            let (q, c) = (random_histograms(&mut noise, n), random_histograms(&mut noise, m));
            assert_matches_oracle(&q, &c, &format!("random {n} x {m}"));
        }
    }

    #[test]
    fn ties_go_to_the_first_candidate() {
        let mut noise = Noise(3);
        let base = random_histograms(&mut noise, 40);
        // Every candidate appears three times, the copies spread over lanes and panels.
        let candidates: Vec<Histogram> = base.iter().chain(&base).chain(&base).copied().collect();
        let got = nearest_neighbours(&base, &candidates);
        assert_eq!(got, (0..base.len()).collect::<Vec<_>>());
        assert_matches_oracle(&base, &candidates, "tripled candidates");
        // All candidates identical: every query gets index 0.
        let same = vec![base[5]; 50];
        assert_eq!(nearest_neighbours(&base[..9], &same), vec![0; 9]);
    }

    #[test]
    fn tiny_and_empty_sets_do_not_panic() {
        let mut noise = Noise(11);
        let some = random_histograms(&mut noise, 5);
        assert!(nearest_neighbours(&[], &some).is_empty());
        assert!(nearest_neighbours(&[], &[]).is_empty());
        // No candidates: index 0 for every query, as the scalar loop answered (callers check
        // for empty clouds before matching).
        assert_eq!(nearest_neighbours(&some, &[]), vec![0; 5]);
        for n in 0..3 {
            for m in 1..3 {
                assert_matches_oracle(&some[..n], &some[..m], &format!("{n} x {m}"));
            }
        }
    }

    #[test]
    fn non_finite_features_answer_as_the_scalar_loop() {
        let mut noise = Noise(5);
        let mut q = random_histograms(&mut noise, 6);
        let mut c = random_histograms(&mut noise, 20);
        q[1][4] = f32::NAN;
        q[2] = [f32::MAX; FPFH_BINS];
        c[3][0] = f32::NAN;
        c[17] = [f32::INFINITY; FPFH_BINS];
        let expected = brute_force(&q, &c);
        for kernel in every_kernel() {
            assert_eq!(with_kernel(kernel, &q, &c), expected, "{kernel:?}");
        }
    }

    fn motion() -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(0.1, -0.05, 0.05), UnitQuaternion::from_euler_angles(0.05, 0.2, -0.03))
    }

    #[test]
    #[cfg_attr(debug_assertions, ignore = "a minute unoptimised; run with --release")]
    fn real_fpfh_features_of_two_views_match_the_brute_force_exactly() {
        let voxel = 0.05;
        let (a, b) = (room_cloud(voxel), view_cloud(&motion(), voxel));
        let (fa, fb) = (fpfh(&a, 5.0 * voxel, 100).unwrap(), fpfh(&b, 5.0 * voxel, 100).unwrap());
        assert!(fa.histograms.len() > 100 && fb.histograms.len() > 100);
        assert_matches_oracle(&fa.histograms, &fb.histograms, "view a -> b");
        assert_matches_oracle(&fb.histograms, &fa.histograms, "view b -> a");
        // Uneven: a finer cloud against a coarser one.
        let fine = room_cloud(0.03);
        let ff = fpfh(&fine, 0.15, 100).unwrap();
        assert_matches_oracle(&ff.histograms, &fb.histograms, "fine -> coarse");
        assert_matches_oracle(&fb.histograms, &ff.histograms, "coarse -> fine");
        // The public entry point is this matcher.
        assert_eq!(fa.nearest_in(&fb), brute_force(&fa.histograms, &fb.histograms));
    }

    /// Coarse views, so that it runs unoptimised too; clouds with 1 and 2 points get all-zero
    /// histograms (no neighbours): matching them is still defined.
    #[test]
    fn features_of_coarse_views_and_of_one_and_two_point_clouds_match() {
        let big = room_cloud(0.08);
        let fbig = fpfh(&big, 0.4, 100).unwrap();
        let other = fpfh(&view_cloud(&motion(), 0.1), 0.5, 100).unwrap();
        assert_matches_oracle(&fbig.histograms, &other.histograms, "coarse views a -> b");
        assert_matches_oracle(&other.histograms, &fbig.histograms, "coarse views b -> a");
        for n in 1..=2 {
            let small = PointSet {
                points: big.points[..n].to_vec(),
                normals: big.normals[..n].to_vec(),
                ..PointSet::default()
            };
            let fs = fpfh(&small, 0.4, 100).unwrap();
            assert_matches_oracle(&fs.histograms, &fbig.histograms, &format!("{n} points -> room"));
            assert_matches_oracle(&fbig.histograms, &fs.histograms, &format!("room -> {n} points"));
        }
    }

    /// Run with `cargo test --release -p cellflow-recon feature_match_timing -- --ignored --nocapture`.
    #[test]
    #[ignore = "timing, for docs/benchmarks.md"]
    fn feature_match_timing() {
        use crate::test_views::{camera, render};
        let cloud_of = |pose: &Isometry3<f64>, voxel: f64| {
            let view = render(camera(640, 480), pose);
            let full = PointSet::from_observation(&view.observation(), 0.3, 3.0).unwrap();
            let mut cloud = full.voxel_down_sample(voxel);
            cloud.estimate_normals(2.0 * voxel, 30, &nalgebra::Point3::origin());
            fpfh(&cloud, 5.0 * voxel, 100).unwrap()
        };
        // The best of `rounds` (the machine is shared), and the answer.
        let time = |f: &mut dyn FnMut() -> Vec<usize>, rounds: usize| {
            let mut answer = Vec::new();
            let mut best = f64::INFINITY;
            for _ in 0..rounds {
                let start = std::time::Instant::now();
                answer = std::hint::black_box(f());
                best = best.min(start.elapsed().as_secs_f64() * 1e3);
            }
            (best, answer)
        };
        eprintln!("kernel: {:?}, {} rayon threads", Kernel::detect(), rayon::current_num_threads());
        for (voxel, rounds) in [(0.05, 5), (0.017, 1)] {
            let (a, b) = (cloud_of(&Isometry3::identity(), voxel), cloud_of(&motion(), voxel));
            let (qa, qb) = (&a.histograms, &b.histograms);
            let (old, expected) = time(&mut || brute_force(qa, qb), rounds);
            let (new, got) = time(&mut || nearest_neighbours(qa, qb), rounds * 4);
            assert_eq!(got, expected);
            let (one, _) = time(&mut || with_kernel(Kernel::detect(), qa, qb), rounds * 4);
            eprintln!(
                "640x480 views at {voxel} m, {} x {} features: brute force {old:.1} ms, new {new:.2} ms ({:.0}x); \
                 new on one thread {one:.2} ms",
                qa.len(),
                qb.len(),
                old / new
            );
            if rounds > 1 {
                let (port, _) = time(&mut || with_kernel(Kernel::Portable, qa, qb), rounds);
                eprintln!("  portable kernel (no AVX), one thread: {port:.1} ms");
            }
        }
    }
}
