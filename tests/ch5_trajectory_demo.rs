//! `graphs/ch5_trajectory_demo.yaml` run end to end on loopback: the bundled hammer-and-nail
//! cloud → geometry → contact pose → trajectory → safety gate → `robot/ur-rtde` playing the
//! checked joint path to `robot/ur-sim`, which runs the sink's program in its interpreter. The
//! graph must end by itself; the simulated arm must end at the checked path's last joints and so
//! where the planned trajectory's last waypoint says (1 mm, 0.5°), read from the RobotState log
//! `io/write-files` keeps (one JSON line per state); and a scene with an obstacle in the
//! hammer's path must stop the trajectory at the gate, so the arm never moves.
//!
//! The simulator listens on free loopback ports picked here (`--set` overrides), so the test
//! neither collides with the Python client test's fixed 30004 nor with a parallel run.

use std::net::TcpListener;
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Event, Executor, NodeEnd, RunReport};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_tests::repo_root;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde_json::Value;

/// How long the arm may take to connect, run the ~4 s trajectory and settle.
const RUN_LIMIT: Duration = Duration::from_secs(90);

/// Three ports that were free a moment ago (bound to port 0, then released).
fn free_ports() -> [u16; 3] {
    let listeners: Vec<TcpListener> = (0..3).map(|_| TcpListener::bind("127.0.0.1:0").unwrap()).collect();
    let ports: Vec<u16> = listeners.iter().map(|l| l.local_addr().unwrap().port()).collect();
    [ports[0], ports[1], ports[2]]
}

enum Seen {
    Stopped(String, NodeEnd),
    Error(String, String),
}

/// Runs the demo graph with `extra` overrides until `until` returns true for what was seen so
/// far (or the limit passes), then stops the graph if it has not ended; says whether it ended by
/// itself.
fn run_demo(record_dir: &Path, extra: &[String], until: impl Fn(&[Seen]) -> bool) -> (RunReport, Vec<Seen>, bool) {
    let [rtde, script, dashboard] = free_ports();
    let mut sets = vec![
        format!("record.dir={}", record_dir.display()),
        format!("log.dir={}", record_dir.display()),
        format!("sim.rtde_port={rtde}"),
        format!("sim.script_port={script}"),
        format!("sim.dashboard_port={dashboard}"),
        format!("arm.rtde_port={rtde}"),
        format!("arm.script_port={script}"),
    ];
    sets.extend(extra.iter().cloned());
    let overrides: Vec<Override> = sets.iter().map(|s| Override::parse(s).unwrap()).collect();
    let registry = builtin_registry();
    let source = GraphSource::read(repo_root().join("graphs/ch5_trajectory_demo.yaml")).unwrap();
    let graph = load_graph(&source, &registry, &overrides).unwrap_or_else(|d| panic!("graph does not check: {d:?}"));
    let nodes = graph.nodes.len();
    let (tx, rx) = mpsc::channel();
    let running = Executor::new(&graph, &registry)
        .on_event(move |event| {
            let seen = match event {
                Event::NodeStopped { node, end } => Seen::Stopped(node.clone(), *end),
                Event::NodeError(e) => Seen::Error(e.node.clone(), e.error.clone()),
                _ => return,
            };
            let _ = tx.send(seen);
        })
        .start()
        .expect("graph starts");
    let deadline = Instant::now() + RUN_LIMIT;
    let mut seen = Vec::new();
    let all_stopped = |seen: &[Seen]| seen.iter().filter(|s| matches!(s, Seen::Stopped(..))).count() == nodes;
    while !until(&seen) && !all_stopped(&seen) {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(s) => seen.push(s),
            Err(_) => break,
        }
    }
    let ended_by_itself = all_stopped(&seen);
    if !ended_by_itself {
        running.request_stop();
    }
    let report = running.wait();
    seen.extend(rx.try_iter());
    (report, seen, ended_by_itself)
}

fn stopped(seen: &[Seen], node: &str) -> Option<NodeEnd> {
    seen.iter().find_map(|s| match s {
        Seen::Stopped(n, end) if n == node => Some(*end),
        _ => None,
    })
}

fn errors(seen: &[Seen]) -> Vec<String> {
    seen.iter()
        .filter_map(|s| match s {
            Seen::Error(n, e) => Some(format!("{n}: {e}")),
            _ => None,
        })
        .collect()
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array().unwrap_or_else(|| panic!("{v} is not an array")).iter().map(|x| x.as_f64().unwrap()).collect()
}

