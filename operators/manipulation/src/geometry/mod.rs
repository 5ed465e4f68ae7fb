//! Key geometric elements of a tool or part (thesis §5.2.3, eqs. 5.26–5.35).
//!
//! Input is one object's [`AffordanceCloud`]: points (m), unit normals and a per-point
//! affordance label. [`ObjectElements::extract`] splits the points of one functional affordance
//! into contact faces (eq. 5.26, decided on fitted planes: [`faces`]), and computes the
//! centroids (5.27, 5.31), the midpoint of the contact area (5.32), the axis (5.28–5.30; for a
//! part from its functional region: [`axes`]), the face normals (5.33) with consistent
//! orientation (5.34), and the tangent between two faces (5.35; with the contact centre and a
//! tool's tip for each kind of contact region: [`structure`]). Fits are robust ([`fit`]) and
//! every element carries a [`Confidence`]: the evidence it rests on and how far it can be
//! trusted.
//!
//! Degenerate geometry (too few points, coincident or collinear points, an axis that PCA cannot
//! single out, one face where two are needed) is a [`GeometryError`], never a NaN.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Unit, Vector3};

pub use cellflow_api::schemas::{AffordanceLabel, ContactShape};

pub mod axes;
pub mod faces;
pub mod fit;
pub mod labelled_cloud;
pub mod message;
pub mod neighbours;
pub mod structure;

use neighbours::NeighbourIndex;

/// Below this variance (m², i.e. a spread of 0.1 µm) a point set is treated as one point.
const MIN_SPREAD_M2: f64 = 1e-14;
/// A point set whose second PCA eigenvalue is below this fraction of the first is a line:
/// it has a direction but no plane normal.
const COLLINEAR_RATIO: f64 = 1e-6;
/// The first PCA eigenvalue must exceed the second by this fraction for the principal axis to
/// be defined (an isotropic blob has no handle direction).
const AXIS_SEPARATION: f64 = 1e-6;

/// Neighbours compared by the isolated-point test of [`ObjectElements::extract`].
const ISOLATION_K: usize = 6;
/// A point this many times further from its neighbours than they are from theirs is isolated.
const ISOLATION_RATIO: f64 = 3.0;

