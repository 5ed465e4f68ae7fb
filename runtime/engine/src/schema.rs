//! A JSON Schema (draft 2020-12) of the graph file format, generated from a registry, for
//! editors: with `# yaml-language-server: $schema=...` at the top of a graph file, VS Code and
//! other editors that speak the YAML language server complete operator names, parameter names
//! and input ports, show each one's documentation, and underline a wrong type or a value out of
//! range as it is typed.
//!
//! The schema says what the loader checks without running anything: the file's fields, a
//! node's fields (`op`, `params`, `inputs` in their two forms, `on_error`, `process`,
//! `restart`), `op` as one of the registered operators, and, per operator (an `if`/`then` on
//! `op`), its input ports and its parameters with their types, ranges, list lengths, defaults
//! and docs. The loader stays the authority: what a schema cannot say (wiring between nodes,
//! message types, cycles, a pose's unit quaternion) is only in `cellflow check`.
//!
//! The output is deterministic (object keys sorted, operators in registry order), so the
//! committed copy in `docs/graph.schema.json` can be compared with a fresh one.

use cellflow_api::{OperatorSpec, ParamSpec, ParamType, PortSpec, QueuePolicy, Registry};
use serde_json::{Map, Value, json};

use crate::model::bounds::{
    MAX_BACKOFF, MAX_QUEUE_DEPTH, MAX_RESTART_WINDOW, MAX_RESTARTS, MAX_SPIN_US, MIN_RESTART_WINDOW,
};
use crate::model::{ErrorPolicy, RestartPolicy};

/// Node ids and process names: lowercase letters, digits, `_` and `-`, starting with a letter
/// or digit (the loader's rule).
const NAME_PATTERN: &str = "^[a-z0-9][a-z0-9_-]*$";

/// `NODE.OUTPUT`, or a timer: `timer/<N>s`, `timer/<N>ms`, `timer/<N>us`, `timer/hz/<N>`.
const SOURCE_PATTERN: &str = r"^([a-z0-9][a-z0-9_-]*\.[^.\s]+|timer/([0-9]+(s|ms|us)|hz/[0-9.eE+-]+))$";

/// The schema of graph files whose operators are those of `registry`.
pub fn graph_schema(registry: &Registry) -> Value {
    let operators: Vec<&OperatorSpec> = registry.iter().map(|entry| &entry.spec).collect();
    let names: Vec<&str> = operators.iter().map(|spec| spec.name).collect();
    let mut defs = Map::new();
    defs.insert("node".into(), node_schema(&names, &operators));
    defs.insert("input".into(), input_schema());
    defs.insert("source".into(), source_schema());
    defs.insert("restart".into(), restart_schema());
    defs.insert("record".into(), record_schema());
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "cellflow graph file",
        "description": "A cellflow data-flow graph: nodes that each run one operator, wired output to input. \
                        `cellflow check FILE` checks everything this schema says and more (wiring, message types, cycles).",
        "type": "object",
        "required": ["graph", "nodes"],
        "additionalProperties": false,
        "properties": {
            "graph": { "type": "string", "description": "The graph's name, shown in status views and drawings." },
            "description": { "type": "string", "description": "What the graph does, for people." },
            "nodes": {
                "type": "object",
                "description": "Node id to node. Ids are lowercase letters, digits, `_` and `-` (no dots: inputs write `NODE.OUTPUT`).",
                "minProperties": 1,
                "propertyNames": { "pattern": NAME_PATTERN },
                "additionalProperties": { "$ref": "#/$defs/node" },
            },
            "record": { "$ref": "#/$defs/record" },
        },
        "$defs": defs,
    })
}

fn node_schema(names: &[&str], operators: &[&OperatorSpec]) -> Value {
    let per_operator: Vec<Value> = operators.iter().map(|spec| operator_branch(spec)).collect();
    json!({
        "type": "object",
        "description": "One node: the operator it runs, its parameters and where its inputs come from.",
        "required": ["op"],
        "additionalProperties": false,
        "properties": {
            "op": {
                "description": "The operator this node runs, `family/name`; `cellflow ops` lists them.",
                "enum": names,
            },
            "params": { "type": ["object", "null"], "description": "Parameter name to value." },
            "inputs": {
                "type": ["object", "null"],
                "description": "Input port to source: `NODE.OUTPUT`, a timer, or `{ from, queue, policy, spin_us }`.",
            },
            "on_error": {
                "description": "What an operator error does: `continue` drops the message, `stop-node` ends the node, `stop-graph` ends the run.",
                "enum": ErrorPolicy::NAMES,
                "default": "continue",
            },
            "process": {
                "type": "string",
                "description": "Run this node in the OS process of this name (nodes with the same name share one); edges between processes go through shared memory.",
                "pattern": NAME_PATTERN,
                "maxLength": 48,
            },
            "restart": { "$ref": "#/$defs/restart" },
            "outputs": {
                "type": ["object", "null"],
                "description": "Output name to message type, for operators whose outputs the file declares (`io/mcap-replay`).",
                "propertyNames": { "pattern": "^[a-z0-9_-]+(\\.[a-z0-9_-]+)*$" },
                "additionalProperties": { "type": "string" },
            },
        },
        "allOf": per_operator,
    })
}

