//! The analytic shapes the evaluation set is made of, and ray casting against them.
//!
//! A [`Solid`] is one convex [`Primitive`] (a box, a hexagonal prism, a capped cylinder) with
//! convex cuts taken out of it (a spanner's jaw, a screw's slot). Every surface of a solid
//! carries an affordance label ([`SurfaceLabels`]), so a ray hit yields a point, its outward
//! normal and its true label. An [`Object`] is a rigid set of solids with a world pose.
//!
//! Conventions: each primitive lives in its own frame, placed in the object's frame by
//! `object_from_primitive`; the object is placed in the world by `world_from_object`. Lengths
//! are metres.

use nalgebra::{Isometry3, Point3, Unit, Vector3};

use crate::geometry::AffordanceLabel;
use cellflow_api::schemas::affordance::ObjectRole;

/// A ray `origin + t·direction`, `direction` unit.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: Point3<f64>,
    pub direction: Unit<Vector3<f64>>,
}

impl Ray {
    fn transformed(&self, frame_from_world: &Isometry3<f64>) -> Ray {
        Ray { origin: frame_from_world * self.origin, direction: frame_from_world.rotation * self.direction }
    }

    pub fn at(&self, t: f64) -> Point3<f64> {
        self.origin + self.direction.into_inner() * t
    }
}

/// Where a ray crosses a convex primitive: it enters at `t_in` through face `face_in` (outward
/// normal `normal_in`) and leaves at `t_out`. Normals are in the primitive's frame.
#[derive(Clone, Copy, Debug)]
struct Crossing {
    t_in: f64,
    face_in: usize,
    normal_in: Vector3<f64>,
    t_out: f64,
    face_out: usize,
    normal_out: Vector3<f64>,
}

/// A convex shape in its own frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Primitive {
    /// The intersection of half-spaces `n·x ≤ d` (`n` the outward unit normal of face k).
    Polyhedron(Vec<(Vector3<f64>, f64)>),
    /// A cylinder about +z from z = 0 to `length`. Faces: 0 the side, 1 the base (z = 0), 2 the
    /// top (z = length).
    Cylinder { radius: f64, length: f64 },
}

/// Face indices of [`Primitive::cuboid`]: −x, +x, −y, +y, −z, +z.
pub mod cuboid_face {
    pub const MIN_X: usize = 0;
    pub const MAX_X: usize = 1;
    pub const MIN_Y: usize = 2;
    pub const MAX_Y: usize = 3;
    pub const MIN_Z: usize = 4;
    pub const MAX_Z: usize = 5;
}

/// Face indices of [`Primitive::Cylinder`].
pub mod cylinder_face {
    pub const SIDE: usize = 0;
    pub const BASE: usize = 1;
    pub const TOP: usize = 2;
}

impl Primitive {
    /// The box `min ≤ x ≤ max`; faces in the order of [`cuboid_face`].
    pub fn cuboid(min: [f64; 3], max: [f64; 3]) -> Primitive {
        let mut planes = Vec::with_capacity(6);
        for axis in 0..3 {
            let mut n = Vector3::zeros();
            n[axis] = -1.0;
            planes.push((n, -min[axis]));
            n[axis] = 1.0;
            planes.push((n, max[axis]));
        }
        Primitive::Polyhedron(planes)
    }

    /// A regular hexagonal prism about +z from z = 0 to `height`, `across_flats` between
    /// opposite side faces. Faces 0–5 are the sides, face k with outward normal at k·60° from +x;
    /// face 6 the base, face 7 the top.
    pub fn hex_prism(across_flats: f64, height: f64) -> Primitive {
        let mut planes: Vec<(Vector3<f64>, f64)> = (0..6)
            .map(|k| {
                let a = (k as f64 * 60.0).to_radians();
                (Vector3::new(a.cos(), a.sin(), 0.0), across_flats / 2.0)
            })
            .collect();
        planes.push((-Vector3::z(), 0.0));
        planes.push((Vector3::z(), height));
        Primitive::Polyhedron(planes)
    }

    fn crossing(&self, ray: &Ray) -> Option<Crossing> {
        match self {
            Primitive::Polyhedron(planes) => polyhedron_crossing(planes, ray),
            Primitive::Cylinder { radius, length } => cylinder_crossing(*radius, *length, ray),
        }
    }

