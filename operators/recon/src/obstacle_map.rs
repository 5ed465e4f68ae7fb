//! The obstacle map of §4.2.1: a 2D occupancy grid from the reconstructed mesh, adapted to the
//! robot's size — "a 1.5-meter-wide passageway is considered an available area for a robot
//! with a 1-meter diameter but considered an obstacle for a robot with a 2-meter diameter".
//!
//! 1. The floor height is a parameter or detected: the heaviest bin of an area-weighted
//!    histogram of the heights of near-horizontal triangles (in a cell the floor is the
//!    largest horizontal surface), refined by the mean height of the triangles in that bin.
//! 2. The mesh surface is sampled (every triangle at half-cell spacing, so big triangles of a
//!    clean mesh count as much as small marching-cubes ones); a sample whose height above the
//!    floor lies in the robot's band `[clearance, robot_height]` makes its cell an obstacle, a
//!    sample on the floor (within `floor_tolerance`) makes its cell seen floor.
//! 3. Obstacles are grown by the robot's radius (every cell whose centre is within the radius
//!    of an obstacle cell's centre), so the map is the robot's configuration space: a free cell
//!    is a place the robot's centre can be.
//! 4. Cells are occupied, free (seen floor, not blocked) or unknown (never seen).
//!
//! The grid is ROS map_server's: cell (0, 0) is the lower-left corner at `origin`, rows grow
//! along the map's y axis; [`OccupancyGrid::pgm_pixels`] gives the PGM image (first row = top).

use cellflow_schemas::{MeshView, OccupancyGridMsg, type_names};
use nalgebra::{Point3, Vector3};

/// Which world axis points up (the map is the plane normal to it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpAxis {
    /// z up (ROS, the simulated cell): map axes (x, y).
    Z,
    /// −y up (a world that is the first camera's frame: y down): map axes (x, z).
    NegY,
    /// y up (OpenGL-style worlds): map axes (z, x).
    Y,
}

impl UpAxis {
    pub const NAMES: &'static [&'static str] = &["z", "-y", "y"];

    pub fn parse(name: &str) -> Option<UpAxis> {
        match name {
            "z" => Some(UpAxis::Z),
            "-y" => Some(UpAxis::NegY),
            "y" => Some(UpAxis::Y),
            _ => None,
        }
    }

    /// (map a, map b, height) of a world point; (a, b, up) is right-handed.
    fn split(self, p: [f32; 3]) -> (f64, f64, f64) {
        let [x, y, z] = p.map(f64::from);
        match self {
            UpAxis::Z => (x, y, z),
            UpAxis::NegY => (x, z, -y),
            UpAxis::Y => (z, x, y),
        }
    }
}

/// Options of [`obstacle_map`].
#[derive(Clone, Debug, PartialEq)]
pub struct ObstacleMapOptions {
    /// Cell edge (m). Default 0.05 m (map_server's usual).
    pub resolution: f64,
    /// Robot diameter (m); obstacles grow by half of it. Default 0.6 m.
    pub robot_diameter: f64,
    /// Top of the robot above the floor (m): anything higher is no obstacle. Default 1.5 m.
    pub robot_height: f64,
    /// Height above the floor below which a surface is floor, not obstacle (m): the robot's
    /// ground clearance. Default 0.05 m.
    pub clearance: f64,
    /// Floor height along `up` (m); `None` = detect it. Default `None`.
    pub floor_height: Option<f64>,
    pub up: UpAxis,
}

impl Default for ObstacleMapOptions {
    fn default() -> ObstacleMapOptions {
        ObstacleMapOptions {
            resolution: 0.05,
            robot_diameter: 0.6,
            robot_height: 1.5,
            clearance: 0.05,
            floor_height: None,
            up: UpAxis::Z,
        }
    }
}

/// Why no map could be made.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ObstacleMapError {
    #[error("the mesh has no triangles")]
    EmptyMesh,
    /// Floor detection found no near-horizontal surface.
    #[error("no floor found: the mesh has no near-horizontal surface (set the floor height)")]
    NoFloor,
    #[error("obstacle-map option `{name}` = {value} is invalid: {reason}")]
    InvalidOption { name: &'static str, value: f64, reason: &'static str },
    /// The grid would be unreasonably large (a stray vertex far away, or a tiny resolution).
    #[error("the map would be {width} x {height} cells; raise the resolution or clean the mesh")]
    TooLarge { width: usize, height: usize },
}

/// One cell's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cell {
    Unknown,
    Free,
    Occupied,
}

