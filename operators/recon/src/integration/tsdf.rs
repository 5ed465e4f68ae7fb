//! The sparse semantic TSDF volume (thesis §4.2.2, eqs. 4.4–4.9) and its integration.
//!
//! **Convention: Open3D legacy (`ScalableTSDFVolume` / `UniformTSDFVolume`)**, so values can be
//! compared with Open3D 0.19. With `origin` o, voxel size s and truncation τ:
//!
//! - voxel i = (i, j, k) has its centre at `o + (i + 0.5) s` (world frame, metres);
//! - `p = camera_from_world · centre` (eq. 4.4 inverted); voxels with `p.z <= 0` are skipped;
//! - nearest pixel with +0.5 rounding (eq. 4.5): `u_f = p.x·fx / p.z + cx + 0.5`,
//!   `v_f = p.y·fy / p.z + cy + 0.5`; skipped unless `0.0001 <= u_f < width − 0.0001` and the
//!   same for v; then `u = ⌊u_f⌋`, `v = ⌊v_f⌋`;
//! - `d = D(u, v)` in metres; skipped if `d <= 0` (no data, or outside [depth_min, depth_max));
//! - SDF along the ray (eq. 4.6 scaled to a distance): `sdf = (d − p.z) · m(u, v)` with
//!   `m(u, v) = sqrt(((u − cx)/fx)² + ((v − cy)/fy)² + 1)`;
//! - only if `sdf > −τ`: `tsdf = min(1, sdf / τ)` (eq. 4.7; never below −1 because of the test)
//!   and the weighted running average with weight 1 per observation (eq. 4.8):
//!   `tsdf ← (tsdf·w + tsdf_new) / (w + 1)`, `colour ← (colour·w + rgb) / (w + 1)`, `w ← w + 1`.
//!
//! The arithmetic is `f32` like Open3D's. Differences from Open3D, all deliberate: colour is
//! stored as rounded `u8` (Open3D keeps `f32`), the weight saturates at 65 535, depth below
//! `depth_min` is dropped (legacy Open3D has no lower bound: set `depth_min` to 0 to compare),
//! and blocks are allocated along each depth ray's truncation band rather than in a cube around
//! each point, so fewer far-from-surface blocks exist (those hold tsdf = 1 free space only).
//!
//! Labels (eq. 4.9): instead of averaging label colours, each voxel within the band
//! (`sdf < τ`, i.e. `tsdf < 1`) collects a vote for its pixel's class id in
//! [`LabelVotes`]; the palette colour is applied to the winning label at meshing time.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use super::label_votes::{LabelVotes, NO_LABEL};
use super::observation::{ColourPixels, Observation, ObservationError};
use super::voxel_block::{
    BLOCK_SIDE, BLOCK_VOXELS, BlockKey, GeometryBlock, LabelBlock, VoxelBlock, local_index, split_voxel_index,
};
use cellflow_schemas::Intrinsics;

/// Options of a [`Tsdf`]; set with the builder methods, then [`TsdfOptions::build`].
#[derive(Clone, Debug, PartialEq)]
pub struct TsdfOptions {
    /// Edge length of a voxel, metres (at least 0.1 mm). Default 3/512 m ≈ 5.86 mm: Open3D's reconstruction system
    /// integrates a 3 m cube at 512³. The thesis' 0.05 m leaves holes with a 0.04 m truncation.
    pub voxel_size: f64,
    /// Truncation distance τ, metres (eq. 4.7), at most 256 voxels. Default 0.04 m (the thesis' `tsdf_trunc`).
    pub truncation: f64,
    /// Depth below this is no data, metres. Default 0.3 m.
    pub depth_min: f64,
    /// Depth at or beyond this is no data, metres (Open3D's `depth_trunc`). Default 3.0 m.
    pub depth_max: f64,
    /// World position of the voxel lattice origin, metres: voxel i's centre is
    /// `origin + (i + 0.5)·voxel_size`. Default 0 (as `ScalableTSDFVolume`).
    pub origin: [f64; 3],
    /// A class id in label images that means "unlabelled" besides [`NO_LABEL`]. Default none.
    pub ignore_label: Option<u16>,
    /// Visit every allocated block in every integration, not only the blocks of the frame's
    /// truncation band. Slower; but then each allocated voxel receives exactly the updates a
    /// dense Open3D `UniformTSDFVolume` gives it (for voxel-by-voxel comparisons). Default false.
    pub update_all_blocks: bool,
}

impl Default for TsdfOptions {
    fn default() -> TsdfOptions {
        TsdfOptions {
            voxel_size: 3.0 / 512.0,
            truncation: 0.04,
            depth_min: 0.3,
            depth_max: 3.0,
            origin: [0.0; 3],
            ignore_label: None,
            update_all_blocks: false,
        }
    }
}

/// An option outside its valid range.
#[derive(Debug, thiserror::Error)]
#[error("TSDF option `{name}` = {value} is invalid: {reason}")]
pub struct TsdfOptionsError {
    pub name: &'static str,
    pub value: String,
    pub reason: &'static str,
}

impl TsdfOptions {
    pub fn new() -> TsdfOptions {
        TsdfOptions::default()
    }
    /// Voxel edge length, metres.
    pub fn voxel_size(mut self, metres: f64) -> TsdfOptions {
        self.voxel_size = metres;
        self
    }
    /// Truncation distance, metres.
    pub fn truncation(mut self, metres: f64) -> TsdfOptions {
        self.truncation = metres;
        self
    }
    /// Usable depth range [min, max), metres.
    pub fn depth_range(mut self, min_metres: f64, max_metres: f64) -> TsdfOptions {
        self.depth_min = min_metres;
        self.depth_max = max_metres;
        self
    }
    /// Lattice origin, metres.
    pub fn origin(mut self, origin: [f64; 3]) -> TsdfOptions {
        self.origin = origin;
        self
    }
    /// A class id to treat as unlabelled.
    pub fn ignore_label(mut self, label: Option<u16>) -> TsdfOptions {
        self.ignore_label = label;
        self
    }

