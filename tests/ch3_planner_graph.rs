//! The chapter 3 planner node inside a real graph run by the engine: a test source stands in
//! for the segmentation and mark rendering that are not built yet (it emits a marked global
//! view, its `MarkSet`, and two marked fine views with theirs), then `planner`
//! (`plan/coarse-to-fine`) and `save` (`io/write-files`). Offline by default (no endpoint: the
//! offline planner); with `--set planner.endpoint=URL --set planner.model=NAME` the same graph
//! plans against an OpenAI-compatible server (a scripted loopback one here).

use std::path::Path;

use cellflow_api::schemas::{Encoding, Image, Mark, MarkSet, MessageBuf, ViewSource, ViewTransform, type_names};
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
        view_source: if parent.is_some() { ViewSource::Crop } else { ViewSource::Whole },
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

// ---------------------------------------------------------------------------------------------
// graphs/ch3_task_planning.yaml end to end: camera/sim → vision/segment → vision/marks →
// vision/roi-view → planner → save, on the bundled scene, with nothing standing in.

/// The longest a whole-graph run may take before the test stops it (and then fails): a bound,
/// not a timed assertion.
const GRAPH_BOUND: std::time::Duration = std::time::Duration::from_secs(900);

/// Runs the bundled task-planning graph with `save.dir` in `out` and `overrides`; returns the
/// planner's log lines and every node error.
fn run_task_graph(out: &Path, overrides: &[String]) -> (Vec<String>, Vec<String>) {
    let registry = builtin_registry();
    let source = GraphSource::read(cellflow_tests::repo_root().join("graphs/ch3_task_planning.yaml")).unwrap();
    let mut all = vec![format!("save.dir={}", out.display())];
    all.extend(overrides.iter().cloned());
    let overrides: Vec<Override> = all.iter().map(|o| Override::parse(o).unwrap()).collect();
    let graph = load_graph(&source, &registry, &overrides).unwrap_or_else(|d| panic!("graph does not check: {d:?}"));
    let events = std::sync::Arc::new(std::sync::Mutex::new((Vec::new(), Vec::new())));
    let sink = events.clone();
    let running = Executor::new(&graph, &registry)
        .on_event(move |event| match event {
            Event::Log { node, text, .. } if node == "planner" => sink.lock().unwrap().0.push(text.clone()),
            Event::NodeError(e) => sink.lock().unwrap().1.push(format!("{}: {}", e.node, e.error)),
            _ => {}
        })
        .start()
        .expect("graph starts");
    let stop = running.stop_handle();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let watchdog = std::thread::spawn(move || {
        if done_rx.recv_timeout(GRAPH_BOUND).is_err() {
            stop.request_stop();
        }
    });
    let report = running.wait();
    let _ = done_tx.send(());
    watchdog.join().unwrap();
    assert!(matches!(report.outcome, Outcome::Completed), "{:?}", report.outcome);
    let events = events.lock().unwrap().clone();
    events
}

/// Every `.json` file `save` wrote for input `name`, in file-name order.
fn all_written(out: &Path, name: &str) -> Vec<Value> {
    let mut paths: Vec<_> = std::fs::read_dir(out.join(name))
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    paths.iter().map(|p| read_json(p)).collect()
}

fn ids(marks: &Value) -> Vec<u64> {
    marks["marks"].as_array().unwrap().iter().map(|m| m["id"].as_u64().unwrap()).collect()
}

