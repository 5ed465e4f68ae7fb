//! Loader tests against a registry of small fake operators defined here, so the loader is
//! tested independently of the real operator crates.

use std::path::PathBuf;
use std::time::Duration;

use cellflow_api::{
    InitContext, ListLen, Operator, OperatorError, OperatorKind, OperatorSpec, ParamSpec, ParamType, ParamValue,
    Params, PortSpec, PortType, PoseConvention, QueuePolicy, Registry,
};
use cellflow_schemas::type_names;

use super::{GraphSource, load_graph};
use crate::diagnostic::{DiagnosticKind, Diagnostics, OVERRIDE_FILE};
use crate::model::{Backoff, ErrorPolicy, Graph, InputSource, RestartPolicy};
use crate::overrides::Override;

macro_rules! fake_operator {
    ($ty:ident, $spec:expr) => {
        struct $ty;
        impl Operator for $ty {
            fn spec() -> OperatorSpec {
                $spec
            }
            fn new(_: &Params, _: &InitContext) -> Result<Self, OperatorError> {
                Ok($ty)
            }
        }
    };
}

fake_operator!(
    FakeCamera,
    OperatorSpec::new("test/camera", OperatorKind::Source, "emits frames")
        .output(PortSpec::new("rgbd", PortType::Named(type_names::RGBD_FRAME), "frames"))
        .output(PortSpec::new("image", PortType::Named(type_names::IMAGE), "colour only"))
        .param(ParamSpec::required("path", ParamType::Path, "sequence folder"))
        .param(ParamSpec::with_default("fps", ParamType::Float { min: Some(0.0), max: None }, 15.0, "frame rate"))
        .param(ParamSpec::with_default("format", ParamType::Choice(&["tum", "icl"]), "tum", "layout"))
        .param(ParamSpec::with_default("loop", ParamType::Bool, false, "start again at the end"))
        .param(ParamSpec::with_default("count", ParamType::Int { min: Some(1), max: Some(100) }, 10i64, "frames"))
);

fake_operator!(
    FakeCloud,
    OperatorSpec::new("test/cloud", OperatorKind::Transform, "frames to clouds")
        .input(PortSpec::new("frame", PortType::Named(type_names::RGBD_FRAME), "frames"))
        .input(
            PortSpec::new("labels", PortType::Named(type_names::IMAGE), "label image")
                .optional()
                .queue(2, QueuePolicy::DropOldest),
        )
        .output(PortSpec::new("cloud", PortType::Named(type_names::POINT_CLOUD), "points"))
        .param(ParamSpec::with_default("voxel", ParamType::Float { min: Some(0.001), max: Some(1.0) }, 0.05, "m"))
);

fake_operator!(
    FakeLoop,
    OperatorSpec::new("test/loop", OperatorKind::Transform, "clouds back to label images")
        .input(PortSpec::new("cloud", PortType::Named(type_names::POINT_CLOUD), "points"))
        .output(PortSpec::new("image", PortType::Named(type_names::IMAGE), "labels"))
        .output(PortSpec::new("cloud", PortType::Named(type_names::POINT_CLOUD), "the points again"))
);

fake_operator!(
    FakePass,
    OperatorSpec::new("test/pass", OperatorKind::Transform, "passes messages through")
        .input(PortSpec::new("in", PortType::Any, "anything"))
        .output(PortSpec::new("out", PortType::SameAs("in"), "what came in"))
);

fake_operator!(
    FakeTicker,
    OperatorSpec::new("test/ticker", OperatorKind::Transform, "text on every tick")
        .input(PortSpec::new("tick", PortType::Named(type_names::TICK), "tick"))
        .output(PortSpec::new("text", PortType::Named(type_names::TEXT), "text"))
);

fake_operator!(
    FakeSink,
    OperatorSpec::new("test/sink", OperatorKind::Sink, "takes anything")
        .variadic_inputs(PortType::Any)
        .param(ParamSpec::with_default("label", ParamType::String, "", "prefix"))
);