    /// See [`TsdfOptions::update_all_blocks`](#structfield.update_all_blocks).
    pub fn update_all_blocks(mut self, all: bool) -> TsdfOptions {
        self.update_all_blocks = all;
        self
    }

    /// Checks the options and makes an empty volume.
    pub fn build(self) -> Result<Tsdf, TsdfOptionsError> {
        let bad = |name, value: f64, reason| Err(TsdfOptionsError { name, value: value.to_string(), reason });
        if !(self.voxel_size.is_finite() && self.voxel_size >= MIN_VOXEL_SIZE) {
            return bad("voxel_size", self.voxel_size, "must be a number of metres of at least 0.0001");
        }
        if !(self.truncation.is_finite() && self.truncation > 0.0) {
            return bad("truncation", self.truncation, "must be a positive number of metres");
        }
        if self.truncation > MAX_TRUNCATION_VOXELS * self.voxel_size {
            // Each depth pixel allocates blocks along ±τ; beyond this a frame would allocate
            // millions of blocks.
            return bad("truncation", self.truncation, "must be at most 256 voxels");
        }
        if !(self.depth_min.is_finite() && self.depth_min >= 0.0) {
            return bad("depth_min", self.depth_min, "must be a non-negative number of metres");
        }
        if self.depth_max.partial_cmp(&self.depth_min) != Some(std::cmp::Ordering::Greater) {
            return bad("depth_max", self.depth_max, "must be greater than depth_min");
        }
        if let Some(o) = self.origin.iter().find(|o| !o.is_finite()) {
            return bad("origin", *o, "must be finite");
        }
        Ok(Tsdf { options: self, blocks: Vec::new(), index: BlockIndex::default(), integrations: 0, scratch: None })
    }
}

/// Smallest voxel edge accepted, metres.
const MIN_VOXEL_SIZE: f64 = 1e-4;
/// Largest truncation accepted, in voxels.
const MAX_TRUNCATION_VOXELS: f64 = 256.0;

/// What one integration did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IntegrationStats {
    /// Depth pixels with usable depth.
    pub valid_pixels: usize,
    /// Blocks whose voxels were visited (allocated or not before this frame).
    pub blocks_touched: usize,
    /// Blocks newly allocated by this frame.
    pub blocks_allocated: usize,
}

/// Why [`Tsdf::integrate`] refused an observation. The volume is unchanged in every case.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IntegrateError {
    /// The observation itself is malformed (sizes, scale, pose, intrinsics).
    #[error(transparent)]
    Observation(#[from] ObservationError),
    /// No pixel has depth inside [depth_min, depth_max): an all-zero or all-NaN frame.
    #[error("no depth pixel lies in [{depth_min}, {depth_max}) m; the frame adds nothing")]
    NoValidDepth { depth_min: f64, depth_max: f64 },
}

/// One voxel as stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Voxel {
    /// Normalised truncated signed distance in [-1, 1] (multiply by the truncation for metres).
    pub tsdf: f32,
    /// Number of observations (0 = never observed).
    pub weight: u16,
    pub colour: [u8; 3],
    /// Label evidence; [`LabelVotes::EMPTY`] when none.
    pub votes: LabelVotes,
}

impl Voxel {
    /// The winning label (eq. 4.9's class), if any vote reached this voxel.
    pub fn label(&self) -> Option<u16> {
        self.votes.winner()
    }
}

/// A sparse TSDF: 8³-voxel blocks in a hash map, allocated on demand. See the module docs for
/// the integration convention and `voxel_block.rs` for the memory layout.
pub struct Tsdf {
    options: TsdfOptions,
    blocks: Vec<VoxelBlock>,
    index: BlockIndex,
    integrations: u32,
    /// Per-frame buffers kept between frames: the ray-length multiplier image of the last
    /// intrinsics and the depth in metres.
    scratch: Option<FrameScratch>,
}

struct FrameScratch {
    intrinsics: Intrinsics,
    multiplier: Vec<f32>,
    depth: Vec<f32>,
}

/// Block keys are packed into one u64 (21 bits per axis), so the map hashes one word.
type BlockIndex = HashMap<u64, u32, BuildHasherDefault<PackedKeyHasher>>;

const KEY_BITS: u32 = 21;
const KEY_BIAS: i64 = 1 << (KEY_BITS - 1);

/// The packed form of a block key; `None` beyond ±2²⁰ blocks per axis (±49 km at 5.86 mm).
fn pack_key(key: BlockKey) -> Option<u64> {
    let mut packed = 0u64;
    for (axis, &k) in key.iter().enumerate() {
        let biased = k as i64 + KEY_BIAS;
        if !(0..(1 << KEY_BITS)).contains(&biased) {
            return None;
        }
        packed |= (biased as u64) << (KEY_BITS * axis as u32);
    }
    Some(packed)
}

/// A multiply–xorshift mix of one u64: the keys are already well spread integers, they only
/// need their high and low bits mixed for hashbrown's control bytes.
#[derive(Default)]
pub struct PackedKeyHasher(u64);

impl Hasher for PackedKeyHasher {
    fn finish(&self) -> u64 {
        let x = self.0.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        x ^ (x >> 29)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = self.0.rotate_left(8) ^ b as u64;
        }
    }
    fn write_u64(&mut self, n: u64) {
        self.0 ^= n;
    }
}

