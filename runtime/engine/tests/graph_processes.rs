//! A graph file with `process:` groups, run as three OS processes under the supervisor: each
//! process runs its share of the graph (`Partition::share_of`) with the executor, crossing
//! edges go through shared memory, 6 MiB frames are checked byte by byte on arrival. The
//! producers build their frames in loaned shared memory (`Outputs::loan`), and the crossing
//! edges count zero copies. A node that panics on its 10th message takes its process down,
//! `restart: on-failure` brings it back, and the other processes keep running. A `block` send
//! to a consumer that never reads is ended by the in-process stop, not by SIGKILL.
//!
//! The group processes are this test binary again (the ignored test `child_group`); each
//! writes its run report to `report-<process>.json` next to the graph file.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cellflow_api::{
    InitContext, Input, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType, ParamValue,
    Params, PortSpec, PortType, Registry, SourceState,
};
use cellflow_engine::group_process::{EXIT_NODE_PANICKED, GroupProcess};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::model::Graph;
use cellflow_engine::partition::{Partition, RunBinding};
use cellflow_engine::shm::{InstanceId, ShmDomain};
use cellflow_engine::supervisor::{ExitReason, ProcessSpec, RunningSupervisor, Supervisor};
use cellflow_schemas::{Encoding, Image, ImageView, MessageBuf, type_names};

mod process_support;
use process_support::*;

const WIDTH: u32 = 2048;
const HEIGHT: u32 = 1024;

/// The pixel pattern of frame `sequence` as the camera makes it; it repeats every 256 bytes,
/// so that a debug build writes and checks 6 MiB quickly.
fn block(sequence: u64) -> [u8; 256] {
    std::array::from_fn(|k| (k as u64).wrapping_mul(13).wrapping_add(sequence) as u8)
}

/// The pattern of frame `sequence` after the relay: every bit of the camera's flipped.
fn relayed_block(sequence: u64) -> [u8; 256] {
    block(sequence).map(|b| !b)
}

/// Builds a 6 MiB frame filled with `pattern` in memory loaned for output `port`, and sends it.
fn send_frame(out: &mut Outputs<'_>, port: &str, sequence: u64, pattern: &[u8; 256]) -> Result<(), OperatorError> {
    let image = Image::new(WIDTH, HEIGHT, Encoding::Rgb8).timestamp_ns(sequence);
    let mut buffer = out.loan(port, image.layout()?.total_len())?;
    image.build_in(buffer.bytes_mut(), |pixels| {
        pixels.chunks_mut(256).for_each(|chunk| chunk.copy_from_slice(&pattern[..chunk.len()]))
    })?;
    out.send_loan(port, buffer)?;
    Ok(())
}

/// Checks every byte of a frame against `pattern(sequence)`; returns the sequence number.
fn check_frame(message: &MessageBuf, pattern: fn(u64) -> [u8; 256]) -> Result<u64, OperatorError> {
    let view = ImageView::parse(message)?;
    let expected = pattern(view.timestamp_ns);
    let pixels = view.image.bytes();
    let intact = pixels.len() == (WIDTH * HEIGHT * 3) as usize
        && pixels.chunks(256).all(|chunk| chunk == &expected[..chunk.len()]);
    if !intact {
        return Err(OperatorError::BadInput(format!("frame {} arrived damaged", view.timestamp_ns)));
    }
    Ok(view.timestamp_ns)
}

/// Emits 6 MiB RGB frames, one every `period_ms`, for at most a minute.
struct Frames {
    period: Duration,
    sequence: u64,
    started: Instant,
}

impl Operator for Frames {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/frames", OperatorKind::Source, "6 MiB frames with a checkable pattern")
            .output(PortSpec::new("image", PortType::Named(type_names::IMAGE), "frames"))
            .param(ParamSpec::with_default("period_ms", ParamType::Int { min: Some(1), max: None }, 30i64, "ms"))
    }
    fn new(params: &Params, _: &InitContext) -> Result<Frames, OperatorError> {
        let period = Duration::from_millis(params.i64("period_ms")? as u64);
        Ok(Frames { period, sequence: 0, started: Instant::now() })
    }
    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if self.started.elapsed() > Duration::from_secs(60) {
            return Ok(SourceState::Done);
        }
        send_frame(out, "image", self.sequence, &block(self.sequence))?;
        self.sequence += 1;
        out.sleep(self.period);
        Ok(SourceState::Continue)
    }
}

