//! The contact centre, tangent and tip of a functional region, for each way its faces hold the
//! contact ([`ContactShape`]).
//!
//! The thesis takes the contact centre as the midpoint of two face centroids (eq. 5.32) and the
//! tangent as the unit vector between them (eq. 5.35). That is exact for two opposite faces seen
//! whole. Sensor views break it in three ways, each handled here:
//!
//! - a **hexagon** shows two to six flats: eq. 5.35 on any two groups of them is a direction no
//!   spanner can use; the tangent comes from *one opposite pair* (its centroid difference, eq.
//!   5.35, fused with the pair's normals), or from one flat's normal where no pair is seen
//!   (every flat's normal is its pair's direction), and the centre is where the flats' planes
//!   are equidistant (a least-squares fit of the centre and the half width);
//! - a **thin** region (a slot, a blade) has faces too close together to fit apart at
//!   millimetre noise: the tangent across it is its smallest extent across the axis, fused with
//!   the faces' normals where they resolve;
//! - a tool's **blade** touches the part with its tip, not its middle: the tip is the region's
//!   far end along the tool's axis.
//!
//! A struck region keeps one face, or both sides of a flat tool (the contact pose picks the side
//! facing the part).

use nalgebra::{Matrix2, Matrix4, Point3, SymmetricEigen, Unit, Vector2, Vector3, Vector4};

use super::faces::{Face, faces_around};
use super::fit::{DirectionEstimate, fuse_directions, quantile};
use super::{AffordanceCloud, AffordanceLabel, Confidence, ContactFace, ContactShape, GeometryOptions, orient};

/// Faces smaller than this fraction of the largest are fragments, not contact faces.
const FRAGMENT: f64 = 0.15;
/// Normals within this of square to the axis are across it (a side face).
const ACROSS_DEG: f64 = 30.0;
/// Two faces whose normals are further apart than this are opposite.
const OPPOSITE_DEG: f64 = 150.0;
/// A region is thin across the axis when its largest spread there is this many times the smallest.
const THIN: f64 = 3.0;

/// A functional region: its robust centroid and size.
#[derive(Clone, Debug, PartialEq)]
pub struct Region {
    pub centroid: Point3<f64>,
    /// The 90th percentile of the points' distances from the centroid (m).
    pub radius: f64,
    pub count: usize,
}

impl Region {
    /// The centroid of the points within 1.5 × the 90th-percentile distance of the plain mean
    /// (a flying pixel 3 cm off does not move it).
    pub fn new(points: &[Point3<f64>], _normals: &[Unit<Vector3<f64>>]) -> Region {
        let mean = super::mean(points.iter());
        let mut d: Vec<f64> = points.iter().map(|p| (p - mean).norm()).collect();
        let limit = 1.5 * quantile(&mut d.clone(), 0.9);
        let inside: Vec<Point3<f64>> = points.iter().filter(|p| (*p - mean).norm() <= limit).copied().collect();
        let centroid = if inside.is_empty() { mean } else { super::mean(inside.iter()) };
        d = points.iter().map(|p| (p - centroid).norm()).collect();
        Region { centroid, radius: quantile(&mut d, 0.9), count: points.len() }
    }
}

/// What [`build`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Built {
    pub faces: Vec<ContactFace>,
    pub shape: ContactShape,
    pub contact_centre: Point3<f64>,
    pub centre_confidence: Confidence,
    pub tangent: Option<(Unit<Vector3<f64>>, Confidence)>,
    pub tip: Option<(Point3<f64>, Confidence)>,
    pub half_width: Option<f64>,
}

fn contact_face(face: &Face, tolerance_deg: f64) -> ContactFace {
    let n = face.indices.len();
    ContactFace {
        centroid: face.plane.centroid,
        normal: face.plane.normal,
        point_count: n,
        confidence: Confidence::of_direction(face.plane.normal_sigma(), tolerance_deg, "face plane", n),
    }
}

/// The noise-only uncertainty of a centroid of `n` points at residual scale `scale` (m).
fn centroid_sigma(scale: f64, n: usize) -> f64 {
    scale * (3.0 / n.max(1) as f64).sqrt()
}

/// `v` with its component along `axis` removed, normalised.
fn across(v: &Vector3<f64>, axis: &Unit<Vector3<f64>>) -> Option<Unit<Vector3<f64>>> {
    Unit::try_new(v - axis.into_inner() * v.dot(axis), 1e-9)
}