/// Why an [`AffordanceCloud`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CloudError {
    /// The normals or labels do not have one entry per point.
    #[error("{what}: expected {expected} entries (one per point), found {found}")]
    LengthMismatch { what: &'static str, expected: usize, found: usize },
    /// A coordinate or normal component is NaN or infinite.
    #[error("{what} of point {index} is not finite")]
    NonFinite { what: &'static str, index: usize },
    /// A given normal has (almost) zero length, so it has no direction.
    #[error("normal of point {index} has zero length")]
    ZeroNormal { index: usize },
    /// Normal estimation needs at least `needed` points (k neighbours, at least 3).
    #[error("normal estimation with k = {k} needs at least {needed} points, the cloud has {found}")]
    TooFewPoints { k: usize, needed: usize, found: usize },
    /// The k nearest neighbours of a point lie on a line (or on one spot), so no plane fits them.
    #[error("the {k} nearest neighbours of point {index} are collinear; no normal can be estimated")]
    DegenerateNeighbourhood { index: usize, k: usize },
}

/// One object's points with unit normals and affordance labels, in one frame (m).
#[derive(Clone, Debug, PartialEq)]
pub struct AffordanceCloud {
    points: Vec<Point3<f64>>,
    normals: Vec<Unit<Vector3<f64>>>,
    labels: Vec<AffordanceLabel>,
}

impl AffordanceCloud {
    /// A cloud with known normals (e.g. from a mesh or a sensor driver). Normals are normalised;
    /// their sign is kept as given.
    pub fn with_normals(
        points: Vec<Point3<f64>>,
        normals: Vec<Vector3<f64>>,
        labels: Vec<AffordanceLabel>,
    ) -> Result<AffordanceCloud, CloudError> {
        check_points(&points, &labels)?;
        if normals.len() != points.len() {
            return Err(CloudError::LengthMismatch { what: "normals", expected: points.len(), found: normals.len() });
        }
        let mut units = Vec::with_capacity(normals.len());
        for (index, n) in normals.iter().enumerate() {
            if !n.iter().all(|c| c.is_finite()) {
                return Err(CloudError::NonFinite { what: "normal", index });
            }
            units.push(Unit::try_new(*n, 1e-12).ok_or(CloudError::ZeroNormal { index })?);
        }
        Ok(AffordanceCloud { points, normals: units, labels })
    }

    /// A cloud whose normals are estimated by local PCA over the `k` nearest neighbours of each
    /// point (the neighbourhood includes the point itself): the eigenvector of the smallest
    /// eigenvalue, as eq. 5.33 does for a whole face. PCA leaves the sign open; each normal is
    /// turned to point away from the cloud's centroid, which orients the outer faces of a
    /// compact object (a hammer face, the two flats of a screwdriver tip, spanner jaws) outwards.
    ///
    /// Neighbours come from a grid of cells ([`neighbours`]).
    pub fn estimate_normals(
        points: Vec<Point3<f64>>,
        labels: Vec<AffordanceLabel>,
        k: usize,
    ) -> Result<AffordanceCloud, CloudError> {
        check_points(&points, &labels)?;
        let k = k.max(3);
        if points.len() < k {
            return Err(CloudError::TooFewPoints { k, needed: k, found: points.len() });
        }
        let centroid = mean(points.iter());
        let index_of = NeighbourIndex::new(&points, k);
        let mut distances: Vec<(f64, usize)> = Vec::with_capacity(k);
        let mut neighbourhood: Vec<Point3<f64>> = Vec::with_capacity(k);
        let mut normals = Vec::with_capacity(points.len());
        for (index, p) in points.iter().enumerate() {
            index_of.nearest(p, k, &mut distances);
            neighbourhood.clear();
            neighbourhood.extend(distances.iter().map(|&(_, j)| points[j]));
            let pca = Pca::of(&neighbourhood).ok_or(CloudError::DegenerateNeighbourhood { index, k })?;
            if pca.eigenvalues[1] < COLLINEAR_RATIO * pca.eigenvalues[0] {
                return Err(CloudError::DegenerateNeighbourhood { index, k });
            }
            let mut normal = pca.axes[2];
            // eq. 5.34 with b = the vector from the object's centroid to the point.
            if normal.dot(&(p - centroid)) < 0.0 {
                normal = -normal;
            }
            normals.push(normal);
        }
        Ok(AffordanceCloud { points, normals, labels })
    }

    /// The cloud without its isolated points: a point whose k-th nearest neighbour is more than
    /// `ratio` times further than is usual, both around it (the median of its neighbours' own
    /// k-th distances) and in the cloud (their median over all points), sits apart from the
    /// surface (a flying pixel between an edge and the background, or a few of them together).
    /// A cloud sampled sparsely everywhere keeps all its points; one of at most 4·k points is
    /// kept whole.
    pub fn without_isolated(&self, k: usize, ratio: f64) -> AffordanceCloud {
        if self.points.len() <= 4 * k {
            return self.clone();
        }
        let index = NeighbourIndex::new(&self.points, k + 1);
        let mut found = Vec::with_capacity(k + 1);
        let mut neighbours: Vec<Vec<usize>> = Vec::with_capacity(self.points.len());
        let mut reach = Vec::with_capacity(self.points.len());
        for p in &self.points {
            index.nearest(p, k + 1, &mut found);
            reach.push(found.last().map_or(0.0, |e| e.0.sqrt()));
            neighbours.push(found.iter().skip(1).map(|e| e.1).collect());
        }
        let usual = fit::median(&mut reach.clone());
        let keep: Vec<bool> = (0..self.points.len())
            .map(|i| {
                let mut around: Vec<f64> = neighbours[i].iter().map(|&j| reach[j]).collect();
                reach[i] <= ratio * fit::median(&mut around).min(usual).max(1e-9)
            })
            .collect();
        let pick = |i: usize| keep[i];
        AffordanceCloud {
            points: (0..self.points.len()).filter(|&i| pick(i)).map(|i| self.points[i]).collect(),
            normals: (0..self.points.len()).filter(|&i| pick(i)).map(|i| self.normals[i]).collect(),
            labels: (0..self.points.len()).filter(|&i| pick(i)).map(|i| self.labels[i]).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    pub fn normals(&self) -> &[Unit<Vector3<f64>>] {
        &self.normals
    }

    pub fn labels(&self) -> &[AffordanceLabel] {
        &self.labels
    }

    /// Points and normals of one label, in cloud order.
    pub(crate) fn select(&self, label: AffordanceLabel) -> (Vec<Point3<f64>>, Vec<Unit<Vector3<f64>>>) {
        self.labels
            .iter()
            .enumerate()
            .filter(|(_, l)| **l == label)
            .map(|(i, _)| (self.points[i], self.normals[i]))
            .unzip()
    }
}

fn check_points(points: &[Point3<f64>], labels: &[AffordanceLabel]) -> Result<(), CloudError> {
    if labels.len() != points.len() {
        return Err(CloudError::LengthMismatch { what: "labels", expected: points.len(), found: labels.len() });
    }
    match points.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
        Some(index) => Err(CloudError::NonFinite { what: "position", index }),
        None => Ok(()),
    }
}

pub(crate) fn mean<'a>(points: impl ExactSizeIterator<Item = &'a Point3<f64>>) -> Point3<f64> {
    let n = points.len().max(1) as f64;
    Point3::from(points.fold(Vector3::zeros(), |acc, p| acc + p.coords) / n)
}

/// Principal component analysis of a point set: eqs. 5.27–5.30 and 5.33.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pca {
    /// eq. 5.27.
    pub centroid: Point3<f64>,
    /// Eigenvalues of the covariance C (eq. 5.28), largest first (m²).
    pub eigenvalues: [f64; 3],
    /// Unit eigenvectors in the order of `eigenvalues`: `axes[0]` is the dominant direction
    /// v̂₁ (eqs. 5.29–5.30), `axes[2]` the plane normal (eq. 5.33). Signs are arbitrary.
    pub axes: [Unit<Vector3<f64>>; 3],
}

