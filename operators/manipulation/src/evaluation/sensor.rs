//! A depth camera over the analytic scene: a pinhole camera casts one ray per pixel, the first
//! surface it meets is back-projected to a point (surfaces seen nearly edge-on often return
//! nothing, as on real depth cameras), depth noise moves the point along its ray,
//! a fraction of pixels become flying outliers, and normals are estimated by k-NN PCA and turned
//! towards the camera that saw each point, as a point-cloud pipeline does.

use nalgebra::{Matrix3, Point3, Rotation3, Unit, UnitQuaternion, Vector3};

use super::random::Rng;
use super::solids::{Object, Ray};
use crate::geometry::neighbours::NeighbourIndex;
use crate::geometry::{AffordanceLabel, Pca};
use cellflow_api::schemas::affordance::ObjectRole;

/// Incidence angles from which a pixel may return no depth, and beyond which none does.
const GRAZING_FROM_DEG: f64 = 75.0;
const GRAZING_TO_DEG: f64 = 85.0;

/// A pinhole camera: `world_from_camera` has x right, y down, z forward (the optical axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub position: Point3<f64>,
    pub world_from_camera: UnitQuaternion<f64>,
    /// Focal length in pixels.
    pub focal: f64,
    pub width: usize,
    pub height: usize,
}

impl Camera {
    /// A camera at `position` looking at `target`, image rows running downwards in the world.
    pub fn looking_at(position: Point3<f64>, target: Point3<f64>, focal: f64, width: usize, height: usize) -> Camera {
        let forward = (target - position).normalize();
        let helper = if forward.z.abs() > 0.99 { Vector3::x() } else { Vector3::z() };
        let right = forward.cross(&helper).normalize();
        let down = forward.cross(&right);
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
        Camera { position, world_from_camera: UnitQuaternion::from_rotation_matrix(&rotation), focal, width, height }
    }

    /// The ray through pixel centre (u, v).
    pub fn ray(&self, u: f64, v: f64) -> Ray {
        let (cx, cy) = (self.width as f64 / 2.0, self.height as f64 / 2.0);
        let local = Vector3::new((u - cx) / self.focal, (v - cy) / self.focal, 1.0);
        Ray { origin: self.position, direction: Unit::new_normalize(self.world_from_camera * local) }
    }

    /// The pixel rectangle (u0, v0, u1, v1), clipped to the image, that holds the image of a
    /// sphere; `None` when the sphere is behind the camera or off the image.
    fn sphere_pixels(&self, centre: &Point3<f64>, radius: f64) -> Option<(usize, usize, usize, usize)> {
        let local = self.world_from_camera.inverse() * (centre - self.position);
        if local.z <= radius {
            return None;
        }
        let (cx, cy) = (self.width as f64 / 2.0, self.height as f64 / 2.0);
        let (u, v) = (cx + self.focal * local.x / local.z, cy + self.focal * local.y / local.z);
        let r = self.focal * radius / (local.z - radius) * 1.2 + 2.0;
        let clip = |x: f64, max: usize| x.clamp(0.0, max as f64) as usize;
        let rect =
            (clip(u - r, self.width), clip(v - r, self.height), clip(u + r, self.width), clip(v + r, self.height));
        (rect.0 < rect.2 && rect.1 < rect.3).then_some(rect)
    }
}

/// How the sensor corrupts what it sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorNoise {
    /// σ of the depth noise along each ray (m).
    pub depth_sigma: f64,
    /// Fraction of pixels that become outliers.
    pub outlier_fraction: f64,
    /// An outlier is moved along its ray by ±U(min, max) metres (a flying pixel).
    pub outlier_shift: (f64, f64),
}

/// One back-projected pixel with its true object and label.
#[derive(Clone, Copy, Debug)]
pub struct SensedPoint {
    pub point: Point3<f64>,
    pub role: ObjectRole,
    pub label: AffordanceLabel,
}