    /// Distance from `p` (primitive frame) to the solid; 0 inside. Exact for boxes and
    /// cylinders; for other polyhedra the largest plane distance (a lower bound).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        match self {
            Primitive::Polyhedron(planes) if planes.len() == 6 && is_axis_aligned(planes) => {
                let mut outside = Vector3::zeros();
                for axis in 0..3 {
                    let (lo, hi) = (-planes[2 * axis].1, planes[2 * axis + 1].1);
                    outside[axis] = (lo - p[axis]).max(p[axis] - hi).max(0.0);
                }
                outside.norm()
            }
            Primitive::Polyhedron(planes) => planes.iter().map(|(n, d)| n.dot(&p.coords) - d).fold(0.0, f64::max),
            Primitive::Cylinder { radius, length } => {
                let radial = (p.x.hypot(p.y) - radius).max(0.0);
                let axial = (-p.z).max(p.z - length).max(0.0);
                radial.hypot(axial)
            }
        }
    }
}

fn is_axis_aligned(planes: &[(Vector3<f64>, f64)]) -> bool {
    planes.iter().enumerate().all(|(k, (n, _))| {
        let mut e = Vector3::zeros();
        e[k / 2] = if k % 2 == 0 { -1.0 } else { 1.0 };
        (n - e).norm() < 1e-12
    })
}

fn polyhedron_crossing(planes: &[(Vector3<f64>, f64)], ray: &Ray) -> Option<Crossing> {
    let (mut t_in, mut t_out) = (f64::NEG_INFINITY, f64::INFINITY);
    let (mut face_in, mut face_out) = (usize::MAX, usize::MAX);
    for (k, (n, d)) in planes.iter().enumerate() {
        let denom = n.dot(&ray.direction);
        let dist = d - n.dot(&ray.origin.coords);
        if denom.abs() < 1e-15 {
            if dist < 0.0 {
                return None;
            }
            continue;
        }
        let t = dist / denom;
        if denom < 0.0 {
            if t > t_in {
                t_in = t;
                face_in = k;
            }
        } else if t < t_out {
            t_out = t;
            face_out = k;
        }
    }
    if t_in > t_out || face_in == usize::MAX || face_out == usize::MAX {
        return None;
    }
    Some(Crossing { t_in, face_in, normal_in: planes[face_in].0, t_out, face_out, normal_out: planes[face_out].0 })
}

fn cylinder_crossing(radius: f64, length: f64, ray: &Ray) -> Option<Crossing> {
    let (o, d) = (ray.origin, ray.direction.into_inner());
    // Side: (ox + t dx)² + (oy + t dy)² = r².
    let a = d.x * d.x + d.y * d.y;
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let side_normal = |t: f64| {
        let p = o + d * t;
        Vector3::new(p.x, p.y, 0.0).normalize()
    };
    if a > 1e-15 {
        let b = 2.0 * (o.x * d.x + o.y * d.y);
        let c = o.x * o.x + o.y * o.y - radius * radius;
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        t0 = (-b - s) / (2.0 * a);
        t1 = (-b + s) / (2.0 * a);
    } else if o.x * o.x + o.y * o.y > radius * radius {
        return None;
    }
    let (mut t_in, mut face_in) = (t0, cylinder_face::SIDE);
    let (mut t_out, mut face_out) = (t1, cylinder_face::SIDE);
    // Caps: 0 ≤ z ≤ length.
    if d.z.abs() < 1e-15 {
        if o.z < 0.0 || o.z > length {
            return None;
        }
    } else {
        let (ta, tb) = ((0.0 - o.z) / d.z, (length - o.z) / d.z);
        let (enter, enter_face, leave, leave_face) = if d.z > 0.0 {
            (ta, cylinder_face::BASE, tb, cylinder_face::TOP)
        } else {
            (tb, cylinder_face::TOP, ta, cylinder_face::BASE)
        };
        if enter > t_in {
            t_in = enter;
            face_in = enter_face;
        }
        if leave < t_out {
            t_out = leave;
            face_out = leave_face;
        }
    }
    if t_in > t_out || !t_in.is_finite() || !t_out.is_finite() {
        return None;
    }
    let normal = |face: usize, t: f64| match face {
        cylinder_face::BASE => -Vector3::z(),
        cylinder_face::TOP => Vector3::z(),
        _ => side_normal(t),
    };
    Some(Crossing {
        t_in,
        face_in,
        normal_in: normal(face_in, t_in),
        t_out,
        face_out,
        normal_out: normal(face_out, t_out),
    })
}

/// A primitive placed in an object's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Placed {
    pub object_from_primitive: Isometry3<f64>,
    pub primitive: Primitive,
}

impl Placed {
    pub fn new(object_from_primitive: Isometry3<f64>, primitive: Primitive) -> Placed {
        Placed { object_from_primitive, primitive }
    }

    pub fn at_origin(primitive: Primitive) -> Placed {
        Placed::new(Isometry3::identity(), primitive)
    }