/// The spread of the region across the axis: its principal directions there, largest first,
/// with their spreads (m²).
fn spread_across(
    points: &[Point3<f64>],
    centre: &Point3<f64>,
    axis: &Unit<Vector3<f64>>,
) -> Option<([Unit<Vector3<f64>>; 2], [f64; 2])> {
    let u = Unit::new_normalize(axis.cross(&if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }));
    let v = axis.cross(&u);
    let mut c = Matrix2::zeros();
    for p in points {
        let d = p - centre;
        let q = Vector2::new(d.dot(&u), d.dot(&v));
        c += q * q.transpose();
    }
    c /= points.len().max(1) as f64;
    let eigen = SymmetricEigen::new(c);
    let (major, minor) = if eigen.eigenvalues[0] >= eigen.eigenvalues[1] { (0, 1) } else { (1, 0) };
    let dir =
        |k: usize| Unit::new_normalize(u.into_inner() * eigen.eigenvectors[(0, k)] + v * eigen.eigenvectors[(1, k)]);
    Some(([dir(major), dir(minor)], [eigen.eigenvalues[major].max(0.0), eigen.eigenvalues[minor].max(0.0)]))
}

/// The plane of a tool around its functional region: the largest well-fitted plane among the
/// tool's other points within reach of the region (a spanner head's flat side around its jaw),
/// whose normal is square to the region's faces; `None` for tools that have none there.
fn tool_plane(
    cloud: &AffordanceCloud,
    function: AffordanceLabel,
    region: &Region,
    options: &GeometryOptions,
) -> Option<Unit<Vector3<f64>>> {
    let reach = region.radius * 2.0 + 0.005;
    let (points, normals): (Vec<Point3<f64>>, Vec<Unit<Vector3<f64>>>) = cloud
        .points()
        .iter()
        .zip(cloud.normals())
        .zip(cloud.labels())
        .filter(|((p, _), l)| **l != function && (*p - region.centroid).norm() <= reach)
        .map(|((p, n), _)| (*p, *n))
        .unzip();
    super::faces::segment_faces(&points, &normals, options.face_angle_threshold, 20)
        .into_iter()
        .find(|f| f.plane.normal_sigma() < 5f64.to_radians())
        .map(|f| f.plane.normal)
}

/// Whether the functional region is the tool's far end along its axis: its median lies beyond
/// 98 % of the tool's other points.
fn is_tip(
    cloud: &AffordanceCloud,
    function: AffordanceLabel,
    region: &Region,
    points: &[Point3<f64>],
    axis: &Unit<Vector3<f64>>,
) -> bool {
    let mut own: Vec<f64> = points.iter().map(|p| (p - region.centroid).dot(axis)).collect();
    let mut rest: Vec<f64> = cloud
        .points()
        .iter()
        .zip(cloud.labels())
        .filter(|(_, l)| **l != function)
        .map(|(p, _)| (p - region.centroid).dot(axis))
        .collect();
    if rest.is_empty() {
        return false;
    }
    super::fit::median(&mut own) > quantile(&mut rest, 0.98)
}