/// Renders one depth image of `objects` standing on a table (the plane z = `table_z`, which
/// hides what lies beneath it) and back-projects it with `noise`.
pub fn render(
    camera: &Camera,
    objects: &[Object],
    table_z: f64,
    noise: &SensorNoise,
    rng: &mut Rng,
) -> Vec<SensedPoint> {
    let mut rect: Option<(usize, usize, usize, usize)> = None;
    for object in objects {
        let (centre, radius) = object.world_bounds();
        if let Some(r) = camera.sphere_pixels(&centre, radius) {
            rect = Some(match rect {
                None => r,
                Some(a) => (a.0.min(r.0), a.1.min(r.1), a.2.max(r.2), a.3.max(r.3)),
            });
        }
    }
    let Some((u0, v0, u1, v1)) = rect else { return vec![] };
    let mut out = Vec::new();
    for v in v0..v1 {
        for u in u0..u1 {
            let ray = camera.ray(u as f64 + 0.5, v as f64 + 0.5);
            let Some(hit) = objects.iter().filter_map(|o| o.hit(&ray)).min_by(|a, b| a.t.total_cmp(&b.t)) else {
                continue;
            };
            if ray.direction.z < 0.0 {
                let t_table = (table_z - ray.origin.z) / ray.direction.z;
                if t_table < hit.t {
                    continue;
                }
            }
            // A depth camera gets no return where it sees a surface edge-on: beyond 75° of
            // incidence the chance of a valid pixel falls to none at 85°.
            let incidence = hit.normal.dot(&-ray.direction).clamp(-1.0, 1.0).acos().to_degrees();
            if incidence > GRAZING_FROM_DEG
                && rng.unit() < (incidence - GRAZING_FROM_DEG) / (GRAZING_TO_DEG - GRAZING_FROM_DEG)
            {
                continue;
            }
            let mut t = hit.t + noise.depth_sigma * rng.normal();
            if rng.chance(noise.outlier_fraction) {
                t += rng.sign() * rng.uniform(noise.outlier_shift.0, noise.outlier_shift.1);
            }
            out.push(SensedPoint { point: ray.at(t), role: hit.role, label: hit.label });
        }
    }
    out
}

/// Normals of one view's points by PCA over each point's `k` nearest neighbours (the
/// eigenvector of the smallest eigenvalue), turned towards the camera at `viewpoint`; `None`
/// where the neighbourhood is degenerate (collinear or coincident).
pub fn estimate_view_normals(
    points: &[Point3<f64>],
    viewpoint: &Point3<f64>,
    k: usize,
) -> Vec<Option<Unit<Vector3<f64>>>> {
    estimate_normals_towards(points, &vec![*viewpoint; points.len()], k)
}

/// [`estimate_view_normals`] for points of several views: each normal is turned towards the
/// camera of its own point, `viewpoints[i]`.
pub fn estimate_normals_towards(
    points: &[Point3<f64>],
    viewpoints: &[Point3<f64>],
    k: usize,
) -> Vec<Option<Unit<Vector3<f64>>>> {
    let index = NeighbourIndex::new(points, k);
    let mut found = Vec::with_capacity(k);
    let mut neighbourhood = Vec::with_capacity(k);
    points
        .iter()
        .zip(viewpoints)
        .map(|(p, viewpoint)| {
            index.nearest(p, k, &mut found);
            neighbourhood.clear();
            neighbourhood.extend(found.iter().map(|&(_, j)| points[j]));
            let pca = Pca::of(&neighbourhood)?;
            if pca.eigenvalues[1] < 1e-6 * pca.eigenvalues[0] {
                return None;
            }
            let n = pca.axes[2];
            Some(if n.dot(&(viewpoint - p)) < 0.0 { -n } else { n })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::solids::{Placed, Primitive, Solid, SurfaceLabels};
    use nalgebra::Isometry3;

    #[test]
    fn a_camera_sees_the_top_of_a_box_with_normals_towards_it() {
        let box_top = Object {
            role: ObjectRole::Part,
            solids: vec![Solid::new(
                Placed::at_origin(Primitive::cuboid([-0.02, -0.02, 0.0], [0.02, 0.02, 0.01])),
                SurfaceLabels::all(AffordanceLabel::Hammer),
            )],
            world_from_object: Isometry3::identity(),
            bounds: (Point3::new(0.0, 0.0, 0.005), 0.03),
        };
        let camera = Camera::looking_at(Point3::new(0.0, 0.0001, 0.5), Point3::origin(), 500.0, 320, 240);
        let quiet = SensorNoise { depth_sigma: 0.0, outlier_fraction: 0.0, outlier_shift: (0.0, 0.0) };
        let seen = render(&camera, &[box_top], 0.0, &quiet, &mut Rng::new(1));
        // 4 cm at 0.49 m and 500 px focal: about 41 × 41 pixels, all on the top z = 0.01.
        assert!((1500..1900).contains(&seen.len()), "{}", seen.len());
        assert!(seen.iter().all(|s| (s.point.z - 0.01).abs() < 1e-9 && s.label == AffordanceLabel::Hammer));
        let points: Vec<Point3<f64>> = seen.iter().map(|s| s.point).collect();
        let normals = estimate_view_normals(&points, &camera.position, 10);
        assert!(normals.iter().all(|n| n.is_some_and(|n| n.z > 0.999)));
    }
}