fake_operator!(
    FakeArm,
    OperatorSpec::new("test/arm", OperatorKind::Sink, "list parameters")
        .input(PortSpec::new("in", PortType::Any, "anything").optional())
        .param(ParamSpec::with_default(
            "joints",
            ParamType::FloatList { len: ListLen::exactly(3), min: Some(-3.0), max: Some(3.0) },
            [0.0, 0.0, 0.0],
            "rad"
        ))
        .param(ParamSpec::with_default(
            "tcp",
            ParamType::Pose(PoseConvention::XyzQuaternion),
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            "m"
        ))
);

fn registry() -> Registry {
    let mut registry = Registry::new();
    registry
        .register::<FakeArm>()
        .register::<FakeCamera>()
        .register::<FakeCloud>()
        .register::<FakeLoop>()
        .register::<FakePass>()
        .register::<FakeTicker>()
        .register::<FakeSink>();
    registry
}

fn source(text: &str) -> GraphSource {
    GraphSource { path: PathBuf::from("graphs/g.yaml"), text: text.to_string() }
}

fn load(text: &str) -> Result<Graph, Diagnostics> {
    load_graph(&source(text), &registry(), &[])
}

fn load_with(text: &str, overrides: &[&str]) -> Result<Graph, Diagnostics> {
    let overrides: Vec<Override> = overrides.iter().map(|o| Override::parse(o).expect("well-formed")).collect();
    load_graph(&source(text), &registry(), &overrides)
}

/// The problems as (kind, line, column), the way the tests compare them.
fn problems(result: Result<Graph, Diagnostics>) -> Vec<(DiagnosticKind, u32, u32)> {
    match result {
        Ok(graph) => panic!("expected problems, the graph `{}` loaded", graph.name),
        Err(diagnostics) => diagnostics.iter().map(|d| (d.kind, d.line, d.column)).collect(),
    }
}

fn single(text: &str) -> (DiagnosticKind, u32, u32, String) {
    let diagnostics = load(text).expect_err("expected a problem");
    assert_eq!(diagnostics.len(), 1, "expected one problem, got:\n{}", diagnostics.render_short());
    let d = &diagnostics.0[0];
    assert!(d.hint.is_some(), "every problem has a hint: {d:?}");
    (d.kind, d.line, d.column, d.message.clone())
}

const GOOD: &str = "\
graph: demo
description: a sample
nodes:
  sink:
    op: test/sink
    inputs:
      clouds: cloud.cloud
      echo: pass.out
      text: ticker.text
  cloud:
    op: test/cloud
    params: { voxel: 0.1 }
    inputs:
      frame: { from: cam.rgbd, queue: 3, policy: drop-oldest, spin_us: 200 }
      labels: cam.image
    on_error: stop-graph
  pass:
    op: test/pass
    inputs: { in: cam.image }
  ticker:
    op: test/ticker
    inputs: { tick: timer/hz/10 }
  cam:
    op: test/camera
    params: { path: data/seq, fps: 30 }
";

#[test]
fn good_graph_loads_in_topological_order() {
    let graph = load(GOOD).unwrap_or_else(|d| panic!("{}", d.render_short()));
    assert_eq!(graph.name, "demo");
    let order: Vec<&str> = graph.nodes.iter().map(|n| n.id.as_str()).collect();
    // Every node after the nodes it reads from; ties broken by file order.
    assert_eq!(order, ["ticker", "cam", "cloud", "pass", "sink"]);
}

#[test]
fn params_are_typed_and_complete() {
    let graph = load(GOOD).expect("loads");
    let cam = graph.node("cam").expect("cam");
    // Relative paths in the file are relative to the file's folder.
    assert_eq!(cam.params.get("path"), Some(&ParamValue::String("graphs/data/seq".into())));
    // An integer for a float parameter becomes a float.
    assert_eq!(cam.params.get("fps"), Some(&ParamValue::Float(30.0)));
    assert_eq!(cam.params.get("format"), Some(&ParamValue::String("tum".into())));
    assert_eq!(cam.params.get("loop"), Some(&ParamValue::Bool(false)));
    assert_eq!(cam.params.get("count"), Some(&ParamValue::Int(10)));
    assert_eq!(graph.node("cloud").and_then(|n| n.params.get("voxel")), Some(&ParamValue::Float(0.1)));
}

