//! With no endpoint and no cassette the `planner` node plans with the offline planner and says
//! so; `plan/offline` does the same as a node of its own. Neither opens a connection.

use cellflow_api::harness::RecordingEmitter;
use cellflow_api::schemas::{Encoding, Image, Mark, MarkSet, MessageBuf, StructuredView, ViewTransform};
use cellflow_api::{InitContext, Input, Operator};
use cellflow_plan::ops::coarse_to_fine::CoarseToFinePlanner;
use cellflow_plan::ops::offline::Offline;
use cellflow_plan::plan::{PLAN, Plan, PlanStatus, Skill};

const TASK: &str = "The gear tray is empty: replenish the gears and resume the assembly.";

fn view(parent: Option<u32>, classes: &[&str]) -> MarkSet {
    MarkSet {
        source_id: "sim".into(),
        timestamp_ns: 4,
        image_width: 10 * classes.len() as u32,
        image_height: 10,
        parent_mark_id: parent,
        parent_from_view: ViewTransform::IDENTITY,
        marks: classes
            .iter()
            .enumerate()
            .map(|(i, class)| {
                let i = i as u32;
                Mark {
                    id: i + 1,
                    mask_index: i,
                    level: 4,
                    area: 50,
                    bbox: [10 * i, 0, 10 * i + 10, 10],
                    centroid: [10.0 * i as f32 + 4.5, 4.5],
                    label_point: [10 * i + 4, 4],
                    class: Some((class.to_string(), 0.7)),
                }
            })
            .collect(),
    }
}

fn image(marks: &MarkSet) -> MessageBuf {
    let len = (marks.image_width * marks.image_height * 3) as usize;
    Image::new(marks.image_width, marks.image_height, Encoding::Rgb8).build_from(&vec![0; len]).unwrap()
}

fn views() -> (MarkSet, Vec<MarkSet>) {
    (
        view(None, &["robot arm", "agv", "gear tray"]),
        vec![view(Some(1), &["table", "gear"]), view(Some(2), &["floor", "gear tray"])],
    )
}

fn decode(rec: &RecordingEmitter, port: usize) -> Vec<Plan> {
    rec.sent_on(port).map(|m| StructuredView::parse(m).unwrap().decode(PLAN).unwrap()).collect()
}

