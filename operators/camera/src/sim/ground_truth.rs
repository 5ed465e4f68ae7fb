//! Ground truth of a simulated cell and the sequence writer: the scene mesh (binary PLY with
//! per-vertex colour and class label), the object boxes (JSON), and whole sequences in the
//! TUM RGB-D layout (colour, depth16, labels, `groundtruth.txt`, `intrinsics.json`).

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::Serialize;

use super::scene::Scene;
use cellflow_formats::ply::{PlyVertices, PlyWriteError, write_ply_file};
use cellflow_formats::tum::{TumFrameData, TumWriteError, TumWriter};

/// One rendered frame after the sensor model.
#[derive(Clone, Debug, PartialEq)]
pub struct SimFrame {
    pub index: u64,
    pub timestamp_ns: u64,
    pub world_from_camera: Isometry3<f64>,
    pub colour: Vec<u8>,
    /// depth16 units ([`super::SensorNoise::depth_scale`] per metre), 0 = no reading.
    pub depth: Vec<u16>,
    /// Ground-truth class ids of the exact view (0 = nothing).
    pub labels: Vec<u16>,
    /// Ground-truth instances: index into [`Scene::objects`] + 1 (0 = nothing).
    pub instances: Vec<u16>,
    /// Ground-truth parts (the solids objects are made of): index into [`Scene::parts`] + 1.
    pub parts: Vec<u16>,
}

/// An index as a 16-bit id, `u32::MAX` (nothing) as 0; ids past 65534 saturate.
fn id16(index: u32) -> u16 {
    if index == u32::MAX { 0 } else { (index + 1).min(u16::MAX as u32) as u16 }
}

/// The first time stamp of a simulated sequence (as the sample data: 2023-11-14).
pub const FIRST_STAMP_NS: u64 = 1_700_000_000_000_000_000;

impl Scene {
    /// The camera poses of all [`Scene::frames`].
    pub fn trajectory(&self) -> Vec<Isometry3<f64>> {
        self.path.poses(self.frames)
    }

    /// Frame `index` of the sequence: rendered, then through the sensor model.
    pub fn frame(&self, index: usize, world_from_camera: &Isometry3<f64>) -> SimFrame {
        let exact = self.render_exact(world_from_camera);
        let mut colour = exact.colour;
        let depth = self.noise.apply(index as u64, self.intrinsics.width as usize, &exact.depth, &mut colour);
        SimFrame {
            index: index as u64,
            timestamp_ns: FIRST_STAMP_NS + (index as f64 * 1e9 / self.fps).round() as u64,
            world_from_camera: *world_from_camera,
            colour,
            depth,
            labels: exact.labels,
            instances: exact.objects.iter().map(|&o| id16(o)).collect(),
            parts: exact.parts.iter().map(|&p| id16(p)).collect(),
        }
    }

    /// The scene's surfaces as one triangle mesh: (vertices, colours, labels, triangles).
    pub fn mesh(&self) -> SceneMesh {
        let mut mesh = SceneMesh::default();
        for part in &self.parts {
            let before = mesh.vertices.len();
            part.solid.triangulate(&mut mesh.vertices, &mut mesh.triangles);
            let object = &self.objects[part.object];
            mesh.colours.resize(mesh.vertices.len(), object.colour);
            mesh.labels.resize(mesh.vertices.len(), object.label);
            debug_assert!(mesh.vertices.len() > before);
        }
        mesh
    }

    /// Object boxes, as written to `objects.json`.
    pub fn object_boxes(&self) -> Vec<ObjectBox> {
        self.objects
            .iter()
            .map(|o| ObjectBox {
                name: o.name.clone(),
                class: self.class_name(o.label).unwrap_or("").to_string(),
                label: o.label,
                centre: [0, 1, 2].map(|k| (o.min[k] + o.max[k]) / 2.0),
                min: o.min,
                max: o.max,
            })
            .collect()
    }

    /// Writes the whole sequence to `root` in the TUM RGB-D layout, plus `scene_mesh.ply`,
    /// `objects.json` and `classes.txt` (one class name per line, label id = line number).
    pub fn write_sequence(&self, root: &Path) -> Result<PathBuf, SimWriteError> {
        let mut writer = TumWriter::create(root)?;
        writer.write_intrinsics(&self.intrinsics)?;
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        for (i, pose) in self.trajectory().iter().enumerate() {
            let frame = self.frame(i, pose);
            writer.write_frame(&TumFrameData {
                rgb_stamp_ns: frame.timestamp_ns,
                depth_stamp_ns: frame.timestamp_ns,
                width: w,
                height: h,
                colour: &frame.colour,
                depth: &frame.depth,
                labels: Some(&frame.labels),
                world_from_camera: Some(frame.world_from_camera),
            })?;
        }
        let root = writer.finish()?;
        let io = |path: PathBuf| move |source| SimWriteError::Io { path, source };
        let ply = root.join("scene_mesh.ply");
        self.mesh().write_ply(&ply)?;
        let json = root.join("objects.json");
        let text = serde_json::to_string_pretty(&self.object_boxes()).expect("plain data serialises");
        std::fs::write(&json, text + "\n").map_err(io(json.clone()))?;
        let classes = root.join("classes.txt");
        std::fs::write(&classes, self.classes.join("\n") + "\n").map_err(io(classes.clone()))?;
        Ok(root)
    }
}

/// Why a simulated sequence could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimWriteError {
    #[error(transparent)]
    Tum(#[from] TumWriteError),
    #[error("scene mesh: {0}")]
    Mesh(#[from] PlyWriteError),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
}

/// An object's ground-truth axis-aligned box.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObjectBox {
    pub name: String,
    pub class: String,
    pub label: u16,
    pub centre: [f64; 3],
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// The ground-truth mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneMesh {
    pub vertices: Vec<[f32; 3]>,
    pub colours: Vec<[u8; 3]>,
    pub labels: Vec<u16>,
    pub triangles: Vec<[u32; 3]>,
}

impl SceneMesh {
    /// Binary little-endian PLY: `x y z red green blue label` per vertex, then the faces.
    pub fn write_ply(&self, path: &Path) -> Result<(), PlyWriteError> {
        let vertices =
            PlyVertices { xyz: &self.vertices, colour: Some(&self.colours), normal: None, label: Some(&self.labels) };
        write_ply_file(path, "cellflow camera/sim ground truth", "world", &vertices, Some(&self.triangles))
    }
}
