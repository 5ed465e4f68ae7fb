//! k nearest neighbours of points in a cloud, through a uniform grid of cells (a spatial hash).
//!
//! The clouds here are object surfaces of a few thousand points; a grid whose cells hold about
//! k points answers a k-NN query from a few cells, so normal estimation is O(n·k) instead of
//! the O(n²) of comparing every pair.

use std::collections::HashMap;

use nalgebra::Point3;

/// A grid over one cloud's points.
#[derive(Clone, Debug)]
pub struct NeighbourIndex<'a> {
    points: &'a [Point3<f64>],
    cell: f64,
    cells: HashMap<[i64; 3], Vec<usize>>,
}

impl<'a> NeighbourIndex<'a> {
    /// An index with cells sized so that a surface sampled like `points` puts about `k` points
    /// in a cell. Coordinate extents are taken between the 2nd and 98th percentiles, so that a
    /// few far outliers do not inflate the cells.
    pub fn new(points: &'a [Point3<f64>], k: usize) -> NeighbourIndex<'a> {
        let n = points.len().max(1);
        let mut extents = [0.0f64; 3];
        for (axis, extent) in extents.iter_mut().enumerate() {
            let mut c: Vec<f64> = points.iter().map(|p| p[axis]).collect();
            if c.is_empty() {
                continue;
            }
            c.sort_by(f64::total_cmp);
            let lo = c[(c.len() as f64 * 0.02) as usize];
            let hi = c[((c.len() as f64 * 0.98) as usize).min(c.len() - 1)];
            *extent = hi - lo;
        }
        extents.sort_by(|a, b| b.total_cmp(a));
        // A surface: n points over about e1·e2, so about k points per cell² of sqrt(e1·e2·k/n).
        let area = (extents[0] * extents[1]).max(extents[0] * extents[0] * 1e-4);
        let cell = (area * k.max(1) as f64 / n as f64).sqrt().max(1e-6);
        NeighbourIndex::with_cell(points, cell)
    }

    /// An index with cubic cells of side `cell` (m).
    pub fn with_cell(points: &'a [Point3<f64>], cell: f64) -> NeighbourIndex<'a> {
        let mut cells: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            cells.entry(key(p, cell)).or_default().push(i);
        }
        NeighbourIndex { points, cell, cells }
    }

    /// The `k` points nearest to `query` (itself included when it is in the cloud), nearest
    /// first, as (squared distance, index); fewer when the cloud has fewer points.
    pub fn nearest(&self, query: &Point3<f64>, k: usize, out: &mut Vec<(f64, usize)>) {
        out.clear();
        if k == 0 || self.points.is_empty() {
            return;
        }
        let k = k.min(self.points.len());
        let centre = key(query, self.cell);
        let mut ring = 0i64;
        loop {
            // Far from the cloud (a query off it, or k near the cloud's size with far outliers)
            // a shell holds more cells than the grid has occupied: compare every point instead.
            let side = (2 * ring + 1) as usize;
            if ring > 0 && side * side * side > 8 * self.cells.len() {
                out.clear();
                out.extend(self.points.iter().enumerate().map(|(j, p)| ((p - query).norm_squared(), j)));
                out.sort_by(|a, b| a.0.total_cmp(&b.0));
                out.truncate(k);
                return;
            }
            for dx in -ring..=ring {
                for dy in -ring..=ring {
                    for dz in -ring..=ring {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != ring {
                            continue;
                        }
                        let Some(members) = self.cells.get(&[centre[0] + dx, centre[1] + dy, centre[2] + dz]) else {
                            continue;
                        };
                        for &j in members {
                            let d = (self.points[j] - query).norm_squared();
                            if out.len() < k {
                                out.push((d, j));
                                if out.len() == k {
                                    out.sort_by(|a, b| a.0.total_cmp(&b.0));
                                }
                            } else if d < out[k - 1].0 {
                                let at = out.partition_point(|e| e.0 <= d);
                                out.insert(at, (d, j));
                                out.pop();
                            }
                        }
                    }
                }
            }
            // Every point outside the rings searched so far is at least ring·cell away.
            let reach = ring as f64 * self.cell;
            if out.len() == k && out[k - 1].0 <= reach * reach {
                break;
            }
            if out.len() == self.points.len() || ring > 1 << 20 {
                out.sort_by(|a, b| a.0.total_cmp(&b.0));
                break;
            }
            ring += 1;
        }
    }
}

fn key(p: &Point3<f64>, cell: f64) -> [i64; 3] {
    [(p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_neighbours_are_the_brute_force_neighbours() {
        // A wavy sheet with a few far outliers.
        let mut points: Vec<Point3<f64>> = (0..40)
            .flat_map(|i| {
                (0..30).map(move |j| {
                    let (x, y) = (i as f64 * 0.002, j as f64 * 0.0021);
                    Point3::new(x, y, 0.003 * (x * 50.0).sin())
                })
            })
            .collect();
        points.push(Point3::new(5.0, 5.0, 5.0));
        points.push(Point3::new(-3.0, 0.0, 1.0));
        let index = NeighbourIndex::new(&points, 10);
        let mut found = Vec::new();
        for q in [points[0], points[517], points[1200], Point3::new(0.5, 0.5, 0.5), points[1201]] {
            index.nearest(&q, 10, &mut found);
            let mut all: Vec<(f64, usize)> =
                points.iter().enumerate().map(|(j, p)| ((p - q).norm_squared(), j)).collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0));
            let expect: Vec<f64> = all[..10].iter().map(|e| e.0).collect();
            let got: Vec<f64> = found.iter().map(|e| e.0).collect();
            assert_eq!(got, expect, "query {q:?}");
        }
        index.nearest(&points[0], 5000, &mut found);
        assert_eq!(found.len(), points.len());
    }
}
