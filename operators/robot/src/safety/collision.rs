//! Collision of the arm and its held tool with the known scene: the part of the
//! safety gate that needs geometry.
//!
//! - The **scene** is a YAML file of named objects built from axis-aligned boxes and upright
//!   cylinders in the world frame, the same `objects:`/`parts:` form `camera/sim` scene files
//!   use (so a cell file such as `graphs/scenes/cell.yaml` can be used as is; keys other than
//!   `objects`, `name` and `parts` are ignored), plus `mesh: { path: FILE.ply }` parts: a
//!   triangle mesh (e.g. a reconstructed cell from `recon/tsdf`) as a parry `TriMesh`, its path
//!   relative to the scene file. A mesh is a surface: a link wholly inside a closed mesh without
//!   touching its surface is not detected, so solid fixtures are better given as boxes.
//! - The **arm** is a chain of capsules placed along the standard DH frames of the model by
//!   forward kinematics ([`ArmModel::link_frames`]): the base column, the shoulder, upper arm,
//!   elbow, forearm and the three wrist bodies. The UR links do not lie on the DH segments: the
//!   upper arm and the forearm are offset along the (parallel) shoulder/elbow axes by the
//!   shoulder and elbow offsets of the model, which only cancel at wrist 1 (d₄); those offsets
//!   are applied here. Radii are envelopes of the link tubes.
//! - The **tool** is a list of capsules in the TCP frame (a handle, a head).
//!
//! Geometry is parry3d's (f32, glam types): points are converted from nalgebra explicitly and in
//! world coordinates, so every parry shape is posed by a translation or a fixed rotation only.
//! A link closer to an obstacle than the margin is a collision.

use std::path::Path;

use nalgebra::{Isometry3, Point3};
use parry3d::math::{Pose, Rot3, Vector};
use parry3d::query;
use parry3d::shape::{Capsule, Cuboid, Cylinder, Shape, TriMesh};
use serde::Deserialize;

use crate::kinematics::{ArmModel, Joints};

/// Why a scene file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    #[error("reading {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: {reason}")]
    Parse { path: String, reason: String },
    /// A part with a negative or non-finite size, an empty box, or a mesh that cannot be read.
    #[error("{path}: object `{object}`, part {part}: {reason}")]
    BadPart { path: String, object: String, part: usize, reason: String },
}

#[derive(Deserialize)]
struct SceneFile {
    #[serde(default)]
    objects: Vec<ObjectFile>,
}

#[derive(Deserialize)]
struct ObjectFile {
    name: String,
    #[serde(default)]
    parts: Vec<PartFile>,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum PartFile {
    /// Axis-aligned box, world frame.
    Box { min: [f64; 3], max: [f64; 3] },
    /// Upright cylinder: axis through `centre` (x, y), from height `z[0]` to `z[1]`.
    Cylinder { centre: [f64; 2], radius: f64, z: [f64; 2] },
    /// A PLY triangle mesh, world frame.
    Mesh { path: String },
}

/// One solid of an obstacle.
#[derive(Clone, Debug, PartialEq)]
pub enum Solid {
    Box {
        min: Point3<f64>,
        max: Point3<f64>,
    },
    Cylinder {
        centre: [f64; 2],
        radius: f64,
        z: [f64; 2],
    },
    /// At least one triangle; indices checked against the vertices.
    Mesh {
        vertices: Vec<Point3<f64>>,
        triangles: Vec<[u32; 3]>,
    },
}

/// A named object of the scene, made of solids (world frame).
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    pub name: String,
    pub solids: Vec<Solid>,
}

/// The known scene the arm must not touch.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub obstacles: Vec<Obstacle>,
}