#[test]
fn inputs_carry_types_queues_and_policies() {
    let graph = load(GOOD).expect("loads");
    let cloud = graph.node("cloud").expect("cloud");
    assert_eq!(cloud.on_error, ErrorPolicy::StopGraph);
    let frame = &cloud.inputs[0];
    assert_eq!((frame.name.as_str(), frame.queue, frame.policy), ("frame", 3, QueuePolicy::DropOldest));
    assert_eq!(frame.source, InputSource::Node { node: "cam".into(), output: "rgbd".into() });
    assert_eq!(frame.type_name, type_names::RGBD_FRAME);
    let labels = &cloud.inputs[1];
    // Defaults come from the port spec.
    assert_eq!((labels.queue, labels.policy), (2, QueuePolicy::DropOldest));
    // `spin_us` only where it is written; a receiver sleeps at once by default.
    assert_eq!((frame.spin, labels.spin), (Duration::from_micros(200), Duration::ZERO));

    let ticker = graph.node("ticker").expect("ticker");
    assert_eq!(ticker.inputs[0].source, InputSource::Timer(Duration::from_millis(100)));
    assert_eq!(ticker.inputs[0].type_name, type_names::TICK);

    // `SameAs("in")` resolves to what is wired to `in`, and travels downstream.
    let pass = graph.node("pass").expect("pass");
    assert_eq!(pass.outputs[0].type_name, type_names::IMAGE);
    let sink = graph.node("sink").expect("sink");
    let types: Vec<(&str, &str)> = sink.inputs.iter().map(|i| (i.name.as_str(), i.type_name.as_str())).collect();
    assert_eq!(types, [("clouds", type_names::POINT_CLOUD), ("echo", type_names::IMAGE), ("text", type_names::TEXT)]);
}

#[test]
fn syntax_error_is_reported_with_position() {
    let (kind, line, column, message) = single("graph: x\nnodes:\n  a: { op: test/pass\n  b: 1\n");
    assert_eq!(kind, DiagnosticKind::YamlSyntax);
    assert!(message.starts_with("invalid YAML"), "{message}");
    assert_eq!(line, 4, "{message} at {line}:{column}");
}

#[test]
fn unknown_fields_suggest_the_nearest_one() {
    let diagnostics =
        load("graph: x\nnodez: {}\nnodes:\n  a:\n    op: test/sink\n    parms: {}\n").expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.kind, d.line, d.column, d.hint.clone())).collect();
    assert_eq!(
        found,
        [
            (DiagnosticKind::UnknownField, 2, 1, Some("did you mean `nodes`?".into())),
            (DiagnosticKind::UnknownField, 6, 5, Some("did you mean `params`?".into())),
        ]
    );
}

#[test]
fn reserved_fields_are_not_supported_yet() {
    let text = "graph: x\nnodes:\n  a:\n    op: test/sink\n    machine: m\n";
    let diagnostics = load(text).expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.kind, d.line, d.message.as_str())).collect();
    assert_eq!(found, [(DiagnosticKind::UnsupportedField, 5, "field `machine` is not supported yet")]);
}

