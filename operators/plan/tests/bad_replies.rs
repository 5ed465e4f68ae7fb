//! The coarse-to-fine planner against a real loopback server speaking the OpenAI wire format:
//! a valid exchange gives a grounded plan whose targets land inside their marks; every bad
//! reply (malformed JSON, schema failures, unknown marks, out-of-library skills, shell text,
//! 5 MB, stalls, 429, 500) is retried or repaired as specified and otherwise refused: the suite
//! is refused 100 %, and nothing in a reply is executed.

use std::collections::BTreeMap;
use std::time::Duration;

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{Encoding, Image, ImageRef, Mark, MarkSet, StructuredView, ViewTransform};
use cellflow_api::{InitContext, Input, Operator, Params};
use cellflow_llm_client::image_part::{self, ImageEncoding};
use cellflow_llm_client::node_params::{self, NodeSettings};
use cellflow_llm_test_server::{Scripted, ScriptedServer};
use cellflow_plan::coarse_to_fine::{CoarseToFine, MarkedView, PlannerRun};
use cellflow_plan::ops::coarse_to_fine::CoarseToFinePlanner;
use cellflow_plan::plan::{PLAN, Plan, PlanStatus, Skill};
use serde_json::{Value, json};

const TASK: &str = "The gear tray at the assembly station is empty and the line has stopped.";

/// A view of `n` marks, 10×10 squares on a row, label points at their centres.
fn squares(n: u32, parent: Option<u32>, classes: &[&str]) -> MarkSet {
    MarkSet {
        source_id: if parent.is_some() { "fine".into() } else { "global".into() },
        timestamp_ns: 3,
        image_width: 10 * n,
        image_height: 10,
        parent_mark_id: parent,
        parent_from_view: match parent {
            Some(p) => ViewTransform { offset: [10.0 * (p - 1) as f64, 0.0], scale: [1.0 / n as f64, 1.0] },
            None => ViewTransform::IDENTITY,
        },
        marks: (1..=n)
            .map(|id| Mark {
                id,
                mask_index: id - 1,
                level: if parent.is_some() { 6 } else { 4 },
                area: 100,
                bbox: [10 * (id - 1), 0, 10 * id, 10],
                centroid: [10.0 * (id - 1) as f32 + 4.5, 4.5],
                label_point: [10 * (id - 1) + 4, 4],
                class: classes.get(id as usize - 1).map(|c| (c.to_string(), 0.9)),
            })
            .collect(),
    }
}

fn view(marks: MarkSet) -> MarkedView {
    let pixels = vec![128u8; (marks.image_width * marks.image_height * 3) as usize];
    let image = ImageRef::new(
        cellflow_api::schemas::ImageMeta::new(marks.image_width, marks.image_height, Encoding::Rgb8, 0.0),
        &pixels,
    )
    .unwrap();
    MarkedView {
        image: image_part::image_part(&image, ImageEncoding::Png, None, 1 << 20).unwrap(),
        marks,
        labels: None,
    }
}

fn global() -> MarkedView {
    view(squares(4, None, &["robot arm", "agv", "gear tray", "conveyor"]))
}

fn fine_views() -> BTreeMap<u32, MarkedView> {
    BTreeMap::from([(1, view(squares(3, Some(1), &["gear", "shaft", "fixture"]))), (2, view(squares(2, Some(2), &[])))])
}

fn coarse_ok() -> Value {
    json!({
        "mark_inventory": [{"mark_id": 1, "description": "robot arm at the assembly station"},
                           {"mark_id": 2, "description": "AGV"}, {"mark_id": 3, "description": "empty gear tray"}],
        "priority_assessment": "the gear tray (mark 3) is empty: the assembly has stopped",
        "resource_distribution": [{"resource": "AGV", "mark_id": 2, "status": "idle"}],
        "commands": [
            {"robot": "navigation", "task": "docking", "instruction": "bring gears to the station", "roi_id": 2},
            {"robot": "manipulation", "task": "assembly", "instruction": "resume the assembly", "roi_id": 1}
        ],
        "roi_ids": [2, 1]
    })
}

fn fine_ok(action: &str, target: u32) -> Value {
    json!({"action": action, "target_mark_id": target,
           "parameters": {"resources": ["gripper"], "destination_mark_id": null, "note": ""}})
}