impl Pca {
    /// `None` for fewer than one point or points that all coincide (within 0.1 µm).
    pub fn of(points: &[Point3<f64>]) -> Option<Pca> {
        if points.is_empty() {
            return None;
        }
        let centroid = mean(points.iter());
        // eq. 5.28: C = (X − c)ᵀ(X − c) / N.
        let mut covariance = Matrix3::zeros();
        for p in points {
            let d = p - centroid;
            covariance += d * d.transpose();
        }
        covariance /= points.len() as f64;
        let eigen = SymmetricEigen::new(covariance);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        let eigenvalues = order.map(|i| eigen.eigenvalues[i].max(0.0));
        if eigenvalues[0] < MIN_SPREAD_M2 {
            return None;
        }
        // eq. 5.30: normalise (SymmetricEigen's vectors are unit already; this guards rounding).
        let axes = order.map(|i| Unit::new_normalize(eigen.eigenvectors.column(i).into_owned()));
        Some(Pca { centroid, eigenvalues, axes })
    }
}

/// Why key geometric elements could not be extracted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GeometryError {
    /// A point set needed for an element has too few points.
    #[error("{what}: needs at least {needed} points, found {found}")]
    TooFewPoints { what: String, needed: usize, found: usize },
    /// All points of a set coincide, so it has neither a direction nor a plane.
    #[error("{what}: all points coincide")]
    CoincidentPoints { what: String },
    /// The points of a face lie on a line, so the face has no normal (eq. 5.33).
    #[error("{what}: points are collinear, so no face normal is defined")]
    CollinearPoints { what: String },
    /// PCA finds no single dominant direction (eq. 5.29): two largest eigenvalues are equal.
    #[error("{what}: no dominant direction (the two largest PCA eigenvalues are equal: {lambda1:e}, {lambda2:e} m²)")]
    NoDominantAxis { what: String, lambda1: f64, lambda2: f64 },
    /// An element needs two contact faces (the tangent of eq. 5.35) but eq. 5.26 found one.
    #[error("{what}: needs two contact faces, but the `{function}` points form {found} face(s)")]
    NeedTwoFaces { what: String, function: AffordanceLabel, found: usize },
    /// The two face centroids coincide, so the tangent of eq. 5.35 has no direction.
    #[error("the two `{function}` face centroids coincide; the tangent is undefined")]
    CoincidentFaceCentroids { function: AffordanceLabel },
    /// The requested label is not a functional affordance.
    #[error("`{0}` is not a functional affordance (expected hammer or screw)")]
    NotFunctional(AffordanceLabel),
    /// Neither the functional region nor the rest of a part singles out its axis.
    #[error("{what}: no axis (no head plane, no faces around an axis, no elongated shaft or body)")]
    NoPartAxis { what: String },
}

/// Options of [`ObjectElements::extract`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometryOptions {
    /// The functional affordance whose points form the contact faces.
    pub function: AffordanceLabel,
    /// θ_threshold of eq. 5.26 (rad): two clusters whose *fitted planes* are further apart than
    /// this are two faces. The thesis gives no value; 30° keeps a hexagon's flats (60°), a box's
    /// faces (90°) and a flat tool's two sides (180°) apart, and a noisy flat face whole (its
    /// clusters' planes agree within a few degrees).
    pub face_angle_threshold: f64,
    /// A cluster smaller than this is noise, not a face (and at least 3 points are needed for a
    /// face normal).
    pub min_face_points: usize,
    /// The tolerances element confidences are measured against (thesis Table 5.4 scoring).
    pub tolerance_deg: f64,
    pub tolerance_m: f64,
}

impl GeometryOptions {
    pub fn new(function: AffordanceLabel) -> GeometryOptions {
        GeometryOptions {
            function,
            face_angle_threshold: 30f64.to_radians(),
            min_face_points: 3,
            tolerance_deg: 5.0,
            tolerance_m: 0.005,
        }
    }
}

/// How far an element can be trusted, and the evidence behind it.
#[derive(Clone, Debug, PartialEq)]
pub struct Confidence {
    /// The chance that the element's error is within the tolerance: 1 − exp(−(τ/u)²) for an
    /// error of RMS `uncertainty` u spread over two axes (a direction's tilt, a point's offset
    /// across the contact); 1 for elements given without evidence.
    pub value: f64,
    /// What the element was computed from (`head plane + shaft line`).
    pub source: String,
    pub points: usize,
    /// RMS uncertainty: degrees for directions, millimetres for points.
    pub uncertainty: f64,
}

impl Confidence {
    /// An element taken at its producer's word (a message without confidences).
    pub fn given(source: &str) -> Confidence {
        Confidence { value: 1.0, source: source.to_string(), points: 0, uncertainty: 0.0 }
    }

    fn from_uncertainty(uncertainty: f64, tolerance: f64, source: &str, points: usize) -> Confidence {
        let value = if uncertainty <= 0.0 { 1.0 } else { 1.0 - (-(tolerance / uncertainty).powi(2)).exp() };
        Confidence { value, source: source.to_string(), points, uncertainty }
    }

    /// A direction with RMS angular uncertainty `sigma` (rad) against `tolerance_deg`.
    pub fn of_direction(sigma: f64, tolerance_deg: f64, source: &str, points: usize) -> Confidence {
        Confidence::from_uncertainty(sigma.to_degrees(), tolerance_deg, source, points)
    }

    /// A point with RMS uncertainty `sigma` (m) against `tolerance_m`.
    pub fn of_point(sigma: f64, tolerance_m: f64, source: &str, points: usize) -> Confidence {
        Confidence::from_uncertainty(sigma * 1000.0, tolerance_m * 1000.0, source, points)
    }

