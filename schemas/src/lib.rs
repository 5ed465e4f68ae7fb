//! Message types of cellflow and their wire layout.
//!
//! Every message is **one contiguous buffer**: a fixed [`Envelope`], a section table, a small
//! type-specific metadata block (a `#[repr(C)]` Pod struct) and the payload sections (pixels,
//! points, UTF-8 text, JSON). The same bytes can sit in an in-process [`MessageBuf`] or in a
//! shared-memory sample; readers get borrowed views (`&[u16]`, `&[[f32; 3]]` via bytemuck),
//! never a decoded copy of a pixel or point array.
//!
//! A key design decision: validation happens once, when a view is made (`ImageView::parse`,
//! `RgbdFrameView::parse`, ...). A truncated buffer or a header whose lengths lie is a
//! [`WireError`], never a panic or an out-of-bounds read; after that, accessors are infallible.
//!
//! Segmentation masks have a binary kind of their own, `cellflow/MaskSet` ([`mask_set`]), and
//! image files for clients outside cellflow travel as `cellflow/EncodedImage`.
//!
//! Every type has a stable name (`cellflow/Image`, ...) that graph files and port specs use.
//!
//! Messages that more than one operator family reads live here too, whatever their wire kind:
//! the small structured (JSON) payloads `cellflow/Trajectory`, `cellflow/CheckedTrajectory`,
//! `cellflow/RobotState` and `cellflow/GeometricElements`, the numbered marks of a marked image
//! (`cellflow/MarkSet`), with their decoded values where families share them
//! ([`Trajectory`]) and the checked field readers they decode with ([`fields`]).

pub mod affordance;
mod buffer;
mod camera_info;
mod checked_trajectory;
mod clock;
mod embeddings;
mod encoded_image;
pub mod fields;
mod geometric_elements;
mod image;
mod kind;
mod mark_set;
pub mod mask_set;
mod mesh;
mod occupancy_grid;
mod point_cloud;
mod pose;
mod rgbd_frame;
mod robot_state;
mod semantic_map;
mod structured;
mod text;
mod tick;
mod trajectory;
mod wire;

pub use affordance::AffordanceLabel;
pub use buffer::{HeapBuffer, MessageBuf, Storage};
pub use camera_info::{CameraInfo, CameraInfoView, Distortion, Intrinsics};
pub use checked_trajectory::{
    CheckedLimits, CheckedStart, CheckedTrajectory, CheckedTrajectoryMsg, JointSample, StartSource,
};
pub use clock::monotonic_ns;
pub use embeddings::{EmbeddingsMsg, UNIT_NORM_TOLERANCE};
pub use encoded_image::{EncodedImage, EncodedImageView, ImageFormat};
pub use fields::{FieldError, PoseMsg};
pub use geometric_elements::{
    ConfidenceMsg, ContactMsg, ContactShape, ElementConfidenceMsg, FaceMsg, GeometricElementsMsg, ObjectElementsMsg,
};
pub use image::{Encoding, Image, ImageMeta, ImageRef, ImageView};
pub use kind::{MessageKind, type_names};
pub use mark_set::{
    MAX_LEVEL, Mark, MarkRecord, MarkSet, MarkSetMeta, MarkSetView, NO_CLASS, ViewSource, ViewTransform,
};
pub use mask_set::{MaskProps, MaskRecord, MaskSetBuilder, MaskSetView};
pub use mesh::{Mesh, MeshView};
pub use occupancy_grid::OccupancyGridMsg;
pub use point_cloud::{PointCloud, PointCloudParts, PointCloudView};
pub use pose::{Pose, PoseMeta, PoseView};
pub use rgbd_frame::{RgbdFrame, RgbdFrameView};
pub use robot_state::{MotionState, RobotStateMsg};
pub use semantic_map::{SemanticMap, SemanticObject};
pub use structured::{Structured, StructuredView};
pub use text::{Text, TextView};
pub use tick::{Tick, TickView};
pub use trajectory::{Trajectory, TrajectoryMsg, Waypoint, WaypointMsg};
/// The wire version this build writes and reads (recordings name it on every native channel).
pub use wire::VERSION as WIRE_VERSION;
pub use wire::{Envelope, MessageLayout, RawMessage, SectionRef, WireError};