/// The elements of a functional region with faces `faces` (largest first) about `axis`.
#[allow(clippy::too_many_arguments)]
pub fn build(
    cloud: &AffordanceCloud,
    function: AffordanceLabel,
    tool: bool,
    points: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    region: &Region,
    faces: &[Face],
    axis: &Unit<Vector3<f64>>,
    options: &GeometryOptions,
) -> Built {
    let tol = options.tolerance_deg;
    let largest = faces.first().map_or(0, |f| f.indices.len());
    let kept: Vec<&Face> = faces.iter().filter(|f| f.indices.len() as f64 >= FRAGMENT * largest as f64).collect();
    let noise = {
        let mut s: Vec<f64> = kept.iter().map(|f| f.plane.scale).collect();
        if s.is_empty() { 0.001 } else { super::fit::median(&mut s) }
    };
    let region_centre =
        Confidence::of_point(centroid_sigma(noise, points.len()), options.tolerance_m, "region centroid", points.len());

    if function != AffordanceLabel::Screw {
        let refined: Vec<Face> = kept.iter().map(|f| refit(points, normals, f)).collect();
        return struck(&refined.iter().collect::<Vec<_>>(), region, region_centre, tol, options.tolerance_m);
    }

    // Side faces: square to the part's axis, to a blade's tool axis, or to the plane of the tool
    // around a jaw; found across that direction ([`faces_around`]).
    let blade = tool && is_tip(cloud, function, region, points, axis);
    let plane_normal = if tool && !blade { tool_plane(cloud, function, region, options) } else { Some(*axis) };
    let side_faces: Vec<Face> = match plane_normal {
        Some(around) => faces_around(points, normals, &around, options.face_angle_threshold, options.min_face_points),
        None => kept
            .iter()
            .filter(|f| f.plane.normal.dot(axis).abs() < ACROSS_DEG.to_radians().sin())
            .map(|f| (*f).clone())
            .collect(),
    };
    let largest_side = side_faces.first().map_or(0, |f| f.indices.len());
    let side: Vec<&Face> =
        side_faces.iter().filter(|f| f.indices.len() as f64 >= FRAGMENT * largest_side as f64).collect();
    let opposite = |a: &Face, b: &Face| a.plane.normal.dot(&b.plane.normal) < OPPOSITE_DEG.to_radians().cos();
    let spread = spread_across(points, &region.centroid, axis);
    // The extent across the axis: the thin direction of a slot or a blade.
    let extent = spread.and_then(|([major, minor], [l1, l2])| {
        (l1 > THIN * l2).then(|| {
            let n = points.len() as f64;
            let sigma = (l1 * l2 / (n * (l1 - l2).powi(2))).sqrt().max(1e-4);
            (major, DirectionEstimate { direction: minor, sigma, source: "region extent".into(), points: points.len() })
        })
    });
    // A part's tangent is square to its axis, and so is a blade's to its tool's. A jaw's lies
    // in the tool's plane (a spanner's), which the handle direction lies in but need not be
    // square to (a spanner's head is often turned 15°): there the estimates are projected into
    // the plane of the tool around the jaw, where it has one ([`tool_plane`]).
    let project_on = |v: &Vector3<f64>, normal: Option<Unit<Vector3<f64>>>| match normal {
        Some(n) => across(v, &n),
        None => Unit::try_new(*v, 1e-9),
    };
    let face_estimate_on = |f: &Face, normal: Option<Unit<Vector3<f64>>>| {
        project_on(&f.plane.normal, normal).map(|d| {
            // Only the normal's tilt within the projection plane is left.
            let sigma = match normal {
                Some(n) => f.plane.normal_sigma_towards(&n.cross(&f.plane.normal)),
                None => f.plane.normal_sigma(),
            };
            DirectionEstimate { direction: d, sigma, source: "face normal".into(), points: f.indices.len() }
        })
    };
    let face_estimate = |f: &Face| face_estimate_on(f, Some(*axis));
    let fused_on = |estimates: &[DirectionEstimate], normal: Option<Unit<Vector3<f64>>>| {
        fuse_directions(estimates).and_then(|e| {
            let d = project_on(&e.direction, normal)?;
            Some((d, Confidence::of_direction(e.sigma, tol, &e.source, e.points)))
        })
    };
    let fused_across = |estimates: &[DirectionEstimate]| fused_on(estimates, Some(*axis));

    // A tool's blade: the tip is its contact point; the tangent is across its flats.
    if blade {
        let mut estimates: Vec<DirectionEstimate> = extent.iter().map(|(_, e)| e.clone()).collect();
        let flats: Vec<&Face> = side
            .iter()
            .copied()
            .filter(|f| {
                extent.as_ref().is_none_or(|(major, _)| f.plane.normal.dot(major).abs() < 45f64.to_radians().sin())
            })
            .collect();
        estimates.extend(flats.iter().filter_map(|f| face_estimate(f)));
        let mut along: Vec<f64> = points.iter().map(|p| (p - region.centroid).dot(axis)).collect();
        let reach = quantile(&mut along.clone(), 0.95);
        let spread_tail = quantile(&mut along.clone(), 0.99) - quantile(&mut along, 0.9);
        let tip = region.centroid + axis.into_inner() * reach;
        let tip_sigma = noise.hypot(0.5 * spread_tail.max(0.0));
        return Built {
            faces: flats.iter().take(2).map(|f| contact_face(f, tol)).collect(),
            shape: ContactShape::Blade,
            contact_centre: region.centroid,
            centre_confidence: region_centre,
            tangent: fused_across(&estimates),
            tip: Some((tip, Confidence::of_point(tip_sigma, options.tolerance_m, "blade end", points.len()))),
            half_width: None,
        };
    }

    // Faces around the axis that are not all parallel: a prism (a hexagon head).
    // A part whose side faces look outwards, well away from the region's middle, is a prism (a
    // hexagon head): one regular polygon fitted to all its side points at once.
    let outer =
        !side.is_empty() && side.iter().all(|f| f.plane.normal.dot(&(f.plane.centroid - region.centroid)) > 0.0);
    if !tool && outer {
        let initial = prism(&side, axis, tol, options.tolerance_m, noise);
        if let Some(built) =
            regular_prism(points, normals, axis, &side, initial.as_ref(), region, tol, options.tolerance_m)
        {
            return built;
        }
        if let Some(built) = initial {
            return built;
        }
    }

    let thin_along =
        |f: &Face| extent.as_ref().is_some_and(|(major, _)| f.plane.normal.dot(major).abs() < 45f64.to_radians().sin());
    match side.as_slice() {
        [a, b, ..] if opposite(a, b) => {
            // eq. 5.35 between the pair's centroids, fused with their normals; eq. 5.32 centre.
            let mut estimates = Vec::new();
            let d = a.plane.centroid - b.plane.centroid;
            if let Some(t) = project_on(&d, plane_normal) {
                let sigma = (centroid_sigma(a.plane.scale, a.indices.len())
                    .hypot(centroid_sigma(b.plane.scale, b.indices.len()))
                    + 0.25 * (a.plane.spread[0].sqrt() + b.plane.spread[0].sqrt()) / 2.0)
                    / d.norm().max(1e-6);
                estimates.push(DirectionEstimate {
                    direction: t,
                    sigma,
                    source: "face pair centroids".into(),
                    points: a.indices.len() + b.indices.len(),
                });
            }
            estimates.extend(face_estimate_on(a, plane_normal));
            estimates
                .extend(face_estimate_on(b, plane_normal).map(|e| DirectionEstimate { direction: -e.direction, ..e }));
            if thin_along(a)
                && let Some((_, e)) = &extent
            {
                estimates.push(e.clone());
            }
            let tangent = fused_on(&estimates, plane_normal).map(|(t, c)| (orient(t, &d), c));
            let centre = Point3::from((a.plane.centroid.coords + b.plane.centroid.coords) / 2.0); // eq. 5.32
            let sigma = centroid_sigma(a.plane.scale, a.indices.len())
                .hypot(centroid_sigma(b.plane.scale, b.indices.len()))
                / 2.0;
            let half_width = tangent.as_ref().map(|(t, _)| d.dot(t).abs() / 2.0);
            Built {
                faces: vec![contact_face(a, tol), contact_face(b, tol)],
                shape: ContactShape::Pair,
                contact_centre: centre,
                centre_confidence: Confidence::of_point(
                    sigma,
                    options.tolerance_m,
                    "face pair midpoint",
                    a.indices.len() + b.indices.len(),
                ),
                tangent,
                tip: None,
                half_width,
            }
        }
        [a, ..] if !tool && thin_along(a) => {
            // One wall of a slot (or flat of a blade) and the rest of the thin region.
            let mut estimates: Vec<DirectionEstimate> = extent.iter().map(|(_, e)| e.clone()).collect();
            estimates.extend(face_estimate(a));
            Built {
                faces: vec![contact_face(a, tol)],
                shape: ContactShape::Extent,
                contact_centre: region.centroid,
                centre_confidence: region_centre,
                tangent: fused_across(&estimates),
                tip: None,
                half_width: None,
            }
        }
        [a, ..] => Built {
            // One face of a pair: the centre lies in front of it by the other object's half width.
            faces: vec![contact_face(a, tol)],
            shape: ContactShape::OneSide,
            contact_centre: a.plane.centroid,
            centre_confidence: Confidence::of_point(
                centroid_sigma(a.plane.scale, a.indices.len()),
                options.tolerance_m,
                "one face",
                a.indices.len(),
            ),
            tangent: fused_on(&face_estimate_on(a, plane_normal).into_iter().collect::<Vec<_>>(), plane_normal),
            tip: None,
            half_width: None,
        },
        [] => Built {
            faces: kept.first().map(|f| contact_face(f, tol)).into_iter().collect(),
            shape: ContactShape::Extent,
            contact_centre: region.centroid,
            centre_confidence: region_centre,
            tangent: if tool { None } else { extent.and_then(|(_, e)| fused_across(&[e])) },
            tip: None,
            half_width: None,
        },
    }
}