#[test]
fn process_groups_and_their_restart_policy_reach_the_model() {
    let text = "graph: x\nnodes:\n  cam:\n    op: test/camera\n    params: { path: seq }\n    process: camera\n    \
                restart: { policy: on-failure, max_restarts: 3, window_s: 10, backoff_ms: 50, max_backoff_ms: 400 }\n  \
                relay:\n    op: test/pass\n    inputs: { in: cam.image }\n    process: camera\n  \
                sink:\n    op: test/sink\n    inputs: { in: relay.out }\n";
    let graph = load(text).expect("valid graph");
    assert!(graph.is_multi_process());
    let expected = RestartPolicy::OnFailure {
        max_restarts: 3,
        window: Duration::from_secs(10),
        backoff: Backoff { initial: Duration::from_millis(50), max: Duration::from_millis(400) },
    };
    let cam = graph.node("cam").expect("cam");
    assert_eq!((cam.deploy.process.as_deref(), cam.deploy.restart), (Some("camera"), expected));
    let relay = graph.node("relay").expect("relay");
    assert_eq!(relay.deploy.restart, expected, "the policy belongs to the process");
    let sink = graph.node("sink").expect("sink");
    assert_eq!((sink.deploy.process_name(), sink.deploy.restart), ("main", RestartPolicy::Never));
    let single = load("graph: x\nnodes:\n  a: { op: test/sink, inputs: { in: timer/10ms } }\n").expect("valid");
    assert!(!single.is_multi_process());
}

#[test]
fn bad_process_and_restart_values_are_reported() {
    let text = "graph: x\nnodes:\n  a:\n    op: test/sink\n    inputs: { in: timer/10ms }\n    process: Big/Name\n  \
                b:\n    op: test/sink\n    inputs: { in: timer/10ms }\n    restart: always\n  \
                c:\n    op: test/sink\n    inputs: { in: timer/10ms }\n    process: p\n    restart: sometimes\n  \
                d:\n    op: test/sink\n    inputs: { in: timer/10ms }\n    process: q\n    restart: always\n  \
                e:\n    op: test/sink\n    inputs: { in: timer/10ms }\n    process: q\n    restart: never\n  \
                f:\n    op: test/sink\n    inputs: { in: timer/10ms }\n    process: r\n    restart: { max_restart: 2 }\n";
    let diagnostics = load(text).expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.kind, d.line, d.message.clone())).collect();
    assert_eq!(
        found,
        [
            (DiagnosticKind::InvalidValue, 6, "invalid process name `Big/Name`".to_string()),
            (DiagnosticKind::InvalidValue, 10, "node `b` has `restart:` but no `process:`".to_string()),
            (DiagnosticKind::InvalidValue, 15, "unknown restart policy `sometimes`".to_string()),
            (
                DiagnosticKind::InvalidValue,
                25,
                "nodes `d` and `e` share process `q` but not its restart policy".to_string()
            ),
            (DiagnosticKind::UnknownField, 30, "unknown field `max_restart` in `restart`".to_string()),
        ]
    );
    assert_eq!(diagnostics.0[4].hint.as_deref(), Some("did you mean `max_restarts`?"));
}

#[test]
fn unknown_operator_suggests_names() {
    let diagnostics = load("graph: x\nnodes:\n  a: { op: test/camra }\n").expect_err("problem");
    let d = &diagnostics.0[0];
    assert_eq!((d.kind, d.line, d.column), (DiagnosticKind::UnknownOperator, 3, 12));
    assert_eq!(d.hint.as_deref(), Some("did you mean `test/camera`?"));
}

#[test]
fn unknown_ports_list_the_valid_ones() {
    let text = "\
graph: x
nodes:
  cam: { op: test/camera, params: { path: p } }
  cloud:
    op: test/cloud
    inputs:
      frame: cam.depth
      frames: cam.rgbd
";
    let diagnostics = load(text).expect_err("problems");
    let found: Vec<_> =
        diagnostics.iter().map(|d| (d.kind, d.line, d.column, d.hint.clone().unwrap_or_default())).collect();
    assert_eq!(found[0], (DiagnosticKind::UnknownOutput, 7, 18, "`test/camera` has outputs: `rgbd`, `image`".into()));
    assert_eq!(found[1], (DiagnosticKind::UnknownInput, 8, 7, "did you mean `frame`?".into()));
    assert_eq!(found.len(), 2, "{}", diagnostics.render_short());
}

