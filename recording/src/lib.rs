//! MCAP recording and replay of cellflow messages: the writer ([`Recorder`], fed by a
//! [`RecordTap`] per recorded port), the reader ([`RecordingFile`]), the native encoding
//! ([`native`]: the message buffer as it is, for exact replay) and the viewer encoding
//! ([`viewer`]: Foxglove's well-known protobuf schemas, JSON elsewhere).
//!
//! This crate holds no operators: the engine's CLI drives the recorder, and `io/mcap-replay`
//! reads files through it.

mod error;
pub mod native;
mod reader;
pub mod viewer;
mod writer;

pub use error::RecordingError;
pub use reader::{
    ChannelInfo, ChannelStats, MAGIC, MessageStream, ReadMode, RecordedMessage, RecordingFile, RecordingInfo,
    Truncation, record_kind,
};
pub use viewer::ImageFormat;
pub use writer::{
    ChannelEncoding, Compression, OverflowPolicy, PortStats, RecordOptions, RecordTap, RecordedPort, Recorder,
    RecorderStats, now_ns,
};

/// Metadata record: how the run was made (graph file path and text, secrets redacted).
pub const META_GRAPH: &str = "cellflow.graph";
/// Metadata record: every node's parameters after defaults and overrides (secrets redacted).
pub const META_PARAMETERS: &str = "cellflow.parameters";
/// Metadata record: the `--set` overrides, as given (secrets redacted).
pub const META_OVERRIDES: &str = "cellflow.overrides";
/// Metadata record written when the recorder closes: per-port offered and dropped counts.
pub const META_RECORDING: &str = "cellflow.recording";

/// What a redacted secret reads as in a recording.
pub const REDACTED: &str = "<redacted>";