/// A 2D occupancy grid.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyGrid {
    pub width: usize,
    pub height: usize,
    /// Cell edge (m).
    pub resolution: f64,
    /// Map coordinates (m) of the lower-left corner of cell (0, 0).
    pub origin: [f64; 2],
    /// The floor height used (m, along the up axis).
    pub floor_height: f64,
    /// Row-major, row 0 at the lowest map y.
    pub cells: Vec<Cell>,
}

/// PGM values for map_server with `negate: 0`: occupancy p = (255 − v) / 255, so 0 is occupied
/// (p = 1 > 0.65), 254 free (p ≈ 0.004 < 0.196) and 205 unknown (p ≈ 0.196, neither), as
/// map_saver writes them.
pub const PGM_OCCUPIED: u8 = 0;
pub const PGM_FREE: u8 = 254;
pub const PGM_UNKNOWN: u8 = 205;
/// map_server thresholds matching those values.
pub const OCCUPIED_THRESH: f64 = 0.65;
pub const FREE_THRESH: f64 = 0.196;

/// The schema name of the grid message ([`OccupancyGridMsg`]).
pub const OCCUPANCY_GRID_SCHEMA: &str = type_names::OCCUPANCY_GRID;

impl OccupancyGrid {
    pub fn cell(&self, col: usize, row: usize) -> Cell {
        self.cells[row * self.width + col]
    }

    /// The cell holding map point (a, b), if inside.
    pub fn cell_at(&self, a: f64, b: f64) -> Option<Cell> {
        let col = ((a - self.origin[0]) / self.resolution).floor();
        let row = ((b - self.origin[1]) / self.resolution).floor();
        (col >= 0.0 && row >= 0.0 && (col as usize) < self.width && (row as usize) < self.height)
            .then(|| self.cell(col as usize, row as usize))
    }

    /// PGM pixels, first row = the top (highest map y), as map_server reads them.
    pub fn pgm_pixels(&self) -> Vec<u8> {
        let mut pixels = Vec::with_capacity(self.cells.len());
        for row in (0..self.height).rev() {
            pixels.extend(self.cells[row * self.width..(row + 1) * self.width].iter().map(|c| match c {
                Cell::Occupied => PGM_OCCUPIED,
                Cell::Free => PGM_FREE,
                Cell::Unknown => PGM_UNKNOWN,
            }));
        }
        pixels
    }

    pub fn to_message(&self, robot_diameter: f64) -> OccupancyGridMsg {
        OccupancyGridMsg {
            width: self.width,
            height: self.height,
            resolution: self.resolution,
            origin: [self.origin[0], self.origin[1], 0.0],
            negate: 0,
            occupied_thresh: OCCUPIED_THRESH,
            free_thresh: FREE_THRESH,
            floor_height: self.floor_height,
            robot_diameter,
            pixels: self.pgm_pixels(),
        }
    }

    pub fn count(&self, cell: Cell) -> usize {
        self.cells.iter().filter(|&&c| c == cell).count()
    }
}

/// Largest grid side, cells (a 100 m hall at 1 cm).
const MAX_SIDE: usize = 10_000;
/// Triangles within this angle of horizontal are floor candidates.
const HORIZONTAL_COS: f64 = 0.966; // cos 15°
/// Floor histogram bin (m).
const FLOOR_BIN: f64 = 0.02;