#[test]
fn type_mismatch_names_both_types() {
    let text = "\
graph: x
nodes:
  cam: { op: test/camera, params: { path: p } }
  cloud: { op: test/cloud, inputs: { frame: cam.image } }
";
    let (kind, line, column, message) = single(text);
    assert_eq!((kind, line, column), (DiagnosticKind::TypeMismatch, 4, 45));
    assert_eq!(
        message,
        "input `frame` of node `cloud` expects cellflow/RgbdFrame, but `cam.image` carries cellflow/Image"
    );
    let hint = load(text).expect_err("problem").0[0].hint.clone();
    assert_eq!(hint.as_deref(), Some("outputs of that node with type cellflow/RgbdFrame: `rgbd`"));
}

#[test]
fn same_as_outputs_are_type_checked_downstream() {
    let text = "\
graph: x
nodes:
  cam: { op: test/camera, params: { path: p } }
  pass: { op: test/pass, inputs: { in: cam.image } }
  cloud: { op: test/cloud, inputs: { frame: pass.out } }
";
    let (kind, line, _, message) = single(text);
    assert_eq!((kind, line), (DiagnosticKind::TypeMismatch, 5));
    assert!(message.ends_with("but `pass.out` carries cellflow/Image"), "{message}");
}

#[test]
fn timer_into_a_typed_input_is_a_type_mismatch() {
    let (kind, _, _, message) = single("graph: x\nnodes:\n  c: { op: test/cloud, inputs: { frame: timer/1s } }\n");
    assert_eq!(kind, DiagnosticKind::TypeMismatch);
    assert!(message.contains("but a timer carries cellflow/Tick"), "{message}");
}

#[test]
fn parameter_problems() {
    let text = "\
graph: x
nodes:
  cam:
    op: test/camera
    params:
      path: 12
      fps: -1
      format: xyz
      loop: \"true\"
      count: 2.5
      speed: 3
";
    let diagnostics = load(text).expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.kind, d.line, d.column)).collect();
    assert_eq!(
        found,
        [
            (DiagnosticKind::ParamType, 6, 13),
            (DiagnosticKind::ParamRange, 7, 12),
            (DiagnosticKind::ParamRange, 8, 15),
            (DiagnosticKind::ParamType, 9, 13),
            (DiagnosticKind::ParamType, 10, 14),
            (DiagnosticKind::UnknownParam, 11, 7),
        ]
    );
    let messages: Vec<&str> = diagnostics.iter().map(|d| d.message.as_str()).collect();
    assert_eq!(messages[0], "parameter `path` of node `cam` should be a path, found an integer");
    assert_eq!(messages[1], "parameter `fps` of node `cam` is out of range: -1 is outside the range >= 0");
    assert_eq!(messages[2], "parameter `format` of node `cam` is out of range: `xyz` is not one of tum, icl");
    assert_eq!(
        diagnostics.0[3].hint.as_deref(),
        Some("remove the quotes to make it a boolean; `loop` is a boolean: start again at the end")
    );
}

#[test]
fn missing_required_input_and_parameter() {
    let diagnostics =
        load("graph: x\nnodes:\n  cam: { op: test/camera }\n  cloud: { op: test/cloud }\n").expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.kind, d.line, d.column, d.message.as_str())).collect();
    assert_eq!(
        found,
        [
            (DiagnosticKind::MissingParam, 3, 3, "node `cam` is missing required parameter `path`"),
            (DiagnosticKind::MissingInput, 4, 3, "node `cloud` is missing required input `frame`"),
        ]
    );
}

