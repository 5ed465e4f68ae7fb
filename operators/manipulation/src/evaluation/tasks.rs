//! The four tool-use tasks of thesis Table 5.4 as random scenes: a held tool and a part on a
//! table, their shapes and poses drawn from ranges, their true affordance labels on every
//! surface, and the ground truth of the functional points, directions, axes and tangents.
//!
//! Object frames. A tool's frame has +x along its handle, from the butt towards the functional
//! end; a part's frame has +z along its axis, out of the table through its head, with the
//! origin at the foot. Every length is metres.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::random::Rng;
use super::sensor::{Camera, SensorNoise, estimate_normals_towards, render};
use super::solids::{Object, Placed, Primitive, Solid, Surface, SurfaceLabels, cuboid_face, cylinder_face};
use crate::contact::ScrewMode;
use crate::geometry::AffordanceLabel::{self, Grasp, Hammer, None as Plain, Screw};
use cellflow_api::schemas::affordance::{ObjectRole, encode_label};

/// The tasks of thesis Table 5.4.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Task {
    ScrewdriverScrew,
    SpannerBolt,
    SpannerNail,
    HammerNail,
}

impl Task {
    pub const ALL: [Task; 4] = [Task::ScrewdriverScrew, Task::SpannerBolt, Task::SpannerNail, Task::HammerNail];

    pub fn name(self) -> &'static str {
        match self {
            Task::ScrewdriverScrew => "screwdriver + slotted screw (screw)",
            Task::SpannerBolt => "spanner + bolt (screw)",
            Task::SpannerNail => "spanner + nail (hammer)",
            Task::HammerNail => "hammer + nail (hammer)",
        }
    }

    pub fn function(self) -> AffordanceLabel {
        match self {
            Task::ScrewdriverScrew | Task::SpannerBolt => Screw,
            Task::SpannerNail | Task::HammerNail => Hammer,
        }
    }

    /// How the tool stands to the part when screwing (the contact-pose parameter a planner
    /// sets for this task).
    pub fn screw_mode(self) -> ScrewMode {
        if self == Task::ScrewdriverScrew { ScrewMode::Along } else { ScrewMode::Across }
    }

    fn stream(self) -> u64 {
        match self {
            Task::ScrewdriverScrew => 1,
            Task::SpannerBolt => 2,
            Task::SpannerNail => 3,
            Task::HammerNail => 4,
        }
    }
}

/// Which cameras see the scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ViewKind {
    /// Two cameras on opposite sides, their points merged.
    Full,
    /// The first camera alone: the far sides are self-occluded.
    Partial,
}

impl ViewKind {
    pub const ALL: [ViewKind; 2] = [ViewKind::Full, ViewKind::Partial];

    pub fn name(self) -> &'static str {
        match self {
            ViewKind::Full => "full",
            ViewKind::Partial => "partial",
        }
    }
}

/// The truth about the held tool, in the world.
#[derive(Clone, Debug, PartialEq)]
pub struct ToolTruth {
    pub world_from_tool: Isometry3<f64>,
    /// The handle (tool frame): where a grasp point must lie.
    pub handle: Placed,
    /// Handle direction, from the handle towards the functional end.
    pub axis: Unit<Vector3<f64>>,
    /// Hammering: the faces that can strike (centre, outward normal); a flat tool has two.
    pub strike_faces: Vec<(Point3<f64>, Unit<Vector3<f64>>)>,
    /// Screwing: the point that goes onto the part's contact point (a jaw's centre, a blade's
    /// tip), the tangent across the contact faces (eq. 5.35), and the direction that must lie
    /// along the part's axis (a spanner's plane normal, a screwdriver's axis).
    pub screw: Option<ScrewTruth>,
}

/// The screwing elements of a tool (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScrewTruth {
    pub point: Point3<f64>,
    pub tangent: Unit<Vector3<f64>>,
    pub along_part_axis: Unit<Vector3<f64>>,
}