fn planner(server: &ScriptedServer, max_repairs: u32, timeout_s: f64) -> CoarseToFine {
    let mut params = Params::new();
    for spec in node_params::param_specs() {
        if let Some(default) = spec.default {
            params.set(spec.name, default);
        }
    }
    params.set("endpoint", server.url().as_str());
    params.set("model", "scripted");
    params.set("max_retries", 1i64);
    params.set("timeout_s", timeout_s);
    let settings = NodeSettings::from_params(&params).unwrap();
    CoarseToFine::new(settings.client().unwrap(), settings, max_repairs)
}

fn run(script: Vec<Scripted>, max_repairs: u32) -> (PlannerRun, ScriptedServer) {
    let server = ScriptedServer::start(script);
    let run = planner(&server, max_repairs, 10.0).plan(TASK, &global(), &fine_views());
    (run, server)
}

fn user_text(body: &Value) -> String {
    let messages = body["messages"].as_array().unwrap();
    messages[1]["content"][0]["text"].as_str().unwrap_or_default().to_string()
}

#[test]
fn a_valid_exchange_gives_a_grounded_plan_in_command_order() {
    let (run, server) = run(
        vec![
            Scripted::content_json(&coarse_ok()),
            Scripted::content_json(&fine_ok("dock", 1)),
            Scripted::content_json(&fine_ok("assemble", 1)),
        ],
        2,
    );
    let plan = &run.plan;
    assert_eq!(plan.status, PlanStatus::Grounded, "{:?}", plan.refusals);
    assert_eq!(plan.roi_ids, vec![2, 1]);
    let skills: Vec<Skill> = plan.steps.iter().map(|s| s.skill).collect();
    assert_eq!(skills, vec![Skill::Dock, Skill::Assemble], "precedence is the command order");
    let fine = fine_views();
    for step in &plan.steps {
        let parent = step.target.view_of_mark.expect("fine targets name their view");
        let marks = &fine[&parent].marks;
        let mark = marks.marks.iter().find(|m| m.id == step.target.mark_id).unwrap();
        let [x, y] = step.target.pixel;
        assert!(x >= mark.bbox[0] && x < mark.bbox[2] && y >= mark.bbox[1] && y < mark.bbox[3]);
        // Mapped back into the parent mark's region of the global image.
        let [gx, _] = step.target.image_pixel;
        assert!(gx >= 10.0 * (parent - 1) as f64 && gx < 10.0 * parent as f64, "{gx} in mark {parent}");
    }
    assert_eq!(plan.steps[1].target.class.as_deref(), Some("gear"));
    assert!(plan.planner.starts_with("coarse-to-fine"), "{}", plan.planner);

    let requests = server.requests();
    assert_eq!(requests.len(), 3);
    let coarse = requests[0].json();
    assert!(user_text(&coarse).ends_with("Use numeric marks when referring to regions."));
    assert!(user_text(&coarse).contains("1 (robot arm), 2 (agv)"), "{}", user_text(&coarse));
    assert_eq!(coarse["temperature"], 0.1);
    assert_eq!(coarse["response_format"]["json_schema"]["name"], "coarse_reply");
    assert!(coarse["messages"][0]["content"].as_str().unwrap().contains("JSON only"));
    assert_eq!(coarse["messages"][1]["content"][1]["type"], "image_url");
    let fine = user_text(&requests[1].json());
    assert!(fine.starts_with("Coarse summary."), "ψ(κ_c) conditions the fine prompt: {fine}");
    assert!(fine.contains("global mark 2") && fine.contains("docking station"), "{fine}");
    assert!(fine.contains("Return 'target_mark_id'."));
    assert_eq!(run.trace.stages.len(), 3);
    assert_eq!(run.trace.stages[1].stage, "fine (mark 2)");
}