/// Side of the pixel tiles that select blocks, pixels.
const TILE: usize = 4;
/// Largest depth range (m) inside a tile that is still treated as one surface.
const TILE_DEPTH_SPAN: f64 = 0.25;

/// Selects the blocks that meet the bounding box of a pixel rectangle's frustum segment.
struct FrustumBlocks {
    rotation: nalgebra::Matrix3<f64>,
    /// Camera position relative to the lattice origin.
    translation: Vector3<f64>,
    inv_block_len: f64,
    intrinsics: Intrinsics,
}

impl FrustumBlocks {
    /// The first and last block (inclusive) of the bounding box of pixels `u0..u1` × `v0..v1`
    /// between depths `near..far` (m); `None` beyond the key space (nothing there can be stored).
    fn block_box(&self, [u0, u1, v0, v1]: [usize; 4], near: f64, far: f64) -> Option<BlockBox> {
        let k = &self.intrinsics;
        let near = near.max(1e-3);
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for u in [u0 as f64 - 0.5, u1 as f64 - 0.5] {
            for v in [v0 as f64 - 0.5, v1 as f64 - 0.5] {
                let ray = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
                let direction = self.rotation * ray;
                for depth in [near, far] {
                    let p = direction * depth + self.translation;
                    for a in 0..3 {
                        lo[a] = lo[a].min(p[a]);
                        hi[a] = hi[a].max(p[a]);
                    }
                }
            }
        }
        let first = lo.map(|x| (x * self.inv_block_len).floor());
        let last = hi.map(|x| (x * self.inv_block_len).floor());
        // Inside pack_key's range, so every key of the box packs.
        let range = -(KEY_BIAS as f64)..=(KEY_BIAS - 1) as f64;
        if !first.iter().chain(&last).all(|x| range.contains(x)) {
            return None;
        }
        Some(BlockBox { first: first.map(|x| x as i32), last: last.map(|x| x as i32) })
    }
}

/// An inclusive box of block keys.
#[derive(Clone, Copy, Debug)]
struct BlockBox {
    first: BlockKey,
    last: BlockKey,
}

/// Largest number of cells of the dense mark grid that deduplicates a frame's block boxes
/// (16 Mi bytes); a frame whose boxes span more is deduplicated by sorting instead.
const MAX_MARK_CELLS: usize = 1 << 24;

/// The distinct keys of `boxes`, ordered by z, then y, then x, so the result (and so the slot
/// order of new blocks) does not depend on thread timing.
fn distinct_keys(boxes: &[BlockBox]) -> Vec<BlockKey> {
    let Some(first) = boxes.first() else { return Vec::new() };
    let (mut lo, mut hi) = (first.first, first.last);
    for b in boxes {
        for a in 0..3 {
            lo[a] = lo[a].min(b.first[a]);
            hi[a] = hi[a].max(b.last[a]);
        }
    }
    let size = [0, 1, 2].map(|a| (hi[a] as i64 - lo[a] as i64 + 1) as usize);
    let cells = size[0].checked_mul(size[1]).and_then(|c| c.checked_mul(size[2]));
    match cells {
        // Neighbouring tiles share most of their blocks: marking a dense grid costs one byte
        // write per (duplicate) key, where sorting the duplicates cost most of the selection.
        Some(cells) if cells <= MAX_MARK_CELLS => {
            let mut marks = vec![false; cells];
            for b in boxes {
                for z in b.first[2]..=b.last[2] {
                    for y in b.first[1]..=b.last[1] {
                        let row = ((z - lo[2]) as usize * size[1] + (y - lo[1]) as usize) * size[0];
                        let (x0, x1) = ((b.first[0] - lo[0]) as usize, (b.last[0] - lo[0]) as usize);
                        marks[row + x0..=row + x1].fill(true);
                    }
                }
            }
            let mut keys = Vec::new();
            for (cell, _) in marks.iter().enumerate().filter(|(_, m)| **m) {
                let (x, y, z) = (cell % size[0], cell / size[0] % size[1], cell / (size[0] * size[1]));
                keys.push([lo[0] + x as i32, lo[1] + y as i32, lo[2] + z as i32]);
            }
            keys
        }
        _ => {
            let mut keys: Vec<BlockKey> = boxes
                .iter()
                .flat_map(|b| {
                    (b.first[2]..=b.last[2]).flat_map(move |z| {
                        (b.first[1]..=b.last[1]).flat_map(move |y| (b.first[0]..=b.last[0]).map(move |x| [x, y, z]))
                    })
                })
                .collect();
            keys.sort_unstable_by_key(|k| [k[2], k[1], k[0]]);
            keys.dedup();
            keys
        }
    }
}

/// Estimated allocator bookkeeping per heap allocation (glibc malloc chunk header).
const ALLOCATION_OVERHEAD: usize = 16;

/// Everything the per-block kernel reads from one frame.
struct FrameView<'a> {
    width: usize,
    height: usize,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    depth: &'a [f32],
    multiplier: &'a [f32],
    observation: &'a Observation<'a>,
    truncation: f32,
    ignore_label: Option<u16>,
    /// The CPU runs AVX2 (checked once per frame).
    avx2: bool,
}

impl Tsdf {
    pub fn options(&self) -> &TsdfOptions {
        &self.options
    }