/// Checks every byte of each camera frame and sends the frame on with every bit flipped, built
/// in a loan; panics on its `panic_at`-th message if `marker` does not exist yet (and creates
/// it, holding the sequence number of the frame it panicked on), so only its first life
/// crashes. With `progress` set, writes the number of the message it is about to send there
/// first.
struct Relay {
    handled: i64,
    panic_at: i64,
    marker: PathBuf,
    progress: Option<PathBuf>,
}

impl Operator for Relay {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/relay", OperatorKind::Transform, "checks, flips, panics once on demand")
            .input(PortSpec::new("in", PortType::Named(type_names::IMAGE), "camera frames"))
            .output(PortSpec::new("out", PortType::Named(type_names::IMAGE), "flipped frames"))
            .param(ParamSpec::with_default("panic_at", ParamType::Int { min: Some(0), max: None }, 0i64, "0: never"))
            .param(ParamSpec::with_default("marker", ParamType::String, "", "file that says it crashed"))
            .param(ParamSpec::with_default("progress", ParamType::String, "", "file of the message being sent"))
    }
    fn new(params: &Params, _: &InitContext) -> Result<Relay, OperatorError> {
        let progress = Some(params.str("progress")?).filter(|p| !p.is_empty()).map(PathBuf::from);
        Ok(Relay {
            handled: 0,
            panic_at: params.i64("panic_at")?,
            marker: PathBuf::from(params.str("marker")?),
            progress,
        })
    }
    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.handled += 1;
        let sequence = check_frame(input.message, block)?;
        if self.handled == self.panic_at && !self.marker.exists() {
            let text = sequence.to_string();
            std::fs::write(&self.marker, text).map_err(|e| OperatorError::BadInput(e.to_string()))?;
            panic!("relay: told to panic on message {} (frame {sequence})", self.panic_at);
        }
        if let Some(progress) = &self.progress {
            std::fs::write(progress, self.handled.to_string()).map_err(|e| OperatorError::io("progress", e))?;
        }
        send_frame(out, "out", sequence, &relayed_block(sequence))
    }
}

/// Checks every byte of each relayed frame and appends its sequence number to `log`.
struct CheckSink {
    log: std::fs::File,
}

impl Operator for CheckSink {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/check-sink", OperatorKind::Sink, "checks frames, logs their numbers")
            .input(PortSpec::new("in", PortType::Named(type_names::IMAGE), "frames"))
            .param(ParamSpec::required("log", ParamType::String, "log file"))
    }
    fn new(params: &Params, _: &InitContext) -> Result<CheckSink, OperatorError> {
        let log = std::fs::File::create(params.str("log")?).map_err(|e| OperatorError::BadInput(e.to_string()))?;
        Ok(CheckSink { log })
    }
    fn on_input(&mut self, input: Input<'_>, _: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let sequence = check_frame(input.message, relayed_block)?;
        writeln!(self.log, "{sequence}")
            .and_then(|()| self.log.flush())
            .map_err(|e| OperatorError::BadInput(e.to_string()))
    }
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    registry.register::<Frames>().register::<Relay>().register::<CheckSink>();
    registry
}