#[test]
fn duplicate_node_id_is_reported_with_other_problems() {
    let text = "\
graph: x
nodes:
  cam: { op: test/camera, params: { path: p } }
  sink: { op: test/sink, inputs: { a: cam.rgbd } }
  cam: { op: test/camera, params: { path: q } }
  bad: { op: nope/none }
";
    let diagnostics = load(text).expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.kind, d.line, d.column)).collect();
    assert_eq!(found, [(DiagnosticKind::DuplicateKey, 5, 3), (DiagnosticKind::UnknownOperator, 6, 14)]);
    assert_eq!(diagnostics.0[0].message, "duplicate node id `cam`");
    assert_eq!(
        diagnostics.0[0].hint.as_deref(),
        Some("`cam` is first written at line 3, column 3; each node id may appear once")
    );
}

#[test]
fn input_from_a_missing_node() {
    let (kind, line, column, message) =
        single("graph: x\nnodes:\n  s: { op: test/sink, inputs: { a: camera.rgbd } }\n");
    assert_eq!((kind, line, column), (DiagnosticKind::UnknownSourceNode, 3, 36));
    assert_eq!(message, "input `a` of node `s` reads from unknown node `camera`");
}

#[test]
fn cycles_are_rejected_with_their_path() {
    let text = "\
graph: x
nodes:
  a: { op: test/pass, inputs: { in: c.out } }
  b: { op: test/pass, inputs: { in: a.out } }
  c: { op: test/pass, inputs: { in: b.out } }
  d: { op: test/sink, inputs: { x: c.out } }
  e: { op: test/pass, inputs: { in: e.out } }
";
    let diagnostics = load(text).expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.kind, d.line, d.column, d.message.as_str())).collect();
    assert_eq!(
        found,
        [
            (DiagnosticKind::Cycle, 3, 37, "the inputs form a cycle: a -> b -> c -> a"),
            (DiagnosticKind::Cycle, 7, 37, "node `e` reads its own output (cycle: e -> e)"),
        ]
    );
}

#[test]
fn a_cycle_through_a_latest_input_is_a_feedback_edge() {
    // `c` feeds `a` back; the edge marked `latest` is the only way the cycle is accepted.
    let text = "\
graph: x
nodes:
  cam: { op: test/camera, params: { path: seq } }
  a: { op: test/cloud, inputs: { frame: cam.rgbd, labels: { from: b.image, policy: latest } } }
  b: { op: test/loop, inputs: { cloud: a.cloud } }
";
    let graph = load(text).unwrap_or_else(|d| panic!("{}", d.render_short()));
    let ids: Vec<&str> = graph.nodes.iter().map(|n| n.id.as_str()).collect();
    assert_eq!(ids, ["cam", "a", "b"], "the feedback edge is left out of the order");
    let labels = graph.nodes[1].inputs.iter().find(|i| i.name == "labels").unwrap();
    assert!(labels.feedback);
    assert_eq!((labels.queue, labels.policy), (1, QueuePolicy::DropOldest));
    assert_eq!(labels.type_name, type_names::IMAGE);
    assert!(!graph.nodes[1].inputs.iter().find(|i| i.name == "frame").unwrap().feedback);
    // Unmarked, the same wiring is a cycle; the hint says how to mark it.
    let diagnostics = load(&text.replace(", policy: latest", "")).expect_err("a cycle");
    let d = diagnostics.iter().find(|d| d.kind == DiagnosticKind::Cycle).expect("the cycle");
    assert_eq!(d.message, "the inputs form a cycle: a -> b -> a");
    assert!(d.hint.as_deref().unwrap_or_default().contains("policy: latest"), "{:?}", d.hint);
    // A feedback edge holds one message: another depth is an error; and its type is checked.
    let diagnostics = load(&text.replace("policy: latest", "policy: latest, queue: 3")).expect_err("depth");
    assert!(diagnostics.iter().any(|d| d.message == "input `labels` has `policy: latest` and `queue: 3`"));
    let diagnostics = load(&text.replace("b.image", "b.cloud")).expect_err("type");
    assert!(
        diagnostics.iter().any(|d| d.kind == DiagnosticKind::TypeMismatch && d.message.contains("`b.cloud`")),
        "{}",
        diagnostics.render_short()
    );
}