/// `face` refitted to every point of its region that lies on its plane (within 3 σ) on its side:
/// segmentation by noisy normals leaves some of a small face's points in fragments.
fn refit(points: &[Point3<f64>], normals: &[Unit<Vector3<f64>>], face: &Face) -> Face {
    let members: Vec<usize> = (0..points.len())
        .filter(|&i| {
            face.plane.distance(&points[i]).abs() <= 3.0 * face.plane.scale && normals[i].dot(&face.plane.normal) > -0.2
        })
        .collect();
    if members.len() <= face.indices.len() {
        return face.clone();
    }
    let member_points: Vec<Point3<f64>> = members.iter().map(|&i| points[i]).collect();
    match super::fit::fit_plane_near(&member_points, Some(&face.plane.normal)) {
        Some(mut plane) if plane.scale <= 1.5 * face.plane.scale => {
            plane.normal = orient(plane.normal, &face.plane.normal);
            Face { indices: members, plane }
        }
        _ => face.clone(),
    }
}

/// A struck region: one face, the two sides of a flat tool, or faces at an angle.
fn struck(kept: &[&Face], region: &Region, region_centre: Confidence, tol: f64, tolerance_m: f64) -> Built {
    let centre_of = |f: &Face| {
        Confidence::of_point(
            centroid_sigma(f.plane.scale, f.indices.len()),
            tolerance_m,
            "face centroid",
            f.indices.len(),
        )
    };
    match kept {
        [a, b, ..] => {
            let opposite = a.plane.normal.dot(&b.plane.normal) < OPPOSITE_DEG.to_radians().cos();
            let outer = a.plane.normal.dot(&(a.plane.centroid - b.plane.centroid)) > 0.0;
            if opposite && outer {
                Built {
                    faces: vec![contact_face(a, tol), contact_face(b, tol)],
                    shape: ContactShape::TwoSides,
                    contact_centre: a.plane.centroid,
                    centre_confidence: centre_of(a),
                    tangent: None,
                    tip: None,
                    half_width: None,
                }
            } else {
                Built {
                    faces: vec![contact_face(a, tol), contact_face(b, tol)],
                    shape: ContactShape::Split,
                    contact_centre: Point3::from((a.plane.centroid.coords + b.plane.centroid.coords) / 2.0), // eq. 5.32
                    centre_confidence: centre_of(a),
                    tangent: None,
                    tip: None,
                    half_width: None,
                }
            }
        }
        [a] => Built {
            faces: vec![contact_face(a, tol)],
            shape: ContactShape::Face,
            contact_centre: a.plane.centroid,
            centre_confidence: centre_of(a),
            tangent: None,
            tip: None,
            half_width: None,
        },
        [] => Built {
            faces: vec![],
            shape: ContactShape::Face,
            contact_centre: region.centroid,
            centre_confidence: region_centre,
            tangent: None,
            tip: None,
            half_width: None,
        },
    }
}