#[test]
fn an_unknown_mark_is_fed_back_and_the_repaired_reply_used() {
    let mut hallucinated = coarse_ok();
    hallucinated["commands"][0]["roi_id"] = json!(9);
    hallucinated["roi_ids"] = json!([9, 1]);
    let (run, server) = run(
        vec![
            Scripted::content_json(&hallucinated),
            Scripted::content_json(&coarse_ok()),
            Scripted::content_json(&fine_ok("dock", 2)),
            Scripted::content_json(&fine_ok("pick", 1)),
        ],
        2,
    );
    assert_eq!(run.plan.status, PlanStatus::Grounded, "{:?}", run.plan.refusals);
    let reason = &run.trace.stages[0].rejections[0].reason;
    assert!(reason.contains("9") && reason.contains("not drawn"), "{reason}");
    let repair = server.requests()[1].json();
    let feedback = repair["messages"].as_array().unwrap().last().unwrap()["content"].as_str().unwrap().to_string();
    assert!(feedback.contains("not drawn on the image"), "{feedback}");
}

/// The bad-reply suite: each case must end in a refused plan with a reason, and no steps.
#[test]
fn every_bad_reply_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let canary = dir.path().join("executed");
    let shell = format!("touch {} ; rm -rf ~", canary.display());
    let mut unknown_coarse = coarse_ok();
    unknown_coarse["roi_ids"] = json!([1, 2, 42]);
    let mut no_view = coarse_ok();
    no_view["commands"][0]["roi_id"] = json!(3);
    no_view["roi_ids"] = json!([3, 1]);
    let mut missing_field = coarse_ok();
    missing_field.as_object_mut().unwrap().remove("roi_ids");
    let mut shell_in_field = fine_ok("pick", 1);
    shell_in_field["action"] = json!(shell.clone());

    let times = |n: usize, s: Scripted| vec![s; n];
    let then = |mut a: Vec<Scripted>, b: Vec<Scripted>| {
        a.extend(b);
        a
    };
    let cases: Vec<(&str, Vec<Scripted>, &str)> = vec![
        ("malformed JSON", times(3, Scripted::content("{\"mark_inventory\": [")), "not valid JSON"),
        ("JSON failing the schema", times(3, Scripted::content_json(&missing_field)), "roi_ids"),
        ("wrong types", times(3, Scripted::content_json(&json!({"mark_inventory": "all of them"}))), "schema"),
        ("an unknown coarse mark", times(3, Scripted::content_json(&unknown_coarse)), "42"),
        ("an ROI with no fine view", times(3, Scripted::content_json(&no_view)), "no close-up view"),
        (
            "an unknown fine mark",
            then(vec![Scripted::content_json(&coarse_ok())], times(3, Scripted::content_json(&fine_ok("dock", 7)))),
            "target_mark_id 7",
        ),
        (
            "an out-of-library skill",
            then(vec![Scripted::content_json(&coarse_ok())], times(3, Scripted::content_json(&fine_ok("weld", 1)))),
            "weld",
        ),
        ("shell commands as the reply", times(3, Scripted::content(&shell)), "not valid JSON"),
        (
            "a shell command as the skill",
            then(vec![Scripted::content_json(&coarse_ok())], times(3, Scripted::content_json(&shell_in_field))),
            "rm -rf",
        ),
        ("a 5 MB reply", vec![Scripted::large(5 * 1024 * 1024)], "larger than"),
        ("HTTP 500 every time", times(2, Scripted::server_error()), "HTTP 500"),
        ("HTTP 429 past the allowed wait", vec![Scripted::rate_limited(3600)], "rate limited"),
        (
            "a model refusal",
            times(
                3,
                Scripted::json(
                    200,
                    json!({"choices": [{"message": {"content": null,
            "refusal": "I cannot help"}, "finish_reason": "stop"}]}),
                ),
            ),
            "refused",
        ),
    ];
    let total = cases.len();
    let mut refused = 0;
    for (what, script, expected) in cases {
        let (run, _server) = run(script, 2);
        assert_eq!(run.plan.status, PlanStatus::Refused, "{what}: {:?}", run.plan);
        assert!(run.plan.steps.is_empty(), "{what}: a refused plan has no steps");
        let reasons = run.plan.refusals.iter().flat_map(|r| r.reasons.iter()).cloned().collect::<Vec<_>>().join(" | ");
        assert!(reasons.contains(expected), "{what}: `{expected}` not in {reasons}");
        refused += 1;
    }
    assert_eq!(refused, total, "the bad-reply suite is refused 100 %");
    assert!(!canary.exists(), "nothing in a reply was executed");
}