/// The three-process graph; `sink_policy` is the queue policy of the edge into the sink.
fn write_graph(dir: &Path, panic_at: u64, sink_policy: &str) -> PathBuf {
    let marker = dir.join("relay-crashed");
    let log = dir.join("sink.log");
    let text = format!(
        "graph: three-processes
nodes:
  camera:
    op: test/frames
    params: {{ period_ms: 30 }}
    process: camera
  relay:
    op: test/relay
    inputs: {{ in: {{ from: camera.image, queue: 2, policy: drop-oldest }} }}
    params: {{ panic_at: {panic_at}, marker: \"{}\" }}
    process: relay
    restart: {{ policy: on-failure, max_restarts: 3, backoff_ms: 50 }}
  sink:
    op: test/check-sink
    inputs: {{ in: {{ from: relay.out, queue: 2, policy: {sink_policy} }} }}
    params: {{ log: \"{}\" }}
    process: sink
",
        marker.display(),
        log.display()
    );
    let path = dir.join("graph.yaml");
    std::fs::write(&path, text).expect("graph file");
    path
}

/// A camera and a relay in process `producer`; the relay sends to process `consumer` with
/// `block` and a queue of one. The test runs a process there that never reads.
fn write_blocked_graph(dir: &Path) -> PathBuf {
    let text = format!(
        "graph: blocked-send
nodes:
  camera:
    op: test/frames
    params: {{ period_ms: 5 }}
    process: producer
  relay:
    op: test/relay
    inputs: {{ in: {{ from: camera.image, queue: 2, policy: block }} }}
    params: {{ progress: \"{}\" }}
    process: producer
  sink:
    op: test/check-sink
    inputs: {{ in: {{ from: relay.out, queue: 1, policy: block }} }}
    params: {{ log: \"{}\" }}
    process: consumer
",
        dir.join("relay-progress").display(),
        dir.join("sink.log").display()
    );
    let path = dir.join("graph.yaml");
    std::fs::write(&path, text).expect("graph file");
    path
}

fn load(path: &Path) -> Graph {
    let source = GraphSource::read(path).expect("graph file");
    load_graph(&source, &registry(), &[]).unwrap_or_else(|d| panic!("graph does not load: {d:?}"))
}

const GRAPH: &str = "CELLFLOW_TEST_GRAPH";
const PROCESS: &str = "CELLFLOW_TEST_PROCESS";
const PREFIX: &str = "CELLFLOW_TEST_PREFIX";
const INSTANCE: &str = "CELLFLOW_TEST_INSTANCE";
/// What the child is, when it is not a group process: `supervisor` or `never-reads`.
const ROLE: &str = "CELLFLOW_TEST_ROLE";
/// The grace period a supervisor process gives its children, in milliseconds.
const SUPERVISOR_GRACE_MS: &str = "CELLFLOW_TEST_SUPERVISOR_GRACE_MS";

static TERMINATE: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigterm(_: libc::c_int) {
    TERMINATE.store(true, Ordering::SeqCst);
}

fn wait_for_sigterm() {
    while !TERMINATE.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Not a test: one group process of the graph, or a supervisor of them, or a consumer that
/// never reads.
#[test]
#[ignore = "runs only as a child process of the graph tests"]
fn child_group() {
    let Ok(graph_path) = std::env::var(GRAPH) else { return };
    let var = |name: &str| std::env::var(name).unwrap_or_else(|_| panic!("{name} is not set"));
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe { libc::signal(libc::SIGTERM, on_sigterm as *const () as libc::sighandler_t) };
    let graph_path = PathBuf::from(graph_path);
    let dir = graph_path.parent().expect("the graph's folder").to_path_buf();
    let graph = load(&graph_path);
    let domain = ShmDomain::new(&var(PREFIX)).expect("prefix");
    let instance = InstanceId::parse(&var(INSTANCE)).expect("instance");
    match std::env::var(ROLE).as_deref() {
        Ok("supervisor") => {
            let grace = Duration::from_millis(var(SUPERVISOR_GRACE_MS).parse().expect("grace in ms"));
            let roles = [("consumer", "never-reads")];
            let supervisor = supervise(&graph_path, &graph, &domain, &instance, grace, &roles);
            wait_for_sigterm();
            supervisor.request_stop();
            let report = supervisor.wait();
            write_json(&dir.join("supervisor-report.json"), &report);
            std::process::exit(0);
        }
        Ok("never-reads") => never_read(&graph, &var(PROCESS), &domain, &instance, &dir),
        _ => {}
    }
    let process = var(PROCESS);
    let binding = RunBinding { prefix: domain.prefix(), instance };
    let group = GroupProcess::new(&graph, &process, &binding, registry()).expect("a share of the graph");
    let outcome = group.run(
        |stop| {
            std::thread::spawn(move || {
                wait_for_sigterm();
                stop.request_stop();
            });
        },
        |_| {},
    );
    let outcome = outcome.expect("runs");
    write_json(&dir.join(format!("report-{process}.json")), &outcome.report);
    std::process::exit(outcome.exit_code());
}

/// Connects to the edge coming into `process` and never takes a message. On SIGTERM it keeps
/// the edge open until the producing process has written its report, so that the producer's
/// blocked send can only end by the producer's own stop.
fn never_read(graph: &Graph, process: &str, domain: &ShmDomain, instance: &InstanceId, dir: &Path) -> ! {
    let partition = Partition::of(graph);
    let crossing = partition.crossings.iter().find(|c| c.to_process == process).expect("an edge into the process");
    let participant = domain.join(instance, process).expect("an iceoryx2 node");
    let receiver = participant.receiver(&crossing.edge, crossing.edge_spec()).expect("the receiving end");
    wait_for_sigterm();
    let producer_report = dir.join(format!("report-{}.json", crossing.from_process));
    while !producer_report.exists() {
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(receiver);
    std::process::exit(0);
}

fn write_json(path: &Path, value: &impl serde::Serialize) {
    let text = serde_json::to_string(value).expect("serialisable");
    // Written aside and renamed, so that a reader never sees half a report.
    let part = path.with_extension("part");
    std::fs::write(&part, text).expect("report file");
    std::fs::rename(&part, path).expect("report file in place");
}

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("JSON")
}

/// The run report that group process `process` wrote when it ended.
fn group_report(dir: &Path, process: &str) -> serde_json::Value {
    read_json(&dir.join(format!("report-{process}.json")))
}

/// Node `node` of a run report.
fn report_node<'a>(report: &'a serde_json::Value, node: &str) -> &'a serde_json::Value {
    let nodes = report["nodes"].as_array().expect("nodes");
    nodes.iter().find(|n| n["id"] == node).unwrap_or_else(|| panic!("no node `{node}` in {report}"))
}

/// The counters of the edge `edge` leaving node `node`, from a run report.
fn outlet_counts(report: &serde_json::Value, node: &str, edge: &str) -> (u64, u64, u64, u64) {
    let outlets = report_node(report, node)["outlets"].as_array().unwrap_or_else(|| panic!("{node} has outlets"));
    let outlet = outlets.iter().find(|o| o["edge"] == edge).unwrap_or_else(|| panic!("no outlet {edge}"));
    let count = |key: &str| outlet[key].as_u64().unwrap_or_else(|| panic!("{key} of {outlet}"));
    (count("sent"), count("dropped"), count("loaned"), count("copied"))
}

/// Starts every group of `graph` under a supervisor in this process; `roles` gives some groups
/// another role of the child (`never-reads`).
fn supervise(
    graph_path: &Path,
    graph: &Graph,
    domain: &ShmDomain,
    instance: &InstanceId,
    grace: Duration,
    roles: &[(&str, &str)],
) -> RunningSupervisor {
    let mut supervisor = Supervisor::new().grace_period(grace).shm_domain(domain.clone());
    for group in Partition::of(graph).groups {
        let role = roles.iter().find(|(name, _)| *name == group.name).map_or("group", |(_, role)| *role).to_string();
        let (graph_path, domain, instance, name) =
            (graph_path.to_path_buf(), domain.clone(), instance.clone(), group.name.clone());
        supervisor = supervisor.process(ProcessSpec {
            name: group.name.clone(),
            command: Box::new(move || {
                let mut command = child(&graph_path, &domain, &instance, &role);
                command.env(PROCESS, &name);
                command
            }),
            restart: group.restart,
        });
    }
    supervisor.start().expect("started")
}

/// This test binary as child `role` of a run of the graph at `graph_path`.
fn child(graph_path: &Path, domain: &ShmDomain, instance: &InstanceId, role: &str) -> Command {
    let mut command = Command::new(std::env::current_exe().expect("test binary"));
    command
        .args(["--exact", "child_group", "--ignored", "--test-threads=1"])
        .env(GRAPH, graph_path)
        .env(PREFIX, domain.prefix())
        .env(INSTANCE, instance.as_str())
        .env(ROLE, role)
        .stdout(std::process::Stdio::null());
    command
}

const GRACE: Duration = Duration::from_secs(2);

#[test]
fn the_partition_bridges_exactly_the_crossing_edges() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut graph = load(&write_graph(dir.path(), 0, "drop-oldest"));
    // An input's `spin_us` travels to the receiving end of its crossing edge.
    let relay_node = graph.nodes.iter_mut().find(|n| n.id == "relay").expect("relay node");
    relay_node.inputs[0].spin = Duration::from_micros(300);
    let partition = Partition::of(&graph);
    let names: Vec<&str> = partition.groups.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["camera", "relay", "sink"]);
    let edges: Vec<&str> = partition.crossings.iter().map(|c| c.edge.as_str()).collect();
    assert_eq!(edges, ["camera.image-relay.in", "relay.out-sink.in"]);
    let binding = RunBinding { prefix: "cft_part_".into(), instance: InstanceId::generate("part") };
    let relay = partition.share_of(&graph, "relay", &binding).expect("relay share");
    let ops: Vec<&str> = relay.nodes.iter().map(|n| n.op.as_str()).collect();
    // The edge going out is no node: it is an outlet of `relay.out`.
    assert_eq!(ops, ["shm/receive", "test/relay"]);
    assert_eq!(partition.crossings[0].edge_spec().spin, Duration::from_micros(300));
    assert_eq!(relay.nodes[0].params.get("spin_us"), Some(&ParamValue::Int(300)));
    let outgoing: Vec<(&str, &str)> =
        partition.outgoing("relay").map(|c| (c.edge.as_str(), c.from_output.as_str())).collect();
    assert_eq!(outgoing, [("relay.out-sink.in", "out")]);
    assert!(partition.share_of(&graph, "nowhere", &binding).is_err());
}

#[test]
fn a_graph_in_three_processes_passes_6mib_frames_built_in_loans_checked_on_arrival() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write_graph(dir.path(), 0, "drop-oldest");
    let graph = load(&path);
    let domain = ShmDomain::new(&format!("cft_graph3_{}_", std::process::id())).expect("prefix");
    let instance = InstanceId::generate(&graph.name);
    let supervisor = supervise(&path, &graph, &domain, &instance, GRACE, &[]);
    let frames = wait_for_frames(dir.path(), 10);
    assert!(frames.windows(2).all(|w| w[0] < w[1]), "{frames:?}");
    assert_eq!(supervisor.status().len(), 3);
    supervisor.request_stop();
    let report = supervisor.wait();
    assert!(report.stopped && report.killed_after_grace.is_empty(), "{report:?}");
    assert_eq!(leftover_files(&domain), Vec::<String>::new());

    // The relay checked every byte of every camera frame it took, the sink every byte of every
    // relayed frame: a damaged one would be a node error.
    let (camera, relay, sink) =
        (group_report(dir.path(), "camera"), group_report(dir.path(), "relay"), group_report(dir.path(), "sink"));
    for (report, node) in [(&relay, "relay"), (&sink, "sink")] {
        assert_eq!(report_node(report, node)["errors"], 0, "{node}: {}", report_node(report, node));
    }
    let checked = report_node(&sink, "sink")["messages_in"].as_u64().expect("a count");
    assert!(checked >= 10, "the sink checked {checked} frames");
    // Both crossing edges: every frame was built in a loaned sample, none was copied.
    for (report, node, edge) in [(&camera, "camera", "camera.image-relay.in"), (&relay, "relay", "relay.out-sink.in")] {
        let (sent, _, loaned, copied) = outlet_counts(report, node, edge);
        assert!(sent >= 10, "{edge}: {sent} sent");
        assert_eq!((loaned, copied), (sent, 0), "{edge}: loaned and copied sends");
    }
}

#[test]
fn a_node_panicking_on_its_10th_message_comes_back_under_on_failure() {
    let dir = tempfile::tempdir().expect("temp dir");
    // `block` into the sink: the relay's first sends wait until the sink's process is connected
    // (it starts at the same time), and no frame is overwritten in the sink's queue, so the
    // sink's log accounts for every frame the relay sent. (With `drop-oldest` the frames sent
    // before the sink was up are lost, as many as the machine's load makes them.)
    let path = write_graph(dir.path(), 10, "block");
    let graph = load(&path);
    let domain = ShmDomain::new(&format!("cft_graphp_{}_", std::process::id())).expect("prefix");
    let instance = InstanceId::generate(&graph.name);
    let supervisor = supervise(&path, &graph, &domain, &instance, GRACE, &[]);
    let (camera, sink) = (pid(&status_of(&supervisor, "camera")), pid(&status_of(&supervisor, "sink")));
    let deadline = Instant::now() + PATIENCE;
    while status_of(&supervisor, "relay").restarts < 1 {
        assert!(Instant::now() < deadline, "the relay never went down: {:?}", supervisor.status());
        std::thread::sleep(Duration::from_millis(10));
    }
    // The first life wrote its report and the marker before it exited, so both are in place
    // now; the second life writes its report only when it stops, at the end of the test.
    let first_life = group_report(dir.path(), "relay");
    let (sent, dropped, _, _) = outlet_counts(&first_life, "relay", "relay.out-sink.in");
    assert_eq!((sent, dropped), (9, 0), "the relay forwarded nine frames before the 10th made it panic");
    let crashed_on: u64 = std::fs::read_to_string(dir.path().join("relay-crashed"))
        .ok()
        .and_then(|text| text.parse().ok())
        .expect("the marker names the frame the relay panicked on");
    // The sink may still be working through frames of the first life: wait until frames of the
    // second life (later camera frames) follow them. iceoryx2 hands out what a gone publisher
    // left in a subscriber's buffer before anything of a new one, so nothing of the first life
    // comes after that.
    let deadline = Instant::now() + PATIENCE;
    let after = loop {
        let log = sink_log(dir.path());
        if log.iter().filter(|&&frame| frame > crashed_on).count() >= 5 {
            break log;
        }
        assert!(Instant::now() < deadline, "the restarted relay sent no 5 frames: {log:?}");
        std::thread::sleep(Duration::from_millis(10));
    };
    let before: Vec<u64> = after.iter().copied().filter(|&frame| frame < crashed_on).collect();
    assert_eq!(before.len(), 9, "nine frames passed before the 10th made the relay panic: {after:?}");
    assert!(!after.contains(&crashed_on), "the frame the relay panicked on was not forwarded: {after:?}");
    let relay = status_of(&supervisor, "relay");
    assert_eq!(relay.restarts, 1);
    assert_eq!(relay.last_exit, Some(ExitReason::Exited { code: EXIT_NODE_PANICKED }));
    assert_eq!(pid(&status_of(&supervisor, "camera")), camera, "the camera process kept running");
    assert_eq!(pid(&status_of(&supervisor, "sink")), sink, "the sink process kept running: it saw a gap");
    assert!(after.windows(2).all(|w| w[0] < w[1]), "{after:?}");
    supervisor.request_stop();
    assert!(supervisor.wait().stopped);
    assert_eq!(leftover_files(&domain), Vec::<String>::new());
}

#[test]
fn a_group_process_killed_with_sigkill_is_cleaned_up_and_started_fresh() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write_graph(dir.path(), 0, "drop-oldest");
    let graph = load(&path);
    let domain = ShmDomain::new(&format!("cft_graphk_{}_", std::process::id())).expect("prefix");
    let instance = InstanceId::generate(&graph.name);
    let supervisor = supervise(&path, &graph, &domain, &instance, GRACE, &[]);
    let before = wait_for_frames(dir.path(), 5).len();
    let relay = pid(&status_of(&supervisor, "relay"));
    // SAFETY: kill(2) on a child of this process's supervisor, alive (it is forwarding frames).
    unsafe { libc::kill(relay as libc::pid_t, libc::SIGKILL) };
    let deadline = Instant::now() + PATIENCE;
    while status_of(&supervisor, "relay").restarts < 1 {
        assert!(Instant::now() < deadline, "the relay was not restarted: {:?}", supervisor.status());
        std::thread::sleep(Duration::from_millis(10));
    }
    let after = wait_for_frames(dir.path(), before + 5);
    let status = status_of(&supervisor, "relay");
    assert_eq!(status.last_exit, Some(ExitReason::Signaled { signal: libc::SIGKILL }));
    assert_ne!(pid(&status), relay, "a fresh process");
    assert!(after.windows(2).all(|w| w[0] < w[1]), "{after:?}");
    supervisor.request_stop();
    assert!(supervisor.wait().stopped);
    assert_eq!(leftover_files(&domain), Vec::<String>::new(), "the killed process's files were removed");
}

/// Shutdown: a `block` send to another process that never reads is ended by the
/// sending process's own two-step stop (the abort after its grace period interrupts the relay's
/// send), so the process exits 0 on its own, long before the supervisor's 30 s grace period
/// would have it killed. Nothing here is timed: the generous grace only keeps SIGKILL out.
#[test]
fn a_blocked_send_to_a_process_that_never_reads_ends_with_the_in_process_stop() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write_blocked_graph(dir.path());
    let graph = load(&path);
    let domain = ShmDomain::new(&format!("cft_graphb_{}_", std::process::id())).expect("prefix");
    let instance = InstanceId::generate(&graph.name);
    let mut supervisor = child(&path, &domain, &instance, "supervisor")
        .env(SUPERVISOR_GRACE_MS, "30000")
        .spawn()
        .expect("a supervisor process");
    // The relay's first frame filled the consumer's queue of one; once it has begun its second
    // send, that send cannot complete: nobody reads.
    let progress = dir.path().join("relay-progress");
    let deadline = Instant::now() + PATIENCE;
    while std::fs::read_to_string(&progress).ok().and_then(|p| p.parse::<u64>().ok()).is_none_or(|n| n < 2) {
        assert!(Instant::now() < deadline, "the relay never began its second send");
        std::thread::sleep(Duration::from_millis(10));
    }
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe { libc::kill(supervisor.id() as libc::pid_t, libc::SIGTERM) };
    let status = supervisor.wait().expect("the supervisor ends");
    assert!(status.success(), "{status}");

    let report = read_json(&dir.path().join("supervisor-report.json"));
    assert_eq!(report["stopped"], true, "{report}");
    assert_eq!(report["killed_after_grace"], serde_json::json!([]), "nothing needed SIGKILL: {report}");
    let processes = report["processes"].as_array().expect("processes");
    let producer = processes.iter().find(|p| p["name"] == "producer").expect("the producer process");
    assert_eq!(producer["last_exit"], serde_json::json!({ "kind": "exited", "code": 0 }), "{producer}");

    let producer = group_report(dir.path(), "producer");
    assert_eq!(producer["unresponsive"], serde_json::json!([]), "no thread was left stuck: {producer}");
    assert_eq!(report_node(&producer, "relay")["state"], "abandoned", "the abort ended the relay");
    let (sent, dropped, loaned, copied) = outlet_counts(&producer, "relay", "relay.out-sink.in");
    assert_eq!((sent, dropped), (2, 1), "one frame queued, the blocked one given up at the stop");
    assert_eq!((loaned, copied), (2, 0));
    assert_eq!(leftover_files(&domain), Vec::<String>::new());
}