    /// Integrates one observation (eqs. 4.4–4.9). On error nothing is changed.
    pub fn integrate(&mut self, observation: &Observation<'_>) -> Result<IntegrationStats, IntegrateError> {
        observation.validate()?;
        let k = observation.intrinsics;
        let mut scratch = match self.scratch.take() {
            Some(s) if s.intrinsics == k => s,
            Some(s) => FrameScratch { intrinsics: k, multiplier: ray_multiplier(&k), depth: s.depth },
            None => FrameScratch { intrinsics: k, multiplier: ray_multiplier(&k), depth: Vec::new() },
        };
        observation.depth_metres(self.options.depth_min as f32, self.options.depth_max as f32, &mut scratch.depth);
        scratch.depth.push(0.0); // the padding pixel of `integrate_block`: no data
        let valid_pixels = scratch.depth.par_iter().filter(|&&d| d > 0.0).count();
        if valid_pixels == 0 {
            self.scratch = Some(scratch);
            return Err(IntegrateError::NoValidDepth {
                depth_min: self.options.depth_min,
                depth_max: self.options.depth_max,
            });
        }

        let keys = self.blocks_in_truncation_band(observation, &scratch);
        self.integrations = self.integrations.wrapping_add(1).max(1);
        let stamp = self.integrations;
        let mut blocks_allocated = 0;
        for key in &keys {
            let Some(packed) = pack_key(*key) else { continue }; // never: boxes are inside the key space
            let next = self.blocks.len() as u32;
            let slot = *self.index.entry(packed).or_insert(next);
            if slot == next {
                self.blocks.push(VoxelBlock::new(*key));
                blocks_allocated += 1;
            }
            self.blocks[slot as usize].touched_by = stamp;
        }
        if self.options.update_all_blocks {
            self.blocks.iter_mut().for_each(|b| b.touched_by = stamp);
        }

        let frame = FrameView {
            width: k.width as usize,
            height: k.height as usize,
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
            depth: &scratch.depth,
            multiplier: &scratch.multiplier,
            observation,
            truncation: self.options.truncation as f32,
            ignore_label: self.options.ignore_label,
            avx2: cpu_has_avx2(),
        };
        let camera_from_world = observation.world_from_camera.inverse();
        let (voxel_size, origin) = (self.options.voxel_size, Vector3::from(self.options.origin));
        let touched: Vec<&mut VoxelBlock> = self.blocks.iter_mut().filter(|b| b.touched_by == stamp).collect();
        let blocks_touched = touched.len();
        touched.into_par_iter().for_each(|block| {
            let first = Vector3::from(block.key.map(|k| (k as f64 * BLOCK_SIDE as f64 + 0.5) * voxel_size));
            let base = camera_from_world * Point3::from(origin + first);
            let steps = camera_from_world.rotation.to_rotation_matrix().into_inner() * voxel_size;
            integrate_block(block, &frame, base.coords.cast::<f32>(), steps.cast::<f32>());
        });
        self.scratch = Some(scratch);
        Ok(IntegrationStats { valid_pixels, blocks_touched, blocks_allocated })
    }

    /// Keys of every block that may hold a voxel with |sdf| < τ for this frame.
    ///
    /// The image is cut into 4 × 4-pixel tiles. Pixel u covers projected coordinates
    /// [u − 0.5, u + 0.5) (the +0.5 rounding), so every voxel that projects into a tile and lies
    /// within τ of one of its depths is inside the tile's frustum between depths
    /// `min d − τ` and `max d + τ` (|sdf| < τ and m ≥ 1 give |d − z| < τ). The blocks meeting the
    /// bounding box of that frustum segment are selected. A tile whose depths span more than
    /// [`TILE_DEPTH_SPAN`] (a depth edge) is handled pixel by pixel instead, so the free space
    /// between a foreground and a background gets no blocks.
    fn blocks_in_truncation_band(&self, observation: &Observation<'_>, scratch: &FrameScratch) -> Vec<BlockKey> {
        let k = observation.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let frustum = FrustumBlocks {
            rotation: observation.world_from_camera.rotation.to_rotation_matrix().into_inner(),
            translation: observation.world_from_camera.translation.vector - Vector3::from(self.options.origin),
            inv_block_len: 1.0 / (self.options.voxel_size * BLOCK_SIDE as f64),
            intrinsics: k,
        };
        let truncation = self.options.truncation;
        let boxes: Vec<BlockBox> = (0..h.div_ceil(TILE))
            .into_par_iter()
            .flat_map_iter(|tile_row| {
                let mut local = Vec::new();
                let (v0, v1) = (tile_row * TILE, ((tile_row + 1) * TILE).min(h));
                for u0 in (0..w).step_by(TILE) {
                    let u1 = (u0 + TILE).min(w);
                    // Depths are finite and ≥ 0 here (0 = no data); branch-free min / max.
                    let (mut near, mut far) = (f32::INFINITY, 0.0f32);
                    for v in v0..v1 {
                        for &d in &scratch.depth[v * w + u0..v * w + u1] {
                            near = near.min(if d > 0.0 { d } else { f32::INFINITY });
                            far = far.max(d);
                        }
                    }
                    if far == 0.0 {
                        continue;
                    }
                    let (near, far) = (near as f64, far as f64);
                    if far - near <= TILE_DEPTH_SPAN {
                        local.extend(frustum.block_box([u0, u1, v0, v1], near - truncation, far + truncation));
                        continue;
                    }
                    for v in v0..v1 {
                        for u in u0..u1 {
                            let d = scratch.depth[v * w + u] as f64;
                            if d > 0.0 {
                                local.extend(frustum.block_box([u, u + 1, v, v + 1], d - truncation, d + truncation));
                            }
                        }
                    }
                }
                local
            })
            .collect();
        distinct_keys(&boxes)
    }