    /// The evidence in words: `head plane + shaft line, 240 points, ±1.3°`.
    pub fn evidence(&self, unit: &str) -> String {
        format!("{}, {} points, ±{:.1}{unit}", self.source, self.points, self.uncertainty)
    }
}

/// One contact face: eqs. 5.31 and 5.33.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactFace {
    /// eq. 5.31 (of the robust fit's inliers).
    pub centroid: Point3<f64>,
    /// The smallest-eigenvalue eigenvector of the face covariance (eq. 5.33), flipped to agree
    /// with the points' own normals (eq. 5.34), so it points out of the object.
    pub normal: Unit<Vector3<f64>>,
    pub point_count: usize,
    /// Confidence in the normal.
    pub confidence: Confidence,
}

impl ContactFace {
    /// A face given by its centroid and normal (no evidence: full confidence).
    pub fn new(centroid: Point3<f64>, normal: Unit<Vector3<f64>>, point_count: usize) -> ContactFace {
        ContactFace { centroid, normal, point_count, confidence: Confidence::given("given") }
    }

    /// The face through `points`, oriented like the mean of `normals`: a robust plane fit
    /// (eq. 5.33 with weights, see [`fit`]).
    pub fn fit(
        points: &[Point3<f64>],
        normals: &[Unit<Vector3<f64>>],
        what: &str,
        tolerance_deg: f64,
    ) -> Result<ContactFace, GeometryError> {
        if points.len() < 3 {
            return Err(GeometryError::TooFewPoints { what: what.to_string(), needed: 3, found: points.len() });
        }
        let pca = Pca::of(points).ok_or_else(|| GeometryError::CoincidentPoints { what: what.to_string() })?;
        if pca.eigenvalues[1] < COLLINEAR_RATIO * pca.eigenvalues[0] {
            return Err(GeometryError::CollinearPoints { what: what.to_string() });
        }
        let plane = fit::fit_plane(points).ok_or_else(|| GeometryError::CollinearPoints { what: what.to_string() })?;
        let mean_normal: Vector3<f64> = normals.iter().map(|n| n.into_inner()).sum();
        Ok(ContactFace::of_plane(&plane, &mean_normal, points.len(), "face plane", tolerance_deg))
    }

    fn of_plane(
        plane: &fit::PlaneFit,
        outward: &Vector3<f64>,
        points: usize,
        source: &str,
        tolerance_deg: f64,
    ) -> ContactFace {
        ContactFace {
            centroid: plane.centroid,
            normal: orient(plane.normal, outward),
            point_count: points,
            confidence: Confidence::of_direction(plane.normal_sigma(), tolerance_deg, source, points),
        }
    }
}

/// eq. 5.34: if a · b < 0, a ← −a.
pub fn orient(a: Unit<Vector3<f64>>, b: &Vector3<f64>) -> Unit<Vector3<f64>> {
    if a.dot(b) < 0.0 { -a } else { a }
}

/// The principal direction v̂₁ of `points` (eqs. 5.28–5.30), sign arbitrary.
pub fn principal_axis(points: &[Point3<f64>], what: &str) -> Result<Unit<Vector3<f64>>, GeometryError> {
    if points.len() < 2 {
        return Err(GeometryError::TooFewPoints { what: what.to_string(), needed: 2, found: points.len() });
    }
    let pca = Pca::of(points).ok_or_else(|| GeometryError::CoincidentPoints { what: what.to_string() })?;
    let [l1, l2, _] = pca.eigenvalues;
    if l1 - l2 <= AXIS_SEPARATION * l1 {
        return Err(GeometryError::NoDominantAxis { what: what.to_string(), lambda1: l1, lambda2: l2 });
    }
    Ok(pca.axes[0])
}

/// The confidences of an object's elements.
#[derive(Clone, Debug, PartialEq)]
pub struct ElementConfidence {
    pub axis: Confidence,
    pub contact_centre: Confidence,
    pub tangent: Option<Confidence>,
    pub tip: Option<Confidence>,
}

impl ElementConfidence {
    /// Elements taken at their producer's word.
    pub fn given() -> ElementConfidence {
        ElementConfidence {
            axis: Confidence::given("given"),
            contact_centre: Confidence::given("given"),
            tangent: None,
            tip: None,
        }
    }
}

/// The key geometric elements of one object (a tool or a part) for one functional affordance.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectElements {
    pub function: AffordanceLabel,
    /// Centroid of the whole object (eq. 5.27).
    pub centroid: Point3<f64>,
    /// Centroid of the `grasp` points (eq. 5.27), when the object has any (tools do).
    pub grasp_centroid: Option<Point3<f64>>,
    /// A tool's handle direction (eqs. 5.28–5.30 on the `grasp` points, end faces left out),
    /// oriented by eq. 5.34 from the handle towards the contact area; a part's axis from its
    /// functional region ([`axes`]), out of the part through its functional end.
    pub axis: Unit<Vector3<f64>>,
    /// Up to two contact faces (eq. 5.26), each with centroid (5.31) and normal (5.33, 5.34).
    pub faces: Vec<ContactFace>,
    /// Where the contact is made: the midpoint of two faces (eq. 5.32), one face's centroid, or
    /// as [`ContactShape`] says.
    pub contact_centre: Point3<f64>,
    /// The tangent across the contact faces (eq. 5.35; [`structure`]).
    pub tangent: Option<Unit<Vector3<f64>>>,
    /// A tool's tip, where it enters a part along its axis (a screwdriver's blade).
    pub tip: Option<Point3<f64>>,
    /// The distance from the contact centre to each face along the tangent (m).
    pub half_width: Option<f64>,
    pub shape: ContactShape,
    pub confidence: ElementConfidence,
}