    fn crossing(&self, ray: &Ray) -> Option<(Crossing, Isometry3<f64>)> {
        let local = ray.transformed(&self.object_from_primitive.inverse());
        self.primitive.crossing(&local).map(|c| (c, self.object_from_primitive))
    }

    /// Distance from `p` (object frame) to the solid.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.primitive.distance(&(self.object_from_primitive.inverse() * p))
    }
}

/// One surface of a solid: a face of its body or a face of one of its cuts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    Body(usize),
    Cut { cut: usize, face: usize },
}

/// The label of each surface of a solid: `default`, except the surfaces listed.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceLabels {
    pub default: AffordanceLabel,
    pub except: Vec<(Surface, AffordanceLabel)>,
}

impl SurfaceLabels {
    pub fn all(label: AffordanceLabel) -> SurfaceLabels {
        SurfaceLabels { default: label, except: vec![] }
    }

    pub fn with(mut self, surface: Surface, label: AffordanceLabel) -> SurfaceLabels {
        self.except.push((surface, label));
        self
    }

    fn of(&self, surface: Surface) -> AffordanceLabel {
        self.except.iter().find(|(s, _)| *s == surface).map_or(self.default, |(_, l)| *l)
    }
}

/// A convex body minus convex cuts, with labelled surfaces.
#[derive(Clone, Debug, PartialEq)]
pub struct Solid {
    pub body: Placed,
    pub cuts: Vec<Placed>,
    pub labels: SurfaceLabels,
}

/// A ray's first visible surface point (object frame).
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub normal: Vector3<f64>,
    pub label: AffordanceLabel,
}

impl Solid {
    pub fn new(body: Placed, labels: SurfaceLabels) -> Solid {
        Solid { body, cuts: vec![], labels }
    }

    pub fn cut(mut self, cut: Placed) -> Solid {
        self.cuts.push(cut);
        self
    }

    /// The first point at t ≥ 0 where `ray` (object frame) meets the material.
    fn hit(&self, ray: &Ray) -> Option<Hit> {
        let (body, body_pose) = self.body.crossing(ray)?;
        if body.t_out < 0.0 {
            return None;
        }
        let cuts: Vec<Option<(Crossing, Isometry3<f64>)>> = self.cuts.iter().map(|c| c.crossing(ray)).collect();
        let inside_a_cut = |t: f64| cuts.iter().flatten().any(|(c, _)| t > c.t_in + 1e-12 && t < c.t_out - 1e-12);
        let mut best: Option<Hit> = None;
        let mut consider = |t: f64, normal: Vector3<f64>, surface: Surface| {
            if t >= 0.0
                && t >= body.t_in - 1e-12
                && t <= body.t_out + 1e-12
                && !inside_a_cut(t)
                && best.is_none_or(|b| t < b.t)
            {
                best = Some(Hit { t, normal, label: self.labels.of(surface) });
            }
        };
        consider(body.t_in, body_pose.rotation * body.normal_in, Surface::Body(body.face_in));
        for (k, crossing) in cuts.iter().enumerate() {
            if let Some((c, pose)) = crossing {
                // Leaving a cut is entering the material; its surface faces back into the cut.
                consider(c.t_out, -(pose.rotation * c.normal_out), Surface::Cut { cut: k, face: c.face_out });
            }
        }
        best
    }
}

/// A rigid object: solids in its frame, placed in the world.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    pub role: ObjectRole,
    pub solids: Vec<Solid>,
    pub world_from_object: Isometry3<f64>,
    /// A sphere (object frame centre, radius) that holds every solid, for culling.
    pub bounds: (Point3<f64>, f64),
}

/// A visible surface point in the world.
#[derive(Clone, Copy, Debug)]
pub struct WorldHit {
    pub t: f64,
    pub point: Point3<f64>,
    pub normal: Unit<Vector3<f64>>,
    pub role: ObjectRole,
    pub label: AffordanceLabel,
}

impl Object {
    /// The nearest visible point of this object along a world ray.
    pub fn hit(&self, ray: &Ray) -> Option<WorldHit> {
        let local = ray.transformed(&self.world_from_object.inverse());
        let (centre, radius) = self.bounds;
        let to_centre = centre - local.origin;
        let along = to_centre.dot(&local.direction);
        if to_centre.norm_squared() - along * along > radius * radius {
            return None;
        }
        let hit = self.solids.iter().filter_map(|s| s.hit(&local)).min_by(|a, b| a.t.total_cmp(&b.t))?;
        let normal = Unit::new_normalize(self.world_from_object.rotation * hit.normal);
        Some(WorldHit { t: hit.t, point: ray.at(hit.t), normal, role: self.role, label: hit.label })
    }