    /// The voxel at global index `index`, if its block is allocated.
    pub fn voxel(&self, index: [i32; 3]) -> Option<Voxel> {
        let (key, local) = split_voxel_index(index);
        let block = &self.blocks[*self.index.get(&pack_key(key)?)? as usize];
        Some(voxel_of(block, local))
    }

    /// Writes one voxel directly (allocating its block): for loading a volume computed
    /// elsewhere and for tests of the mesher.
    pub fn write_voxel(&mut self, index: [i32; 3], voxel: Voxel) -> Result<(), TsdfOptionsError> {
        let (key, local) = split_voxel_index(index);
        let packed = pack_key(key).ok_or(TsdfOptionsError {
            name: "voxel index",
            value: format!("{index:?}"),
            reason: "lies beyond ±2^20 blocks per axis",
        })?;
        let next = self.blocks.len() as u32;
        let slot = *self.index.entry(packed).or_insert(next) as usize;
        if slot == next as usize {
            self.blocks.push(VoxelBlock::new(key));
        }
        let block = &mut self.blocks[slot];
        block.geometry.tsdf[local] = voxel.tsdf;
        block.geometry.weight[local] = voxel.weight;
        block.geometry.colour[local] = voxel.colour;
        if voxel.votes != LabelVotes::EMPTY || block.labels.is_some() {
            block.labels.get_or_insert_with(LabelBlock::empty).votes[local] = voxel.votes;
        }
        Ok(())
    }

    /// World position (m) of the centre of voxel `index`.
    pub fn voxel_centre(&self, index: [i32; 3]) -> Point3<f64> {
        let o = self.options.origin;
        let s = self.options.voxel_size;
        Point3::new(
            o[0] + (index[0] as f64 + 0.5) * s,
            o[1] + (index[1] as f64 + 0.5) * s,
            o[2] + (index[2] as f64 + 0.5) * s,
        )
    }

    /// Index of the voxel whose cell (centre ± half a voxel) contains `point`.
    pub fn voxel_index_at(&self, point: &Point3<f64>) -> [i32; 3] {
        let o = self.options.origin;
        let s = self.options.voxel_size;
        [0, 1, 2].map(|a| ((point[a] - o[a]) / s).floor() as i32)
    }

    /// Every allocated voxel with its global index, in block order.
    pub fn voxels(&self) -> impl Iterator<Item = ([i32; 3], Voxel)> + '_ {
        self.blocks.iter().flat_map(|block| {
            let base = block.key.map(|k| k * BLOCK_SIDE as i32);
            (0..BLOCK_VOXELS).map(move |local| {
                let (x, y, z) =
                    (local % BLOCK_SIDE, local / BLOCK_SIDE % BLOCK_SIDE, local / (BLOCK_SIDE * BLOCK_SIDE));
                ([base[0] + x as i32, base[1] + y as i32, base[2] + z as i32], voxel_of(block, local))
            })
        })
    }

    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Allocated voxels (512 per block, observed or not).
    pub fn voxel_count(&self) -> usize {
        self.blocks.len() * BLOCK_VOXELS
    }

    /// Heap bytes the volume holds: block payloads (with an estimated 16 B allocator header
    /// each), the block table at its capacity and the hash map at its bucket count (16 B per
    /// entry plus 1 control byte). Per-frame scratch images are not counted.
    pub fn memory_bytes(&self) -> usize {
        let label_blocks = self.blocks.iter().filter(|b| b.labels.is_some()).count();
        let buckets = if self.index.capacity() == 0 { 0 } else { (self.index.capacity() * 8 / 7).next_power_of_two() };
        self.blocks.capacity() * size_of::<VoxelBlock>()
            + self.blocks.len() * (size_of::<GeometryBlock>() + ALLOCATION_OVERHEAD)
            + label_blocks * (size_of::<LabelBlock>() + ALLOCATION_OVERHEAD)
            + buckets * (size_of::<(u64, u32)>() + 1)
    }

    /// [`Tsdf::memory_bytes`] per allocated voxel; 0 for an empty volume.
    pub fn bytes_per_voxel(&self) -> f64 {
        if self.blocks.is_empty() { 0.0 } else { self.memory_bytes() as f64 / self.voxel_count() as f64 }
    }

    pub(crate) fn blocks(&self) -> &[VoxelBlock] {
        &self.blocks
    }

    /// Slot in [`Tsdf::blocks`] of the block with `key`.
    pub(crate) fn block_slot(&self, key: BlockKey) -> Option<u32> {
        self.index.get(&pack_key(key)?).copied()
    }
}

fn voxel_of(block: &VoxelBlock, local: usize) -> Voxel {
    Voxel {
        tsdf: block.geometry.tsdf[local],
        weight: block.geometry.weight[local],
        colour: block.geometry.colour[local],
        votes: block.labels.as_ref().map_or(LabelVotes::EMPTY, |l| l.votes[local]),
    }
}

fn cpu_has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Open3D's depth-to-ray-distance multiplier, computed the same way in `f32`:
/// `sqrt(((u − cx)/fx)² + ((v − cy)/fy)² + 1)` at integer pixel (u, v), plus one padding
/// entry after the last pixel.
fn ray_multiplier(k: &Intrinsics) -> Vec<f32> {
    let (inv_fx, inv_fy) = (1.0 / k.fx as f32, 1.0 / k.fy as f32);
    let (cx, cy) = (k.cx as f32, k.cy as f32);
    let xs: Vec<f32> = (0..k.width).map(|u| (u as f32 - cx) * inv_fx).collect();
    let mut out = Vec::with_capacity(k.width as usize * k.height as usize);
    for v in 0..k.height {
        let y = (v as f32 - cy) * inv_fy;
        out.extend(xs.iter().map(|x| (x * x + y * y + 1.0).sqrt()));
    }
    out.push(0.0); // the padding pixel of `integrate_block`
    out
}

