//! Marching cubes over the sparse TSDF, across block boundaries, into an indexed [`Mesh`].
//!
//! A cell is the cube between 8 neighbouring voxel centres; it is skipped unless all 8 have
//! weight > 0 (as Open3D does). Corner c is inside when tsdf < 0; the case table is
//! `cube_cases.rs`. A vertex lies on a crossed edge between voxels with tsdf f0, f1 at
//! `t = f0 / (f0 − f1)` from the first (the linear zero crossing, Open3D's `|f0| / (|f0| + |f1|)`),
//! its colour is interpolated with the same `t`, and its label is **not** interpolated: it is the
//! winning label of the nearer voxel (`t <= 0.5` → first), or of the other one when the nearer
//! has no votes, so a vertex never gets an id between two classes.
//!
//! Shared vertices: every edge belongs to the block of its first voxel, which creates its vertex
//! once; triangles of cells on a block's upper faces refer to edges owned by the neighbouring
//! blocks. Blocks are meshed in parallel, then numbered by a prefix sum and stitched, so the
//! result is one watertight indexed mesh.

use rayon::prelude::*;

use super::cube_cases::{corner_offset, cube_case, edge_axis, edge_start};
use super::triangle_mesh::Mesh;
use crate::integration::BLOCK_SIDE;
use crate::integration::{NO_LABEL, Tsdf, local_index};

/// Samples on a block's voxels plus one layer of its +x, +y, +z neighbours.
const SIDE: usize = BLOCK_SIDE + 1;
const SAMPLES: usize = SIDE * SIDE * SIDE;

/// Reference to an edge: which of the 8 blocks (self and +x/+y/+z neighbours, bit-coded like
/// cube corners) owns it, and its id there (`local voxel index · 3 + axis`).
type EdgeRef = (u8, u16);

struct BlockMesh {
    /// Slots of this block and its 7 upper neighbours, by corner code.
    neighbours: [Option<u32>; 8],
    /// Owned edge ids that carry a vertex, ascending (parallel to `vertices`).
    edge_ids: Vec<u16>,
    vertices: Vec<[f32; 3]>,
    colours: Vec<[u8; 3]>,
    labels: Vec<u16>,
    triangles: Vec<[EdgeRef; 3]>,
}

/// The 9³ voxel values one block's cells read.
struct Samples {
    tsdf: [f32; SAMPLES],
    observed: [bool; SAMPLES],
    colour: [[u8; 3]; SAMPLES],
    label: [u16; SAMPLES],
    /// Whether observed samples of both signs exist; without, the block yields nothing.
    has_sign_change: bool,
}

#[inline]
fn sample_index(x: usize, y: usize, z: usize) -> usize {
    x + SIDE * (y + SIDE * z)
}

impl Tsdf {
    /// The zero level set as a triangle mesh (§4.2.2: "the areas where the TSDF value is zero
    /// represent the surface … identified using the Marching Cubes algorithm").
    pub fn extract_mesh(&self) -> Mesh {
        let blocks = self.blocks();
        let has_labels = blocks.iter().any(|b| b.labels.is_some());
        let per_block: Vec<BlockMesh> = (0..blocks.len()).into_par_iter().map(|slot| self.mesh_block(slot)).collect();

        let mut offsets = Vec::with_capacity(per_block.len() + 1);
        let mut total = 0u32;
        for b in &per_block {
            offsets.push(total);
            total += b.vertices.len() as u32;
        }
        let triangles: Vec<Vec<[u32; 3]>> = per_block
            .par_iter()
            .map(|b| {
                let resolve = |(which, edge): EdgeRef| -> Option<u32> {
                    let owner = b.neighbours[which as usize]? as usize;
                    let at = per_block[owner].edge_ids.binary_search(&edge).ok()?;
                    Some(offsets[owner] + at as u32)
                };
                b.triangles.iter().filter_map(|t| Some([resolve(t[0])?, resolve(t[1])?, resolve(t[2])?])).collect()
            })
            .collect();

        let mut mesh = Mesh {
            vertices: Vec::with_capacity(total as usize),
            colours: Vec::with_capacity(total as usize),
            labels: has_labels.then(|| Vec::with_capacity(total as usize)),
            triangles: triangles.concat(),
        };
        for b in per_block {
            mesh.vertices.extend_from_slice(&b.vertices);
            mesh.colours.extend_from_slice(&b.colours);
            if let Some(labels) = &mut mesh.labels {
                labels.extend_from_slice(&b.labels);
            }
        }
        // Edges crossed between observed voxels whose every cell has an unobserved corner
        // carry a vertex no triangle uses.
        mesh.drop_unused_vertices();
        mesh
    }