/// Faces around an axis at a common distance a from a centre c: in the plane across the axis,
/// each face centroid is c + a·n (n its normal there). Least squares over all faces gives c and
/// a; the tangent comes from one opposite pair (eq. 5.35 fused with its normals) or, where none
/// is seen, from the largest face's normal (the direction of its pair).
fn prism(side: &[&Face], axis: &Unit<Vector3<f64>>, tol: f64, tolerance_m: f64, noise: f64) -> Option<Built> {
    // Unknowns (c in 3-D, a); each face gives c + a·n⊥ = centroid, in the two directions across
    // the axis; the axial coordinate of c is the faces' mean centroid height.
    let mut lhs4 = Matrix4::<f64>::zeros();
    let mut rhs4 = Vector4::<f64>::zeros();
    let u = Unit::new_normalize(axis.cross(&if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }));
    let v = axis.cross(&u);
    let mut height = 0.0;
    let mut total = 0.0;
    for f in side {
        let n = across(&f.plane.normal, axis)?;
        let w = f.indices.len() as f64;
        let (nu, nv) = (n.dot(&u), n.dot(&v));
        let (cu, cv) = (f.plane.centroid.coords.dot(&u), f.plane.centroid.coords.dot(&v));
        // Rows: [1, 0, nu] · (x, y, a) = cu and [0, 1, nv] · (x, y, a) = cv.
        for (row, b) in [(Vector4::new(1.0, 0.0, nu, 0.0), cu), (Vector4::new(0.0, 1.0, nv, 0.0), cv)] {
            lhs4 += row * row.transpose() * w;
            rhs4 += row * b * w;
        }
        height += w * f.plane.centroid.coords.dot(axis);
        total += w;
    }
    let lhs = lhs4.fixed_view::<3, 3>(0, 0).into_owned();
    let b = rhs4.fixed_rows::<3>(0).into_owned();
    let solution = lhs.lu().solve(&b)?;
    let (x, y, half_width) = (solution[0], solution[1], solution[2]);
    if half_width <= 0.0 {
        return None;
    }
    let centre = Point3::from(u.into_inner() * x + v * y + axis.into_inner() * (height / total));
    let face_estimate = |f: &Face, sign: f64| {
        across(&f.plane.normal, axis).map(|d| DirectionEstimate {
            direction: if sign < 0.0 { -d } else { d },
            sigma: f.plane.normal_sigma(),
            source: "face normal".into(),
            points: f.indices.len(),
        })
    };
    // The best-supported opposite pair, if any.
    let mut pair: Option<(&Face, &Face)> = None;
    for (i, a) in side.iter().enumerate() {
        for b in &side[i + 1..] {
            if a.plane.normal.dot(&b.plane.normal) < OPPOSITE_DEG.to_radians().cos()
                && pair.is_none_or(|(p, q)| a.indices.len().min(b.indices.len()) > p.indices.len().min(q.indices.len()))
            {
                pair = Some((a, b));
            }
        }
    }
    let (tangent, faces, source) = match pair {
        Some((a, b)) => {
            let d = a.plane.centroid - b.plane.centroid;
            let mut estimates: Vec<DirectionEstimate> =
                face_estimate(a, 1.0).into_iter().chain(face_estimate(b, -1.0)).collect();
            if let Some(t) = across(&d, axis) {
                let sigma = centroid_sigma(a.plane.scale, a.indices.len())
                    .hypot(centroid_sigma(b.plane.scale, b.indices.len()))
                    / d.norm().max(1e-6);
                estimates.push(DirectionEstimate {
                    direction: t,
                    sigma,
                    source: "face pair centroids".into(),
                    points: a.indices.len() + b.indices.len(),
                });
            }
            let e = fuse_directions(&estimates)?;
            (orient(across(&e.direction, axis)?, &d), vec![contact_face(a, tol), contact_face(b, tol)], e)
        }
        None => {
            let e = face_estimate(side[0], 1.0)?;
            (e.direction, vec![contact_face(side[0], tol)], e)
        }
    };
    let points: usize = side.iter().map(|f| f.indices.len()).sum();
    let centre_sigma = centroid_sigma(noise, points) * (side.len() as f64).sqrt();
    Some(Built {
        faces,
        shape: ContactShape::Prism,
        contact_centre: centre,
        centre_confidence: Confidence::of_point(centre_sigma, tolerance_m, "faces around the axis", points),
        tangent: Some((tangent, Confidence::of_direction(source.sigma, tol, &source.source, source.points))),
        tip: None,
        half_width: Some(half_width),
    })
}