    /// The bounding sphere in the world.
    pub fn world_bounds(&self) -> (Point3<f64>, f64) {
        (self.world_from_object * self.bounds.0, self.bounds.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use AffordanceLabel::{Hammer, None as Plain, Screw};

    fn ray(o: [f64; 3], d: [f64; 3]) -> Ray {
        Ray { origin: Point3::from(o), direction: Unit::new_normalize(Vector3::from(d)) }
    }

    #[test]
    fn rays_meet_boxes_cylinders_and_prisms_where_expected() {
        let cube = Solid::new(
            Placed::at_origin(Primitive::cuboid([-0.01; 3], [0.01; 3])),
            SurfaceLabels::all(Plain).with(Surface::Body(cuboid_face::MAX_Z), Hammer),
        );
        let hit = cube.hit(&ray([0.0, 0.0, 1.0], [0.0, 0.0, -1.0])).unwrap();
        assert!((hit.t - 0.99).abs() < 1e-12 && (hit.normal - Vector3::z()).norm() < 1e-12);
        assert_eq!(hit.label, Hammer);
        assert_eq!(cube.hit(&ray([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0])).unwrap().label, Plain);
        assert!(cube.hit(&ray([0.0, 0.5, 1.0], [0.0, 0.0, -1.0])).is_none());

        let cylinder =
            Solid::new(Placed::at_origin(Primitive::Cylinder { radius: 0.02, length: 0.1 }), SurfaceLabels::all(Plain));
        let side = cylinder.hit(&ray([1.0, 0.0, 0.05], [-1.0, 0.0, 0.0])).unwrap();
        assert!((side.t - 0.98).abs() < 1e-12 && (side.normal - Vector3::x()).norm() < 1e-12);
        let top = cylinder.hit(&ray([0.01, 0.0, 1.0], [0.0, 0.0, -1.0])).unwrap();
        assert!((top.t - 0.9).abs() < 1e-12 && (top.normal - Vector3::z()).norm() < 1e-12);

        let hex = Solid::new(Placed::at_origin(Primitive::hex_prism(0.02, 0.01)), SurfaceLabels::all(Screw));
        let flat = hex.hit(&ray([1.0, 0.0, 0.005], [-1.0, 0.0, 0.0])).unwrap();
        assert!((flat.t - 0.99).abs() < 1e-12, "{}", flat.t);
    }

    #[test]
    fn a_cut_leaves_a_slot_whose_walls_face_into_it() {
        // A plate with a slot |y| < 0.005 through it along z for x > 0: a ray down the slot
        // misses, a ray at the slot's wall sees a wall facing into the slot.
        let plate = Solid::new(
            Placed::at_origin(Primitive::cuboid([-0.05, -0.02, -0.003], [0.05, 0.02, 0.003])),
            SurfaceLabels::all(Hammer).with(Surface::Cut { cut: 0, face: cuboid_face::MIN_Y }, Screw),
        )
        .cut(Placed::at_origin(Primitive::cuboid([0.0, -0.005, -1.0], [1.0, 0.005, 1.0])));
        assert!(plate.hit(&ray([0.02, 0.0, 1.0], [0.0, 0.0, -1.0])).is_none());
        assert_eq!(plate.hit(&ray([-0.02, 0.0, 1.0], [0.0, 0.0, -1.0])).unwrap().label, Hammer);
        // From inside the slot looking along −y at the wall y = −0.005 (the cut's −y face).
        let wall = plate.hit(&ray([0.02, 0.0, 0.0], [0.0, -1.0, 0.0])).unwrap();
        assert!((wall.t - 0.005).abs() < 1e-12);
        assert!((wall.normal - Vector3::y()).norm() < 1e-12, "{:?}", wall.normal);
        assert_eq!(wall.label, Screw);
    }

    #[test]
    fn distances_to_boxes_and_cylinders() {
        let b = Primitive::cuboid([0.0; 3], [1.0; 3]);
        assert!((b.distance(&Point3::new(2.0, 0.5, 0.5)) - 1.0).abs() < 1e-12);
        assert_eq!(b.distance(&Point3::new(0.5, 0.5, 0.5)), 0.0);
        let c = Primitive::Cylinder { radius: 1.0, length: 2.0 };
        assert!((c.distance(&Point3::new(3.0, 0.0, 1.0)) - 2.0).abs() < 1e-12);
        assert!((c.distance(&Point3::new(0.0, 0.0, -1.0)) - 1.0).abs() < 1e-12);
    }
}