/// The per-voxel update of the module docs, for the 512 voxels of one block. `base` is the
/// camera-frame centre of the block's first voxel; `steps` has the camera-frame offsets of one
/// voxel along world x, y, z as columns.
///
/// This is the hot loop. Dispatches once per block to [`integrate_block_avx2`] when the CPU
/// has AVX2 (hand-written 8-lane intrinsics doing the same IEEE operations in the same order,
/// no FMA: results are bit-identical to the portable [`integrate_block_body`]).
fn integrate_block(block: &mut VoxelBlock, frame: &FrameView<'_>, base: Vector3<f32>, steps: nalgebra::Matrix3<f32>) {
    #[cfg(target_arch = "x86_64")]
    if frame.avx2 {
        // SAFETY: `frame.avx2` is only true when `is_x86_feature_detected!("avx2")` said so.
        unsafe { integrate_block_avx2(block, frame, base, steps) };
        return;
    }
    integrate_block_body(block, frame, base, steps)
}

/// [`integrate_block_body`] written with AVX2 intrinsics, one block row (8 voxels) per
/// vector: LLVM vectorises the portable body only 4 lanes wide and keeps the depth reads and
/// the running average scalar. Every lane performs the portable body's IEEE operations in the
/// same order (no FMA), so the two give bit-identical volumes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn integrate_block_avx2(
    block: &mut VoxelBlock,
    frame: &FrameView<'_>,
    base: Vector3<f32>,
    steps: nalgebra::Matrix3<f32>,
) {
    use std::arch::x86_64::*;
    let column = |c: usize| [steps[(0, c)], steps[(1, c)], steps[(2, c)]];
    let (sx, sy, sz) = (column(0), column(1), column(2));
    let base = [base.x, base.y, base.z];
    let safe_width = frame.width as f32 - 0.0001;
    let safe_height = frame.height as f32 - 0.0001;
    let truncation = frame.truncation;
    let inv_truncation = 1.0 / truncation;
    let outside = (frame.width * frame.height) as i32;
    let geometry = &mut *block.geometry;
    let colour = frame.observation.colour;
    let labels = frame.observation.labels;
    // The gathers below read `depth` and `multiplier` at indices in 0..=outside only.
    assert!(frame.depth.len() > outside as usize && frame.multiplier.len() > outside as usize);
    let xs = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
    let step_x = [0, 1, 2].map(|a| _mm256_mul_ps(_mm256_set1_ps(sx[a]), xs));
    let (fx, fy) = (_mm256_set1_ps(frame.fx), _mm256_set1_ps(frame.fy));
    let (cx, cy) = (_mm256_set1_ps(frame.cx), _mm256_set1_ps(frame.cy));
    let (half, zero, one) = (_mm256_set1_ps(0.5), _mm256_setzero_ps(), _mm256_set1_ps(1.0));
    let margin = _mm256_set1_ps(0.0001);
    let (safe_w, safe_h) = (_mm256_set1_ps(safe_width), _mm256_set1_ps(safe_height));
    let width = _mm256_set1_epi32(frame.width as i32);
    let outside_v = _mm256_set1_epi32(outside);
    let (neg_truncation, inv_truncation_v) = (_mm256_set1_ps(-truncation), _mm256_set1_ps(inv_truncation));
    for z in 0..BLOCK_SIDE {
        for y in 0..BLOCK_SIDE {
            let (yf, zf) = (y as f32, z as f32);
            let row: [f32; 3] = std::array::from_fn(|a| base[a] + sy[a] * yf + sz[a] * zf);
            // Phase 1: projection (eq. 4.5) and pixel index, as in the portable body.
            let px = _mm256_add_ps(_mm256_set1_ps(row[0]), step_x[0]);
            let py = _mm256_add_ps(_mm256_set1_ps(row[1]), step_x[1]);
            let pz = _mm256_add_ps(_mm256_set1_ps(row[2]), step_x[2]);
            let u_f = _mm256_add_ps(_mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(px, fx), pz), cx), half);
            let v_f = _mm256_add_ps(_mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(py, fy), pz), cy), half);
            // Ordered comparisons: false for NaN, like Rust's.
            let inside = _mm256_and_ps(
                _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(pz, zero), _mm256_cmp_ps::<_CMP_GE_OQ>(u_f, margin)),
                _mm256_and_ps(
                    _mm256_and_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(u_f, safe_w), _mm256_cmp_ps::<_CMP_GE_OQ>(v_f, margin)),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(v_f, safe_h),
                ),
            );
            // Inside lanes are already within [0, safe]; the clamp only keeps the others' casts
            // tame (their index is replaced by `outside`).
            let u = _mm256_cvttps_epi32(_mm256_min_ps(_mm256_max_ps(u_f, zero), safe_w));
            let v = _mm256_cvttps_epi32(_mm256_min_ps(_mm256_max_ps(v_f, zero), safe_h));
            let pixel = _mm256_add_epi32(_mm256_mullo_epi32(v, width), u);
            let pixel = _mm256_blendv_epi8(outside_v, pixel, _mm256_castps_si256(inside));
            // SAFETY: every index is `outside` or v·width + u with u < width, v < height, so in
            // 0..=outside, inside both slices (asserted above).
            let (d, m) = unsafe {
                (
                    _mm256_i32gather_ps::<4>(frame.depth.as_ptr(), pixel),
                    _mm256_i32gather_ps::<4>(frame.multiplier.as_ptr(), pixel),
                )
            };
            // Phase 2: SDF (eq. 4.6), truncation (eq. 4.7), running average (eq. 4.8).
            let sdf = _mm256_mul_ps(_mm256_sub_ps(d, pz), m);
            let ok =
                _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(d, zero), _mm256_cmp_ps::<_CMP_GT_OQ>(sdf, neg_truncation));
            // min_ps returns its second operand for NaN, as f32::min(NaN, 1) gives 1.
            let tsdf = _mm256_min_ps(_mm256_mul_ps(sdf, inv_truncation_v), one);
            let first = local_index(0, y, z);
            let tsdf_row: &mut [f32; BLOCK_SIDE] =
                (&mut geometry.tsdf[first..first + BLOCK_SIDE]).try_into().expect("a block row");
            let weight_row: &mut [u16; BLOCK_SIDE] =
                (&mut geometry.weight[first..first + BLOCK_SIDE]).try_into().expect("a block row");
            let old_weights = *weight_row;
            // SAFETY: 8 f32 / 8 u16 read and written through references to exactly that many.
            unsafe {
                let w16 = _mm_loadu_si128(weight_row.as_ptr().cast());
                let wf = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(w16));
                let old = _mm256_loadu_ps(tsdf_row.as_ptr());
                let averaged = _mm256_div_ps(_mm256_add_ps(_mm256_mul_ps(old, wf), tsdf), _mm256_add_ps(wf, one));
                _mm256_storeu_ps(tsdf_row.as_mut_ptr(), _mm256_blendv_ps(old, averaged, ok));
                let ok_i = _mm256_castps_si256(ok);
                let ok16 = _mm_packs_epi32(_mm256_castsi256_si128(ok_i), _mm256_extracti128_si256::<1>(ok_i));
                let added = _mm_adds_epu16(w16, _mm_and_si128(ok16, _mm_set1_epi16(1)));
                _mm_storeu_si128(weight_row.as_mut_ptr().cast(), added);
            }
            let updated = _mm256_movemask_ps(ok) as u32;
            if updated == 0 || (colour.is_none() && labels.is_none()) {
                continue;
            }
            // Phase 3: colour and label evidence of the updated lanes, as in the portable body.
            let mut pixels = [0i32; BLOCK_SIDE];
            let (mut ds, mut ms, mut zs) = ([0.0f32; BLOCK_SIDE], [0.0f32; BLOCK_SIDE], [0.0f32; BLOCK_SIDE]);
            // SAFETY: arrays of exactly 8 lanes.
            unsafe {
                _mm256_storeu_si256(pixels.as_mut_ptr().cast(), pixel);
                _mm256_storeu_ps(ds.as_mut_ptr(), d);
                _mm256_storeu_ps(ms.as_mut_ptr(), m);
                _mm256_storeu_ps(zs.as_mut_ptr(), pz);
            }
            let mut lanes = updated;
            while lanes != 0 {
                let x = lanes.trailing_zeros() as usize;
                lanes &= lanes - 1;
                let (pixel, i) = (pixels[x] as usize, first + x);
                if let Some(colour) = &colour {
                    // The three channels in one vector, each with the portable body's operations.
                    let [r, g, b] = colour.at(pixel);
                    let old = &mut geometry.colour[i];
                    let channels = |c: [u8; 3]| {
                        _mm_cvtepi32_ps(_mm_cvtepu8_epi32(_mm_cvtsi32_si128(i32::from_le_bytes([c[0], c[1], c[2], 0]))))
                    };
                    let w = _mm_set1_ps(old_weights[x] as f32);
                    let inv = _mm_div_ps(_mm_set1_ps(1.0), _mm_add_ps(w, _mm_set1_ps(1.0)));
                    let sum = _mm_add_ps(_mm_mul_ps(channels(*old), w), channels([r, g, b]));
                    // In [0, 256): the truncating conversion rounds to nearest after the + 0.5.
                    let new = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(sum, inv), _mm_set1_ps(0.5)));
                    let bytes = _mm_cvtsi128_si32(_mm_packus_epi16(_mm_packus_epi32(new, new), _mm_setzero_si128()));
                    let [nr, ng, nb, _] = bytes.to_le_bytes();
                    *old = [nr, ng, nb];
                }
                if let Some(labels) = labels {
                    let sdf = (ds[x] - zs[x]) * ms[x];
                    let label = labels[pixel];
                    if sdf * inv_truncation < 1.0 && label != NO_LABEL && Some(label) != frame.ignore_label {
                        block.labels.get_or_insert_with(LabelBlock::empty).votes[i].vote(label);
                    }
                }
            }
        }
    }
}

