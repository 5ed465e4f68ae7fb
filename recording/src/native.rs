//! The native encoding: a channel's messages are the cellflow message buffers exactly as they
//! travelled on the edge (`schemas/src/wire.rs`), so that replay hands downstream operators the
//! very bytes they saw in the recorded run.

use std::collections::BTreeMap;

/// The message encoding and the schema encoding of native channels.
pub const ENCODING: &str = "cellflow";

/// Channel metadata keys of a native channel.
pub const META_PORT: &str = "cellflow.port";
pub const META_TYPE: &str = "cellflow.type";
pub const META_WIRE_VERSION: &str = "cellflow.wire_version";

/// The schema record's data: what a reader that does not know cellflow needs to find the
/// layout (the schema name is the port's message type, `cellflow/RgbdFrame`).
pub fn schema_data(type_name: &str) -> Vec<u8> {
    format!(
        "{type_name}: one cellflow message buffer, wire version {}. Layout: a 32-byte envelope \
         (magic \"CFLW\", u16 version, u16 kind, u64 total_len, u64 timestamp_ns, u32 meta_len, \
         u32 section_count), then section_count x (u64 offset, u64 len), the meta block and the \
         8-aligned sections; all little-endian. See cellflow's schemas/src/wire.rs.",
        cellflow_schemas::WIRE_VERSION
    )
    .into_bytes()
}

/// Channel metadata of the native channel for port `port` (`node.output`) of type `type_name`.
pub fn channel_metadata(port: &str, type_name: &str) -> BTreeMap<String, String> {
    BTreeMap::from([
        (META_PORT.to_string(), port.to_string()),
        (META_TYPE.to_string(), type_name.to_string()),
        (META_WIRE_VERSION.to_string(), cellflow_schemas::WIRE_VERSION.to_string()),
    ])
}

/// True when a channel read from a file is a native cellflow channel.
pub fn is_native(message_encoding: &str) -> bool {
    message_encoding == ENCODING
}