/// The truth about the part, in the world.
#[derive(Clone, Debug, PartialEq)]
pub struct PartTruth {
    /// The part's axis, out of the part through its functional end.
    pub axis: Unit<Vector3<f64>>,
    /// The functional point: a nail head's centre, a bolt head's centre, a slot's centre.
    pub contact: Point3<f64>,
    /// Screw parts: every valid tangent across a pair of contact faces (a hexagon has three).
    pub tangents: Vec<Unit<Vector3<f64>>>,
    pub tilt_deg: f64,
}

/// Ranges of one evaluation set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneOptions {
    pub seed: u64,
    /// σ of the depth noise is drawn from this range per sample (m).
    pub depth_sigma: (f64, f64),
    /// Outlier fraction range per sample.
    pub outlier_fraction: (f64, f64),
    /// Parts stand tilted by at least this (degrees).
    pub min_tilt_deg: f64,
    /// Parts stand tilted up to this (degrees).
    pub max_tilt_deg: f64,
    /// Neighbours for the normal estimation of the thinned cloud.
    pub normal_k: usize,
    /// Each object keeps at most this many points (the thesis' n_c = 3000).
    pub max_points_per_object: usize,
    pub focal_px: f64,
    pub image: (usize, usize),
}

impl Default for SceneOptions {
    fn default() -> SceneOptions {
        SceneOptions {
            seed: 20_250_512,
            depth_sigma: (0.0005, 0.002),
            outlier_fraction: (0.005, 0.02),
            min_tilt_deg: 0.0,
            max_tilt_deg: 15.0,
            normal_k: 15,
            max_points_per_object: 3000,
            focal_px: 1050.0,
            image: (1280, 960),
        }
    }
}

/// One labelled cloud of a task with its ground truth.
#[derive(Clone, Debug)]
pub struct Sample {
    pub task: Task,
    pub view: ViewKind,
    pub index: usize,
    pub xyz: Vec<[f32; 3]>,
    pub normal: Vec<[f32; 3]>,
    pub label: Vec<u16>,
    pub tool: ToolTruth,
    pub part: PartTruth,
    pub world_from_tcp_observed: Isometry3<f64>,
    pub depth_sigma: f64,
    pub outlier_fraction: f64,
}

/// A tool or part model before it is placed: its solids and truth in its own frame.
struct Model {
    solids: Vec<Solid>,
    bounds: (Point3<f64>, f64),
}

struct ToolModel {
    model: Model,
    handle: Placed,
    /// The point that is placed (a striking face's centre, a jaw's centre, a blade's tip).
    functional: Point3<f64>,
    strike_faces: Vec<(Point3<f64>, Vector3<f64>)>,
    screw: Option<(Point3<f64>, Vector3<f64>, Vector3<f64>)>,
    /// The tool-frame direction the robot turns towards the camera when it presents the tool.
    presented: Vector3<f64>,
    /// From the butt to the functional point along +x (for keeping the butt above the table).
    length: f64,
}

struct PartModel {
    model: Model,
    contact: Point3<f64>,
    tangents: Vec<Vector3<f64>>,
}

/// The pose that turns local +z onto `axis` and keeps local x horizontal-ish.
fn along(axis: Vector3<f64>, from: Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&from, &axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI))
}

fn cylinder_along_x(x0: f64, length: f64, radius: f64) -> Placed {
    Placed::new(
        Isometry3::from_parts(Translation3::new(x0, 0.0, 0.0), along(Vector3::x(), Vector3::z())),
        Primitive::Cylinder { radius, length },
    )
}

