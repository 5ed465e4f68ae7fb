//! The key geometric elements of both objects of one affordance-labelled cloud: the points are
//! split into the held tool and the part by their labels (`100 · object + affordance`, see
//! [`cellflow_api::schemas::affordance`]), normals are taken from the cloud or estimated per
//! object, and [`ObjectElements::extract`] runs on each.

use cellflow_api::schemas::affordance::{ObjectRole, decode_label};
use nalgebra::{Point3, Vector3};

use super::{AffordanceCloud, AffordanceLabel, CloudError, GeometryError, GeometryOptions, ObjectElements};

/// Why the elements of a labelled cloud could not be extracted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LabelledCloudError {
    #[error("the cloud has no per-point labels")]
    NoLabels,
    #[error("point {index} has label {label}, which is neither a tool label (0-3) nor a part label (100-103)")]
    UnknownLabel { index: usize, label: u16 },
    #[error("the cloud has {found} {what} for {points} points")]
    LengthMismatch { what: &'static str, points: usize, found: usize },
    #[error("the cloud has no {object} points")]
    NoPoints { object: &'static str },
    #[error("{object}: {source}")]
    Cloud { object: &'static str, source: CloudError },
    #[error("{object}: {source}")]
    Geometry { object: &'static str, source: GeometryError },
}

/// The points of one labelled cloud (m, one frame), as a `cellflow/PointCloud` carries them.
#[derive(Clone, Copy, Debug)]
pub struct LabelledPoints<'a> {
    pub xyz: &'a [[f32; 3]],
    /// One unit normal per point, or `None`: estimated per object.
    pub normal: Option<&'a [[f32; 3]]>,
    pub label: Option<&'a [u16]>,
}

/// Options of [`tool_and_part_elements`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelledCloudOptions {
    pub geometry: GeometryOptions,
    /// Neighbours for normal estimation when the cloud has no normals.
    pub normal_k: usize,
}

/// The elements of the tool and of the part of `cloud`, or an error naming the object.
pub fn tool_and_part_elements(
    cloud: &LabelledPoints<'_>,
    options: &LabelledCloudOptions,
) -> Result<(ObjectElements, ObjectElements), LabelledCloudError> {
    let labels = cloud.label.ok_or(LabelledCloudError::NoLabels)?;
    let points = cloud.xyz.len();
    for (what, found) in [("labels", Some(labels.len())), ("normals", cloud.normal.map(<[_]>::len))] {
        if let Some(found) = found.filter(|&n| n != points) {
            return Err(LabelledCloudError::LengthMismatch { what, points, found });
        }
    }
    let mut split = [ObjectPoints::default(), ObjectPoints::default()];
    for (index, &label) in labels.iter().enumerate() {
        let (role, affordance) = decode_label(label).ok_or(LabelledCloudError::UnknownLabel { index, label })?;
        let object = &mut split[usize::from(role == ObjectRole::Part)];
        let [x, y, z] = cloud.xyz[index];
        object.points.push(Point3::new(f64::from(x), f64::from(y), f64::from(z)));
        if let Some(normals) = cloud.normal {
            let [x, y, z] = normals[index];
            object.normals.push(Vector3::new(f64::from(x), f64::from(y), f64::from(z)));
        }
        object.labels.push(affordance);
    }
    let [tool, part] = split;
    let has_normals = cloud.normal.is_some();
    Ok((tool.extract(has_normals, options, "tool")?, part.extract(has_normals, options, "part")?))
}

#[derive(Default)]
struct ObjectPoints {
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    labels: Vec<AffordanceLabel>,
}

impl ObjectPoints {
    fn extract(
        self,
        has_normals: bool,
        options: &LabelledCloudOptions,
        object: &'static str,
    ) -> Result<ObjectElements, LabelledCloudError> {
        if self.points.is_empty() {
            return Err(LabelledCloudError::NoPoints { object });
        }
        let cloud = if has_normals {
            AffordanceCloud::with_normals(self.points, self.normals, self.labels)
        } else {
            AffordanceCloud::estimate_normals(self.points, self.labels, options.normal_k)
        }
        .map_err(|source| LabelledCloudError::Cloud { object, source })?;
        ObjectElements::extract(&cloud, &options.geometry)
            .map_err(|source| LabelledCloudError::Geometry { object, source })
    }
}
