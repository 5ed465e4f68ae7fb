//! A planning session recorded against a (scripted) live endpoint replays with no server and
//! gives the same plan; the API key reaches the server's header and no plan, trace, log,
//! refusal or cassette. (Its own binary: it sets an environment variable.)

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{Encoding, Image, Mark, MarkSet, MessageBuf, StructuredView, ViewTransform};
use cellflow_api::{InitContext, Input, Operator, Params};
use cellflow_llm_test_server::{Scripted, ScriptedServer};
use cellflow_plan::ops::coarse_to_fine::CoarseToFinePlanner;
use cellflow_plan::plan::{PLAN, Plan, PlanStatus};
use serde_json::json;

const VAR: &str = "CELLFLOW_PLAN_SECRET_TEST_KEY";
const KEY: &str = "sk-cellflow-plan-secret-77aa0c3d";
const TASK: &str = "Replenish the gears and resume the assembly.";

fn view(parent: Option<u32>, n: u32) -> MarkSet {
    MarkSet {
        source_id: "sim".into(),
        timestamp_ns: 8,
        image_width: 10 * n,
        image_height: 10,
        parent_mark_id: parent,
        parent_from_view: ViewTransform::IDENTITY,
        marks: (1..=n)
            .map(|id| Mark {
                id,
                mask_index: id - 1,
                level: 5,
                area: 100,
                bbox: [10 * (id - 1), 0, 10 * id, 10],
                centroid: [10.0 * (id - 1) as f32 + 4.5, 4.5],
                label_point: [10 * (id - 1) + 4, 4],
                class: None,
            })
            .collect(),
    }
}

fn image(marks: &MarkSet, shade: u8) -> MessageBuf {
    let len = (marks.image_width * marks.image_height * 3) as usize;
    Image::new(marks.image_width, marks.image_height, Encoding::Rgb8).build_from(&vec![shade; len]).unwrap()
}

fn plan_once(params: &Params, rec: &mut RecordingEmitter) {
    let spec = CoarseToFinePlanner::spec();
    let mut node = CoarseToFinePlanner::new(params, &InitContext::new("planner")).map_err(|e| e.to_string()).unwrap();
    let (global, fine) = (view(None, 3), view(Some(2), 2));
    for (port, message) in [
        ("global_image", image(&global, 10)),
        ("global_marks", global.build().unwrap()),
        ("fine_image", image(&fine, 20)),
        ("fine_marks", fine.build().unwrap()),
    ] {
        node.on_input(Input { port, index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap();
    }
    node.on_stop(&mut rec.outputs(&spec)).unwrap();
}

fn plans(rec: &RecordingEmitter) -> Vec<Plan> {
    rec.sent_on(0).map(|m| StructuredView::parse(m).unwrap().decode(PLAN).unwrap()).collect()
}

#[test]
fn a_recorded_session_replays_offline_and_the_key_never_leaks() {
    // SAFETY: the only test in this binary; no other thread reads the environment yet.
    unsafe { std::env::set_var(VAR, KEY) };
    let dir = tempfile::tempdir().unwrap();
    let cassette = dir.path().join("ch3.jsonl");
    let coarse = json!({"mark_inventory": [{"mark_id": 2, "description": "AGV"}], "priority_assessment": "gears",
        "resource_distribution": [], "commands": [{"robot": "navigation", "task": "docking",
        "instruction": "bring gears", "roi_id": 2}], "roi_ids": [2]});
    let fine = json!({"action": "dock", "target_mark_id": 2,
        "parameters": {"resources": [], "destination_mark_id": null, "note": ""}});
    let server = ScriptedServer::start(vec![Scripted::content_json(&coarse), Scripted::content_json(&fine)]);
    let base = CoarseToFinePlanner::spec().default_params().with("task", TASK).with("model", "vlm");
    let record = base
        .clone()
        .with("endpoint", server.url().as_str())
        .with("api_key_env", VAR)
        .with("mode", "record")
        .with("cassette", cassette.to_str().unwrap());
    let mut recorded = RecordingEmitter::default();
    plan_once(&record, &mut recorded);
    assert_eq!(server.requests().len(), 2);
    assert_eq!(server.requests()[0].header("authorization"), Some(format!("Bearer {KEY}").as_str()));
    drop(server);

    // mode auto with only a cassette: replay, no endpoint, no key needed.
    let replay = base.with("cassette", cassette.to_str().unwrap());
    let mut replayed = RecordingEmitter::default();
    plan_once(&replay, &mut replayed);
    let (first, again) = (plans(&recorded), plans(&replayed));
    assert_eq!(first.len(), 1);
    assert_eq!(first[0].status, PlanStatus::Grounded);
    assert_eq!(again[0].steps, first[0].steps, "the replayed session gives the same plan");
    assert!(again[0].planner.contains("replaying"), "{}", again[0].planner);

    let mut outputs: Vec<String> = vec![std::fs::read_to_string(&cassette).unwrap()];
    for rec in [&recorded, &replayed] {
        outputs.extend(rec.log_lines().iter().map(|l| l.to_string()));
        outputs.extend(rec.sent.iter().map(|(_, m)| String::from_utf8_lossy(m.bytes()).into_owned()));
    }
    for (i, text) in outputs.iter().enumerate() {
        assert!(!text.contains(KEY), "output {i} leaks the key: {text}");
    }
}