impl Scene {
    /// Reads a scene YAML file (see the module doc).
    pub fn from_file(path: &Path) -> Result<Scene, SceneError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io { path: shown.clone(), source })?;
        Scene::from_yaml_in(&text, &shown, path.parent().unwrap_or(Path::new(".")))
    }

    /// Parses scene YAML; `origin` names the text in errors; mesh paths are relative to the
    /// current directory.
    pub fn from_yaml(text: &str, origin: &str) -> Result<Scene, SceneError> {
        Scene::from_yaml_in(text, origin, Path::new("."))
    }

    /// Parses scene YAML with mesh paths relative to `base_dir`.
    pub fn from_yaml_in(text: &str, origin: &str, base_dir: &Path) -> Result<Scene, SceneError> {
        let file: SceneFile = serde_saphyr::from_str(text)
            .map_err(|e| SceneError::Parse { path: origin.to_string(), reason: e.to_string() })?;
        let mut obstacles = Vec::with_capacity(file.objects.len());
        for object in file.objects {
            let mut solids = Vec::with_capacity(object.parts.len());
            for (index, part) in object.parts.into_iter().enumerate() {
                let bad = |reason: &str| SceneError::BadPart {
                    path: origin.to_string(),
                    object: object.name.clone(),
                    part: index,
                    reason: reason.to_string(),
                };
                let solid = match part {
                    PartFile::Box { min, max } => {
                        if !min.iter().chain(&max).all(|v| v.is_finite()) {
                            return Err(bad("a coordinate is not finite"));
                        }
                        if (0..3).any(|i| min[i] >= max[i]) {
                            return Err(bad("each `min` coordinate must be below its `max`"));
                        }
                        Solid::Box { min: Point3::from(min), max: Point3::from(max) }
                    }
                    PartFile::Cylinder { centre, radius, z } => {
                        if !(radius.is_finite() && radius > 0.0) {
                            return Err(bad("the radius must be a positive number"));
                        }
                        if !(centre.iter().chain(&z).all(|v| v.is_finite()) && z[0] < z[1]) {
                            return Err(bad("`z` must be [bottom, top] with bottom < top"));
                        }
                        Solid::Cylinder { centre, radius, z }
                    }
                    PartFile::Mesh { path } => {
                        let file = base_dir.join(&path);
                        let shown = file.display();
                        let reader = std::fs::File::open(&file).map_err(|e| bad(&format!("{shown}: {e}")))?;
                        let mesh = cellflow_formats::ply::read_ply_mesh(std::io::BufReader::new(reader))
                            .map_err(|e| bad(&format!("{shown}: {e}")))?;
                        if mesh.triangles.is_empty() {
                            return Err(bad(&format!("{shown}: the mesh has no triangles")));
                        }
                        let vertices = mesh
                            .vertices
                            .xyz
                            .iter()
                            .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                            .collect();
                        Solid::Mesh { vertices, triangles: mesh.triangles }
                    }
                };
                solids.push(solid);
            }
            obstacles.push(Obstacle { name: object.name, solids });
        }
        Ok(Scene { obstacles })
    }
}

/// The finest joint-space sampling step of a segment (rad, summed over the joints), reached only
/// with a margin under 0.2 mm.
const MIN_SWEEP_STEP_RAD: f64 = 1e-4;
/// At most this many samples per segment (a segment that needs more is one the branch-jump rule
/// refuses anyway).
const MAX_SWEEP_SAMPLES: usize = 2000;

/// A capsule: segment `a`–`b` and radius (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CapsuleSpec {
    pub a: Point3<f64>,
    pub b: Point3<f64>,
    pub radius: f64,
}

/// One arm link as a capsule between two points, each fixed in one DH frame (0 = base,
/// i = after joint i, 6 = flange).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkCapsule {
    pub name: &'static str,
    pub a: (usize, [f64; 3]),
    pub b: (usize, [f64; 3]),
    pub radius: f64,
}