#[test]
fn malformed_values_are_reported() {
    let text = "\
graph: x
nodes:
  Cam.1: { op: test/sink }
  s:
    op: test/sink
    on_error: explode
    inputs:
      a: nodot
      b: timer/0ms
      c: { from: s2.x, queue: 0, policy: newest }
      d: [1]
      e: { queue: 2 }
";
    let found = problems(load(text));
    let expected = [
        (DiagnosticKind::InvalidValue, 3, 3),
        (DiagnosticKind::InvalidValue, 6, 15),
        (DiagnosticKind::InvalidValue, 8, 10),
        (DiagnosticKind::InvalidValue, 9, 10),
        (DiagnosticKind::UnknownSourceNode, 10, 18),
        (DiagnosticKind::InvalidValue, 10, 31),
        (DiagnosticKind::InvalidValue, 10, 42),
        (DiagnosticKind::InvalidValue, 11, 10),
        (DiagnosticKind::MissingField, 12, 7),
    ];
    assert_eq!(found, expected);
}

#[test]
fn missing_top_level_fields_and_empty_files() {
    assert_eq!(problems(load("nodes:\n  s: { op: test/sink }\n")), [(DiagnosticKind::MissingField, 1, 1)]);
    assert_eq!(problems(load("graph: x\n")), [(DiagnosticKind::MissingField, 1, 1)]);
    assert_eq!(problems(load("")), [(DiagnosticKind::InvalidValue, 1, 1)]);
    assert_eq!(problems(load("graph: x\nnodes: {}\n")), [(DiagnosticKind::InvalidValue, 2, 8)]);
    assert_eq!(problems(load("graph: x\nnodes:\n  s: {}\n")), [(DiagnosticKind::MissingField, 3, 3)]);
}

#[test]
fn many_problems_in_one_file_are_all_reported() {
    let text = "\
graph: many
nodes:
  cam:
    op: test/camera
    params: { fps: fast, colour: true }
    machine: robot
  cloud:
    op: test/cloud
    inputs:
      frame: cam.image
      extra: cam.rgbd
  lseg:
    op: vision/lseg
  sink:
    op: test/sink
    inputs: { a: cloud.points, b: ghost.out }
  cloud:
    op: test/cloud
";
    let diagnostics = load(text).expect_err("problems");
    let short = diagnostics.render_short();
    let expected = "\
graphs/g.yaml:3:3: error: node `cam` is missing required parameter `path`
graphs/g.yaml:5:20: error: parameter `fps` of node `cam` should be a number, found a string
graphs/g.yaml:5:26: error: unknown parameter `colour` for `test/camera`
graphs/g.yaml:6:5: error: field `machine` is not supported yet
graphs/g.yaml:10:14: error: input `frame` of node `cloud` expects cellflow/RgbdFrame, but `cam.image` carries cellflow/Image
graphs/g.yaml:11:7: error: unknown input `extra` for `test/cloud`
graphs/g.yaml:13:9: error: unknown operator `vision/lseg`
graphs/g.yaml:16:24: error: node `cloud` (`test/cloud`) has no output `points`
graphs/g.yaml:16:35: error: input `b` of node `sink` reads from unknown node `ghost`
graphs/g.yaml:17:3: error: duplicate node id `cloud`
";
    assert_eq!(short, expected);
}

#[test]
fn overrides_replace_file_values() {
    let graph = load_with(GOOD, &["cam.fps=5", "cam.path=elsewhere/seq", "cam.loop=true", "sink.label=42x"])
        .unwrap_or_else(|d| panic!("{}", d.render_short()));
    let cam = graph.node("cam").expect("cam");
    assert_eq!(cam.params.get("fps"), Some(&ParamValue::Float(5.0)));
    // A relative path given with --set stays relative to the current directory.
    assert_eq!(cam.params.get("path"), Some(&ParamValue::String("elsewhere/seq".into())));
    assert_eq!(cam.params.get("loop"), Some(&ParamValue::Bool(true)));
    assert_eq!(graph.node("sink").and_then(|n| n.params.get("label")), Some(&ParamValue::String("42x".into())));
}