/// `if op is NAME then params and inputs are NAME's`.
fn operator_branch(spec: &OperatorSpec) -> Value {
    let mut then = Map::new();
    let mut properties = Map::new();
    properties.insert("params".into(), params_schema(spec));
    properties.insert("inputs".into(), inputs_schema(spec));
    then.insert("properties".into(), Value::Object(properties));
    let mut required = Vec::new();
    if spec.params.iter().any(ParamSpec::is_required) {
        required.push("params");
    }
    if spec.inputs.iter().any(|p| p.required) {
        required.push("inputs");
    }
    if !required.is_empty() {
        then.insert("required".into(), json!(required));
    }
    json!({
        "if": { "properties": { "op": { "const": spec.name } }, "required": ["op"] },
        "then": Value::Object(then),
    })
}

fn params_schema(spec: &OperatorSpec) -> Value {
    let properties: Map<String, Value> = spec.params.iter().map(|p| (p.name.to_string(), param_schema(p))).collect();
    let required: Vec<&str> = spec.params.iter().filter(|p| p.is_required()).map(|p| p.name).collect();
    let mut schema = json!({
        "type": ["object", "null"],
        "description": format!("Parameters of `{}`: {}", spec.name, spec.summary),
        "additionalProperties": false,
        "properties": properties,
    });
    if !required.is_empty() {
        schema["required"] = json!(required);
    }
    schema
}

/// A number bound as JSON: integral values as integers, so `minimum: 0` reads as written.
fn bound(v: f64) -> Value {
    if v.fract() == 0.0 && v.abs() < 9e15 { json!(v as i64) } else { json!(v) }
}

fn number_schema(ty: &str, min: Option<f64>, max: Option<f64>) -> Map<String, Value> {
    let mut schema = Map::new();
    schema.insert("type".into(), json!(ty));
    if let Some(min) = min {
        schema.insert("minimum".into(), bound(min));
    }
    if let Some(max) = max {
        schema.insert("maximum".into(), bound(max));
    }
    schema
}

fn array_of(items: Value, min: usize, max: Option<usize>) -> Map<String, Value> {
    let mut schema = Map::new();
    schema.insert("type".into(), json!("array"));
    schema.insert("items".into(), items);
    if min > 0 {
        schema.insert("minItems".into(), json!(min));
    }
    if let Some(max) = max {
        schema.insert("maxItems".into(), json!(max));
    }
    schema
}

fn param_schema(param: &ParamSpec) -> Value {
    let mut schema = match &param.ty {
        ParamType::Bool => Map::from_iter([("type".to_string(), json!("boolean"))]),
        ParamType::Int { min, max } => number_schema("integer", min.map(|v| v as f64), max.map(|v| v as f64)),
        ParamType::Float { min, max } => number_schema("number", *min, *max),
        ParamType::String | ParamType::Path => Map::from_iter([("type".to_string(), json!("string"))]),
        ParamType::Choice(choices) => {
            Map::from_iter([("type".to_string(), json!("string")), ("enum".to_string(), json!(choices))])
        }
        ParamType::FloatList { len, min, max } => {
            array_of(Value::Object(number_schema("number", *min, *max)), len.min, len.max)
        }
        ParamType::StringList { len } => array_of(json!({ "type": "string", "minLength": 1 }), len.min, len.max),
        ParamType::FloatRows { columns, rows, min, max } => {
            let row = array_of(Value::Object(number_schema("number", *min, *max)), *columns, Some(*columns));
            array_of(Value::Object(row), rows.min, rows.max)
        }
        ParamType::StringRows { rows, columns } => {
            let row = array_of(json!({ "type": "string", "minLength": 1 }), columns.min, columns.max);
            array_of(Value::Object(row), rows.min, rows.max)
        }
        ParamType::Pose(convention) => array_of(json!({ "type": "number" }), convention.len(), Some(convention.len())),
    };
    schema.insert("description".into(), json!(param_description(param)));
    if let Some(default) = &param.default {
        schema.insert("default".into(), serde_json::to_value(default).unwrap_or(Value::Null));
    }
    Value::Object(schema)
}

