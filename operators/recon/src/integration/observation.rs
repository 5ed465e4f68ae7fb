//! One RGB-D observation to integrate: depth, optional colour and labels, intrinsics, pose.
//!
//! Checking happens here, once per frame, before any voxel is touched: image sizes against the
//! intrinsics, the depth scale, the pose. Per-pixel problems (0, NaN, infinite, out-of-range
//! depth) are not errors: such pixels are "no data" and skipped.

use cellflow_schemas::{Encoding, ImageRef, Intrinsics, RgbdFrameView};
use nalgebra::Isometry3;

/// Depth pixels, row-major, `width * height` of them.
#[derive(Clone, Copy, Debug)]
pub enum DepthPixels<'a> {
    /// Metres; 0, negative or non-finite = no data.
    Metres(&'a [f32]),
    /// Integer units (`depth16`): metres = value / `units_per_metre` (5000 for TUM, 1000 for mm); 0 = no data.
    Units { pixels: &'a [u16], units_per_metre: f64 },
}

impl DepthPixels<'_> {
    fn len(&self) -> usize {
        match self {
            DepthPixels::Metres(p) => p.len(),
            DepthPixels::Units { pixels, .. } => pixels.len(),
        }
    }
}

/// Colour pixels registered to the depth image, row-major.
#[derive(Clone, Copy, Debug)]
pub enum ColourPixels<'a> {
    Rgb8(&'a [[u8; 3]]),
    /// Grey levels, integrated as r = g = b.
    Mono8(&'a [u8]),
}

impl ColourPixels<'_> {
    fn len(&self) -> usize {
        match self {
            ColourPixels::Rgb8(p) => p.len(),
            ColourPixels::Mono8(p) => p.len(),
        }
    }

    #[inline]
    pub(crate) fn at(&self, i: usize) -> [u8; 3] {
        match self {
            ColourPixels::Rgb8(p) => p[i],
            ColourPixels::Mono8(p) => [p[i]; 3],
        }
    }
}

/// What [`crate::Tsdf::integrate`] takes: one registered RGB-D(-L) frame and its pose.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    pub intrinsics: Intrinsics,
    /// Pose of the camera in the world (eq. 4.4: `P_wrd = R_k P_cam + T_k`).
    pub world_from_camera: Isometry3<f64>,
    pub depth: DepthPixels<'a>,
    pub colour: Option<ColourPixels<'a>>,
    /// Class ids per pixel (`label16`); [`crate::NO_LABEL`] = unlabelled.
    pub labels: Option<&'a [u16]>,
}

/// Why an observation was refused. The volume is unchanged whenever one is returned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObservationError {
    /// Focal lengths not positive and finite, a principal point not finite, or a 0-sized image.
    #[error("intrinsics {0:?} do not describe a usable pinhole camera")]
    BadIntrinsics(Intrinsics),
    /// An image does not have `width * height` pixels of the intrinsics.
    #[error("{image} image has {found} pixels but the intrinsics say {width}x{height} = {expected}")]
    WrongSize { image: &'static str, width: u32, height: u32, expected: usize, found: usize },
    /// `depth16` units per metre not positive and finite.
    #[error("depth scale {0} units per metre is not positive and finite")]
    BadDepthScale(f64),
    /// The pose has a non-finite translation or rotation.
    #[error("world_from_camera pose is not finite")]
    BadPose,
    /// An image of an encoding the TSDF cannot use in that role.
    #[error("{image} image is {encoding}, which the TSDF cannot integrate")]
    UnsupportedEncoding { image: &'static str, encoding: &'static str },
    /// A frame without a pose when no pose was given either.
    #[error("frame {frame} has no world_from_camera pose")]
    MissingPose { frame: u64 },
}