#[test]
fn override_supplies_a_missing_required_parameter() {
    let graph = load_with("graph: x\nnodes:\n  cam: { op: test/camera }\n", &["cam.path=/data/seq"]).expect("loads");
    assert_eq!(graph.nodes[0].params.get("path"), Some(&ParamValue::String("/data/seq".into())));
}

#[test]
fn bad_overrides_are_diagnostics() {
    let diagnostics = load_with(GOOD, &["camm.fps=5", "cam.speed=3", "cam.fps=fast", "cam.count=0", "cam.fps=[1]"])
        .expect_err("problems");
    // The line is the number of the `--set` argument, the column a column in it.
    let found: Vec<_> = diagnostics.iter().map(|d| (d.file.as_str(), d.line, d.column, d.snippet.as_deref())).collect();
    assert_eq!(
        found,
        [
            (OVERRIDE_FILE, 1, 1, Some("camm.fps=5")),
            (OVERRIDE_FILE, 2, 5, Some("cam.speed=3")),
            (OVERRIDE_FILE, 3, 9, Some("cam.fps=fast")),
            (OVERRIDE_FILE, 4, 11, Some("cam.count=0")),
            (OVERRIDE_FILE, 5, 9, Some("cam.fps=[1]")),
        ]
    );
    assert!(diagnostics.iter().all(|d| d.kind == DiagnosticKind::BadOverride));
    assert_eq!(diagnostics.0[0].message, "`--set`: no node `camm` in this graph");
    assert_eq!(diagnostics.0[0].hint.as_deref(), Some("did you mean `cam`?"));
    assert_eq!(diagnostics.0[2].message, "`--set`: parameter `fps` of node `cam` should be a number, found a string");
    let human = diagnostics.render_human(GOOD);
    assert!(human.contains(" --> --set:3:9\n  |\n3 | cam.fps=fast\n  |         ^^^^\n"), "{human}");
}

#[test]
fn spin_us_out_of_range_is_an_invalid_value() {
    let text = GOOD.replace("spin_us: 200", "spin_us: -5");
    let (kind, line, _, message) = single(&text);
    assert_eq!((kind, line), (DiagnosticKind::InvalidValue, 14));
    assert!(message.contains("`spin_us` should be an integer from 0 to 1000000"), "{message}");
}

#[test]
fn list_parameters_are_sequences_in_the_file_and_after_set() {
    let text = "graph: x\nnodes:\n  arm:\n    op: test/arm\n    params:\n      joints:\n        - 0.5\n        - -1\n        - 2\n";
    let graph = load(text).unwrap_or_else(|d| panic!("{}", d.render_short()));
    assert_eq!(graph.nodes[0].params.get("joints"), Some(&ParamValue::from([0.5, -1.0, 2.0])));

    let graph = load_with(text, &["arm.joints=[1, 2, 3]"]).unwrap_or_else(|d| panic!("{}", d.render_short()));
    assert_eq!(graph.nodes[0].params.get("joints"), Some(&ParamValue::from([1.0, 2.0, 3.0])));

    // A problem inside the list points at the element, in the file and in the `--set` argument.
    let bad = text.replace("- -1", "- -7");
    assert_eq!(problems(load(&bad)), [(DiagnosticKind::ParamRange, 8, 11)]);
    let diagnostics = load_with(text, &["arm.joints=[1, x, 3]", "arm.joints=[1, 2]"]).expect_err("problems");
    let found: Vec<_> = diagnostics.iter().map(|d| (d.line, d.column, d.len, d.message.as_str())).collect();
    assert_eq!(
        found,
        [
            (
                1,
                16,
                1,
                "`--set`: parameter `joints` of node `arm` should be a list of numbers, but element 2 of 3 is a string"
            ),
            (2, 12, 6, "`--set`: parameter `joints` of node `arm` has 2 numbers, expected 3 numbers"),
        ]
    );
}