/// The capsule chain of `model`. Shoulder offset s (upper arm, along z₁) and forearm offset f
/// (s plus the negative elbow offset, along z₂) are from Universal Robots' published link
/// dimensions: UR5 0.13585 / 0.01615, UR5e 0.138 / 0.007, UR10e 0.176 / 0.039.
pub fn link_capsules(model: &ArmModel) -> Vec<LinkCapsule> {
    let (s, f, r) = match model.name {
        "ur5e" => (0.138, 0.007, 1.0),
        "ur10e" => (0.176, 0.039, 1.3),
        _ => (0.13585, 0.01615, 1.0),
    };
    let dh = &model.dh;
    vec![
        LinkCapsule { name: "base", a: (0, [0.0, 0.0, 0.0]), b: (0, [0.0, 0.0, dh.d1]), radius: 0.075 * r },
        LinkCapsule { name: "shoulder", a: (1, [0.0, 0.0, 0.0]), b: (1, [0.0, 0.0, s]), radius: 0.075 * r },
        LinkCapsule { name: "upper_arm", a: (1, [0.0, 0.0, s]), b: (2, [0.0, 0.0, s]), radius: 0.06 * r },
        LinkCapsule { name: "elbow", a: (2, [0.0, 0.0, f]), b: (2, [0.0, 0.0, s]), radius: 0.06 * r },
        LinkCapsule { name: "forearm", a: (2, [0.0, 0.0, f]), b: (3, [0.0, 0.0, f]), radius: 0.045 * r },
        LinkCapsule { name: "wrist_1", a: (3, [0.0, 0.0, f]), b: (3, [0.0, 0.0, dh.d4]), radius: 0.045 * r },
        LinkCapsule { name: "wrist_2", a: (4, [0.0, 0.0, 0.0]), b: (4, [0.0, 0.0, dh.d5]), radius: 0.045 * r },
        LinkCapsule { name: "wrist_3", a: (5, [0.0, 0.0, 0.0]), b: (5, [0.0, 0.0, dh.d6]), radius: 0.045 * r },
    ]
}

/// A link or tool capsule closer to an obstacle than the margin.
#[derive(Clone, Debug, PartialEq)]
pub struct Contact {
    /// `base`, `shoulder`, ..., `wrist_3`, or `tool[i]` for the i-th tool capsule.
    pub link: String,
    pub obstacle: String,
    /// Separation (m); 0 when they overlap.
    pub distance: f64,
}

/// One solid of an obstacle as a parry shape posed in the world frame.
struct PosedShape {
    pose: Pose,
    shape: Box<dyn Shape>,
}

/// The collision model of one arm with its tool in one scene.
pub struct CollisionModel {
    model: ArmModel,
    links: Vec<LinkCapsule>,
    /// In the TCP frame.
    tool: Vec<CapsuleSpec>,
    /// Each obstacle's solids as parry shapes with their poses (world frame).
    obstacles: Vec<(String, Vec<PosedShape>)>,
    /// The robot base in the world frame.
    world_from_base: Isometry3<f64>,
    flange_from_tcp: Isometry3<f64>,
    margin: f64,
}

