//! The chapter 3 planner node inside a real graph run by the engine: a test source stands in
//! for the segmentation and mark rendering that are not built yet (it emits a marked global
//! view, its `MarkSet`, and two marked fine views with theirs), then `planner`
//! (`plan/coarse-to-fine`) and `save` (`io/write-files`). Offline by default (no endpoint: the
//! offline planner); with `--set planner.endpoint=URL --set planner.model=NAME` the same graph
//! plans against an OpenAI-compatible server (a scripted loopback one here).

use std::path::Path;

use cellflow_api::schemas::{Encoding, Image, Mark, MarkSet, MessageBuf, ViewTransform, type_names};
use cellflow_api::{
    InitContext, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, Params, PortSpec, PortType, SourceState,
};
use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Event, Executor, Outcome};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_llm_test_server::{Scripted, ScriptedServer};
use serde_json::{Value, json};

/// Emits the views once: global image and marks, then per fine view its image and marks.
struct MarkedViews {
    sent: bool,
}

fn marks(parent: Option<u32>, classes: &[&str]) -> MarkSet {
    MarkSet {
        source_id: "sim-global".into(),
        timestamp_ns: 1_000,
        image_width: 10 * classes.len() as u32,
        image_height: 10,
        parent_mark_id: parent,
        parent_from_view: match parent {
            Some(p) => ViewTransform { offset: [10.0 * (p - 1) as f64, 0.0], scale: [0.5, 1.0] },
            None => ViewTransform::IDENTITY,
        },
        marks: classes
            .iter()
            .enumerate()
            .map(|(i, class)| {
                let i = i as u32;
                Mark {
                    id: i + 1,
                    mask_index: i,
                    level: if parent.is_some() { 6 } else { 4 },
                    area: 100,
                    bbox: [10 * i, 0, 10 * i + 10, 10],
                    centroid: [10.0 * i as f32 + 4.5, 4.5],
                    label_point: [10 * i + 4, 4],
                    class: Some((class.to_string(), 0.8)),
                }
            })
            .collect(),
    }
}

fn image(marks: &MarkSet) -> MessageBuf {
    let len = (marks.image_width * marks.image_height * 3) as usize;
    Image::new(marks.image_width, marks.image_height, Encoding::Rgb8)
        .frame_id(&marks.source_id)
        .timestamp_ns(marks.timestamp_ns)
        .build_from(&vec![90; len])
        .unwrap()
}

impl Operator for MarkedViews {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/marked-views", OperatorKind::Source, "marked views for the planner test")
            .output(PortSpec::new("global_image", PortType::Named(type_names::IMAGE), "marked global image"))
            .output(PortSpec::new("global_marks", PortType::Named(type_names::MARK_SET), "its marks"))
            .output(PortSpec::new("fine_image", PortType::Named(type_names::IMAGE), "marked fine views"))
            .output(PortSpec::new("fine_marks", PortType::Named(type_names::MARK_SET), "their marks"))
    }
    fn new(_: &Params, _: &InitContext) -> Result<MarkedViews, OperatorError> {
        Ok(MarkedViews { sent: false })
    }
    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if self.sent {
            return Ok(SourceState::Done);
        }
        self.sent = true;
        let global = marks(None, &["robot arm", "agv", "gear tray"]);
        out.send("global_image", image(&global))?;
        out.send("global_marks", global.build()?)?;
        for fine in [marks(Some(1), &["table", "gear"]), marks(Some(2), &["floor", "gear tray"])] {
            out.send("fine_image", image(&fine))?;
            out.send("fine_marks", fine.build()?)?;
        }
        Ok(SourceState::Done)
    }
}

const GRAPH: &str = r#"
graph: ch3-planner-test
nodes:
  views:
    op: test/marked-views
  planner:
    op: plan/coarse-to-fine
    inputs:
      global_image: views.global_image
      global_marks: views.global_marks
      fine_image: views.fine_image
      fine_marks: views.fine_marks
    params:
      task: "The gear tray is empty: replenish the gears and resume the assembly."
      endpoint: ""
      model: ""
      api_key_env: ""
  save:
    op: io/write-files
    inputs:
      plan: planner.plan
      refusal: planner.refusal
      trace: planner.trace
    params: { dir: OUT }
