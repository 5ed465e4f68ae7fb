//! The triangulation of each of the 256 sign configurations of a marching-cubes cell.
//!
//! Marching cubes (Lorensen & Cline, "Marching cubes: a high resolution 3D surface construction
//! algorithm", SIGGRAPH 1987) looks up, for each cell, triangles whose corners lie on the cell
//! edges where the field changes sign. The published 256-entry table is not typed in here; it is
//! **generated** at first use from one rule, which also settles the face ambiguity the 1987
//! table is known to get inconsistent:
//!
//! 1. On each of the 6 faces, walk the 4 corners counter-clockwise as seen from outside the
//!    cell. Every sign change along the walk is a crossed edge: "entering" (outside → inside)
//!    or "leaving". Inside means tsdf < 0.
//! 2. Each entering crossing is joined by a contour segment to the next crossing of the walk.
//!    On a face with 4 crossings (the ambiguous one) this cuts each inside corner off on its
//!    own: inside corners that touch only diagonally are kept apart. The rule depends only on
//!    the face's 4 signs, and the neighbouring cell walks the shared face the other way round
//!    and makes the same pairing, so the surface is watertight across cells.
//! 3. Each crossed edge starts one segment and ends one, so the segments chain into closed
//!    loops; each loop is triangulated as a fan from its first vertex.
//!
//! Triangles wind counter-clockwise seen from outside (tsdf > 0, the free space the camera saw),
//! so their right-hand normals point out of the surface.

use std::sync::LazyLock;

/// Corner `c` of a cell sits at offset `(c & 1, (c >> 1) & 1, (c >> 2) & 1)` from its first voxel.
pub fn corner_offset(c: usize) -> [usize; 3] {
    [c & 1, (c >> 1) & 1, (c >> 2) & 1]
}

/// Edge `e` runs from corner [`edge_start`] along axis `e / 4` to the corner with that bit set.
pub fn edge_axis(e: usize) -> usize {
    e / 4
}

/// The corner an edge starts from (its coordinate along the edge's axis is 0).
pub fn edge_start(e: usize) -> usize {
    let axis = e / 4;
    let rank = e % 4;
    // Insert a 0 bit at position `axis` into the 2-bit rank.
    let low = rank & ((1 << axis) - 1);
    let high = rank >> axis;
    low | (high << (axis + 1))
}

fn edge_between(a: usize, b: usize) -> usize {
    let diff = a ^ b;
    debug_assert!(diff.count_ones() == 1, "corners {a} and {b} do not share an edge");
    let axis = diff.trailing_zeros() as usize;
    let start = a & b;
    let rank = (start & ((1 << axis) - 1)) | ((start >> (axis + 1)) << axis);
    axis * 4 + rank
}

/// Corners of the face normal to `axis` on `side` (0 or 1), counter-clockwise seen from outside.
fn face_corners(axis: usize, side: usize) -> [usize; 4] {
    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
    // (e_b, e_c, e_axis) is right-handed, so this order is counter-clockwise about +e_axis.
    let around = [(0, 0), (1, 0), (1, 1), (0, 1)];
    let mut corners = around.map(|(i, j)| (side << axis) | (i << b) | (j << c));
    if side == 0 {
        corners.reverse();
    }
    corners
}

/// Triangles of one configuration, as triples of edge indices.
#[derive(Clone, Copy, Debug)]
pub struct CubeCase {
    triangles: [[u8; 3]; 12],
    count: u8,
}

impl CubeCase {
    pub fn triangles(&self) -> &[[u8; 3]] {
        &self.triangles[..self.count as usize]
    }
}

/// The triangulation of configuration `mask` (bit c set = corner c inside).
pub fn cube_case(mask: u8) -> &'static CubeCase {
    static CASES: LazyLock<[CubeCase; 256]> = LazyLock::new(|| std::array::from_fn(|m| triangulate(m as u8)));
    &CASES[mask as usize]
}

fn triangulate(mask: u8) -> CubeCase {
    let inside = |c: usize| mask >> c & 1 == 1;
    let mut next = [usize::MAX; 12];
    for axis in 0..3 {
        for side in 0..2 {
            let corners = face_corners(axis, side);
            let crossings: Vec<(usize, bool)> = (0..4)
                .filter(|&k| inside(corners[k]) != inside(corners[(k + 1) % 4]))
                .map(|k| (edge_between(corners[k], corners[(k + 1) % 4]), inside(corners[(k + 1) % 4])))
                .collect();
            for (i, &(edge, entering)) in crossings.iter().enumerate() {
                if entering {
                    next[edge] = crossings[(i + 1) % crossings.len()].0;
                }
            }
        }
    }
    let mut case = CubeCase { triangles: [[0; 3]; 12], count: 0 };
    let mut used = [false; 12];
    for first in 0..12 {
        if next[first] == usize::MAX || used[first] {
            continue;
        }
        let mut cycle = vec![first];
        used[first] = true;
        let mut e = next[first];
        while e != first {
            used[e] = true;
            cycle.push(e);
            e = next[e];
        }
        for i in 1..cycle.len() - 1 {
            case.triangles[case.count as usize] = [cycle[0] as u8, cycle[i] as u8, cycle[i + 1] as u8];
            case.count += 1;
        }
    }
    case
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crossed(mask: u8, e: usize) -> bool {
        let a = edge_start(e);
        let b = a | 1 << edge_axis(e);
        (mask >> a & 1) != (mask >> b & 1)
    }

    #[test]
    fn edges_are_numbered_consistently() {
        for e in 0..12 {
            let start = edge_start(e);
            assert_eq!(start >> edge_axis(e) & 1, 0);
            assert_eq!(edge_between(start, start | 1 << edge_axis(e)), e);
        }
    }

    #[test]
    fn every_case_uses_exactly_its_crossed_edges() {
        for mask in 0..=255u8 {
            let mut used = [false; 12];
            for t in cube_case(mask).triangles() {
                for &e in t {
                    used[e as usize] = true;
                }
            }
            for (e, &u) in used.iter().enumerate() {
                assert_eq!(u, crossed(mask, e), "mask {mask:#010b} edge {e}");
            }
        }
        assert!(cube_case(0).triangles().is_empty() && cube_case(255).triangles().is_empty());
    }

    #[test]
    fn the_surface_of_one_case_is_closed_by_the_cell_faces() {
        // Inside a cell, every triangle edge between two crossed cube edges lying on different
        // faces appears once (it bounds the surface on a face); inner fan diagonals twice, opposite.
        for mask in 0..=255u8 {
            let mut directed = std::collections::HashMap::new();
            for t in cube_case(mask).triangles() {
                for k in 0..3 {
                    *directed.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
                }
            }
            for (&(a, b), &n) in &directed {
                assert_eq!(n, 1, "mask {mask}: edge {a}->{b} used {n} times");
            }
        }
    }

    #[test]
    fn single_inside_corner_faces_away_from_it() {
        // Corner 0 inside: the triangle on edges x (0), y (4), z (8) must face (1, 1, 1).
        let t = cube_case(1).triangles();
        assert_eq!(t.len(), 1);
        let point = |e: u8| -> [f64; 3] {
            let mut p = [0.0; 3];
            p[edge_axis(e as usize)] = 0.5;
            p
        };
        let [a, b, c] = t[0].map(point);
        let (u, v) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
        let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
        assert!(n.iter().all(|&x| x > 0.0), "normal {n:?}");
    }
}
