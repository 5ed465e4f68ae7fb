use crate::WireError;

/// Stable names of the message types, as graph files and port specs write them.
pub mod type_names {
    pub const IMAGE: &str = "cellflow/Image";
    pub const CAMERA_INFO: &str = "cellflow/CameraInfo";
    pub const RGBD_FRAME: &str = "cellflow/RgbdFrame";
    pub const POSE: &str = "cellflow/Pose";
    pub const POINT_CLOUD: &str = "cellflow/PointCloud";
    pub const TEXT: &str = "cellflow/Text";
    pub const TICK: &str = "cellflow/Tick";
    pub const MESH: &str = "cellflow/Mesh";
    /// K binary masks over one image with their descriptors ([`crate::MaskSetView`]).
    pub const MASK_SET: &str = "cellflow/MaskSet";
    /// A PNG or JPEG file's bytes ([`crate::EncodedImageView`]).
    pub const ENCODED_IMAGE: &str = "cellflow/EncodedImage";
    /// A small serde payload (JSON) whose own schema name travels in the message.
    pub const STRUCTURED: &str = "cellflow/Structured";
    /// Structured schema of [`crate::OccupancyGridMsg`].
    pub const OCCUPANCY_GRID: &str = "cellflow/OccupancyGrid";
    /// Structured schema of [`crate::TrajectoryMsg`].
    pub const TRAJECTORY: &str = "cellflow/Trajectory";
    /// Structured schema of [`crate::CheckedTrajectoryMsg`]: what `robot/safety` accepted.
    pub const CHECKED_TRAJECTORY: &str = "cellflow/CheckedTrajectory";
    /// Structured schema of [`crate::RobotStateMsg`].
    pub const ROBOT_STATE: &str = "cellflow/RobotState";
    /// Structured schema of [`crate::GeometricElementsMsg`].
    pub const GEOMETRIC_ELEMENTS: &str = "cellflow/GeometricElements";
    /// Structured schema of [`crate::EmbeddingsMsg`].
    pub const EMBEDDINGS: &str = "cellflow/Embeddings";
    /// Numbered marks over an image, for a planner ([`crate::MarkSet`]).
    pub const MARK_SET: &str = "cellflow/MarkSet";
    /// Structured schema of [`crate::SemanticMap`].
    pub const SEMANTIC_MAP: &str = "cellflow/SemanticMap";
}

/// The wire-level kind of a message. Structured messages carry their schema name inside, so one
/// kind serves many small types (`cellflow/Plan`, `cellflow/SemanticMap`, ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum MessageKind {
    Image,
    CameraInfo,
    RgbdFrame,
    Pose,
    PointCloud,
    Text,
    Tick,
    Structured,
    Mesh,
    MarkSet,
    MaskSet,
    EncodedImage,
}

impl MessageKind {
    pub const ALL: [MessageKind; 12] = [
        MessageKind::Image,
        MessageKind::CameraInfo,
        MessageKind::RgbdFrame,
        MessageKind::Pose,
        MessageKind::PointCloud,
        MessageKind::Text,
        MessageKind::Tick,
        MessageKind::Structured,
        MessageKind::Mesh,
        MessageKind::MarkSet,
        MessageKind::MaskSet,
        MessageKind::EncodedImage,
    ];

    pub fn type_name(self) -> &'static str {
        match self {
            MessageKind::Image => type_names::IMAGE,
            MessageKind::CameraInfo => type_names::CAMERA_INFO,
            MessageKind::RgbdFrame => type_names::RGBD_FRAME,
            MessageKind::Pose => type_names::POSE,
            MessageKind::PointCloud => type_names::POINT_CLOUD,
            MessageKind::Text => type_names::TEXT,
            MessageKind::Tick => type_names::TICK,
            MessageKind::Structured => type_names::STRUCTURED,
            MessageKind::Mesh => type_names::MESH,
            MessageKind::MarkSet => type_names::MARK_SET,
            MessageKind::MaskSet => type_names::MASK_SET,
            MessageKind::EncodedImage => type_names::ENCODED_IMAGE,
        }
    }

    pub fn from_type_name(name: &str) -> Option<MessageKind> {
        MessageKind::ALL.into_iter().find(|k| k.type_name() == name)
    }

    /// Wire numbers are part of the format: never renumber, only append.
    pub fn to_wire(self) -> u16 {
        match self {
            MessageKind::Image => 1,
            MessageKind::CameraInfo => 2,
            MessageKind::RgbdFrame => 3,
            MessageKind::Pose => 4,
            MessageKind::PointCloud => 5,
            MessageKind::Text => 6,
            MessageKind::Tick => 7,
            MessageKind::Structured => 8,
            MessageKind::Mesh => 9,
            MessageKind::MarkSet => 10,
            MessageKind::MaskSet => 11,
            MessageKind::EncodedImage => 12,
        }
    }

    pub fn from_wire(n: u16) -> Result<MessageKind, WireError> {
        MessageKind::ALL.into_iter().find(|k| k.to_wire() == n).ok_or(WireError::UnknownKind(n))
    }
}
