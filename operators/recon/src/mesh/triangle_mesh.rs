//! An indexed triangle mesh with per-vertex colour and optional class label.

use super::palette::LabelPalette;
use crate::integration::NO_LABEL;

/// Vertices (m, world frame), their colours and labels, and triangles as vertex-index triples.
/// Triangles wind counter-clockwise seen from the free-space side of the surface.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    pub colours: Vec<[u8; 3]>,
    /// One class id per vertex ([`NO_LABEL`] where none), when the volume had labels.
    pub labels: Option<Vec<u16>>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Eq. 4.9's semantic colouring: each labelled vertex takes its class's palette colour
    /// (vertices without a label keep their RGB colour). The label itself stays exact.
    pub fn apply_palette(&mut self, palette: &LabelPalette) {
        if let Some(labels) = &self.labels {
            for (colour, &label) in self.colours.iter_mut().zip(labels) {
                if label != NO_LABEL {
                    *colour = palette.colour(label);
                }
            }
        }
    }

    /// Removes connected components (triangles joined through shared vertices) with fewer than
    /// `min_triangles` triangles, and the vertices left unused. Returns the triangles removed.
    pub fn remove_small_components(&mut self, min_triangles: usize) -> usize {
        let mut sets = DisjointSets::new(self.vertices.len());
        for t in &self.triangles {
            sets.union(t[0] as usize, t[1] as usize);
            sets.union(t[0] as usize, t[2] as usize);
        }
        let mut size = vec![0usize; self.vertices.len()];
        for t in &self.triangles {
            size[sets.find(t[0] as usize)] += 1;
        }
        let before = self.triangles.len();
        self.triangles.retain(|t| size[sets.find(t[0] as usize)] >= min_triangles);
        self.drop_unused_vertices();
        before - self.triangles.len()
    }

    /// Removes vertices no triangle uses, renumbering the triangles.
    pub fn drop_unused_vertices(&mut self) {
        let mut remap = vec![u32::MAX; self.vertices.len()];
        for t in &self.triangles {
            for &v in t {
                remap[v as usize] = 0;
            }
        }
        let mut next = 0u32;
        for slot in remap.iter_mut() {
            if *slot == 0 {
                *slot = next;
                next += 1;
            }
        }
        let keep = |i: usize| remap[i] != u32::MAX;
        let mut i = 0;
        self.vertices.retain(|_| (keep(i), i += 1).0);
        i = 0;
        self.colours.retain(|_| (keep(i), i += 1).0);
        if let Some(labels) = &mut self.labels {
            i = 0;
            labels.retain(|_| (keep(i), i += 1).0);
        }
        for t in &mut self.triangles {
            *t = t.map(|v| remap[v as usize]);
        }
    }
}

/// Union–find with path halving and union by size.
struct DisjointSets {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl DisjointSets {
    fn new(n: usize) -> DisjointSets {
        DisjointSets { parent: (0..n as u32).collect(), size: vec![1; n] }
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] as usize != x {
            let grandparent = self.parent[self.parent[x] as usize];
            self.parent[x] = grandparent;
            x = grandparent as usize;
        }
        x
    }

    fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a as u32;
        self.size[a] += self.size[b];
    }
}

/// Test fixture shared with `recon/mesh`'s tests: two components, a quad (2 triangles)
/// and a lone triangle far away, labelled 1 and 2.
#[cfg(test)]
pub(crate) fn two_islands() -> Mesh {
    Mesh {
        vertices: vec![
            [0.0; 3],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [5.0; 3],
            [6.0, 5.0, 5.0],
            [5.0, 6.0, 5.0],
        ],
        colours: vec![[1; 3]; 7],
        labels: Some(vec![1, 1, 1, 1, 2, 2, 2]),
        triangles: vec![[0, 1, 2], [0, 2, 3], [4, 5, 6]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_components_go_and_vertices_are_renumbered() {
        let mut mesh = two_islands();
        assert_eq!(mesh.remove_small_components(2), 1);
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(mesh.vertices.len(), 4);
        assert_eq!(mesh.labels.as_deref(), Some(&[1, 1, 1, 1][..]));
    }

    #[test]
    fn palette_colours_follow_labels() {
        let mut mesh = two_islands();
        let palette = LabelPalette::from_colours([(1, [10, 20, 30])]);
        mesh.apply_palette(&palette);
        assert_eq!(mesh.colours[0], [10, 20, 30]);
        assert_eq!(mesh.colours[4], palette.colour(2));
    }
}
