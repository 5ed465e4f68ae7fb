//! The library half of the `cellflow` binary: the registry of built-in operators, shared by
//! the binary and by the integration tests so both see exactly the same operators.

use cellflow_api::Registry;

/// The JSON Schema of graph files for `registry`'s operators, as `cellflow schema` prints it and
/// `docs/graph.schema.json` holds it: pretty-printed, without a final newline.
pub fn graph_schema_text(registry: &Registry) -> String {
    let schema = cellflow_engine::schema::graph_schema(registry);
    serde_json::to_string_pretty(&schema).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
}

/// Every operator this build ships, by family crate.
pub fn builtin_registry() -> Registry {
    let mut registry = Registry::new();
    cellflow_camera::register(&mut registry);
    cellflow_debug::register(&mut registry);
    cellflow_io::register(&mut registry);
    cellflow_manipulation::register(&mut registry);
    cellflow_recon::register(&mut registry);
    cellflow_robot::register(&mut registry);
    cellflow_text::register(&mut registry);
    cellflow_vision::register(&mut registry);
    registry
}
