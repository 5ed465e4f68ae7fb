//! The scene file of `camera/sim` (YAML): a room, the objects standing in it (each a class and
//! one or more boxes and cylinders with a colour texture), the camera (image size, intrinsics,
//! path) and the sensor noise. [`Scene::load`] reads and checks it; errors name the file and
//! the field.
//!
//! ```yaml
//! name: cell
//! classes: [floor, wall, workstation, chair]   # label id = position + 1 (0 = nothing)
//! room: { size: [6.0, 5.0], height: 2.6 }      # floor z = 0 over [0, 6] x [0, 5], four walls
//! objects:
//!   - name: chair_1
//!     class: chair
//!     colour: [40, 90, 200]
//!     texture: checker                          # noise (default) | checker | stripes
//!     parts:
//!       - box: { min: [1.0, 1.0, 0.0], max: [1.4, 1.4, 0.45] }
//!       - cylinder: { centre: [2.0, 1.2], radius: 0.2, z: [0.0, 0.5] }
//! camera:
//!   width: 640
//!   height: 480                                 # fx, fy, cx, cy optional (TUM defaults, scaled)
//!   frames: 300
//!   fps: 30
//!   path:
//!     orbit: { centre: [3.0, 2.5], radius: 0.6, height: 1.3, pitch_deg: 20, sweep_deg: 360, facing: outward }
//!     # or waypoints: [ { position: [x, y, z], look_at: [x, y, z] }, ... ]
//!   viewpoints:                                 # fixed views `camera/sim` can take instead of the path
//!     arm: { position: [1.1, 3.4, 1.6], look_at: [1.1, 4.3, 0.9] }   # up: [x, y, z] optional
//!     # `top-down` is built in: straight down at the whole room (or every object), north up
//! sensor: { depth_scale: 5000, noise_k: 0.0015, dropout: 0.005, edge_holes: 0.6, seed: 7 }
//! lighting: { direction: [0.3, 0.5, 0.81], ambient: 0.7, diffuse: 0.3, exposure: 1.0 }   # optional, see lighting.rs
//! ```
//!
//! Optional looks (defaults = the fixed look above): an object's `texture_scale` (texel and
//! pattern size, 1 = 2 cm texels); the room's `floor_colour`, `floor_texture`, `wall_colours`
//! (four: south, north, west, east) and `wall_texture`; texture `grid` and `plain`.
//!
//! World frame: z up, metres; the floor is the plane z = 0.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cellflow_schemas::Intrinsics;
use serde::Deserialize;

use super::geometry::Solid;
use super::lighting::Lighting;
use super::noise::SensorNoise;
use super::path::{CameraPath, Viewpoint};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Why a scene file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// Not YAML, or YAML that does not have the scene's fields (the message names the field).
    #[error("{}: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    /// Well-formed but unusable: the field and why.
    #[error("{}: {field}: {reason}", path.display())]
    Invalid { path: PathBuf, field: String, reason: String },
}

/// The file's form.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    #[serde(default)]
    name: String,
    classes: Vec<String>,
    room: Option<RoomFile>,
    #[serde(default)]
    objects: Vec<ObjectFile>,
    camera: CameraFile,
    #[serde(default)]
    sensor: SensorNoise,
    #[serde(default)]
    lighting: Lighting,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RoomFile {
    size: [f64; 2],
    height: f64,
    #[serde(default = "default_wall_thickness")]
    wall_thickness: f64,
    #[serde(default = "default_floor_class")]
    floor_class: String,
    #[serde(default = "default_wall_class")]
    wall_class: String,
    #[serde(default = "default_floor_colour")]
    floor_colour: [u8; 3],
    #[serde(default = "default_floor_texture")]
    floor_texture: Texture,
    #[serde(default = "default_wall_colours")]
    wall_colours: [[u8; 3]; 4],
    #[serde(default = "default_wall_texture")]
    wall_texture: Texture,
}