fn vector(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

impl CollisionModel {
    /// The model of `model` carrying `tool` (TCP frame) in `scene`. Fails only for a mesh parry
    /// refuses (`Scene` has checked sizes and indices already), naming the obstacle.
    pub fn new(
        model: ArmModel,
        scene: &Scene,
        tool: Vec<CapsuleSpec>,
        world_from_base: Isometry3<f64>,
        flange_from_tcp: Isometry3<f64>,
        margin: f64,
    ) -> Result<CollisionModel, SceneError> {
        let mut obstacles = Vec::with_capacity(scene.obstacles.len());
        for o in &scene.obstacles {
            let mut shapes = Vec::with_capacity(o.solids.len());
            for (part, solid) in o.solids.iter().enumerate() {
                shapes.push(match solid {
                    &Solid::Box { min, max } => {
                        let centre = Point3::from((min.coords + max.coords) / 2.0);
                        let half = (max - min) / 2.0;
                        PosedShape {
                            pose: Pose::from_translation(vector(&centre)),
                            shape: Box::new(Cuboid::new(vector(&Point3::from(half)))),
                        }
                    }
                    &Solid::Cylinder { centre, radius, z } => {
                        let mid = Point3::new(centre[0], centre[1], (z[0] + z[1]) / 2.0);
                        // parry's cylinders stand along y; a quarter turn about x stands them along z.
                        let pose = Pose::from_parts(vector(&mid), Rot3::from_rotation_x(std::f32::consts::FRAC_PI_2));
                        PosedShape { pose, shape: Box::new(Cylinder::new(((z[1] - z[0]) / 2.0) as f32, radius as f32)) }
                    }
                    Solid::Mesh { vertices, triangles } => {
                        let points = vertices.iter().map(vector).collect();
                        let mesh = TriMesh::new(points, triangles.clone()).map_err(|e| SceneError::BadPart {
                            path: "scene".into(),
                            object: o.name.clone(),
                            part,
                            reason: format!("parry refuses the mesh: {e}"),
                        })?;
                        PosedShape { pose: Pose::identity(), shape: Box::new(mesh) }
                    }
                });
            }
            obstacles.push((o.name.clone(), shapes));
        }
        Ok(CollisionModel {
            model,
            links: link_capsules(&model),
            tool,
            obstacles,
            world_from_base,
            flange_from_tcp,
            margin,
        })
    }

    /// Closer than this (m) is a collision.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// An upper bound on the distance of any point of the arm or the tool from any joint axis
    /// (m): the sum of the DH lengths, plus the farthest tool point, plus the thickest link.
    fn reach(&self) -> f64 {
        let dh = &self.model.dh;
        let arm = dh.d1 + dh.a2.abs() + dh.a3.abs() + dh.d4 + dh.d5 + dh.d6;
        let tool = self.tool.iter().map(|t| t.a.coords.norm().max(t.b.coords.norm()) + t.radius).fold(0.0, f64::max);
        let thickest = self.links.iter().map(|l| l.radius).fold(0.0, f64::max);
        arm + tool + thickest + self.flange_from_tcp.translation.vector.norm()
    }

    /// [`CollisionModel::first_contact`] along the joint-space segment `from` → `to` (`from`
    /// excluded, `to` included), sampled so finely that no point of the arm or tool moves more
    /// than half the margin between samples: a point at distance r from joint j's axis moves at
    /// most r·|Δqⱼ|, so a step of Σ|Δqⱼ| ≤ margin / (2·reach) suffices. The controller servos the
    /// TCP along a line rather than the joints along one; for waypoints millimetres apart the
    /// two paths coincide to well under the margin.
    pub fn first_contact_on_segment(&self, from: &Joints, to: &Joints) -> Option<Contact> {
        let total: f64 = (0..6).map(|j| (to[j] - from[j]).abs()).sum();
        let step = (self.margin / (2.0 * self.reach())).max(MIN_SWEEP_STEP_RAD);
        let samples = ((total / step).ceil() as usize).clamp(1, MAX_SWEEP_SAMPLES);
        (1..=samples).find_map(|k| {
            let t = k as f64 / samples as f64;
            let q: Joints = std::array::from_fn(|j| from[j] + (to[j] - from[j]) * t);
            self.first_contact(&q)
        })
    }

    /// The world-frame capsules of the arm at `q` and of the tool, with their names.
    pub fn capsules(&self, q: &Joints) -> Vec<(String, CapsuleSpec)> {
        let frames = self.model.link_frames(q);
        let world = |(frame, p): (usize, [f64; 3])| self.world_from_base * (frames[frame] * Point3::from(p));
        let mut out: Vec<(String, CapsuleSpec)> = self
            .links
            .iter()
            .map(|l| (l.name.to_string(), CapsuleSpec { a: world(l.a), b: world(l.b), radius: l.radius }))
            .collect();
        let world_from_tcp = self.world_from_base * frames[6] * self.flange_from_tcp;
        for (i, t) in self.tool.iter().enumerate() {
            out.push((
                format!("tool[{i}]"),
                CapsuleSpec { a: world_from_tcp * t.a, b: world_from_tcp * t.b, radius: t.radius },
            ));
        }
        out
    }

    /// The first link (base to tool) closer than the margin to an obstacle, with the nearest
    /// solid of that obstacle; `None` when the arm at `q` is clear.
    pub fn first_contact(&self, q: &Joints) -> Option<Contact> {
        for (link, c) in self.capsules(q) {
            let capsule = Capsule::new(vector(&c.a), vector(&c.b), c.radius as f32);
            for (obstacle, solids) in &self.obstacles {
                let nearest = solids
                    .iter()
                    .filter_map(|s| query::distance(&Pose::identity(), &capsule, &s.pose, s.shape.as_ref()).ok())
                    .map(|d| f64::from(d.distance))
                    .fold(f64::INFINITY, f64::min);
                if nearest < self.margin {
                    return Some(Contact { link, obstacle: obstacle.clone(), distance: nearest });
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::UR5;
    use crate::ur_sim::HOME_JOINTS;
    use nalgebra::Vector3;

    fn scene(yaml: &str) -> Scene {
        Scene::from_yaml(yaml, "test").unwrap()
    }

    #[test]
    fn capsules_follow_the_dh_chain_to_the_flange() {
        let m = CollisionModel::new(UR5, &Scene::default(), vec![], Isometry3::identity(), Isometry3::identity(), 0.0)
            .unwrap();
        let caps = m.capsules(&HOME_JOINTS);
        let flange = UR5.forward(&HOME_JOINTS).translation.vector;
        let wrist_3 = &caps.iter().find(|(n, _)| n == "wrist_3").unwrap().1;
        assert!((wrist_3.b.coords - flange).norm() < 1e-12);
        // At home the upper arm stands up, offset 0.136 m along the shoulder axis (−y here).
        let upper = &caps.iter().find(|(n, _)| n == "upper_arm").unwrap().1;
        assert!((upper.a.coords - Vector3::new(0.0, -0.13585, UR5.dh.d1)).norm() < 1e-9, "{upper:?}");
        assert!((upper.b.z - (UR5.dh.d1 - UR5.dh.a2)).abs() < 1e-9);
    }

    #[test]
    fn a_box_on_the_forearm_is_a_contact_and_one_beside_it_is_not() {
        // At home the forearm runs from the elbow (0, −0.016, 0.514) to x = −0.392 at that height.
        let model = |yaml: &str| {
            CollisionModel::new(UR5, &scene(yaml), vec![], Isometry3::identity(), Isometry3::identity(), 0.01).unwrap()
        };
        let on = model(
            "objects:\n  - name: crate\n    parts:\n      - box: { min: [-0.3, -0.1, 0.45], max: [-0.2, 0.1, 0.6] }\n",
        );
        let contact = on.first_contact(&HOME_JOINTS).unwrap();
        assert_eq!((contact.link.as_str(), contact.obstacle.as_str()), ("forearm", "crate"));
        assert_eq!(contact.distance, 0.0);
        let beside = model(
            "objects:\n  - name: crate\n    parts:\n      - box: { min: [-0.3, 0.3, 0.45], max: [-0.2, 0.5, 0.6] }\n",
        );
        assert_eq!(beside.first_contact(&HOME_JOINTS), None);
    }

    #[test]
    fn upright_cylinders_and_tool_capsules() {
        // The tool: a 20 cm rod straight out of the flange (TCP z), pointing down at home.
        let rod = vec![CapsuleSpec { a: Point3::origin(), b: Point3::new(0.0, 0.0, 0.2), radius: 0.01 }];
        let flange = UR5.forward(&HOME_JOINTS).translation.vector;
        let post = format!(
            "objects:\n  - name: post\n    parts:\n      - cylinder: {{ centre: [{}, {}], radius: 0.02, z: [0.0, {}] }}\n",
            flange.x,
            flange.y,
            flange.z - 0.15
        );
        let with_tool =
            CollisionModel::new(UR5, &scene(&post), rod, Isometry3::identity(), Isometry3::identity(), 0.005).unwrap();
        let contact = with_tool.first_contact(&HOME_JOINTS).unwrap();
        assert_eq!((contact.link.as_str(), contact.obstacle.as_str()), ("tool[0]", "post"));
        let bare = CollisionModel::new(UR5, &scene(&post), vec![], Isometry3::identity(), Isometry3::identity(), 0.005)
            .unwrap();
        assert_eq!(bare.first_contact(&HOME_JOINTS), None, "the flange itself is 15 cm above the post");
    }

    #[test]
    fn a_mesh_part_is_a_triangle_surface_relative_to_the_scene_file() {
        // A 20 cm square sheet (two triangles) held level 5 cm below the home flange.
        let dir = tempfile::tempdir().unwrap();
        let f = UR5.forward(&HOME_JOINTS).translation.vector;
        let z = f.z - 0.05;
        let corners = [[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]];
        let mut ply = String::from(
            "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n",
        );
        for [x, y] in corners {
            ply.push_str(&format!("{} {} {z}\n", f.x + x, f.y + y));
        }
        ply.push_str("4 0 1 2 3\n");
        std::fs::create_dir(dir.path().join("meshes")).unwrap();
        std::fs::write(dir.path().join("meshes/sheet.ply"), ply).unwrap();
        let scene_file = dir.path().join("scene.yaml");
        std::fs::write(
            &scene_file,
            "objects:\n  - name: sheet\n    parts:\n      - mesh: { path: meshes/sheet.ply }\n",
        )
        .unwrap();
        let scene = Scene::from_file(&scene_file).unwrap();
        let model = |margin| {
            CollisionModel::new(UR5, &scene, vec![], Isometry3::identity(), Isometry3::identity(), margin).unwrap()
        };
        // Wrist 3 ends at the flange with a 4.5 cm radius: 5 mm above the sheet.
        let contact = model(0.01).first_contact(&HOME_JOINTS).unwrap();
        assert_eq!((contact.link.as_str(), contact.obstacle.as_str()), ("wrist_3", "sheet"));
        assert!((contact.distance - 0.005).abs() < 1e-4, "{contact:?}");
        assert_eq!(model(0.004).first_contact(&HOME_JOINTS), None);
        // A missing mesh names the scene file, the object and the part.
        std::fs::write(&scene_file, "objects:\n  - name: sheet\n    parts:\n      - mesh: { path: gone.ply }\n")
            .unwrap();
        let err = Scene::from_file(&scene_file).unwrap_err().to_string();
        assert!(err.contains("object `sheet`, part 0") && err.contains("gone.ply"), "{err}");
    }

    #[test]
    fn camera_sim_scene_files_are_accepted_and_bad_parts_are_named() {
        let cell = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs/scenes/cell.yaml");
        let s = Scene::from_file(&cell).unwrap();
        assert!(s.obstacles.iter().any(|o| o.name == "table" && o.solids.len() == 5));
        let err = Scene::from_yaml(
            "objects:\n  - name: b\n    parts:\n      - box: { min: [1, 0, 0], max: [0, 1, 1] }\n",
            "s.yaml",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(err, "s.yaml: object `b`, part 0: each `min` coordinate must be below its `max`");
        assert!(Scene::from_yaml("objects: 3", "s.yaml").unwrap_err().to_string().starts_with("s.yaml: "));
        assert!(Scene::from_file(Path::new("/nonexistent.yaml")).is_err());
    }
}