fn check(name: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<(), ObstacleMapError> {
    if ok { Ok(()) } else { Err(ObstacleMapError::InvalidOption { name, value, reason }) }
}

/// The floor height: heaviest bin of the area-weighted heights of near-horizontal triangles.
pub fn detect_floor(mesh: &MeshView<'_>, up: UpAxis) -> Option<f64> {
    let mut bins: std::collections::HashMap<i64, (f64, f64)> = std::collections::HashMap::new();
    for t in mesh.triangles {
        let p = t.map(|i| {
            let (a, b, h) = up.split(mesh.xyz[i as usize]);
            Vector3::new(a, b, h)
        });
        let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
        let area2 = n.norm();
        if area2 <= 0.0 || n.z.abs() / area2 < HORIZONTAL_COS {
            continue;
        }
        let h = (p[0].z + p[1].z + p[2].z) / 3.0;
        let bin = bins.entry((h / FLOOR_BIN).floor() as i64).or_default();
        bin.0 += area2;
        bin.1 += area2 * h;
    }
    // Ties go to the lower bin (a floor under a same-sized table top).
    let (&key, _) = bins.iter().max_by(|a, b| a.1.0.total_cmp(&b.1.0).then(b.0.cmp(a.0)))?;
    let (w, wh) = (key - 1..=key + 1).filter_map(|k| bins.get(&k)).fold((0.0, 0.0), |s, b| (s.0 + b.0, s.1 + b.1));
    Some(wh / w)
}

/// Builds the robot's obstacle map from `mesh`.
pub fn obstacle_map(mesh: &MeshView<'_>, options: &ObstacleMapOptions) -> Result<OccupancyGrid, ObstacleMapError> {
    let o = options;
    check("resolution", o.resolution, o.resolution.is_finite() && o.resolution >= 0.005, "must be at least 5 mm")?;
    check("robot_diameter", o.robot_diameter, o.robot_diameter.is_finite() && o.robot_diameter >= 0.0, "must be >= 0")?;
    check("clearance", o.clearance, o.clearance.is_finite() && o.clearance >= 0.0, "must be >= 0")?;
    check(
        "robot_height",
        o.robot_height,
        o.robot_height.is_finite() && o.robot_height > o.clearance,
        "must exceed the clearance",
    )?;
    if mesh.triangles.is_empty() {
        return Err(ObstacleMapError::EmptyMesh);
    }
    let floor = match o.floor_height {
        Some(h) => h,
        None => detect_floor(mesh, o.up).ok_or(ObstacleMapError::NoFloor)?,
    };
    let floor_tolerance = o.clearance.min(0.5 * o.resolution).max(0.01);

    // Samples of the surface: (a, b, height above floor).
    let mut samples = Vec::new();
    let step = 0.5 * o.resolution;
    for t in mesh.triangles {
        let p = t.map(|i| {
            let (a, b, h) = o.up.split(mesh.xyz[i as usize]);
            Point3::new(a, b, h - floor)
        });
        let longest =
            [(p[0] - p[1]).norm(), (p[1] - p[2]).norm(), (p[2] - p[0]).norm()].into_iter().fold(0.0, f64::max);
        let n = ((longest / step).ceil() as usize).clamp(1, 4096);
        for i in 0..=n {
            for j in 0..=n - i {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                samples.push(p[0] + (p[1] - p[0]) * u + (p[2] - p[0]) * v);
            }
        }
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for s in &samples {
        for k in 0..2 {
            lo[k] = lo[k].min(s[k]);
            hi[k] = hi[k].max(s[k]);
        }
    }
    // One cell of margin, the origin on the resolution lattice (maps of one scene line up).
    let origin = lo.map(|v| ((v / o.resolution).floor() - 1.0) * o.resolution);
    let width = ((hi[0] - origin[0]) / o.resolution).floor() as usize + 2;
    let height = ((hi[1] - origin[1]) / o.resolution).floor() as usize + 2;
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(ObstacleMapError::TooLarge { width, height });
    }
    let mut obstacle = vec![false; width * height];
    let mut floor_seen = vec![false; width * height];
    for s in &samples {
        let col = ((s.x - origin[0]) / o.resolution).floor() as usize;
        let row = ((s.y - origin[1]) / o.resolution).floor() as usize;
        let i = row * width + col;
        if s.z >= o.clearance && s.z <= o.robot_height {
            obstacle[i] = true;
        } else if s.z.abs() <= floor_tolerance {
            floor_seen[i] = true;
        }
    }

    // Grow obstacles by the radius: a disk stamp of cell offsets.
    let radius = 0.5 * o.robot_diameter / o.resolution;
    let reach = radius.floor() as i64;
    let disk: Vec<(i64, i64)> = (-reach..=reach)
        .flat_map(|dy| (-reach..=reach).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| ((dx * dx + dy * dy) as f64) <= radius * radius)
        .collect();
    let mut blocked = obstacle.clone();
    for row in 0..height as i64 {
        for col in 0..width as i64 {
            if !obstacle[row as usize * width + col as usize] {
                continue;
            }
            for &(dx, dy) in &disk {
                let (c, r) = (col + dx, row + dy);
                if c >= 0 && r >= 0 && (c as usize) < width && (r as usize) < height {
                    blocked[r as usize * width + c as usize] = true;
                }
            }
        }
    }
    let cells = (0..width * height)
        .map(|i| {
            if blocked[i] {
                Cell::Occupied
            } else if floor_seen[i] {
                Cell::Free
            } else {
                Cell::Unknown
            }
        })
        .collect();
    Ok(OccupancyGrid { width, height, resolution: o.resolution, origin, floor_height: floor, cells })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mesh;

    /// An axis-aligned box's 12 triangles appended to `mesh`.
    fn add_box(mesh: &mut Mesh, min: [f32; 3], max: [f32; 3]) {
        let base = mesh.vertices.len() as u32;
        for c in 0..8 {
            let pick = |k: usize| if c >> k & 1 == 1 { max[k] } else { min[k] };
            mesh.vertices.push([pick(0), pick(1), pick(2)]);
        }
        mesh.colours.resize(mesh.vertices.len(), [100; 3]);
        for k in 0..3 {
            let (u, v) = ((k + 1) % 3, (k + 2) % 3);
            for side in 0..2u32 {
                let corner = |a: u32, b: u32| base + (side << k | a << u | b << v);
                let q = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)];
                mesh.triangles.push([q[0], q[1], q[2]]);
                mesh.triangles.push([q[0], q[2], q[3]]);
            }
        }
    }

    /// A 4 m x 4 m floor slab (top at z = 0) with a 1.5 m wide corridor between two walls
    /// along x ∈ [1, 3].
    fn corridor() -> Mesh {
        let mut mesh = Mesh::default();
        add_box(&mut mesh, [0.0, -2.0, -0.1], [4.0, 2.0, 0.0]);
        add_box(&mut mesh, [1.0, -1.75, 0.0], [3.0, -0.75, 1.0]);
        add_box(&mut mesh, [1.0, 0.75, 0.0], [3.0, 1.75, 1.0]);
        mesh
    }

    #[test]
    fn a_corridor_is_free_for_a_small_robot_and_blocked_for_a_large_one() {
        let mesh = corridor();
        let map = |diameter: f64| {
            obstacle_map(&mesh.view("world", 0), &ObstacleMapOptions { robot_diameter: diameter, ..Default::default() })
                .unwrap()
        };
        let (small, large) = (map(1.0), map(2.0));
        assert!(small.floor_height.abs() < 1e-6, "floor detected at {}", small.floor_height);
        // Along the corridor's centre line, every cell: free for the 1 m robot, blocked for the 2 m one.
        for i in 0..40 {
            let x = 1.025 + i as f64 * 0.05;
            assert_eq!(small.cell_at(x, 0.0), Some(Cell::Free), "1 m robot at x = {x}");
            assert_eq!(large.cell_at(x, 0.0), Some(Cell::Occupied), "2 m robot at x = {x}");
        }
        // The walls themselves are occupied for both; open floor far from them is free for both.
        assert_eq!(small.cell_at(2.0, 1.2), Some(Cell::Occupied));
        assert_eq!(small.cell_at(2.0, -0.45), Some(Cell::Occupied), "within 0.5 m of a wall");
        assert_eq!(small.cell_at(0.2, 0.0), Some(Cell::Free));
        assert_eq!(large.cell_at(0.1, 0.0), Some(Cell::Free), "1.17 m from the nearest wall corner");
    }

    #[test]
    fn height_band_floor_parameter_and_pgm_orientation() {
        let mut mesh = corridor();
        // A shelf board at 1.8 m: above a 1.5 m robot, an obstacle for a 2 m tall one.
        add_box(&mut mesh, [3.3, -0.2, 1.8], [3.7, 0.2, 1.85]);
        let low =
            obstacle_map(&mesh.view("world", 0), &ObstacleMapOptions { robot_diameter: 0.0, ..Default::default() })
                .unwrap();
        assert_eq!(low.cell_at(3.5, 0.0), Some(Cell::Free), "the board is above a 1.5 m robot");
        let tall = ObstacleMapOptions { robot_diameter: 0.0, robot_height: 2.0, ..Default::default() };
        assert_eq!(obstacle_map(&mesh.view("world", 0), &tall).unwrap().cell_at(3.5, 0.0), Some(Cell::Occupied));
        // A floor height given 1 m up: the walls' tops are the floor, nothing is in the band.
        let raised = ObstacleMapOptions { floor_height: Some(1.0), ..Default::default() };
        let map = obstacle_map(&mesh.view("world", 0), &raised).unwrap();
        assert_eq!(map.cell_at(2.0, 1.2), Some(Cell::Free));
        // PGM: the first row is the top of the map.
        let pixels = low.pgm_pixels();
        let (col, row) = (((2.0 - low.origin[0]) / 0.05) as usize, ((1.2 - low.origin[1]) / 0.05) as usize);
        assert_eq!(pixels[(low.height - 1 - row) * low.width + col], PGM_OCCUPIED);
    }

    #[test]
    fn bad_options_and_empty_meshes_are_errors() {
        let mesh = corridor();
        let bad = ObstacleMapOptions { resolution: 0.0, ..Default::default() };
        assert!(matches!(
            obstacle_map(&mesh.view("world", 0), &bad),
            Err(ObstacleMapError::InvalidOption { name: "resolution", .. })
        ));
        assert_eq!(
            obstacle_map(&Mesh::default().view("world", 0), &Default::default()),
            Err(ObstacleMapError::EmptyMesh)
        );
        let wall_only = Mesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            colours: vec![[0; 3]; 3],
            labels: None,
            triangles: vec![[0, 1, 2]],
        };
        assert_eq!(obstacle_map(&wall_only.view("world", 0), &Default::default()), Err(ObstacleMapError::NoFloor));
    }
}