/// The last line of a JSON Lines log.
fn last_line(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() > 10, "{}: one line per state, {} lines", path.display(), lines.len());
    serde_json::from_str(lines[lines.len() - 1]).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_graph_ends_by_itself_with_the_arm_at_the_end_of_the_checked_path() {
    let dir = tempfile::tempdir().unwrap();
    let (report, seen, ended) = run_demo(dir.path(), &[], |seen| !errors(seen).is_empty());
    assert_eq!(errors(&seen), Vec::<String>::new());
    assert!(ended, "the graph ended by itself (the simulator once the arm had gone)");
    assert_eq!(stopped(&seen, "arm"), Some(NodeEnd::Finished), "the sink finished after one trajectory");
    assert_eq!(stopped(&seen, "sim"), Some(NodeEnd::Finished), "the simulator ended when its client left");
    assert_eq!(report.node("safety").map(|n| n.errors), Some(0));

    let planned = read_json(&dir.path().join("planned.json"));
    let waypoints = planned["waypoints"].as_array().unwrap();
    assert!(waypoints.len() > 30, "approach, stroke and retreat: {} waypoints", waypoints.len());
    let checked = read_json(&dir.path().join("checked.json"));
    assert_eq!(checked["waypoint_count"].as_u64(), Some(waypoints.len() as u64));
    assert_eq!(checked["frame_id"], "base");
    // Checked from the arm's measured state, fed back to the gate.
    assert_eq!(checked["start"]["source"], "measured");
    let path = checked["path"].as_array().expect("the checked joint path");
    let end_joints = numbers(&path.last().unwrap()["joints"]);

    let last = last_line(&dir.path().join("state.jsonl"));
    assert_eq!(last["schema"], "cellflow/RobotState");
    let state = &last["data"];
    assert_eq!(state["trajectories_completed"], 1);
    assert_eq!(state["motion"]["state"], "idle");
    assert_eq!(state["trajectory_id"], checked["id"]);
    let joints = numbers(&state["joints"]);
    let worst = joints.iter().zip(&end_joints).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-6, "the arm ends at the checked joints ({worst} rad off)");

    let last = waypoints.last().unwrap();
    let target = Vector3::from_vec(numbers(&last["position"]));
    let q = numbers(&last["orientation_xyzw"]);
    let target_rotation = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
    let tcp = numbers(&state["tcp_pose"]);
    let reached = Vector3::new(tcp[0], tcp[1], tcp[2]);
    let reached_rotation = UnitQuaternion::from_scaled_axis(Vector3::new(tcp[3], tcp[4], tcp[5]));
    let error_mm = (reached - target).norm() * 1000.0;
    let error_deg = reached_rotation.angle_to(&target_rotation).to_degrees();
    assert!(error_mm < 1.0, "the arm is {error_mm:.3} mm from the last waypoint");
    assert!(error_deg < 0.5, "the arm is {error_deg:.3}° off the last waypoint");

    // It really went somewhere: from the home TCP to above the nail, 20 cm away.
    let home = Vector3::new(-0.4869, -0.10915, 0.431859);
    assert!((reached - home).norm() > 0.2, "{reached:?}");
    // The trajectory passes the pre-contact pose the contact-pose node solved.
    let pre = std::fs::read_to_string(dir.path().join("pre_contact.txt")).unwrap();
    let p: Vec<f64> = pre.split_whitespace().skip(1).take(3).map(|v| v.parse().unwrap()).collect();
    let pre_contact = Vector3::new(p[0], p[1], p[2]);
    let on_path = waypoints.iter().any(|w| (Vector3::from_vec(numbers(&w["position"])) - pre_contact).norm() < 1e-6);
    assert!(on_path, "the pre-contact TCP pose {pre_contact:?} is a waypoint");
}

#[test]
fn an_obstacle_in_the_hammer_path_stops_the_trajectory_at_the_gate() {
    let dir = tempfile::tempdir().unwrap();
    // A block on the table right next to the nail head, where the hammer head comes down.
    let scene = dir.path().join("blocked.yaml");
    std::fs::write(
        &scene,
        "objects:\n  - name: block\n    parts:\n      - box: { min: [-0.43, -0.33, 0.10], max: [-0.37, -0.27, 0.20] }\n",
    )
    .unwrap();
    let extra = [format!("safety.scene={}", scene.display())];
    let (_, seen, _) = run_demo(dir.path(), &extra, |seen| !errors(seen).is_empty());
    let errors = errors(&seen);
    assert_eq!(errors.len(), 1, "{errors:?}");
    let error = &errors[0];
    assert!(error.starts_with("safety: trajectory refused at waypoint "), "{error}");
    assert!(error.contains("collides with obstacle `block`"), "{error}");
    assert!(error.contains("link `tool["), "the hammer is what hits it: {error}");
    assert!(!dir.path().join("checked.json").exists(), "nothing passed the gate");
    // The sink never had a trajectory: it was stopped with the graph, not finished.
    assert_ne!(stopped(&seen, "arm"), Some(NodeEnd::Finished));
}