/// The doc, plus what the type alone does not say (a path's base, a pose's convention).
fn param_description(param: &ParamSpec) -> String {
    let doc = param.doc.to_string();
    let extra = match &param.ty {
        ParamType::Path => Some("a path; relative to this file's folder".to_string()),
        ParamType::Pose(convention) => Some(format!("a pose {}", convention.describe())),
        _ => None,
    };
    match (doc.is_empty(), extra) {
        (true, Some(extra)) => extra,
        (false, Some(extra)) => format!("{doc} ({extra})"),
        (_, None) => doc,
    }
}

fn inputs_schema(spec: &OperatorSpec) -> Value {
    let properties: Map<String, Value> = spec
        .inputs
        .iter()
        .map(|port| {
            let description = port_description(port);
            (port.name.to_string(), json!({ "$ref": "#/$defs/input", "description": description }))
        })
        .collect();
    let required: Vec<&str> = spec.inputs.iter().filter(|p| p.required).map(|p| p.name).collect();
    let mut schema = json!({
        "type": ["object", "null"],
        "description": format!("Inputs of `{}`.", spec.name),
        "properties": properties,
    });
    schema["additionalProperties"] = match &spec.variadic_inputs {
        Some(ty) => json!({ "$ref": "#/$defs/input", "description": format!("any input name, {}", ty.describe()) }),
        None => json!(false),
    };
    if !required.is_empty() {
        schema["required"] = json!(required);
    }
    schema
}

fn port_description(port: &PortSpec) -> String {
    format!(
        "{} ({}; queue {}, {} unless the input says){}",
        port.doc,
        port.ty.describe(),
        port.default_queue,
        port.default_policy.name(),
        if port.required { "" } else { "; optional" }
    )
}

fn source_schema() -> Value {
    json!({
        "type": "string",
        "description": "`NODE.OUTPUT`, or a timer: `timer/100ms`, `timer/2s`, `timer/500us`, `timer/hz/30` (periods from 10 µs to one day).",
        "pattern": SOURCE_PATTERN,
    })
}

fn input_schema() -> Value {
    let policies = [QueuePolicy::DropOldest.name(), QueuePolicy::Block.name(), "latest"];
    json!({
        "oneOf": [
            { "$ref": "#/$defs/source" },
            {
                "type": "object",
                "required": ["from"],
                "additionalProperties": false,
                "properties": {
                    "from": { "$ref": "#/$defs/source" },
                    "queue": {
                        "type": "integer",
                        "description": "How many messages wait for this input.",
                        "minimum": 1,
                        "maximum": MAX_QUEUE_DEPTH,
                    },
                    "policy": {
                        "description": "What a full queue does: `drop-oldest` (sensor streams) or `block` (commands, files); `latest` makes the input a feedback edge (queue 1, drop-oldest, the only edge a cycle may run through).",
                        "enum": policies,
                    },
                    "spin_us": {
                        "type": "integer",
                        "description": "Microseconds a receiver in another process polls before it sleeps (0: it sleeps at once).",
                        "minimum": 0,
                        "maximum": MAX_SPIN_US,
                    },
                },
            },
        ],
    })
}

fn record_schema() -> Value {
    use crate::model::record_choices as choices;
    json!({
        "type": "object",
        "description": "Record outputs of this graph to an MCAP file (`cellflow run --record` does the same from the command line).",
        "required": ["path"],
        "additionalProperties": false,
        "properties": {
            "path": { "type": "string", "description": "The MCAP file, relative to this graph file." },
            "topics": {
                "description": "`all`, or the outputs to record: `NODE.OUTPUT`, with `*` and `?` globs.",
                "oneOf": [{ "const": "all" }, { "type": "array", "items": { "type": "string" } }],
                "default": "all",
            },
            "encoding": {
                "description": "Channels per output: `native` (the message as it is, for exact replay), `foxglove` (viewer schemas), `both`.",
                "enum": choices::ENCODINGS,
                "default": choices::ENCODINGS[0],
            },
            "encodings": {
                "type": "object",
                "description": "Output pattern to encoding, overriding `encoding` for the outputs it matches.",
                "additionalProperties": { "enum": choices::ENCODINGS },
            },
            "compression": { "enum": choices::COMPRESSIONS, "default": choices::COMPRESSIONS[0], "description": "Chunk compression." },
            "policy": {
                "enum": choices::POLICIES,
                "default": choices::POLICIES[0],
                "description": "What a full recorder queue does: `drop` the new message (counted), or `block` the producer.",
            },
            "queue": {
                "type": "integer",
                "minimum": 1,
                "maximum": MAX_QUEUE_DEPTH,
                "default": choices::DEFAULT_QUEUE,
                "description": "Messages waiting for the recorder before `policy` applies.",
            },
            "images": { "enum": choices::IMAGES, "default": choices::IMAGES[0], "description": "Images for viewers: `raw` (RawImage) or `png` (CompressedImage)." },
        },
    })
}