fn default_wall_thickness() -> f64 {
    0.1
}
fn default_floor_class() -> String {
    "floor".into()
}
fn default_wall_class() -> String {
    "wall".into()
}
fn default_floor_colour() -> [u8; 3] {
    [150, 150, 140]
}
fn default_floor_texture() -> Texture {
    Texture::Checker
}
fn default_wall_colours() -> [[u8; 3]; 4] {
    [[170, 185, 200], [200, 190, 170], [180, 200, 180], [200, 180, 190]]
}
fn default_wall_texture() -> Texture {
    Texture::Stripes
}
fn unit_scale() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectFile {
    name: String,
    class: String,
    colour: [u8; 3],
    #[serde(default)]
    texture: Texture,
    #[serde(default = "unit_scale")]
    texture_scale: f64,
    parts: Vec<PartFile>,
}

#[derive(Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
enum PartFile {
    Box { min: [f64; 3], max: [f64; 3] },
    Cylinder { centre: [f64; 2], radius: f64, z: [f64; 2] },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    #[serde(default = "default_width")]
    width: u32,
    #[serde(default = "default_height")]
    height: u32,
    fx: Option<f64>,
    fy: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    #[serde(default = "default_frames")]
    frames: usize,
    #[serde(default = "default_fps")]
    fps: f64,
    path: CameraPath,
    #[serde(default)]
    viewpoints: BTreeMap<String, Viewpoint>,
}

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_frames() -> usize {
    300
}
fn default_fps() -> f64 {
    30.0
}

/// A surface pattern, so that colour registration has something to lock onto.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Texture {
    /// A per-2 cm-texel brightness hash.
    #[default]
    Noise,
    /// 24 cm light and dark squares, plus the hash.
    Checker,
    /// Soft stripes along the first surface axis, plus the hash.
    Stripes,
    /// Dark lines every 20 cm on both surface axes (tiles, pegboard), plus the hash.
    Grid,
    /// The base colour with a faint hash (a painted surface).
    Plain,
}

/// One solid of the scene with what a pixel that sees it records.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenePart {
    pub solid: Solid,
    /// Index into [`Scene::objects`].
    pub object: usize,
}

/// A named object of one class.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    pub name: String,
    /// Class id (position in [`Scene::classes`] + 1).
    pub label: u16,
    pub colour: [u8; 3],
    pub texture: Texture,
    /// Texel and pattern size relative to the 2 cm default.
    pub texture_scale: f64,
    /// Axis-aligned bounds of its parts.
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// A checked scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub name: String,
    /// Class names; label id `i + 1` is `classes[i]`.
    pub classes: Vec<String>,
    pub objects: Vec<SceneObject>,
    pub parts: Vec<ScenePart>,
    pub intrinsics: Intrinsics,
    pub frames: usize,
    pub fps: f64,
    pub path: CameraPath,
    /// Named fixed views of the scene file (`camera.viewpoints`); `top-down` is built in.
    pub viewpoints: BTreeMap<String, Viewpoint>,
    pub noise: SensorNoise,
    pub lighting: Lighting,
}

/// The name of the built-in view from above.
pub const TOP_DOWN: &str = "top-down";

