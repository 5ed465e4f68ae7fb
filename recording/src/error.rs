//! What can go wrong with a recording, each case naming the file and, for a file that does not
//! read, the byte offset and the kind of record where reading stopped.

use std::path::Path;

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    /// The file does not start with the MCAP magic: a foreign file, or an empty one.
    #[error("{path}: not an MCAP file: byte 0 starts with {found}, not the MCAP magic `\\x89MCAP0\\r\\n`")]
    NotMcap { path: String, found: String },
    /// The file ends inside a record: the writer was killed, or the file was cut.
    #[error(
        "{path}: truncated at byte {offset}: the {kind} record there needs {need} B, the file has {available} B left"
    )]
    Truncated { path: String, offset: u64, kind: &'static str, need: u64, available: u64 },
    /// A record whose bytes do not parse (a flipped byte, a bad CRC, a lying length).
    #[error("{path}: corrupt {kind} record at byte {offset}: {reason}")]
    Corrupt { path: String, offset: u64, kind: &'static str, reason: String },
    /// A native channel's message is not a cellflow message of the channel's type.
    #[error(
        "{path}: message {sequence} on `{topic}` (in the record at byte {offset}) is not a valid {type_name}: {reason}"
    )]
    BadPayload { path: String, topic: String, sequence: u32, offset: u64, type_name: String, reason: String },
    /// A topic asked for is not in the file.
    #[error("{path}: no native channel `{topic}` in this recording (it has: {available})")]
    UnknownTopic { path: String, topic: String, available: String },
    #[error("{path}: writing MCAP failed: {reason}")]
    Write { path: String, reason: String },
    /// A message could not be converted for viewers (a message that lies about its shape).
    #[error("`{topic}`: cannot encode for viewers: {reason}")]
    Encode { topic: String, reason: String },
}

impl RecordingError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> RecordingError {
        RecordingError::Io { path: path.display().to_string(), source }
    }

    pub(crate) fn write(path: &Path, reason: impl std::fmt::Display) -> RecordingError {
        RecordingError::Write { path: path.display().to_string(), reason: reason.to_string() }
    }

    /// The byte offset the error points at, when it has one.
    pub fn offset(&self) -> Option<u64> {
        match self {
            RecordingError::Truncated { offset, .. }
            | RecordingError::Corrupt { offset, .. }
            | RecordingError::BadPayload { offset, .. } => Some(*offset),
            RecordingError::NotMcap { .. } => Some(0),
            _ => None,
        }
    }
}
