//! How a graph starts and ends: it ends by itself when its finite sources are done and every
//! queue has drained; a stop request ends an endless graph; a node stuck past the grace period
//! is abandoned; a node that cannot be built stops the start before anything runs.

mod executor_support;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cellflow_api::{Params, QueuePolicy};
use cellflow_engine::executor::{Event, Executor, NodeEnd, NodeStartError, NodeState, Outcome, StartError, StopCause};
use executor_support::{GraphBuilder, Seen, collect_until, gate, probe, received_by, registry};

#[test]
fn a_graph_ends_when_its_finite_sources_are_done_and_queues_drained() {
    const COUNT: u64 = 100;
    let seen = probe("ends");
    let graph = GraphBuilder::new("ends")
        .node("a", "test/count", Params::new().with("count", COUNT as i64))
        .node("b", "test/count", Params::new().with("count", 7i64))
        .node("pass", "test/pass", Params::new())
        .input("in", "a.out", 2, QueuePolicy::Block)
        .node("sink", "test/collect", Params::new().with("probe", "ends"))
        .input("from_pass", "pass.out", 2, QueuePolicy::Block)
        .input("from_b", "b.out", 2, QueuePolicy::Block)
        .build();
    let registry = registry();
    let events = Arc::new(Mutex::new(Vec::new()));
    let sink_events = events.clone();
    let report = Executor::new(&graph, &registry)
        .on_event(move |e| sink_events.lock().unwrap().push(e.clone()))
        .start()
        .expect("graph starts")
        .wait();

    assert_eq!(report.outcome, Outcome::Completed);
    let seen = collect_until(&seen, |s| matches!(s, Seen::Stopped { .. }));
    assert_eq!(received_by(&seen, "sink").len() as u64, COUNT + 7, "every message was drained before the end");
    for node in &report.nodes {
        assert_eq!(node.state, NodeState::Finished, "node `{}`", node.id);
    }
    let sink = report.node("sink").expect("sink");
    assert_eq!(
        sink.inputs.iter().map(|i| (i.name.as_str(), i.received)).collect::<Vec<_>>(),
        [("from_pass", COUNT), ("from_b", 7)]
    );
    assert_eq!(report.node("a").expect("a").progress.map(|p| (p.done, p.total)), Some((COUNT, Some(COUNT))));
    let stopped: Vec<String> = events
        .lock()
        .unwrap()
        .iter()
        .filter_map(|e| match e {
            Event::NodeStopped { node, end: NodeEnd::Finished } => Some(node.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(stopped.len(), 4, "one stop event per node: {stopped:?}");
}

#[test]
fn a_stop_request_ends_an_endless_graph_and_its_queues_drain() {
    let seen = probe("endless");
    let graph = GraphBuilder::new("endless")
        .node("camera", "test/count", Params::new().with("count", -1i64).with("period_us", 200i64))
        .node("sink", "test/collect", Params::new().with("probe", "endless"))
        .input("in", "camera.out", 8, QueuePolicy::Block)
        .build();
    let registry = registry();
    let running = Executor::new(&graph, &registry).start().expect("graph starts");
    collect_until(&seen, |s| matches!(s, Seen::Received { seq: 5, .. }));
    let stop = running.stop_handle();
    stop.request_stop();
    let report = running.wait();
    assert_eq!(report.outcome, Outcome::Stopped);
    let camera = report.node("camera").expect("camera");
    let sink = report.node("sink").expect("sink");
    assert_eq!(camera.state, NodeState::Stopped);
    assert_eq!(sink.state, NodeState::Finished, "the sink drained its queue and ended by itself");
    assert_eq!(sink.messages_in, camera.messages_out, "nothing queued was lost");
    assert!(report.unresponsive.is_empty());
}

#[test]
fn a_node_stuck_past_the_grace_period_is_abandoned_and_the_run_still_returns() {
    let seen = probe("stuck");
    let hold = gate("stuck");
    let graph = GraphBuilder::new("stuck")
        .node("camera", "test/count", Params::new().with("count", -1i64))
        .node("pass", "test/pass", Params::new())
        .input("in", "camera.out", 2, QueuePolicy::Block)
        .node("stuck", "test/collect", Params::new().with("probe", "stuck").with("gate", "stuck"))
        .input("in", "pass.out", 2, QueuePolicy::Block)
        .build();
    let registry = registry();
    let events = Arc::new(Mutex::new(Vec::new()));
    let sink_events = events.clone();
    let running = Executor::new(&graph, &registry)
        .grace_period(Duration::from_millis(100))
        .on_event(move |e| sink_events.lock().unwrap().push(e.clone()))
        .start()
        .expect("graph starts");
    collect_until(&seen, |s| matches!(s, Seen::Received { .. }));
    // Wait until the pipeline is saturated. Once the camera has sent 6 messages, `pass` has taken
    // at least 4 out of its queue (depth 2); `stuck` holds one and its queue (depth 2) is full, so
    // `pass` is blocked sending the 4th.
    let stats = running.stats();
    let saturated = Instant::now();
    while stats.snapshot().nodes[0].messages_out < 6 {
        assert!(saturated.elapsed() < Duration::from_secs(10), "the pipeline never filled up");
        std::thread::sleep(Duration::from_millis(1));
    }
    let stop_at = Instant::now();
    running.request_stop();
    let report = running.wait();
    let waited = stop_at.elapsed();
    drop(hold);

    assert_eq!(report.outcome, Outcome::Stopped);
    assert_eq!(report.unresponsive, ["stuck"], "the gated sink never returned from on_input");
    assert_eq!(report.node("pass").expect("pass").state, NodeState::Abandoned, "its send was interrupted");
    assert!(waited < Duration::from_secs(8), "wait() must be bounded, took {waited:?}");
    let events = events.lock().unwrap();
    assert!(events.iter().any(|e| matches!(e, Event::StopRequested { cause: StopCause::Request })));
    assert!(
        events
            .iter()
            .any(|e| matches!(e, Event::GracePeriodOver { unfinished } if unfinished.contains(&"stuck".to_string())))
    );
}

#[test]
fn a_constructor_that_panics_is_reported_with_its_node_and_nothing_starts() {
    let seen = probe("panic-build");
    let graph = GraphBuilder::new("panic-build")
        .node("ok", "test/count", Params::new().with("probe", "panic-build"))
        .node("detector", "test/pass", Params::new().with("mode", "panic-in-new"))
        .input("in", "ok.out", 2, QueuePolicy::Block)
        .node("sink", "test/collect", Params::new().with("probe", "panic-build"))
        .input("in", "detector.out", 2, QueuePolicy::Block)
        .build();
    let registry = registry();
    let Err(StartError::Nodes(failures)) = Executor::new(&graph, &registry).start() else {
        panic!("the start must fail");
    };
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(
        matches!(&failures[0], NodeStartError::BuildPanicked { node, op, panic }
            if node == "detector" && op == "test/pass" && panic == "test/pass was told to panic while it was built"),
        "{failures:?}"
    );
    let text = StartError::Nodes(failures).to_string();
    assert_eq!(
        text,
        "node `detector` (test/pass) panicked while it was built: test/pass was told to panic while it was built"
    );
    assert!(seen.try_recv().is_err(), "no node ran");
}

#[test]
fn a_node_that_cannot_be_built_is_named_and_nothing_starts() {
    let seen = probe("no-build");
    let graph = GraphBuilder::new("no-build")
        .node("ok", "test/count", Params::new().with("probe", "no-build"))
        .node("camera", "test/count", Params::new().with("fail_build", true))
        .node("sink", "test/collect", Params::new())
        .input("a", "ok.out", 2, QueuePolicy::Block)
        .input("b", "camera.out", 2, QueuePolicy::Block)
        .node("ghost", "test/nothing", Params::new())
        .build();
    let registry = registry();
    let Err(StartError::Nodes(failures)) = Executor::new(&graph, &registry).start() else {
        panic!("the start must fail");
    };
    let named: Vec<&str> = failures.iter().map(|f| f.node()).collect();
    assert_eq!(named, ["camera", "ghost"]);
    assert!(matches!(&failures[0], NodeStartError::Build { op, .. } if op == "test/count"));
    let text = StartError::Nodes(failures).to_string();
    assert!(text.contains("node `camera` (test/count): opening data/missing: no such file"), "{text}");
    assert!(text.contains("operator `test/nothing` is not registered"), "{text}");
    assert!(seen.try_recv().is_err(), "no node ran");
}

#[test]
fn stage_progress_reaches_events_and_snapshots_and_logs_carry_no_second_prefix() {
    let graph = GraphBuilder::new("stages").node("fragments", "test/stages", Params::new()).build();
    let registry = registry();
    let events = Arc::new(Mutex::new(Vec::new()));
    let sink = events.clone();
    let report = Executor::new(&graph, &registry)
        .on_event(move |e| sink.lock().unwrap().push(e.clone()))
        .start()
        .expect("starts")
        .wait();
    let events = events.lock().unwrap();
    let logs: Vec<&str> = events
        .iter()
        .filter_map(|e| match e {
            Event::Log { node, text, .. } if node == "fragments" => Some(text.as_str()),
            _ => None,
        })
        .collect();
    assert_eq!(logs, ["prefixed by the operator", "plain"]);
    let stages: Vec<(String, u64, Option<u64>)> = events
        .iter()
        .filter_map(|e| match e {
            Event::StageProgress { node, stage, done, total } if node == "fragments" => {
                Some((stage.clone(), *done, *total))
            }
            _ => None,
        })
        .collect();
    assert_eq!(stages, (0..=3).map(|d| ("loop closures".to_string(), d, Some(3))).collect::<Vec<_>>());
    let node = report.node("fragments").expect("reported");
    assert_eq!(node.stage.as_ref().map(|s| s.to_string()).as_deref(), Some("loop closures 3/3"));
    assert_eq!(node.progress, None, "a stage is not a source's progress");
}
