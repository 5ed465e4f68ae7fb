//! `camera/sim`: a procedural RGB-D camera over a manufacturing cell, with exact ground truth.
//!
//! - [`Scene`] (`scene.rs`): the YAML scene file — room, objects made of boxes and cylinders
//!   with colour textures, camera, sensor — read and checked with errors naming file and field;
//! - `geometry.rs`: the solids ([`Solid`]): ray intersection, surface distance, triangulation;
//! - `render.rs`: exact ray casting, rows split across threads ([`Scene::render_exact`]);
//! - [`SensorNoise`] (`noise.rs`): σ = k·z² axial noise, dropout, holes at depth edges, range,
//!   quantisation, colour blur and noise, all seeded;
//! - [`Lighting`] (`lighting.rs`): the light, exposure and white balance;
//! - [`CameraPath`] (`path.rs`): orbit or waypoints; fixed [`Viewpoint`]s (named in the scene
//!   file, e.g. an arm-mounted camera, or the built-in `top-down` view of the whole room);
//! - `ground_truth.rs`: frames with their pose and labels ([`Scene::frame`]), the scene mesh
//!   (PLY), object boxes (JSON) and [`Scene::write_sequence`] in the TUM RGB-D layout, which
//!   `camera/replay` and Open3D read;
//! - the source operator `camera/sim` is `ops/sim.rs`.
//!
//! `graphs/scenes/cell.yaml` is the manufacturing cell of chapter 4 (floor, walls, workstation,
//! shelf, cabinet, table, chairs, an AGV).

mod geometry;
mod ground_truth;
mod lighting;
mod noise;
mod path;
mod render;
mod scene;

pub use geometry::{CYLINDER_SEGMENTS, Hit, Solid};
pub use ground_truth::{FIRST_STAMP_NS, ObjectBox, SceneMesh, SimFrame, SimWriteError};
pub use lighting::{Lighting, blur_rgb};
pub use noise::SensorNoise;
pub use path::{CameraPath, Facing, Orbit, Viewpoint, Waypoint, look_at, look_at_with_up};
pub use render::ExactView;
pub use scene::{Scene, SceneError, SceneObject, ScenePart, TOP_DOWN, Texture};

#[cfg(test)]
mod tests;