impl ObjectElements {
    /// Elements given by their axis and faces (eq. 5.32 for the contact centre, eq. 5.35 for the
    /// tangent of two faces), with full confidence: for callers that know the geometry.
    pub fn from_faces(
        function: AffordanceLabel,
        centroid: Point3<f64>,
        grasp_centroid: Option<Point3<f64>>,
        axis: Unit<Vector3<f64>>,
        faces: Vec<ContactFace>,
    ) -> ObjectElements {
        let contact_centre = match faces.as_slice() {
            [a, b] => Point3::from((a.centroid.coords + b.centroid.coords) / 2.0), // eq. 5.32
            [a, ..] => a.centroid,
            [] => centroid,
        };
        let shape = if faces.len() == 2 { ContactShape::Pair } else { ContactShape::Face };
        ObjectElements {
            function,
            centroid,
            grasp_centroid,
            axis,
            faces,
            contact_centre,
            tangent: None,
            tip: None,
            half_width: None,
            shape,
            confidence: ElementConfidence::given(),
        }
    }

    /// Extracts the elements of `cloud` for `options.function`. Isolated points are left out
    /// first ([`AffordanceCloud::without_isolated`]): flying pixels off a small face can form a
    /// cluster of their own, which no fit on that face's points can tell from a face.
    pub fn extract(cloud: &AffordanceCloud, options: &GeometryOptions) -> Result<ObjectElements, GeometryError> {
        let function = options.function;
        if !function.is_functional() {
            return Err(GeometryError::NotFunctional(function));
        }
        let what = |s: &str| format!("`{function}` {s}");
        let needed = 3.max(options.min_face_points);
        // Too few labelled points is said with the count the caller sent, before isolated
        // points are dropped.
        let labelled = cloud.labels().iter().filter(|l| **l == function).count();
        if labelled < needed {
            return Err(GeometryError::TooFewPoints { what: what("points"), needed, found: labelled });
        }
        let sent_grasp = cloud.select(AffordanceLabel::Grasp);
        // A functional region sampled much more sparsely than the rest of the cloud looks
        // isolated as a whole; then it is read as sent (its fits drop outliers themselves).
        let filtered = cloud.without_isolated(ISOLATION_K, ISOLATION_RATIO);
        let (points, normals) = match filtered.select(function) {
            (p, n) if p.len() >= needed => (p, n),
            _ => cloud.select(function),
        };
        let cloud = &filtered;
        // Whether this is a tool is read from the labels as sent. A handle sampled much more
        // sparsely than the functional region looks isolated next to it as a whole; then its
        // points as sent are used (the handle's line fit drops outliers itself).
        let filtered_grasp = cloud.select(AffordanceLabel::Grasp);
        let (grasp_points, grasp_normals) =
            if filtered_grasp.0.len() >= 3 || sent_grasp.0.len() < 3 { filtered_grasp } else { sent_grasp };
        if points.len() < needed {
            return Err(GeometryError::TooFewPoints { what: what("points"), needed, found: points.len() });
        }
        let region = structure::Region::new(&points, &normals);
        let mut faces = faces::segment_faces(&points, &normals, options.face_angle_threshold, options.min_face_points);
        if faces.is_empty() {
            // No cluster is a face on its own: the whole region is one (eq. 5.26's "otherwise").
            let pca = Pca::of(&points).ok_or_else(|| GeometryError::CoincidentPoints { what: what("face 1") })?;
            if pca.eigenvalues[1] < COLLINEAR_RATIO * pca.eigenvalues[0] {
                return Err(GeometryError::CollinearPoints { what: what("face 1") });
            }
            let all: Vec<usize> = (0..points.len()).collect();
            faces.extend(faces::face_of(&points, &normals, all));
            if faces.is_empty() {
                return Err(GeometryError::CollinearPoints { what: what("face 1") });
            }
        }

        let centroid = mean(cloud.points().iter()); // eq. 5.27
        let grasp_centroid = (!grasp_points.is_empty()).then(|| mean(grasp_points.iter()));
        let tool = grasp_points.len() >= 2;
        let axis = if tool {
            let handle = axes::handle_axis(&grasp_points, &grasp_normals, "grasp points (handle direction)")?;
            // eq. 5.34 with b = the vector from the handle to the contact area.
            let from = grasp_centroid.unwrap_or(centroid);
            let direction = orient(handle.direction, &(region.centroid - from));
            fit::DirectionEstimate { direction, ..handle }
        } else {
            axes::part_axis(cloud, function, &region, &faces, options, &what("part axis"))?
        };
        let axis_confidence = Confidence::of_direction(axis.sigma, options.tolerance_deg, &axis.source, axis.points);
        let built =
            structure::build(cloud, function, tool, &points, &normals, &region, &faces, &axis.direction, options);
        let mut faces = built.faces;
        if !tool && function == AffordanceLabel::Hammer && built.shape == ContactShape::Face {
            // A part's struck face is its head, square to its axis (a nail): the axis, resting on
            // the head plane and the shaft together, is the better normal.
            if let Some(face) = faces.first_mut()
                && face.normal.dot(&axis.direction).abs() > 15f64.to_radians().cos()
            {
                face.normal = orient(axis.direction, &face.normal);
                face.confidence = axis_confidence.clone();
            }
        }
        Ok(ObjectElements {
            function,
            centroid,
            grasp_centroid,
            axis: axis.direction,
            faces,
            contact_centre: built.contact_centre,
            tangent: built.tangent.as_ref().map(|(t, _)| *t),
            tip: built.tip.as_ref().map(|(p, _)| *p),
            half_width: built.half_width,
            shape: built.shape,
            confidence: ElementConfidence {
                axis: axis_confidence,
                contact_centre: built.centre_confidence,
                tangent: built.tangent.map(|(_, c)| c),
                tip: built.tip.map(|(_, c)| c),
            },
        })
    }