#[test]
fn the_planner_node_without_an_endpoint_uses_the_offline_planner_and_says_so() {
    let spec = CoarseToFinePlanner::spec();
    let params = spec.default_params().with("task", TASK);
    let mut node = CoarseToFinePlanner::new(&params, &InitContext::new("planner")).map_err(|e| e.to_string()).unwrap();
    let mut rec = RecordingEmitter::default();
    let (global, fine) = views();
    let mut send = |port: &str, message: MessageBuf| {
        node.on_input(Input { port, index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap()
    };
    send("global_image", image(&global));
    send("global_marks", global.build().unwrap());
    for marks in &fine {
        send("fine_image", image(marks));
        send("fine_marks", marks.build().unwrap());
    }
    node.on_stop(&mut rec.outputs(&spec)).unwrap();
    let plans = decode(&rec, 0);
    assert_eq!(plans.len(), 1, "logs: {:?}", rec.log_lines());
    assert_eq!(plans[0].status, PlanStatus::Grounded);
    assert!(plans[0].planner.starts_with("offline"), "{}", plans[0].planner);
    let skills: Vec<Skill> = plans[0].steps.iter().map(|s| s.skill).collect();
    assert_eq!(skills, vec![Skill::Replenish, Skill::Assemble]);
    assert!(
        rec.log_lines().iter().any(|l| l.contains("offline") && l.contains("no endpoint")),
        "{:?}",
        rec.log_lines()
    );
}

#[test]
fn plan_offline_plans_when_the_views_are_in_and_refuses_what_it_cannot_match() {
    let spec = Offline::spec();
    let params = spec.default_params().with("task", TASK).with("fine_views", 2i64);
    let mut node = Offline::new(&params, &InitContext::new("offline")).map_err(|e| e.to_string()).unwrap();
    let mut rec = RecordingEmitter::default();
    let (global, fine) = views();
    for (port, marks) in [("global_marks", &global), ("fine_marks", &fine[0]), ("fine_marks", &fine[1])] {
        let message = marks.build().unwrap();
        node.on_input(Input { port, index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap();
    }
    let plans = decode(&rec, 0);
    assert_eq!(plans.len(), 1, "planned as soon as both views arrived");
    assert_eq!(plans[0].roi_ids, vec![2, 1]);
    assert!(rec.log_lines()[0].contains("offline planner"), "{:?}", rec.log_lines());

    let params = spec.default_params().with("task", "weld the frame");
    let mut node = Offline::new(&params, &InitContext::new("offline")).map_err(|e| e.to_string()).unwrap();
    let mut rec = RecordingEmitter::default();
    for (port, marks) in [("global_marks", &global), ("fine_marks", &fine[0])] {
        let message = marks.build().unwrap();
        node.on_input(Input { port, index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap();
    }
    node.on_stop(&mut rec.outputs(&spec)).unwrap();
    assert_eq!(rec.sent_on(0).count(), 0, "a refused plan never leaves on `plan`");
    assert_eq!(decode(&rec, 1)[0].status, PlanStatus::Refused);
}

/// A label image per fine view: `hole` makes the label point of mark `hole` a pixel outside
/// its mask (labelled 0).
fn labels(marks: &MarkSet, hole: Option<u32>) -> MessageBuf {
    let (w, h) = (marks.image_width, marks.image_height);
    let mut ids = vec![0u16; (w * h) as usize];
    for mark in &marks.marks {
        let [x0, y0, x1, y1] = mark.bbox;
        for y in y0..y1 {
            for x in x0..x1 {
                ids[(y * w + x) as usize] = mark.id as u16;
            }
        }
        if hole == Some(mark.id) {
            let [x, y] = mark.label_point;
            ids[(y * w + x) as usize] = 0;
        }
    }
    let bytes: Vec<u8> = ids.iter().flat_map(|v| v.to_ne_bytes()).collect();
    Image::new(w, h, Encoding::Label16).build_from(&bytes).unwrap()
}

fn plan_with_labels(hole: Option<u32>) -> (Vec<Plan>, Vec<Plan>) {
    let spec = CoarseToFinePlanner::spec();
    let params = spec.default_params().with("task", TASK);
    let ctx = InitContext {
        node_id: "planner".into(),
        input_names: ["global_image", "global_marks", "fine_image", "fine_marks", "fine_labels"]
            .map(String::from)
            .to_vec(),
    };
    let mut node = CoarseToFinePlanner::new(&params, &ctx).map_err(|e| e.to_string()).unwrap();
    let mut rec = RecordingEmitter::default();
    let (global, fine) = views();
    let mut send = |port: &str, message: MessageBuf| {
        node.on_input(Input { port, index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap()
    };
    send("global_image", image(&global));
    send("global_marks", global.build().unwrap());
    for marks in &fine {
        send("fine_image", image(marks));
        send("fine_marks", marks.build().unwrap());
        send("fine_labels", labels(marks, hole));
    }
    node.on_stop(&mut rec.outputs(&spec)).unwrap();
    (decode(&rec, 0), decode(&rec, 1))
}

#[test]
fn with_label_images_every_target_is_checked_inside_its_mask() {
    let (grounded, refused) = plan_with_labels(None);
    assert_eq!((grounded.len(), refused.len()), (1, 0));
    // Mark 2 of each fine view is the target (gear, gear tray); make its label point a hole.
    let (grounded, refused) = plan_with_labels(Some(2));
    assert_eq!((grounded.len(), refused.len()), (0, 1));
    let reason = &refused[0].refusals[0].reasons[0];
    assert!(reason.contains("not inside the mask"), "{reason}");
}

#[test]
fn with_global_depth_and_a_pose_targets_get_a_world_point() {
    use cellflow_api::schemas::{Intrinsics, RgbdFrame};
    let spec = CoarseToFinePlanner::spec();
    let params = spec.default_params().with("task", TASK);
    let mut node = CoarseToFinePlanner::new(&params, &InitContext::new("planner")).map_err(|e| e.to_string()).unwrap();
    let mut rec = RecordingEmitter::default();
    let (global, fine) = views();
    let k =
        Intrinsics { width: global.image_width, height: global.image_height, fx: 20.0, fy: 20.0, cx: 15.0, cy: 5.0 };
    let n = (k.width * k.height) as usize;
    let depth: Vec<u8> = vec![1500u16; n].iter().flat_map(|v| v.to_ne_bytes()).collect();
    let frame = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 1000.0)
        .world_from_camera(Some(nalgebra::Isometry3::identity()))
        .build_from(&vec![0; n * 3], &depth, None)
        .unwrap();
    let mut send = |port: &str, message: MessageBuf| {
        node.on_input(Input { port, index: 0, message: &message }, &mut rec.outputs(&spec)).unwrap()
    };
    send("global_depth", frame);
    send("global_image", image(&global));
    send("global_marks", global.build().unwrap());
    for marks in &fine {
        send("fine_image", image(marks));
        send("fine_marks", marks.build().unwrap());
    }
    node.on_stop(&mut rec.outputs(&spec)).unwrap();
    let plan = &decode(&rec, 0)[0];
    for step in &plan.steps {
        let [x, _, z] = step.target.point.expect("depth everywhere: every target has a point");
        assert!((z - 1.5).abs() < 1e-9, "{z}");
        let expected_x = (step.target.image_pixel[0] - 0.5 - 15.0) * 1.5 / 20.0;
        assert!((x - expected_x).abs() < 1e-9);
    }
    assert!(rec.log_lines().iter().any(|l| l.contains("2 plan targets got a 3-D point")), "{:?}", rec.log_lines());
}