fn hammer(rng: &mut Rng) -> ToolModel {
    let length = rng.uniform(0.20, 0.30);
    let handle = if rng.chance(0.5) {
        cylinder_along_x(0.0, length, rng.uniform(0.010, 0.015))
    } else {
        let (hy, hz) = (rng.uniform(0.009, 0.013), rng.uniform(0.012, 0.017));
        Placed::at_origin(Primitive::cuboid([0.0, -hy, -hz], [length, hy, hz]))
    };
    let (below, above) = (rng.uniform(0.030, 0.045), rng.uniform(0.040, 0.070));
    let (head, face) = if rng.chance(0.5) {
        let (a, b) = (rng.uniform(0.022, 0.032), rng.uniform(0.022, 0.032));
        let head = Placed::at_origin(Primitive::cuboid(
            [length - a / 2.0, -b / 2.0, -below],
            [length + a / 2.0, b / 2.0, above],
        ));
        (Solid::new(head, SurfaceLabels::all(Plain).with(Surface::Body(cuboid_face::MIN_Z), Hammer)), a.max(b))
    } else {
        let radius = rng.uniform(0.011, 0.016);
        let head = Placed::new(
            Isometry3::translation(length, 0.0, -below),
            Primitive::Cylinder { radius, length: below + above },
        );
        (Solid::new(head, SurfaceLabels::all(Plain).with(Surface::Body(cylinder_face::BASE), Hammer)), 2.0 * radius)
    };
    let functional = Point3::new(length, 0.0, -below);
    ToolModel {
        model: Model {
            solids: vec![Solid::new(handle.clone(), SurfaceLabels::all(Grasp)), head],
            bounds: (Point3::new(length / 2.0, 0.0, 0.0), (length / 2.0 + face).hypot(above.max(below)) + 0.002),
        },
        handle,
        functional,
        strike_faces: vec![(functional, -Vector3::z())],
        screw: None,
        presented: -Vector3::z(),
        length,
    }
}

