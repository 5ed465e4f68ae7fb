//! The storage unit of the sparse TSDF: a block of 8 × 8 × 8 voxels, allocated on demand.
//!
//! Layout per voxel (structure of arrays inside a block, so the integration loop streams
//! through contiguous `f32`s):
//!
//! | field | type | bytes | why |
//! |---|---|---|---|
//! | tsdf | `f32` | 4 | normalised, in [-1, 1]; `f32` so values match Open3D's `f32` arithmetic |
//! | weight | `u16` | 2 | observation count, saturating at 65 535 |
//! | colour | `[u8; 3]` | 3 | running average, rounded to nearest |
//! | label votes | [`LabelVotes`] | 6 | only in blocks that received a labelled observation |
//!
//! so 9 B per voxel for geometry + colour and 15 B with labels, plus the per-block header and
//! hash-map entry that [`crate::Tsdf::bytes_per_voxel`] adds.

use super::label_votes::LabelVotes;

/// Voxels along one edge of a block.
pub const BLOCK_SIDE: usize = 8;
/// Voxels in one block.
pub const BLOCK_VOXELS: usize = BLOCK_SIDE * BLOCK_SIDE * BLOCK_SIDE;

/// Integer block coordinates: block `k` holds global voxel indices `8k .. 8k + 7` on each axis.
pub type BlockKey = [i32; 3];

/// The block that holds global voxel index `voxel`, and the voxel's index inside it.
pub fn split_voxel_index(voxel: [i32; 3]) -> (BlockKey, usize) {
    let side = BLOCK_SIDE as i32;
    let key = voxel.map(|v| v.div_euclid(side));
    let [x, y, z] = voxel.map(|v| v.rem_euclid(side) as usize);
    (key, local_index(x, y, z))
}

/// Index inside a block of local voxel (x, y, z), each in `0..8`; x varies fastest.
#[inline]
pub fn local_index(x: usize, y: usize, z: usize) -> usize {
    x + BLOCK_SIDE * (y + BLOCK_SIDE * z)
}

/// Geometry and colour of the 512 voxels of one block (4 608 bytes, one allocation).
#[derive(Clone)]
pub struct GeometryBlock {
    pub tsdf: [f32; BLOCK_VOXELS],
    pub weight: [u16; BLOCK_VOXELS],
    pub colour: [[u8; 3]; BLOCK_VOXELS],
}

impl GeometryBlock {
    /// Unobserved voxels: tsdf 0, weight 0 (as Open3D initialises them), black.
    pub fn unobserved() -> Box<GeometryBlock> {
        Box::new(GeometryBlock { tsdf: [0.0; BLOCK_VOXELS], weight: [0; BLOCK_VOXELS], colour: [[0; 3]; BLOCK_VOXELS] })
    }
}

/// Label votes of the 512 voxels of one block (3 072 bytes), allocated on the first labelled
/// observation that reaches the block.
#[derive(Clone)]
pub struct LabelBlock {
    pub votes: [LabelVotes; BLOCK_VOXELS],
}

impl LabelBlock {
    pub fn empty() -> Box<LabelBlock> {
        Box::new(LabelBlock { votes: [LabelVotes::EMPTY; BLOCK_VOXELS] })
    }
}

/// One allocated block: where it is, its voxels, and the frame that last touched it.
pub struct VoxelBlock {
    pub key: BlockKey,
    pub geometry: Box<GeometryBlock>,
    pub labels: Option<Box<LabelBlock>>,
    /// Number of the last integration that allocated or selected this block.
    pub touched_by: u32,
}

impl VoxelBlock {
    pub fn new(key: BlockKey) -> VoxelBlock {
        VoxelBlock { key, geometry: GeometryBlock::unobserved(), labels: None, touched_by: 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_indices_split_into_block_and_local_index_also_below_zero() {
        assert_eq!(split_voxel_index([0, 0, 0]), ([0, 0, 0], 0));
        assert_eq!(split_voxel_index([9, 0, 0]), ([1, 0, 0], 1));
        assert_eq!(split_voxel_index([-1, -8, -9]), ([-1, -1, -2], local_index(7, 0, 7)));
    }

    #[test]
    fn block_payloads_have_the_documented_sizes() {
        assert_eq!(size_of::<GeometryBlock>(), 9 * BLOCK_VOXELS);
        assert_eq!(size_of::<LabelBlock>(), 6 * BLOCK_VOXELS);
    }
}