    /// The tangent across the contact faces: the one extracted ([`structure`]), else eq. 5.35,
    /// t = (c₁ − c₂)/‖c₁ − c₂‖, from two faces.
    pub fn tangent(&self) -> Result<Unit<Vector3<f64>>, GeometryError> {
        if let Some(t) = self.tangent {
            return Ok(t);
        }
        match self.faces.as_slice() {
            [a, b] => Unit::try_new(a.centroid - b.centroid, 1e-9)
                .ok_or(GeometryError::CoincidentFaceCentroids { function: self.function }),
            other => Err(GeometryError::NeedTwoFaces {
                what: "tangent (eq. 5.35)".into(),
                function: self.function,
                found: other.len(),
            }),
        }
    }

    /// The single contact face (hammering); `None` when eq. 5.26 found two.
    pub fn single_face(&self) -> Option<&ContactFace> {
        match self.faces.as_slice() {
            [face] => Some(face),
            _ => None,
        }
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use AffordanceLabel::{Grasp, Hammer, None as Plain, Screw};

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    fn assert_vec(actual: &Vector3<f64>, expected: [f64; 3], tol: f64) {
        let e = Vector3::from(expected);
        assert!((actual - e).norm() <= tol, "expected {e:?}, got {actual:?}");
    }

    /// A planar grid: `origin + i·du + j·dv` for i < nu, j < nv.
    fn grid(origin: [f64; 3], du: [f64; 3], dv: [f64; 3], nu: usize, nv: usize) -> Vec<Point3<f64>> {
        let (o, du, dv) = (Vector3::from(origin), Vector3::from(du), Vector3::from(dv));
        (0..nu).flat_map(|i| (0..nv).map(move |j| Point3::from(o + du * i as f64 + dv * j as f64))).collect()
    }

    struct CloudBuilder {
        points: Vec<Point3<f64>>,
        normals: Vec<Vector3<f64>>,
        labels: Vec<AffordanceLabel>,
    }

    impl CloudBuilder {
        fn new() -> CloudBuilder {
            CloudBuilder { points: vec![], normals: vec![], labels: vec![] }
        }
        fn add(mut self, points: Vec<Point3<f64>>, normal: [f64; 3], label: AffordanceLabel) -> CloudBuilder {
            self.normals.extend(std::iter::repeat_n(Vector3::from(normal), points.len()));
            self.labels.extend(std::iter::repeat_n(label, points.len()));
            self.points.extend(points);
            self
        }
        fn build(self) -> AffordanceCloud {
            AffordanceCloud::with_normals(self.points, self.normals, self.labels).expect("valid cloud")
        }
    }

    /// A hammer lying along +x: a handle (grasp) on the top surface y = 0.01 of a bar from x = 0 to
    /// 0.29 (11 × 3 grid, 29 mm × 10 mm spacing), and a striking face (hammer) in the plane
    /// y = 0.05, 5 × 5 points, x ∈ [0.30, 0.34], z ∈ [−0.02, 0.02].
    fn hammer() -> AffordanceCloud {
        CloudBuilder::new()
            .add(grid([0.0, 0.01, -0.01], [0.029, 0.0, 0.0], [0.0, 0.0, 0.01], 11, 3), [0.0, 1.0, 0.0], Grasp)
            .add(grid([0.30, 0.05, -0.02], [0.01, 0.0, 0.0], [0.0, 0.0, 0.01], 5, 5), [0.0, 1.0, 0.0], Hammer)
            .build()
    }

    #[test]
    fn hammer_head_has_one_face_with_known_centroid_and_normal() {
        let e = ObjectElements::extract(&hammer(), &GeometryOptions::new(Hammer)).unwrap();
        assert_eq!(e.faces.len(), 1);
        let face = e.single_face().unwrap();
        assert_eq!(face.point_count, 25);
        // Grid mean: x = 0.30 + 0.01·2, y = 0.05, z = −0.02 + 0.01·2.
        assert_vec(&face.centroid.coords, [0.32, 0.05, 0.0], 1e-12);
        assert_vec(&face.normal, [0.0, 1.0, 0.0], 1e-12);
        assert_vec(&e.contact_centre.coords, [0.32, 0.05, 0.0], 1e-12);
        // Handle direction +x: the handle runs along x and the head lies at larger x.
        assert_vec(&e.axis, [1.0, 0.0, 0.0], 1e-12);
        // Grasp centroid: x = 0.029·5, y = 0.01, z = 0.
        assert_vec(&e.grasp_centroid.unwrap().coords, [0.145, 0.01, 0.0], 1e-12);
        // Whole-object centroid: (33 grasp + 25 face points) weighted means.
        let x = (33.0 * 0.145 + 25.0 * 0.32) / 58.0;
        let y = (33.0 * 0.01 + 25.0 * 0.05) / 58.0;
        assert_vec(&e.centroid.coords, [x, y, 0.0], 1e-12);
        assert!(matches!(e.tangent(), Err(GeometryError::NeedTwoFaces { found: 1, .. })));
    }

    #[test]
    fn axis_flips_to_point_at_the_contact_area() {
        // The same hammer mirrored in x: the handle now points towards −x.
        let mirrored = hammer();
        let points = mirrored.points().iter().map(|p| Point3::new(-p.x, p.y, p.z)).collect();
        let normals = mirrored.normals().iter().map(|n| n.into_inner()).collect();
        let cloud = AffordanceCloud::with_normals(points, normals, mirrored.labels().to_vec()).unwrap();
        let e = ObjectElements::extract(&cloud, &GeometryOptions::new(Hammer)).unwrap();
        assert_vec(&e.axis, [-1.0, 0.0, 0.0], 1e-12);
    }

    /// A flat screwdriver along z with its tip at the bottom: a handle (grasp) ring grid from
    /// z = 0.05 to 0.15 and a blade whose two flats x = ±0.002 (5 × 5 points each, y ∈ [−0.003,
    /// 0.003], z ∈ [0, 0.006]) are labelled `screw`, with outward normals ±x.
    fn screwdriver() -> AffordanceCloud {
        let flat = |x: f64| grid([x, -0.003, 0.0], [0.0, 0.0015, 0.0], [0.0, 0.0, 0.0015], 5, 5);
        CloudBuilder::new()
            .add(grid([0.01, -0.005, 0.05], [0.0, 0.005, 0.0], [0.0, 0.0, 0.01], 3, 11), [1.0, 0.0, 0.0], Grasp)
            .add(flat(0.002), [1.0, 0.0, 0.0], Screw)
            .add(flat(-0.002), [-1.0, 0.0, 0.0], Screw)
            .add(grid([0.0, -0.003, 0.01], [0.0, 0.003, 0.0], [0.0, 0.0, 0.01], 3, 4), [0.0, 1.0, 0.0], Plain)
            .build()
    }

    #[test]
    fn screwdriver_tip_has_two_parallel_faces() {
        let e = ObjectElements::extract(&screwdriver(), &GeometryOptions::new(Screw)).unwrap();
        assert_eq!(e.faces.len(), 2);
        let mut faces = e.faces.clone();
        faces.sort_by(|a, b| a.centroid.x.total_cmp(&b.centroid.x));
        assert_vec(&faces[0].centroid.coords, [-0.002, 0.0, 0.003], 1e-12);
        assert_vec(&faces[1].centroid.coords, [0.002, 0.0, 0.003], 1e-12);
        assert_vec(&faces[0].normal, [-1.0, 0.0, 0.0], 1e-12);
        assert_vec(&faces[1].normal, [1.0, 0.0, 0.0], 1e-12);
        assert_vec(&e.contact_centre.coords, [0.0, 0.0, 0.003], 1e-12);
        let t = e.tangent().unwrap();
        assert!(close(t.x.abs(), 1.0, 1e-12) && close(t.y, 0.0, 1e-12) && close(t.z, 0.0, 1e-12), "{t:?}");
        // The handle lies above the tip, so the axis points down (−z), from handle to tip.
        assert_vec(&e.axis, [0.0, 0.0, -1.0], 1e-12);
    }

    #[test]
    fn face_split_follows_the_angle_threshold() {
        // Two faces of a box meeting at a right angle: top z = 0 (normal +z), side x = 0.05 (+x).
        let cloud = CloudBuilder::new()
            .add(grid([0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0], 5, 5), [0.0, 0.0, 1.0], Hammer)
            .add(grid([0.05, 0.0, -0.05], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01], 5, 4), [1.0, 0.0, 0.0], Hammer)
            .add(grid([0.0, 0.0, -0.3], [0.0, 0.0, 0.01], [0.0, 0.01, 0.0], 20, 2), [1.0, 0.0, 0.0], Grasp)
            .build();
        let mut options = GeometryOptions::new(Hammer);
        options.face_angle_threshold = 60f64.to_radians();
        let split = ObjectElements::extract(&cloud, &options).unwrap();
        assert_eq!(split.faces.len(), 2);
        let counts: Vec<usize> = split.faces.iter().map(|f| f.point_count).collect();
        assert!(counts.contains(&25) && counts.contains(&20), "{counts:?}");
        options.face_angle_threshold = 100f64.to_radians();
        let whole = ObjectElements::extract(&cloud, &options).unwrap();
        assert_eq!(whole.faces.len(), 1);
        assert_eq!(whole.faces[0].point_count, 45);
    }

