//! `cellflow supervise` on the bundled sample split over three processes: the stream's end
//! crosses processes and every process ends by itself; the summary shows what crossed each
//! edge between processes (the camera's frames are built in loaned shared memory); SIGTERM to
//! the supervisor leaves no process and no shared-memory file behind.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const GRAPH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../graphs/sample_processes.yaml");
const PATIENCE: Duration = Duration::from_secs(60);

fn leftover_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|name| name.starts_with(prefix) && !name.ends_with(".global_mgmt"))
        .collect()
}

fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// The row of edge `edge` in the summary's table of edges across processes:
/// (sent, dropped, loaned, copied, reports).
fn crossing_row(stderr: &str, edge: &str) -> [u64; 5] {
    let table = stderr.split("edges across processes").nth(1).unwrap_or_else(|| panic!("no edge table: {stderr}"));
    let row = table.lines().find(|l| l.trim_start().starts_with(edge)).unwrap_or_else(|| panic!("no row {edge}"));
    let numbers: Vec<u64> = row.split_whitespace().rev().take(5).map(|n| n.parse().expect("a count")).collect();
    [numbers[4], numbers[3], numbers[2], numbers[1], numbers[0]]
}

fn count_files(dir: &Path) -> usize {
    std::fs::read_dir(dir).map(|entries| entries.count()).unwrap_or(0)
}

#[test]
fn a_graph_in_three_processes_runs_to_its_end() {
    let out = tempfile::tempdir().expect("temp dir");
    let prefix = format!("cft_cli_end_{}_", std::process::id());
    let output = Command::new(env!("CARGO_BIN_EXE_cellflow"))
        .args(["supervise", GRAPH, "--set", "camera.fps=0", "--shm-prefix", &prefix])
        .arg("--set")
        .arg(format!("save.dir={}", out.path().display()))
        .output()
        .expect("cellflow runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("every process has ended"), "{stderr}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(stdout.lines().filter(|l| l.starts_with("print: #")).count(), 10, "{stdout}");
    assert_eq!(count_files(&out.path().join("rgbd/colour")), 10, "every frame crossed two processes");
    assert_eq!(leftover_files(&prefix), Vec::<String>::new());
    // camera/replay builds its frames in loans: the camera's edge published every one without a
    // copy. Each sender ended by itself, so each edge has one report.
    assert_eq!(crossing_row(&stderr, "camera.rgbd-print.in"), [10, 0, 10, 0, 1], "{stderr}");
    let [sent, dropped, loaned, copied, reports] = crossing_row(&stderr, "print.out-save.rgbd");
    assert_eq!((sent, dropped, loaned + copied, reports), (10, 0, 10, 1), "{stderr}");
}

#[test]
fn the_json_summary_counts_every_edge_across_processes() {
    let out = tempfile::tempdir().expect("temp dir");
    let prefix = format!("cft_cli_json_{}_", std::process::id());
    let output = Command::new(env!("CARGO_BIN_EXE_cellflow"))
        .args(["supervise", GRAPH, "--json", "--set", "camera.fps=0", "--shm-prefix", &prefix])
        .arg("--set")
        .arg(format!("save.dir={}", out.path().display()))
        .output()
        .expect("cellflow runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let summary: serde_json::Value = stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find_map(|v| v.get("summary").cloned())
        .unwrap_or_else(|| panic!("no summary object: {stdout}"));
    let edges = summary["crossing_edges"].as_array().unwrap_or_else(|| panic!("no crossing_edges: {summary}"));
    let names: Vec<&str> = edges.iter().filter_map(|e| e["edge"].as_str()).collect();
    assert_eq!(names, ["camera.rgbd-print.in", "print.out-save.rgbd"]);
    let camera = &edges[0];
    assert_eq!((&camera["from_process"], &camera["to_process"]), (&"camera".into(), &"viewer".into()));
    let counts: Vec<u64> = ["sent", "dropped", "loaned", "copied", "lives_reported"]
        .iter()
        .map(|key| camera[key].as_u64().unwrap_or_else(|| panic!("{key} of {camera}")))
        .collect();
    assert_eq!(counts, [10, 0, 10, 0, 1], "{camera}");
    assert_eq!(leftover_files(&prefix), Vec::<String>::new());
}

#[test]
fn cellflow_run_supervises_a_graph_with_process_groups() {
    let out = tempfile::tempdir().expect("temp dir");
    let output = Command::new(env!("CARGO_BIN_EXE_cellflow"))
        .args(["run", GRAPH, "--set", "camera.fps=0"])
        .arg("--set")
        .arg(format!("save.dir={}", out.path().display()))
        .output()
        .expect("cellflow runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("in 3 processes") && stderr.contains("every process has ended"), "{stderr}");
    assert_eq!(count_files(&out.path().join("rgbd/colour")), 10);
}

#[test]
fn sigterm_to_the_supervisor_stops_every_process_and_cleans_shared_memory() {
    let out = tempfile::tempdir().expect("temp dir");
    let prefix = format!("cft_cli_term_{}_", std::process::id());
    let mut supervisor = Command::new(env!("CARGO_BIN_EXE_cellflow"))
        .args(["supervise", GRAPH, "--set", "camera.fps=2", "--shm-prefix", &prefix])
        .arg("--set")
        .arg(format!("save.dir={}", out.path().display()))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cellflow runs");
    let (line_tx, line_rx) = mpsc::channel::<String>();
    let stderr = supervisor.stderr.take().expect("stderr");
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = line_tx.send(line);
        }
    });
    let deadline = Instant::now() + PATIENCE;
    let mut pids = Vec::new();
    let mut transcript = Vec::new();
    while pids.len() < 3 {
        let line = line_rx.recv_timeout(deadline - Instant::now()).expect("three processes start");
        if let Some(pid) = line.split("running, pid ").nth(1).and_then(|rest| rest.split(';').next()) {
            pids.push(pid.trim().parse::<u32>().expect("a pid"));
        }
        transcript.push(line);
    }
    while count_files(&out.path().join("rgbd/colour")) == 0 {
        assert!(Instant::now() < deadline, "no frame reached the writer: {transcript:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
    let sent = Command::new("kill").args(["-TERM", &supervisor.id().to_string()]).status().expect("kill(1)");
    assert!(sent.success());
    let status = supervisor.wait().expect("the supervisor ends");
    reader.join().expect("reader");
    transcript.extend(line_rx.try_iter());
    assert!(status.success(), "{status}: {transcript:?}");
    assert!(transcript.iter().any(|l| l == "stopped"), "{transcript:?}");
    assert!(pids.iter().all(|&pid| !alive(pid)), "a child outlived the supervisor");
    assert_eq!(leftover_files(&prefix), Vec::<String>::new());
}