fn restart_schema() -> Value {
    let backoff_ms = MAX_BACKOFF.as_millis() as u64;
    json!({
        "description": "What the supervisor does when this node's process dies (needs `process:`).",
        "oneOf": [
            { "enum": RestartPolicy::NAMES },
            {
                "type": "object",
                "required": ["policy"],
                "additionalProperties": false,
                "properties": {
                    "policy": { "enum": RestartPolicy::NAMES },
                    "max_restarts": {
                        "type": "integer",
                        "description": "Restarts allowed within `window_s` (default 5).",
                        "minimum": 0,
                        "maximum": MAX_RESTARTS,
                    },
                    "window_s": {
                        "type": "number",
                        "description": "The window (s) over which `max_restarts` is counted (default 60).",
                        "minimum": MIN_RESTART_WINDOW.as_secs_f64(),
                        "maximum": MAX_RESTART_WINDOW.as_secs(),
                    },
                    "backoff_ms": {
                        "type": "number",
                        "description": "The wait (ms) before the first restart; it doubles up to `max_backoff_ms` (default 100).",
                        "minimum": 0,
                        "maximum": backoff_ms,
                    },
                    "max_backoff_ms": {
                        "type": "number",
                        "description": "The longest wait (ms) between restarts (default 5000).",
                        "minimum": 0,
                        "maximum": backoff_ms,
                    },
                },
            },
        ],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_api::{InitContext, ListLen, Operator, OperatorError, OperatorKind, Params, PortType, PoseConvention};

    struct Arm;

    impl Operator for Arm {
        fn spec() -> OperatorSpec {
            OperatorSpec::new("test/arm", OperatorKind::Sink, "an arm")
                .input(PortSpec::new("plan", PortType::Named("cellflow/Trajectory"), "what to do"))
                .param(ParamSpec::required("host", ParamType::String, "controller"))
                .param(ParamSpec::with_default(
                    "joints",
                    ParamType::FloatList { len: ListLen::exactly(6), min: Some(-6.5), max: Some(6.5) },
                    [0.0; 6],
                    "start (rad)",
                ))
                .param(ParamSpec::with_default("tcp", ParamType::Pose(PoseConvention::XyzQuaternion), [0.0; 7], ""))
        }
        fn new(_: &Params, _: &InitContext) -> Result<Arm, OperatorError> {
            Ok(Arm)
        }
    }

    #[test]
    fn operators_become_an_enum_and_their_params_and_ports_a_branch() {
        let mut registry = Registry::new();
        registry.register::<Arm>();
        let schema = graph_schema(&registry);
        let node = &schema["$defs"]["node"];
        assert_eq!(node["properties"]["op"]["enum"], json!(["test/arm"]));
        let branch = &node["allOf"][0];
        assert_eq!(branch["if"]["properties"]["op"]["const"], "test/arm");
        assert_eq!(branch["then"]["required"], json!(["params", "inputs"]));
        let params = &branch["then"]["properties"]["params"];
        assert_eq!(params["required"], json!(["host"]));
        let joints = &params["properties"]["joints"];
        assert_eq!(
            (joints["type"].as_str(), &joints["minItems"], &joints["maxItems"]),
            (Some("array"), &json!(6), &json!(6))
        );
        assert_eq!(joints["items"], json!({ "type": "number", "minimum": -6.5, "maximum": 6.5 }));
        assert_eq!(joints["default"], json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(joints["description"], "start (rad)");
        let tcp = &params["properties"]["tcp"];
        assert_eq!(tcp["maxItems"], json!(7));
        assert!(tcp["description"].as_str().unwrap().contains("unit quaternion"), "{tcp}");
        let inputs = &branch["then"]["properties"]["inputs"];
        assert_eq!(inputs["required"], json!(["plan"]));
        assert_eq!(inputs["additionalProperties"], json!(false));
        assert_eq!(schema["$defs"]["input"]["oneOf"][1]["properties"]["queue"]["maximum"], json!(MAX_QUEUE_DEPTH));
    }

    #[test]
    fn the_schema_is_the_same_every_time() {
        let mut registry = Registry::new();
        registry.register::<Arm>();
        assert_eq!(
            serde_json::to_string(&graph_schema(&registry)).unwrap(),
            serde_json::to_string(&graph_schema(&registry)).unwrap()
        );
    }
}