"#;

fn run(out: &Path, overrides: &[&str]) -> Vec<(String, String)> {
    let mut registry = builtin_registry();
    registry.register::<MarkedViews>();
    let text = GRAPH.replace("OUT", &out.display().to_string());
    let source = GraphSource { path: out.join("ch3_planner_test.yaml"), text };
    let overrides: Vec<Override> = overrides.iter().map(|o| Override::parse(o).unwrap()).collect();
    let graph = load_graph(&source, &registry, &overrides).unwrap_or_else(|d| panic!("graph does not check: {d:?}"));
    let logs = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = logs.clone();
    let report = Executor::new(&graph, &registry)
        .on_event(move |event| {
            if let Event::Log { node, text, .. } = event {
                sink.lock().unwrap().push((node.clone(), text.clone()));
            }
        })
        .start()
        .expect("graph starts")
        .wait();
    assert!(matches!(report.outcome, Outcome::Completed), "{:?}", report.outcome);
    let logs = logs.lock().unwrap().clone();
    logs
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// The JSON file `save` wrote for input `name` (whatever its file name).
fn written(out: &Path, name: &str) -> Option<Value> {
    let mut found = std::fs::read_dir(out)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .chain(std::fs::read_dir(out.join(name)).into_iter().flatten().filter_map(|e| e.ok().map(|e| e.path())))
        .filter(|p| p.is_file() && p.to_string_lossy().contains(name) && p.extension().is_some_and(|e| e == "json"))
        .collect::<Vec<_>>();
    found.sort();
    found.first().map(|p| read_json(p))
}

#[test]
fn offline_by_default_the_graph_writes_a_grounded_plan_named_offline() {
    let dir = tempfile::tempdir().unwrap();
    let logs = run(dir.path(), &[]);
    let plan = written(dir.path(), "plan").unwrap_or_else(|| panic!("no plan written; logs {logs:?}"));
    assert_eq!(plan["status"], "grounded");
    assert!(plan["planner"].as_str().unwrap().starts_with("offline"), "{plan}");
    assert_eq!(plan["roi_ids"], json!([2, 1]));
    assert_eq!(plan["steps"].as_array().unwrap().len(), 2);
    assert!(written(dir.path(), "refusal").is_none(), "nothing refused");
    assert!(logs.iter().any(|(node, line)| node == "planner" && line.contains("offline")), "{logs:?}");
}

#[test]
fn with_an_endpoint_set_the_same_graph_plans_live() {
    let coarse = json!({"mark_inventory": [{"mark_id": 2, "description": "AGV"}], "priority_assessment": "gears",
        "resource_distribution": [], "commands": [
            {"robot": "navigation", "task": "docking", "instruction": "bring gears", "roi_id": 2},
            {"robot": "manipulation", "task": "assembly", "instruction": "resume", "roi_id": 1}],
        "roi_ids": [2, 1]});
    let fine = |target: u32| {
        json!({"action": "dock", "target_mark_id": target,
               "parameters": {"resources": [], "destination_mark_id": null, "note": ""}})
    };
    let server = ScriptedServer::start(vec![
        Scripted::content_json(&coarse),
        Scripted::content_json(&fine(1)),
        Scripted::content_json(&fine(2)),
    ]);
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("planner.endpoint={}", server.url());
    let logs = run(dir.path(), &[&endpoint, "planner.model=scripted-vlm"]);
    assert_eq!(server.requests().len(), 3, "coarse + one fine prompt per command; logs {logs:?}");
    let plan = written(dir.path(), "plan").unwrap_or_else(|| panic!("no plan written; logs {logs:?}"));
    assert_eq!(plan["status"], "grounded");
    assert!(plan["planner"].as_str().unwrap().contains("live `scripted-vlm`"), "{plan}");
    let trace = written(dir.path(), "trace").expect("the trace is written");
    let stages = trace["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 3);
    assert!(stages[0]["prompt"].as_str().unwrap().ends_with("Use numeric marks when referring to regions."));
}