impl Scene {
    /// Reads and checks a scene file.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io { path: path.into(), source })?;
        Scene::parse(&text, path)
    }

    /// Parses scene YAML; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<Scene, SceneError> {
        let file: SceneFile = serde_saphyr::from_str(text)
            .map_err(|e| SceneError::Syntax { path: origin.into(), message: e.to_string() })?;
        let invalid = |field: String, reason: String| SceneError::Invalid { path: origin.into(), field, reason };
        if file.classes.is_empty() {
            return Err(invalid("classes".into(), "at least one class is needed".into()));
        }
        if file.classes.len() >= u16::MAX as usize {
            return Err(invalid("classes".into(), "too many classes".into()));
        }
        let label_of = |name: &str, field: String| {
            file.classes.iter().position(|c| c == name).map(|i| i as u16 + 1).ok_or_else(|| {
                invalid(field, format!("class `{name}` is not in `classes` ({})", file.classes.join(", ")))
            })
        };
        let mut objects = Vec::new();
        let mut parts = Vec::new();
        let mut add = |name: String, label: u16, colour, texture, texture_scale, solids: Vec<Solid>| {
            let object = objects.len();
            let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for solid in solids {
                let (lo, hi) = solid.bounds();
                for k in 0..3 {
                    min[k] = min[k].min(lo[k]);
                    max[k] = max[k].max(hi[k]);
                }
                parts.push(ScenePart { solid, object });
            }
            objects.push(SceneObject { name, label, colour, texture, texture_scale, min, max });
        };

        if let Some(room) = &file.room {
            let [sx, sy] = room.size;
            let (h, w) = (room.height, room.wall_thickness);
            for (field, value) in
                [("room.size[0]", sx), ("room.size[1]", sy), ("room.height", h), ("room.wall_thickness", w)]
            {
                if !(value.is_finite() && value > 0.0) {
                    return Err(invalid(field.into(), format!("{value} is not a positive length")));
                }
            }
            let floor = label_of(&room.floor_class, "room.floor_class".into())?;
            let wall = label_of(&room.wall_class, "room.wall_class".into())?;
            add(
                "floor".into(),
                floor,
                room.floor_colour,
                room.floor_texture,
                1.0,
                vec![Solid::Box { min: [-w, -w, -w], max: [sx + w, sy + w, 0.0] }],
            );
            let walls = [
                ("wall_south", [-w, -w, 0.0], [sx + w, 0.0, h]),
                ("wall_north", [-w, sy, 0.0], [sx + w, sy + w, h]),
                ("wall_west", [-w, 0.0, 0.0], [0.0, sy, h]),
                ("wall_east", [sx, 0.0, 0.0], [sx + w, sy, h]),
            ];
            for (i, (name, min, max)) in walls.into_iter().enumerate() {
                add(name.into(), wall, room.wall_colours[i], room.wall_texture, 1.0, vec![Solid::Box { min, max }]);
            }
        }
        for (i, object) in file.objects.iter().enumerate() {
            let field = |rest: &str| format!("objects[{i}] ({}){rest}", object.name);
            let label = label_of(&object.class, field(".class"))?;
            if object.parts.is_empty() {
                return Err(invalid(field(".parts"), "an object needs at least one part".into()));
            }
            let mut solids = Vec::new();
            for (j, part) in object.parts.iter().enumerate() {
                let solid = match *part {
                    PartFile::Box { min, max } => {
                        if (0..3).any(|k| !(min[k].is_finite() && max[k].is_finite() && min[k] < max[k])) {
                            return Err(invalid(
                                field(&format!(".parts[{j}].box")),
                                format!("min {min:?} must be below max {max:?} on every axis"),
                            ));
                        }
                        Solid::Box { min, max }
                    }
                    PartFile::Cylinder { centre, radius, z } => {
                        if !(radius.is_finite() && radius > 0.0 && z[0] < z[1] && centre.iter().all(|c| c.is_finite()))
                        {
                            return Err(invalid(
                                field(&format!(".parts[{j}].cylinder")),
                                format!("needs a positive radius (got {radius}) and z[0] < z[1] (got {z:?})"),
                            ));
                        }
                        Solid::Cylinder { centre, radius, z }
                    }
                };
                solids.push(solid);
            }
            if !(object.texture_scale.is_finite() && object.texture_scale > 0.0) {
                return Err(invalid(
                    field(".texture_scale"),
                    format!("{} is not a positive scale", object.texture_scale),
                ));
            }
            add(object.name.clone(), label, object.colour, object.texture, object.texture_scale, solids);
        }
        if parts.is_empty() {
            return Err(invalid("objects".into(), "the scene has neither a room nor objects".into()));
        }

        let c = &file.camera;
        if c.width == 0 || c.height == 0 || c.width > 8192 || c.height > 8192 {
            return Err(invalid(
                "camera.width/height".into(),
                format!("{}x{} is not an image size", c.width, c.height),
            ));
        }
        // TUM's default camera (fx 525 at 640 px), scaled to the width.
        let scale = c.width as f64 / Intrinsics::TUM_DEFAULT.width as f64;
        let intrinsics = Intrinsics {
            width: c.width,
            height: c.height,
            fx: c.fx.unwrap_or(Intrinsics::TUM_DEFAULT.fx * scale),
            fy: c.fy.unwrap_or(Intrinsics::TUM_DEFAULT.fy * scale),
            cx: c.cx.unwrap_or((c.width as f64 - 1.0) / 2.0),
            cy: c.cy.unwrap_or((c.height as f64 - 1.0) / 2.0),
        };
        intrinsics.validate().map_err(|reason| invalid("camera".into(), reason.to_string()))?;
        if c.frames == 0 {
            return Err(invalid("camera.frames".into(), "must be at least 1".into()));
        }
        if !(c.fps.is_finite() && c.fps > 0.0) {
            return Err(invalid("camera.fps".into(), format!("{} is not a positive rate", c.fps)));
        }
        c.path.validate().map_err(|(field, reason)| invalid(format!("camera.path.{field}"), reason))?;
        for (name, view) in &c.viewpoints {
            if name == TOP_DOWN {
                return Err(invalid(format!("camera.viewpoints.{name}"), "`top-down` is built in".into()));
            }
            if view.pose().is_none() {
                return Err(invalid(
                    format!("camera.viewpoints.{name}"),
                    "look_at must differ from position, and `up` must not be the viewing direction".into(),
                ));
            }
        }
        file.sensor.validate().map_err(|(field, reason)| invalid(format!("sensor.{field}"), reason))?;
        file.lighting.validate().map_err(|(field, reason)| invalid(format!("lighting.{field}"), reason))?;

        Ok(Scene {
            name: file.name,
            classes: file.classes,
            objects,
            parts,
            intrinsics,
            frames: c.frames,
            fps: c.fps,
            path: c.path.clone(),
            viewpoints: c.viewpoints.clone(),
            noise: file.sensor,
            lighting: file.lighting,
        })
    }

    /// The pose of the fixed view `name`: one of the scene file's `camera.viewpoints`, or
    /// [`TOP_DOWN`], straight down over the middle of every solid's bounds from high enough that
    /// their extent on the floor (z = 0) fits the image with a 5 % margin (what stands taller
    /// looks larger), image x along world x and image up along world y.
    pub fn viewpoint(&self, name: &str) -> Option<Isometry3<f64>> {
        if name != TOP_DOWN {
            return self.viewpoints.get(name).and_then(Viewpoint::pose);
        }
        let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for o in &self.objects {
            for k in 0..3 {
                min[k] = min[k].min(o.min[k]);
                max[k] = max[k].max(o.max[k]);
            }
        }
        let k = self.intrinsics;
        let half = [(max[0] - min[0]) / 2.0, (max[1] - min[1]) / 2.0];
        // Distance at which each half extent fills half the image, plus the margin.
        let distance = 1.05 * (half[0] * k.fx / (k.width as f64 / 2.0)).max(half[1] * k.fy / (k.height as f64 / 2.0));
        let eye = Vector3::new((min[0] + max[0]) / 2.0, (min[1] + max[1]) / 2.0, distance);
        // Camera axes in the world: x right = +x, y down = -y, z forward = -z.
        let axes = Matrix3::from_columns(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
        Some(Isometry3::from_parts(Translation3::from(eye), rotation))
    }

    /// The class name of a label id (`None` for 0 or an unknown id).
    pub fn class_name(&self, label: u16) -> Option<&str> {
        (label as usize).checked_sub(1).and_then(|i| self.classes.get(i)).map(String::as_str)
    }

    /// Unsigned distance from `p` to the nearest scene surface (metres).
    pub fn surface_distance(&self, p: &nalgebra::Point3<f64>) -> f64 {
        self.parts.iter().map(|part| part.solid.surface_distance(p)).fold(f64::INFINITY, f64::min)
    }

    /// The scene at another image size (intrinsics scaled, so the field of view is kept).
    pub fn with_image_size(mut self, width: u32, height: u32) -> Scene {
        let (sx, sy) = (width as f64 / self.intrinsics.width as f64, height as f64 / self.intrinsics.height as f64);
        let k = self.intrinsics;
        self.intrinsics = Intrinsics {
            width,
            height,
            fx: k.fx * sx,
            fy: k.fy * sy,
            cx: (k.cx + 0.5) * sx - 0.5,
            cy: (k.cy + 0.5) * sy - 0.5,
        };
        self
    }
}