impl<'a> Observation<'a> {
    /// The observation held by a `cellflow/RgbdFrame` view, with `world_from_camera` overriding
    /// the frame's own (ground-truth) pose when given (e.g. an estimated pose).
    pub fn from_frame(
        frame: &RgbdFrameView<'a>,
        world_from_camera: Option<Isometry3<f64>>,
    ) -> Result<Observation<'a>, ObservationError> {
        let pose = world_from_camera
            .or(frame.world_from_camera)
            .ok_or(ObservationError::MissingPose { frame: frame.index })?;
        let depth = depth_pixels(&frame.depth)?;
        let colour = match frame.colour.encoding() {
            Encoding::Rgb8 => frame.colour.rgb8().ok().map(ColourPixels::Rgb8),
            Encoding::Mono8 => frame.colour.mono8().ok().map(ColourPixels::Mono8),
            other => return Err(ObservationError::UnsupportedEncoding { image: "colour", encoding: other.name() }),
        };
        let labels = match frame.labels {
            Some(image) => Some(image.label16().map_err(|_| ObservationError::UnsupportedEncoding {
                image: "labels",
                encoding: image.encoding().name(),
            })?),
            None => None,
        };
        Ok(Observation { intrinsics: frame.intrinsics, world_from_camera: pose, depth, colour, labels })
    }

    /// Checks everything that is not per pixel.
    pub fn validate(&self) -> Result<(), ObservationError> {
        let k = &self.intrinsics;
        let finite = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite());
        if !finite || k.fx <= 0.0 || k.fy <= 0.0 || k.width == 0 || k.height == 0 {
            return Err(ObservationError::BadIntrinsics(*k));
        }
        let expected = k.width as usize * k.height as usize;
        let wrong =
            |image, found| ObservationError::WrongSize { image, width: k.width, height: k.height, expected, found };
        if self.depth.len() != expected {
            return Err(wrong("depth", self.depth.len()));
        }
        if let Some(colour) = &self.colour
            && colour.len() != expected
        {
            return Err(wrong("colour", colour.len()));
        }
        if let Some(labels) = self.labels
            && labels.len() != expected
        {
            return Err(wrong("labels", labels.len()));
        }
        if let DepthPixels::Units { units_per_metre, .. } = self.depth
            && !(units_per_metre.is_finite() && units_per_metre > 0.0)
        {
            return Err(ObservationError::BadDepthScale(units_per_metre));
        }
        let pose = &self.world_from_camera;
        let pose_finite =
            pose.translation.vector.iter().chain(pose.rotation.quaternion().coords.iter()).all(|v| v.is_finite());
        if !pose_finite {
            return Err(ObservationError::BadPose);
        }
        Ok(())
    }

    /// Depth in metres per pixel, with "no data" as 0: pixels that are 0, non-finite, below
    /// `depth_min` or at/after `depth_max` (Open3D drops depth ≥ `depth_trunc` the same way).
    pub(crate) fn depth_metres(&self, depth_min: f32, depth_max: f32, out: &mut Vec<f32>) {
        let keep = |d: f32| if d.is_finite() && d > 0.0 && d >= depth_min && d < depth_max { d } else { 0.0 };
        out.clear();
        match self.depth {
            DepthPixels::Metres(p) => out.extend(p.iter().map(|&d| keep(d))),
            DepthPixels::Units { pixels, units_per_metre } => {
                out.extend(pixels.iter().map(|&raw| keep((raw as f64 / units_per_metre) as f32)))
            }
        }
    }
}

fn depth_pixels<'a>(image: &ImageRef<'a>) -> Result<DepthPixels<'a>, ObservationError> {
    match image.encoding() {
        Encoding::Depth32f => Ok(DepthPixels::Metres(image.depth32f().expect("encoding checked"))),
        Encoding::Depth16 => Ok(DepthPixels::Units {
            pixels: image.depth16().expect("encoding checked"),
            units_per_metre: image.depth_scale(),
        }),
        other => Err(ObservationError::UnsupportedEncoding { image: "depth", encoding: other.name() }),
    }
}