    fn mesh_block(&self, slot: usize) -> BlockMesh {
        let blocks = self.blocks();
        let key = blocks[slot].key;
        let neighbours: [Option<u32>; 8] = std::array::from_fn(|c| {
            let [dx, dy, dz] = corner_offset(c);
            self.block_slot([key[0] + dx as i32, key[1] + dy as i32, key[2] + dz as i32])
        });
        let samples = gather(self, &neighbours);
        let mut out = BlockMesh {
            neighbours,
            edge_ids: Vec::new(),
            vertices: Vec::new(),
            colours: Vec::new(),
            labels: Vec::new(),
            triangles: Vec::new(),
        };
        if !samples.has_sign_change {
            return out;
        }
        let voxel_size = self.options().voxel_size;
        let origin = self.options().origin;
        let first_voxel = key.map(|k| k * BLOCK_SIDE as i32);

        // Vertices on the edges this block owns, in ascending edge id order.
        for z in 0..BLOCK_SIDE {
            for y in 0..BLOCK_SIDE {
                for x in 0..BLOCK_SIDE {
                    let a = sample_index(x, y, z);
                    if !samples.observed[a] {
                        continue;
                    }
                    let centre: [f64; 3] = std::array::from_fn(|a| {
                        origin[a] + ((first_voxel[a] + [x, y, z][a] as i32) as f64 + 0.5) * voxel_size
                    });
                    for axis in 0..3 {
                        let mut q = [x, y, z];
                        q[axis] += 1;
                        let b = sample_index(q[0], q[1], q[2]);
                        let (f0, f1) = (samples.tsdf[a], samples.tsdf[b]);
                        if !samples.observed[b] || (f0 < 0.0) == (f1 < 0.0) {
                            continue;
                        }
                        let t = f0 / (f0 - f1);
                        let mut p = centre;
                        p[axis] += t as f64 * voxel_size;
                        let (c0, c1) = (samples.colour[a], samples.colour[b]);
                        let (l0, l1) = (samples.label[a], samples.label[b]);
                        let label = match (t <= 0.5, l0, l1) {
                            (true, NO_LABEL, other) | (false, other, NO_LABEL) => other,
                            (true, near, _) | (false, _, near) => near,
                        };
                        out.edge_ids.push((local_index(x, y, z) * 3 + axis) as u16);
                        out.vertices.push(p.map(|c| c as f32));
                        out.colours.push(std::array::from_fn(|i| {
                            (c0[i] as f32 + t * (c1[i] as f32 - c0[i] as f32)).round().clamp(0.0, 255.0) as u8
                        }));
                        out.labels.push(label);
                    }
                }
            }
        }

        // Triangles of the cells whose first corner is in this block.
        for z in 0..BLOCK_SIDE {
            for y in 0..BLOCK_SIDE {
                'cell: for x in 0..BLOCK_SIDE {
                    let mut mask = 0u8;
                    for c in 0..8 {
                        let [dx, dy, dz] = corner_offset(c);
                        let s = sample_index(x + dx, y + dy, z + dz);
                        if !samples.observed[s] {
                            continue 'cell;
                        }
                        if samples.tsdf[s] < 0.0 {
                            mask |= 1 << c;
                        }
                    }
                    for t in cube_case(mask).triangles() {
                        out.triangles.push(t.map(|e| {
                            let [dx, dy, dz] = corner_offset(edge_start(e as usize));
                            let q = [x + dx, y + dy, z + dz];
                            let which = (q[0] / BLOCK_SIDE) | (q[1] / BLOCK_SIDE) << 1 | (q[2] / BLOCK_SIDE) << 2;
                            let local = local_index(q[0] % BLOCK_SIDE, q[1] % BLOCK_SIDE, q[2] % BLOCK_SIDE);
                            (which as u8, (local * 3 + edge_axis(e as usize)) as u16)
                        }));
                    }
                }
            }
        }
        out
    }
}

fn gather(tsdf: &Tsdf, neighbours: &[Option<u32>; 8]) -> Box<Samples> {
    let blocks = tsdf.blocks();
    let mut s = Box::new(Samples {
        tsdf: [0.0; SAMPLES],
        observed: [false; SAMPLES],
        colour: [[0; 3]; SAMPLES],
        label: [NO_LABEL; SAMPLES],
        has_sign_change: false,
    });
    let (mut negative, mut positive) = (false, false);
    for z in 0..SIDE {
        for y in 0..SIDE {
            for x in 0..SIDE {
                let which = (x / BLOCK_SIDE) | (y / BLOCK_SIDE) << 1 | (z / BLOCK_SIDE) << 2;
                let Some(slot) = neighbours[which] else { continue };
                let block = &blocks[slot as usize];
                let local = local_index(x % BLOCK_SIDE, y % BLOCK_SIDE, z % BLOCK_SIDE);
                let i = sample_index(x, y, z);
                let observed = block.geometry.weight[local] > 0;
                let tsdf = block.geometry.tsdf[local];
                s.observed[i] = observed;
                s.tsdf[i] = tsdf;
                negative |= observed && tsdf < 0.0;
                positive |= observed && tsdf >= 0.0;
                s.colour[i] = block.geometry.colour[local];
                if let Some(labels) = &block.labels {
                    s.label[i] = labels.votes[local].winner().unwrap_or(NO_LABEL);
                }
            }
        }
    }
    s.has_sign_change = negative && positive;
    s
}