/// A regular polygon of `sides` sides about `axis`, fitted to points across the axis: centre c,
/// apothem a and turn φ, each point on the side it faces (k = round((∠(q − c) − φ)·sides/2π)),
/// residual (q − c)·n_k − a; Gauss–Newton with Tukey weights. Returns (c in 2-D, a, φ, residual
/// scale, inlier share, σ of φ).
fn fit_polygon(
    q: &[Vector2<f64>],
    sides: usize,
    start: (Vector2<f64>, f64, f64),
) -> Option<(Vector2<f64>, f64, f64, f64, f64, f64)> {
    let step = std::f64::consts::TAU / sides as f64;
    let (mut c, mut a, mut phi) = start;
    let mut scale = 1e-3;
    let mut weights = vec![1.0; q.len()];
    let mut information = Matrix4::zeros();
    for round in 0..20 {
        let mut residuals = Vec::with_capacity(q.len());
        let mut rows = Vec::with_capacity(q.len());
        for p in q {
            let d = p - c;
            let k = ((d.y.atan2(d.x) - phi) / step).round();
            let angle = phi + k * step;
            let (sn, cs) = angle.sin_cos();
            let n = Vector2::new(cs, sn);
            residuals.push(d.dot(&n) - a);
            rows.push(Vector4::new(-n.x, -n.y, -1.0, d.dot(&Vector2::new(-sn, cs))));
        }
        let mut abs: Vec<f64> = residuals.iter().map(|r| r.abs()).collect();
        scale = (1.4826 * super::fit::median(&mut abs)).max(5e-5);
        for (w, r) in weights.iter_mut().zip(&residuals) {
            let u = r / (4.685 * scale);
            *w = if u.abs() >= 1.0 { 0.0 } else { (1.0 - u * u).powi(2) };
        }
        let mut lhs = Matrix4::zeros();
        let mut rhs = Vector4::zeros();
        for ((row, r), w) in rows.iter().zip(&residuals).zip(&weights) {
            lhs += row * row.transpose() * *w;
            rhs -= row * (*r * *w);
        }
        information = lhs;
        let delta = lhs.lu().solve(&rhs)?;
        c += Vector2::new(delta[0], delta[1]);
        a += delta[2];
        phi += delta[3];
        if delta.norm() < 1e-7 && round > 2 {
            break;
        }
    }
    let support = weights.iter().filter(|w| **w > 0.0).count() as f64 / q.len().max(1) as f64;
    let covariance = information.try_inverse()?;
    let phi_sigma = (covariance[(3, 3)].max(0.0)).sqrt() * scale;
    (a > 0.0).then_some((c, a, phi.rem_euclid(step), scale, support, phi_sigma))
}