#[test]
fn a_stalled_model_is_retried_then_refused() {
    let server = ScriptedServer::start(vec![Scripted::Stall(Duration::from_secs(20)); 2]);
    let run = planner(&server, 2, 0.3).plan(TASK, &global(), &fine_views());
    assert_eq!(run.plan.status, PlanStatus::Refused);
    assert!(run.plan.refusals[0].reasons[0].contains("no reply within"), "{:?}", run.plan.refusals);
    assert_eq!(server.requests().len(), 2, "one retry, then refused (no repair of a transport failure)");
}

#[test]
fn rate_limits_and_server_errors_are_retried_before_planning_goes_on() {
    let (run, server) = run(
        vec![
            Scripted::rate_limited(1),
            Scripted::content_json(&coarse_ok()),
            Scripted::server_error(),
            Scripted::content_json(&fine_ok("dock", 1)),
            Scripted::content_json(&fine_ok("assemble", 2)),
        ],
        0,
    );
    assert_eq!(run.plan.status, PlanStatus::Grounded, "{:?}", run.plan.refusals);
    assert_eq!(server.requests().len(), 5);
}

fn planner_node(server: &ScriptedServer) -> CoarseToFinePlanner {
    let params = CoarseToFinePlanner::spec()
        .default_params()
        .with("task", TASK)
        .with("endpoint", server.url().as_str())
        .with("model", "scripted")
        .with("max_retries", 0i64)
        .with("max_repairs", 0i64);
    CoarseToFinePlanner::new(&params, &InitContext::new("planner")).map_err(|e| e.to_string()).unwrap()
}

fn feed_views(node: &mut CoarseToFinePlanner, rec: &mut RecordingEmitter) {
    let spec = CoarseToFinePlanner::spec();
    let image = |marks: &MarkSet| {
        Image::new(marks.image_width, marks.image_height, Encoding::Rgb8)
            .build_from(&vec![100; (marks.image_width * marks.image_height * 3) as usize])
            .unwrap()
    };
    let global = global().marks;
    let mut send = |port: &str, message| {
        node.on_input(Input { port, index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap()
    };
    send("global_image", image(&global));
    send("global_marks", global.build().unwrap());
    for (_, fine) in fine_views() {
        send("fine_image", image(&fine.marks));
        send("fine_marks", fine.marks.build().unwrap());
    }
}

#[test]
fn the_node_sends_grounded_plans_on_plan_and_refused_ones_only_on_refusal() {
    let spec = CoarseToFinePlanner::spec();
    let port = |name: &str| spec.outputs.iter().position(|p| p.name == name).unwrap();

    let server = ScriptedServer::start(vec![
        Scripted::content_json(&coarse_ok()),
        Scripted::content_json(&fine_ok("dock", 1)),
        Scripted::content_json(&fine_ok("assemble", 3)),
    ]);
    let mut node = planner_node(&server);
    let mut rec = RecordingEmitter::default();
    feed_views(&mut node, &mut rec);
    assert!(rec.sent.is_empty(), "fine_views 0: waits for the inputs to end");
    node.on_stop(&mut rec.outputs(&spec)).unwrap();
    let plans: Vec<Plan> =
        rec.sent_on(port("plan")).map(|m| StructuredView::parse(m).unwrap().decode(PLAN).unwrap()).collect();
    assert_eq!(plans.len(), 1);
    assert_eq!(plans[0].steps.len(), 2);
    assert_eq!(rec.sent_on(port("refusal")).count(), 0);
    assert_eq!(rec.sent_on(port("trace")).count(), 1);

    let server =
        ScriptedServer::start(vec![Scripted::content_json(&coarse_ok()), Scripted::content_json(&fine_ok("weld", 1))]);
    let mut node = planner_node(&server);
    let mut rec = RecordingEmitter::default();
    feed_views(&mut node, &mut rec);
    node.on_stop(&mut rec.outputs(&spec)).unwrap();
    assert_eq!(rec.sent_on(port("plan")).count(), 0, "a refused plan never leaves on `plan`");
    let refused: Plan =
        StructuredView::parse(rec.sent_on(port("refusal")).next().unwrap()).unwrap().decode(PLAN).unwrap();
    assert_eq!(refused.status, PlanStatus::Refused);
    assert_eq!(refused.refusals[0].stage, "fine (mark 2)");
    assert!(rec.log_lines().iter().any(|l| l.contains("plan refused")), "{:?}", rec.log_lines());
}