/// An open-end spanner lying in its xy plane, jaw opening `opening`, the head turned by up to
/// 15° about z as on real spanners.
fn spanner(rng: &mut Rng, opening: f64, for_screwing: bool) -> ToolModel {
    let s = opening;
    let thickness = rng.uniform(0.004, 0.007);
    let width = (rng.uniform(0.9, 1.3) * s).clamp(0.010, 0.022);
    let length = rng.uniform(0.10, 0.18);
    let depth = rng.uniform(0.9, 1.15) * s;
    let back = rng.uniform(0.35, 0.55) * s;
    let head_length = depth + back;
    let head_width = s + 2.0 * rng.uniform(0.55, 0.75) * s;
    let angle = rng.sign() * rng.uniform(0.0, 15f64.to_radians());
    // The handle is a little thinner than the head, so their flat faces never coincide.
    let handle = Placed::at_origin(Primitive::cuboid(
        [0.0, -width / 2.0, -0.4 * thickness],
        [length, width / 2.0, 0.4 * thickness],
    ));
    let head_frame = Isometry3::from_parts(
        Translation3::new(length, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
    );
    let overlap = 0.004;
    let body = Placed::new(
        head_frame,
        Primitive::cuboid(
            [-overlap, -head_width / 2.0, -thickness / 2.0],
            [head_length, head_width / 2.0, thickness / 2.0],
        ),
    );
    let jaw = Placed::new(
        head_frame,
        Primitive::cuboid([head_length - depth, -s / 2.0, -1.0], [head_length + 1.0, s / 2.0, 1.0]),
    );
    let labels = SurfaceLabels::all(Plain)
        .with(Surface::Body(cuboid_face::MIN_Z), Hammer)
        .with(Surface::Body(cuboid_face::MAX_Z), Hammer)
        .with(Surface::Cut { cut: 0, face: cuboid_face::MIN_Y }, Screw)
        .with(Surface::Cut { cut: 0, face: cuboid_face::MAX_Y }, Screw);
    let head = Solid::new(body, labels).cut(jaw);
    // The striking sides are the head's flat faces, a rectangle less the jaw: their centroid.
    let (a1, x1) = ((head_length + overlap) * head_width, (head_length - overlap) / 2.0);
    let (a2, x2) = (depth * s, head_length - depth / 2.0);
    let side_x = (a1 * x1 - a2 * x2) / (a1 - a2);
    let in_head = |p: Point3<f64>| head_frame * p;
    let head_z = head_frame.rotation * Vector3::z();
    let strike_faces = vec![
        (in_head(Point3::new(side_x, 0.0, thickness / 2.0)), head_z),
        (in_head(Point3::new(side_x, 0.0, -thickness / 2.0)), -head_z),
    ];
    let jaw_centre = in_head(Point3::new(head_length - depth / 2.0, 0.0, 0.0));
    let head_y = head_frame.rotation * Vector3::y();
    let side = rng.sign();
    let presented = if for_screwing {
        // Tilted about the jaw's depth axis so that the camera looks into the jaw.
        let beta = rng.sign() * rng.uniform(30f64, 50.0).to_radians();
        head_z * (side * beta.cos()) + head_y * beta.sin()
    } else {
        head_z * side
    };
    ToolModel {
        model: Model {
            solids: vec![Solid::new(handle.clone(), SurfaceLabels::all(Grasp)), head],
            bounds: (
                Point3::new((length + head_length) / 2.0, 0.0, 0.0),
                ((length + head_length) / 2.0).hypot(head_width) + 0.002,
            ),
        },
        handle,
        functional: if for_screwing { jaw_centre } else { strike_faces[0].0 },
        strike_faces,
        screw: Some((jaw_centre, head_y, head_z)),
        presented,
        length: length + head_length,
    }
}

/// A flat-bladed screwdriver for a slot `slot_width` wide in a head `head_diameter` across.
fn screwdriver(rng: &mut Rng, head_diameter: f64, slot_width: f64) -> ToolModel {
    let (handle_radius, handle_length) = (rng.uniform(0.012, 0.017), rng.uniform(0.08, 0.11));
    let (shaft_radius, shaft_length) = (rng.uniform(0.0025, 0.004), rng.uniform(0.06, 0.11));
    let blade_length = rng.uniform(0.008, 0.012);
    let width = rng.uniform(0.8, 0.95) * head_diameter;
    let thickness = rng.uniform(0.6, 0.85) * slot_width;
    let handle = cylinder_along_x(0.0, handle_length, handle_radius);
    let shaft = cylinder_along_x(handle_length - 0.005, shaft_length + 0.005, shaft_radius);
    let x0 = handle_length + shaft_length;
    let blade = Placed::at_origin(Primitive::cuboid(
        [x0 - 0.002, -width / 2.0, -thickness / 2.0],
        [x0 + blade_length, width / 2.0, thickness / 2.0],
    ));
    let tip = Point3::new(x0 + blade_length, 0.0, 0.0);
    let beta = rng.uniform(15f64, 40.0).to_radians();
    let total = x0 + blade_length;
    ToolModel {
        model: Model {
            solids: vec![
                Solid::new(handle.clone(), SurfaceLabels::all(Grasp)),
                Solid::new(shaft, SurfaceLabels::all(Plain)),
                Solid::new(blade, SurfaceLabels::all(Screw)),
            ],
            bounds: (Point3::new(total / 2.0, 0.0, 0.0), (total / 2.0).hypot(handle_radius.max(width)) + 0.002),
        },
        handle,
        functional: tip,
        strike_faces: vec![],
        screw: Some((tip, Vector3::z(), Vector3::x())),
        presented: Vector3::z() * (rng.sign() * beta.cos()) + Vector3::x() * beta.sin(),
        length: total,
    }
}

fn shaft(radius: f64, visible: f64) -> Solid {
    // 5 mm of it are in the board, under the table's surface.
    Solid::new(
        Placed::new(Isometry3::translation(0.0, 0.0, -0.005), Primitive::Cylinder { radius, length: visible + 0.005 }),
        SurfaceLabels::all(Plain),
    )
}

fn nail(rng: &mut Rng) -> PartModel {
    let radius = rng.uniform(0.0015, 0.003);
    let visible = rng.uniform(0.025, 0.06);
    let head_radius = rng.uniform((2.0 * radius + 0.0015).max(0.004), 0.008);
    let head_height = rng.uniform(0.0015, 0.003);
    let head = Solid::new(
        Placed::new(
            Isometry3::translation(0.0, 0.0, visible),
            Primitive::Cylinder { radius: head_radius, length: head_height },
        ),
        SurfaceLabels::all(Plain).with(Surface::Body(cylinder_face::TOP), Hammer),
    );
    let top = visible + head_height;
    PartModel {
        model: Model {
            solids: vec![shaft(radius, visible), head],
            bounds: (Point3::new(0.0, 0.0, top / 2.0), top / 2.0 + head_radius + 0.006),
        },
        contact: Point3::new(0.0, 0.0, top),
        tangents: vec![],
    }
}

/// A hexagon-head bolt of nominal diameter `d` (ISO 4017 proportions, roughly).
fn bolt(rng: &mut Rng, d: f64, across_flats: f64) -> PartModel {
    let head_height = rng.uniform(0.6, 0.7) * d;
    let visible = rng.uniform(0.003, 0.02);
    let mut labels = SurfaceLabels::all(Plain);
    for k in 0..6 {
        labels = labels.with(Surface::Body(k), Screw);
    }
    let head = Solid::new(
        Placed::new(Isometry3::translation(0.0, 0.0, visible), Primitive::hex_prism(across_flats, head_height)),
        labels,
    );
    let top = visible + head_height;
    let tangents = (0..3)
        .map(|k| {
            let a = (k as f64 * 60.0).to_radians();
            Vector3::new(a.cos(), a.sin(), 0.0)
        })
        .collect();
    PartModel {
        model: Model {
            solids: vec![shaft(d / 2.0, visible), head],
            bounds: (Point3::new(0.0, 0.0, top / 2.0), top / 2.0 + across_flats),
        },
        contact: Point3::new(0.0, 0.0, visible + head_height / 2.0),
        tangents,
    }
}

/// A slotted cheese-head screw (ISO 1207 proportions, roughly): head `head_diameter` across,
/// slot `slot_width` wide along the head's x.
fn slotted_screw(rng: &mut Rng, d: f64, head_diameter: f64, slot_width: f64) -> PartModel {
    let head_height = rng.uniform(0.6, 0.7) * d;
    let slot_depth = rng.uniform(0.4, 0.5) * head_height;
    let visible = rng.uniform(0.004, 0.02);
    let top = visible + head_height;
    let slot = Placed::at_origin(Primitive::cuboid(
        [-1.0, -slot_width / 2.0, top - slot_depth],
        [1.0, slot_width / 2.0, top + 1.0],
    ));
    let labels = SurfaceLabels::all(Plain)
        .with(Surface::Cut { cut: 0, face: cuboid_face::MIN_Y }, Screw)
        .with(Surface::Cut { cut: 0, face: cuboid_face::MAX_Y }, Screw)
        .with(Surface::Cut { cut: 0, face: cuboid_face::MIN_Z }, Screw);
    let head = Solid::new(
        Placed::new(
            Isometry3::translation(0.0, 0.0, visible),
            Primitive::Cylinder { radius: head_diameter / 2.0, length: head_height },
        ),
        labels,
    )
    .cut(slot);
    PartModel {
        model: Model {
            solids: vec![shaft(d / 2.0, visible), head],
            bounds: (Point3::new(0.0, 0.0, top / 2.0), top / 2.0 + head_diameter),
        },
        contact: Point3::new(0.0, 0.0, top - slot_depth / 2.0),
        tangents: vec![Vector3::y()],
    }
}

/// The tool and part models of `task`, sized to fit each other.
fn models(task: Task, rng: &mut Rng) -> (ToolModel, PartModel) {
    match task {
        Task::HammerNail => (hammer(rng), nail(rng)),
        Task::SpannerNail => {
            let opening = rng.uniform(0.010, 0.019);
            (spanner(rng, opening, false), nail(rng))
        }
        Task::SpannerBolt => {
            let d = rng.uniform(0.006, 0.016);
            let across_flats = rng.uniform(1.5, 1.7) * d;
            let part = bolt(rng, d, across_flats);
            (spanner(rng, across_flats + 0.0003, true), part)
        }
        Task::ScrewdriverScrew => {
            let d = rng.uniform(0.006, 0.012);
            let head_diameter = rng.uniform(1.55, 1.7) * d;
            let slot_width = rng.uniform(0.2, 0.26) * d;
            let part = slotted_screw(rng, d, head_diameter, slot_width);
            (screwdriver(rng, head_diameter, slot_width), part)
        }
    }
}

fn spherical(azimuth: f64, elevation: f64) -> Vector3<f64> {
    Vector3::new(elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin())
}

/// Draws sample `index` of `task`, seen as `view`. The partial view of an index is the first
/// camera of its full view, with the very same pixels and noise.
pub fn generate(task: Task, view: ViewKind, index: usize, options: &SceneOptions) -> Sample {
    let mut rng = Rng::for_item(options.seed, task.stream(), index as u64);
    let (tool_model, part_model) = models(task, &mut rng);

    // The part stands on the table near the origin, tilted and turned about its axis.
    let tilt = rng.uniform(options.min_tilt_deg, options.max_tilt_deg).to_radians();
    let tilt_about = Vector3::z_axis().cross(&spherical(rng.uniform(0.0, std::f64::consts::TAU), 0.0));
    let part_rotation = UnitQuaternion::from_axis_angle(&Unit::new_normalize(tilt_about), tilt)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.uniform(0.0, std::f64::consts::TAU));
    let world_from_part = Isometry3::from_parts(
        Translation3::new(rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.0),
        part_rotation,
    );
    let part_contact = world_from_part * part_model.contact;

    // The first camera's side; the held tool is beside the part as that camera sees it, raised.
    let azimuth = rng.uniform(0.0, std::f64::consts::TAU);
    let beside = azimuth + rng.sign() * rng.uniform(60f64, 120.0).to_radians();
    let functional_at = Point3::new(part_contact.x, part_contact.y, 0.0)
        + spherical(beside, 0.0) * rng.uniform(0.10, 0.16)
        + Vector3::z() * rng.uniform(0.12, 0.20);
    let first_elevation = rng.uniform(30f64, 55.0).to_radians();
    let opposite = azimuth + std::f64::consts::PI + rng.uniform(-30f64, 30.0).to_radians();
    let second_elevation = rng.uniform(30f64, 55.0).to_radians();

    // The robot presents the tool's functional side towards the first camera, 15–35° lower
    // than the line of sight (so the second camera sees its back), turned about that direction
    // so that the butt stays above the table.
    let shown = spherical(
        azimuth + rng.uniform(-20f64, 20.0).to_radians(),
        first_elevation - rng.uniform(15f64, 35.0).to_radians(),
    );
    let align = UnitQuaternion::rotation_between(&tool_model.presented.normalize(), &shown)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    let max_rise = (functional_at.z - 0.03) / tool_model.length;
    let mut rotation = align;
    let mut best_rise = f64::INFINITY;
    for _ in 0..64 {
        let roll =
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(shown), rng.uniform(0.0, std::f64::consts::TAU));
        let candidate = roll * align;
        let rise = (candidate * Vector3::x()).z;
        if rise < best_rise {
            best_rise = rise;
            rotation = candidate;
        }
        if rise <= max_rise {
            break;
        }
    }
    let world_from_tool = Isometry3::from_parts(
        Translation3::from(functional_at.coords - (rotation * tool_model.functional).coords),
        rotation,
    );

    let tool_object = Object {
        role: ObjectRole::Tool,
        solids: tool_model.model.solids.clone(),
        world_from_object: world_from_tool,
        bounds: tool_model.model.bounds,
    };
    let part_object = Object {
        role: ObjectRole::Part,
        solids: part_model.model.solids.clone(),
        world_from_object: world_from_part,
        bounds: part_model.model.bounds,
    };

    // Both cameras look at the middle of the scene from far enough to frame all of it.
    let (tool_centre, tool_radius) = tool_object.world_bounds();
    let (part_centre, part_radius) = part_object.world_bounds();
    let centre = Point3::from((tool_centre.coords + part_centre.coords) / 2.0);
    let scene_radius = ((tool_centre - part_centre).norm() / 2.0 + tool_radius.max(part_radius)).max(0.05);
    let (width, height) = options.image;
    let half_view = (height.min(width) as f64 / 2.0 / options.focal_px).atan();
    let framing = scene_radius / half_view.sin();
    let first = centre + spherical(azimuth, first_elevation) * rng.uniform(0.45, 0.6).max(framing);
    let second = centre + spherical(opposite, second_elevation) * rng.uniform(0.45, 0.6).max(framing);

    let depth_sigma = rng.uniform(options.depth_sigma.0, options.depth_sigma.1);
    let outlier_fraction = rng.uniform(options.outlier_fraction.0, options.outlier_fraction.1);
    let noise = SensorNoise { depth_sigma, outlier_fraction, outlier_shift: (0.005, 0.03) };
    let cameras = match view {
        ViewKind::Full => vec![first, second],
        ViewKind::Partial => vec![first],
    };
    let objects = [tool_object, part_object];
    // (point, camera, object, label) of every pixel of every camera.
    let mut sensed: Vec<(Point3<f64>, usize, ObjectRole, AffordanceLabel)> = Vec::new();
    for (k, position) in cameras.iter().enumerate() {
        let camera = Camera::looking_at(*position, centre, options.focal_px, width, height);
        let mut pixels = Rng::for_item(options.seed ^ 0x5eed, task.stream() * 16 + k as u64, index as u64);
        sensed.extend(
            render(&camera, &objects, 0.0, &noise, &mut pixels).into_iter().map(|s| (s.point, k, s.role, s.label)),
        );
    }
    // Each object keeps at most n_c points, drawn at random (as the thesis' model samples its
    // input); this keeps the share of flying pixels as the camera made it.
    let mut keep = Rng::for_item(options.seed ^ 0xc0ffee, task.stream(), index as u64);
    let mut kept: Vec<usize> = Vec::new();
    for role in [ObjectRole::Tool, ObjectRole::Part] {
        let mine: Vec<usize> = (0..sensed.len()).filter(|&i| sensed[i].2 == role).collect();
        kept.extend(keep.subset(mine.len(), options.max_points_per_object).into_iter().map(|k| mine[k]));
    }
    // Normals of the thinned cloud by k-NN PCA, each turned towards the camera that saw its
    // point (the driver knows which one did).
    let points: Vec<Point3<f64>> = kept.iter().map(|&i| sensed[i].0).collect();
    let normals = estimate_normals_towards(
        &points,
        &kept.iter().map(|&i| cameras[sensed[i].1]).collect::<Vec<_>>(),
        options.normal_k,
    );
    let (mut xyz, mut normal, mut label) = (vec![], vec![], vec![]);
    for (k, n) in normals.iter().enumerate() {
        let Some(n) = n else { continue };
        let (p, _, role, l) = sensed[kept[k]];
        xyz.push([p.x as f32, p.y as f32, p.z as f32]);
        normal.push([n.x as f32, n.y as f32, n.z as f32]);
        label.push(encode_label(role, l));
    }

    let tool_rotation = world_from_tool.rotation;
    let unit = |v: Vector3<f64>| Unit::new_normalize(tool_rotation * v);
    let tool = ToolTruth {
        world_from_tool,
        handle: tool_model.handle.clone(),
        axis: unit(Vector3::x()),
        strike_faces: tool_model.strike_faces.iter().map(|(p, n)| (world_from_tool * p, unit(*n))).collect(),
        screw: tool_model.screw.map(|(p, t, a)| ScrewTruth {
            point: world_from_tool * p,
            tangent: unit(t),
            along_part_axis: unit(a),
        }),
    };
    let part = PartTruth {
        axis: Unit::new_normalize(part_rotation * Vector3::z()),
        contact: part_contact,
        tangents: part_model.tangents.iter().map(|t| Unit::new_normalize(part_rotation * t)).collect(),
        tilt_deg: tilt.to_degrees(),
    };
    // The gripper holds the handle's middle, its z axis across the handle.
    let grasp = world_from_tool * Point3::new(tool_model.length * 0.25, 0.0, 0.0);
    let world_from_tcp_observed = Isometry3::from_parts(Translation3::from(grasp.coords), rotation);
    Sample { task, view, index, xyz, normal, label, tool, part, world_from_tcp_observed, depth_sigma, outlier_fraction }
}