/// A part's prism head fitted as one regular polygon (four or six sides, whichever fits its side
/// points better) about its axis: the centre, the half width (apothem) and the tangent of every
/// opposite pair of flats, from all side points together. `initial` (the faces' own
/// least-squares prism) starts it.
#[allow(clippy::too_many_arguments)]
fn regular_prism(
    points: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    axis: &Unit<Vector3<f64>>,
    side: &[&Face],
    initial: Option<&Built>,
    region: &Region,
    tol: f64,
    tolerance_m: f64,
) -> Option<Built> {
    let u = Unit::new_normalize(axis.cross(&if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }));
    let v = axis.cross(&u);
    let members: Vec<usize> =
        (0..points.len()).filter(|&i| normals[i].dot(axis).abs() < 45f64.to_radians().cos()).collect();
    if members.len() < 10 {
        return None;
    }
    let flat = |p: &Point3<f64>| Vector2::new(p.coords.dot(&u), p.coords.dot(&v));
    let q: Vec<Vector2<f64>> = members.iter().map(|&i| flat(&points[i])).collect();
    let largest = side.first()?;
    let n0 = across(&largest.plane.normal, axis)?;
    let phi0 = n0.dot(&v).atan2(n0.dot(&u));
    let (c0, a0) = match initial {
        Some(b) => (flat(&b.contact_centre), b.half_width.unwrap_or(region.radius)),
        None => (flat(&region.centroid), region.radius),
    };
    let best = [6usize, 4]
        .into_iter()
        .filter_map(|sides| fit_polygon(&q, sides, (c0, a0, phi0)).map(|fit| (sides, fit)))
        .filter(|(_, (_, a, _, _, support, _))| *a < 3.0 * region.radius.max(1e-3) && *support >= 0.5)
        .min_by(|x, y| x.1.3.total_cmp(&y.1.3))?;
    let (sides, (c, half_width, phi, scale, _, phi_sigma)) = best;
    let height = members.iter().map(|&i| points[i].coords.dot(axis)).sum::<f64>() / members.len() as f64;
    let centre = Point3::from(u.into_inner() * c.x + v * c.y + axis.into_inner() * height);
    let tangent = Unit::new_normalize(u.into_inner() * phi.cos() + v * phi.sin());
    let faces = side.iter().take(2).map(|f| contact_face(f, tol)).collect();
    let source = if sides == 6 { "hexagon fit" } else { "square fit" };
    Some(Built {
        faces,
        shape: ContactShape::Prism,
        contact_centre: centre,
        centre_confidence: Confidence::of_point(
            centroid_sigma(scale, members.len()),
            tolerance_m,
            source,
            members.len(),
        ),
        tangent: Some((tangent, Confidence::of_direction(phi_sigma, tol, source, members.len()))),
        tip: None,
        half_width: Some(half_width),
    })
}
