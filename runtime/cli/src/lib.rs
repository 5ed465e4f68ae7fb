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
    cellflow_llm::register(&mut registry);
    cellflow_manipulation::register(&mut registry);
    cellflow_plan::register(&mut registry);
    cellflow_recon::register(&mut registry);
    cellflow_robot::register(&mut registry);
    cellflow_text::register(&mut registry);
    cellflow_vision::register(&mut registry);
    registry
}

/// The operator table of `docs/architecture.md` (`cellflow ops --format markdown`): one row per
/// registered operator with the file that declares it and its one-line summary.
pub fn operator_table(registry: &Registry) -> String {
    let mut table = String::from("| op | file | what it does |\n|---|---|---|\n");
    for entry in registry.iter() {
        let spec = &entry.spec;
        let summary = spec.summary.replace('|', "\\|");
        table.push_str(&format!("| `{}` | [`{}`](../{}) | {summary} |\n", spec.name, spec.source, spec.source));
    }
    table
}