    #[test]
    fn estimated_normals_of_a_box_point_outwards() {
        // The six faces of a 10 cm cube centred at the origin, 6 × 6 points per face (1 cm apart),
        // each face's grid kept 2.5 cm inside the edges so that the 8 nearest neighbours of a face
        // point (at most 2.24 cm away) all lie on its own face (the next face is 3.5 cm away).
        let mut points = vec![];
        let mut expected = vec![];
        for axis in 0..3 {
            for sign in [-1.0, 1.0] {
                for i in 0..6 {
                    for j in 0..6 {
                        let (u, v) = (-0.025 + 0.01 * i as f64, -0.025 + 0.01 * j as f64);
                        let mut p = [0.0; 3];
                        p[axis] = 0.05 * sign;
                        p[(axis + 1) % 3] = u;
                        p[(axis + 2) % 3] = v;
                        points.push(Point3::from(p));
                        let mut n = [0.0; 3];
                        n[axis] = sign;
                        expected.push(Vector3::from(n));
                    }
                }
            }
        }
        let labels = vec![Plain; points.len()];
        let cloud = AffordanceCloud::estimate_normals(points, labels, 8).unwrap();
        for (n, e) in cloud.normals().iter().zip(&expected) {
            assert!((n.into_inner() - e).norm() < 1e-9, "expected {e:?}, got {n:?}");
        }
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        // Too few functional points.
        let few = CloudBuilder::new()
            .add(grid([0.0; 3], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0], 1, 2), [0.0, 0.0, 1.0], Hammer)
            .add(grid([0.0; 3], [0.01, 0.0, 0.0], [0.0, 0.0, 0.01], 10, 2), [0.0, 1.0, 0.0], Grasp)
            .build();
        let err = ObjectElements::extract(&few, &GeometryOptions::new(Hammer)).unwrap_err();
        assert!(matches!(err, GeometryError::TooFewPoints { needed: 3, found: 2, .. }), "{err}");
        // No functional points of the requested kind at all.
        let err = ObjectElements::extract(&few, &GeometryOptions::new(Screw)).unwrap_err();
        assert!(matches!(err, GeometryError::TooFewPoints { found: 0, .. }), "{err}");
        // Collinear functional points (a line of 6 points along x).
        let line = CloudBuilder::new()
            .add(grid([0.0; 3], [0.01, 0.0, 0.0], [0.0, 0.0, 0.0], 6, 1), [0.0, 0.0, 1.0], Hammer)
            .add(grid([0.0, 0.1, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0], 10, 2), [0.0, 0.0, 1.0], Grasp)
            .build();
        let err = ObjectElements::extract(&line, &GeometryOptions::new(Hammer)).unwrap_err();
        assert!(matches!(err, GeometryError::CollinearPoints { .. }), "{err}");
        // Coincident points.
        let spot = CloudBuilder::new()
            .add(vec![Point3::new(0.1, 0.1, 0.1); 5], [0.0, 0.0, 1.0], Hammer)
            .add(grid([0.0; 3], [0.01, 0.0, 0.0], [0.0, 0.0, 0.01], 10, 2), [0.0, 1.0, 0.0], Grasp)
            .build();
        let err = ObjectElements::extract(&spot, &GeometryOptions::new(Hammer)).unwrap_err();
        assert!(matches!(err, GeometryError::CoincidentPoints { .. }), "{err}");
        // A handle that is a square grid has no dominant direction.
        let square = CloudBuilder::new()
            .add(grid([0.0; 3], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0], 5, 5), [0.0, 0.0, 1.0], Grasp)
            .add(grid([0.2, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01], 4, 4), [1.0, 0.0, 0.0], Hammer)
            .build();
        let err = ObjectElements::extract(&square, &GeometryOptions::new(Hammer)).unwrap_err();
        assert!(matches!(err, GeometryError::NoDominantAxis { .. }), "{err}");
        // `grasp` is not a functional affordance.
        let err = ObjectElements::extract(&square, &GeometryOptions::new(Grasp)).unwrap_err();
        assert_eq!(err, GeometryError::NotFunctional(Grasp));
    }

    #[test]
    fn bad_clouds_are_rejected() {
        let p = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(f64::NAN, 0.0, 0.0)];
        let err = AffordanceCloud::with_normals(p, vec![Vector3::z(); 2], vec![Plain; 2]).unwrap_err();
        assert_eq!(err, CloudError::NonFinite { what: "position", index: 1 });
        let p = vec![Point3::origin(); 2];
        let err = AffordanceCloud::with_normals(p.clone(), vec![Vector3::z(); 2], vec![Plain; 3]).unwrap_err();
        assert!(matches!(err, CloudError::LengthMismatch { what: "labels", expected: 2, found: 3 }));
        let err = AffordanceCloud::with_normals(p.clone(), vec![Vector3::z(), Vector3::zeros()], vec![Plain; 2]);
        assert_eq!(err.unwrap_err(), CloudError::ZeroNormal { index: 1 });
        let err = AffordanceCloud::estimate_normals(p, vec![Plain; 2], 8).unwrap_err();
        assert!(matches!(err, CloudError::TooFewPoints { found: 2, .. }));
        let line = grid([0.0; 3], [0.01, 0.0, 0.0], [0.0; 3], 10, 1);
        let err = AffordanceCloud::estimate_normals(line, vec![Plain; 10], 4).unwrap_err();
        assert!(matches!(err, CloudError::DegenerateNeighbourhood { .. }), "{err}");
    }
}