/// The written files of a run, and the plan's grounding checked against the marks the graph
/// drew: every ROI is a global mark with a fine view, every target a mark of the fine view of
/// the global mark it names, its pixel inside that mark's box.
fn check_grounded_plan(out: &Path) -> Value {
    for dir in ["global_marked", "fine_marked"] {
        let pngs = std::fs::read_dir(out.join(dir)).map(|d| d.count()).unwrap_or(0);
        assert!(pngs > 0, "no marked image in {dir}/");
    }
    let global = all_written(out, "global_marks");
    assert_eq!(global.len(), 1, "one global inventory");
    let global_ids = ids(&global[0]);
    let fine = all_written(out, "fine_marks");
    assert!(!fine.is_empty(), "fine inventories are written");
    let plans = all_written(out, "plan");
    assert_eq!(plans.len(), 1, "one plan; refusals {:?}", all_written(out, "refusal"));
    let plan = plans[0].clone();
    assert_eq!(plan["status"], "grounded", "{plan}");
    let roi_ids: Vec<u64> = plan["roi_ids"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert!(!roi_ids.is_empty());
    for roi in &roi_ids {
        assert!(global_ids.contains(roi), "ROI {roi} is not a drawn global mark {global_ids:?}");
    }
    let steps = plan["steps"].as_array().unwrap();
    assert!(!steps.is_empty(), "{plan}");
    for step in steps {
        let target = &step["target"];
        let parent = target["view_of_mark"].as_u64().expect("targets lie in fine views");
        assert!(roi_ids.contains(&parent), "step {step} is outside the ROIs");
        let view = fine
            .iter()
            .find(|f| f["parent_mark_id"].as_u64() == Some(parent))
            .unwrap_or_else(|| panic!("no fine inventory of global mark {parent}"));
        let id = target["mark_id"].as_u64().unwrap();
        let mark = view["marks"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["id"].as_u64() == Some(id))
            .unwrap_or_else(|| panic!("target mark {id} is not drawn in the fine view of mark {parent}"));
        let (px, py) = (target["pixel"][0].as_u64().unwrap(), target["pixel"][1].as_u64().unwrap());
        let b: Vec<u64> = mark["bbox"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
        assert!(b[0] <= px && px < b[2] && b[1] <= py && py < b[3], "pixel ({px}, {py}) outside box {b:?}");
    }
    assert!(std::fs::read_dir(out.join("instances")).map(|d| d.count()).unwrap_or(0) > 0, "ground truth written");
    plan
}

#[test]
fn the_bundled_task_planning_graph_plans_offline_on_the_marks_it_drew() {
    let dir = tempfile::tempdir().unwrap();
    let (logs, errors) = run_task_graph(dir.path(), &[]);
    assert!(errors.is_empty(), "{errors:?}");
    let plan = check_grounded_plan(dir.path());
    assert!(plan["planner"].as_str().unwrap().starts_with("offline"), "{plan}");
    assert!(logs.iter().any(|l| l.contains("with offline")), "the log names the offline planner: {logs:?}");
}

/// The marks of a prompt's list (`The marks drawn on this image are: 1 (floor), 2, ...`), with
/// their classes.
fn listed_marks(prompt: &str) -> Vec<(u32, String)> {
    let Some(list) = prompt.lines().find_map(|l| l.strip_prefix("The marks drawn on this image are: ")) else {
        return vec![];
    };
    list.trim_end_matches('.')
        .split(", ")
        .filter_map(|item| {
            let (id, class) = item.split_once(' ').unwrap_or((item, ""));
            Some((id.parse().ok()?, class.trim_matches(|c| c == '(' || c == ')').to_string()))
        })
        .collect()
}

fn user_text(request: &cellflow_llm_test_server::ReceivedRequest) -> String {
    let body = request.json();
    let parts = &body["messages"][1]["content"];
    match parts {
        Value::String(text) => text.clone(),
        _ => parts.as_array().unwrap().iter().filter_map(|p| p["text"].as_str()).collect::<Vec<_>>().join("\n"),
    }
}

/// A scripted model on a real loopback server that reads the mark lists of the prompts it gets
/// (as a model reads the numbers on the image): the coarse reply sends the AGV to its zone and
/// the arm to pick, naming the marks listed with those classes; each fine reply targets the
/// listed mark of the class its command concerns. `bad_target` replaces every fine target with
/// a mark that is not drawn.
fn scripted_planner(bad_target: Option<u32>) -> ScriptedServer {
    ScriptedServer::start_with(move |request, _| {
        let prompt = user_text(request);
        let marks = listed_marks(&prompt);
        let first = |class: &str| marks.iter().find(|(_, c)| c == class).map(|(id, _)| *id);
        if prompt.starts_with("Global monitoring") {
            let (agv, arm) = (first("agv").unwrap_or(1), first("robot arm").unwrap_or(1));
            return Scripted::content_json(&json!({
                "mark_inventory": [{"mark_id": agv, "description": "the AGV"}, {"mark_id": arm, "description": "the arm"}],
                "priority_assessment": "materials first, then the assembly",
                "resource_distribution": [],
                "commands": [
                    {"robot": "navigation", "task": "zone", "instruction": "drive to the loading zone", "roi_id": agv},
                    {"robot": "manipulation", "task": "picking", "instruction": "pick a gear pump base", "roi_id": arm}],
                "roi_ids": [agv, arm]}));
        }
        // The command this fine prompt is about (the summary before it names every command).
        let command = prompt.lines().find_map(|l| l.strip_prefix("Command: ")).unwrap_or("");
        let (action, class) =
            if command.contains("pick a gear pump base") { ("pick", "gear pump base") } else { ("navigate", "agv") };
        let target = bad_target.unwrap_or_else(|| first(class).or(marks.first().map(|m| m.0)).unwrap_or(1));
        Scripted::content_json(&json!({"action": action, "target_mark_id": target,
            "parameters": {"resources": [], "destination_mark_id": null, "note": "scripted"}}))
    })
}

#[test]
fn the_bundled_graph_plans_against_a_loopback_model_and_refuses_undrawn_marks() {
    // A model that names drawn marks: a grounded plan, targets on the classes it asked for.
    let server = scripted_planner(None);
    let dir = tempfile::tempdir().unwrap();
    let live = [format!("planner.endpoint={}", server.url()), "planner.model=scripted-vlm".to_string()];
    let (logs, errors) = run_task_graph(dir.path(), &live);
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(server.requests().len(), 3, "coarse + one fine prompt per command; logs {logs:?}");
    let plan = check_grounded_plan(dir.path());
    assert!(plan["planner"].as_str().unwrap().contains("live `scripted-vlm`"), "{plan}");
    let classes: Vec<&str> =
        plan["steps"].as_array().unwrap().iter().map(|s| s["target"]["class"].as_str().unwrap_or("")).collect();
    assert_eq!(classes, ["agv", "gear pump base"], "{plan}");
    let trace = &all_written(dir.path(), "trace")[0];
    assert_eq!(trace["stages"].as_array().unwrap().len(), 3);

    // A model that names a mark the fine view does not have: retried with the validator's
    // message, then refused; no plan is written.
    let server = scripted_planner(Some(999));
    let dir = tempfile::tempdir().unwrap();
    let live = [format!("planner.endpoint={}", server.url()), "planner.model=scripted-vlm".to_string()];
    let (_, errors) = run_task_graph(dir.path(), &live);
    assert!(errors.is_empty(), "{errors:?}");
    assert!(all_written(dir.path(), "plan").is_empty(), "a refused plan is not written as a plan");
    let refusal = &all_written(dir.path(), "refusal")[0];
    assert_eq!(refusal["status"], "refused");
    assert!(refusal["steps"].as_array().unwrap().is_empty());
    assert!(refusal.to_string().contains("999"), "the reason names the mark: {refusal}");
    let requests = server.requests();
    assert_eq!(requests.len(), 1 + 3, "the coarse prompt, then one fine prompt and its 2 repairs");
    assert!(user_text(&requests[3]).contains("999") || requests[3].json().to_string().contains("999"));
}