#[inline(always)]
fn integrate_block_body(
    block: &mut VoxelBlock,
    frame: &FrameView<'_>,
    base: Vector3<f32>,
    steps: nalgebra::Matrix3<f32>,
) {
    let column = |c: usize| [steps[(0, c)], steps[(1, c)], steps[(2, c)]];
    let (sx, sy, sz) = (column(0), column(1), column(2));
    let base = [base.x, base.y, base.z];
    let safe_width = frame.width as f32 - 0.0001;
    let safe_height = frame.height as f32 - 0.0001;
    let (fx, fy, cx, cy) = (frame.fx, frame.fy, frame.cx, frame.cy);
    let truncation = frame.truncation;
    let inv_truncation = 1.0 / truncation;
    let width = frame.width as u32;
    // Index of the padding pixel after the image: depth 0 there, so "outside the image" needs
    // no branch of its own.
    let outside = (frame.width * frame.height) as u32;
    let geometry = &mut *block.geometry;
    let colour = frame.observation.colour;
    let labels = frame.observation.labels;
    let (depth, multiplier) = (&frame.depth[..=outside as usize], &frame.multiplier[..=outside as usize]);
    let xs: [f32; BLOCK_SIDE] = std::array::from_fn(|x| x as f32);
    let outside_i = outside as i32;
    let width_i = width as i32;
    for z in 0..BLOCK_SIDE {
        for y in 0..BLOCK_SIDE {
            let (yf, zf) = (y as f32, z as f32);
            let row: [f32; 3] = std::array::from_fn(|a| base[a] + sy[a] * yf + sz[a] * zf);
            // Phase 1, branch-free over the row so it vectorises: projection (eq. 4.5, with
            // Open3D's +0.5 nearest-pixel rounding) and pixel index.
            let mut pixels = [outside_i; BLOCK_SIDE];
            let mut depths = [0.0f32; BLOCK_SIDE];
            for x in 0..BLOCK_SIDE {
                let (px, py, pz) = (row[0] + sx[0] * xs[x], row[1] + sx[1] * xs[x], row[2] + sx[2] * xs[x]);
                let u_f = px * fx / pz + cx + 0.5;
                let v_f = py * fy / pz + cy + 0.5;
                let inside = pz > 0.0 && u_f >= 0.0001 && u_f < safe_width && v_f >= 0.0001 && v_f < safe_height;
                // Clamped before the conversion so the (saturating) casts stay cheap and the
                // index stays in the image whatever `inside` says; i32, not u32: x86 converts
                // f32 to signed integers 8 lanes at a time, unsigned ones not at all.
                let (u, v) = (u_f.clamp(0.0, safe_width) as i32, v_f.clamp(0.0, safe_height) as i32);
                pixels[x] = if inside { v * width_i + u } else { outside_i };
                depths[x] = pz;
            }
            // The pixel reads (the only gather), apart so the arithmetic around them vectorises.
            let mut d = [0.0f32; BLOCK_SIDE];
            let mut m = [0.0f32; BLOCK_SIDE];
            for x in 0..BLOCK_SIDE {
                let pixel = (pixels[x] as u32).min(outside) as usize;
                d[x] = depth[pixel];
                m[x] = multiplier[pixel];
            }
            // Phase 2, also branch-free: SDF along the ray (eq. 4.6), truncation (eq. 4.7) and
            // the running average (eq. 4.8) of every voxel with data and sdf > −τ.
            let first = local_index(0, y, z);
            let row_of = first..first + BLOCK_SIDE;
            let tsdf_row: &mut [f32; BLOCK_SIDE] =
                (&mut geometry.tsdf[row_of.clone()]).try_into().expect("a block row");
            let weight_row: &mut [u16; BLOCK_SIDE] =
                (&mut geometry.weight[row_of.clone()]).try_into().expect("a block row");
            let old_weights = *weight_row;
            let mut valid = [false; BLOCK_SIDE];
            for x in 0..BLOCK_SIDE {
                let sdf = (d[x] - depths[x]) * m[x];
                let ok = d[x] > 0.0 && sdf > -truncation;
                let tsdf = (sdf * inv_truncation).min(1.0);
                let wf = old_weights[x] as f32;
                let averaged = (tsdf_row[x] * wf + tsdf) / (wf + 1.0);
                tsdf_row[x] = if ok { averaged } else { tsdf_row[x] };
                weight_row[x] = old_weights[x].saturating_add(ok as u16);
                valid[x] = ok;
            }
            let updated = valid.iter().enumerate().fold(0u32, |mask, (x, &ok)| mask | (ok as u32) << x);
            if updated == 0 {
                continue;
            }
            // Phase 3: colour (eq. 4.8 with the same weights), all lanes computed, only the
            // updated ones stored.
            if let Some(colour) = &colour {
                let mut rgb = [[0u8; 3]; BLOCK_SIDE];
                for x in 0..BLOCK_SIDE {
                    // Lanes that did not update may point at the padding pixel, which the colour
                    // image does not have.
                    let pixel = if valid[x] { pixels[x] as usize } else { 0 };
                    rgb[x] = match colour {
                        ColourPixels::Rgb8(p) => p[pixel],
                        ColourPixels::Mono8(p) => [p[pixel]; 3],
                    };
                }
                let colour_row: &mut [[u8; 3]; BLOCK_SIDE] =
                    (&mut geometry.colour[row_of]).try_into().expect("a block row");
                for x in 0..BLOCK_SIDE {
                    let w = old_weights[x] as f32;
                    let inv = 1.0 / (w + 1.0);
                    for c in 0..3 {
                        // + 0.5 then truncation rounds these values in [0, 256) to nearest
                        // (f32::round is a libm call on baseline x86-64); via i32, which
                        // converts without the saturation a u8 cast adds.
                        let old = colour_row[x][c];
                        let new = ((old as f32 * w + rgb[x][c] as f32) * inv + 0.5) as i32 as u8;
                        colour_row[x][c] = if valid[x] { new } else { old };
                    }
                }
            }
            // Label evidence of the updated voxels only.
            if let Some(labels) = labels {
                let mut lanes = updated;
                while lanes != 0 {
                    let x = lanes.trailing_zeros() as usize;
                    lanes &= lanes - 1;
                    let pixel = pixels[x] as usize;
                    // Inside the band (tsdf < 1, computed as in phase 2).
                    let sdf = (d[x] - depths[x]) * m[x];
                    let label = labels[pixel];
                    if sdf * inv_truncation < 1.0 && label != NO_LABEL && Some(label) != frame.ignore_label {
                        block.labels.get_or_insert_with(LabelBlock::empty).votes[first + x].vote(label);
                    }
                }
            }
        }
    }
}
