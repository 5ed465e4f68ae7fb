//! A graph split over three OS processes under the supervisor: a camera process sends 6 MiB
//! frames to a relay process, which checks every byte and forwards them to a sink process,
//! which checks every byte again. Crashes, restarts and the stop are tested on that pipeline.
//!
//! The three processes are this test binary again, running the ignored test `child_role`
//! with its role in the environment.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use cellflow_api::QueuePolicy;
use cellflow_engine::model::{Backoff, RestartPolicy};
use cellflow_engine::shm::{EdgeSpec, InstanceId, ShmDomain, ShmRecvError, ShmSender};
use cellflow_engine::stop_signal::StopSignal;
use cellflow_engine::supervisor::{ExitReason, ProcessSpec, ProcessState, Supervisor};
use cellflow_schemas::{Encoding, Image, ImageView, MessageBuf};

mod process_support;
use process_support::*;

/// 2048 x 1024 RGB: 6 MiB of pixels.
const WIDTH: u32 = 2048;
const HEIGHT: u32 = 1024;
const CAMERA_EDGE: &str = "camera.rgb-relay.rgb";
const RELAY_EDGE: &str = "relay.rgb-sink.rgb";

const ROLE: &str = "CELLFLOW_TEST_ROLE";
const PREFIX: &str = "CELLFLOW_TEST_PREFIX";
const INSTANCE: &str = "CELLFLOW_TEST_INSTANCE";
const DIR: &str = "CELLFLOW_TEST_DIR";
/// The relay aborts on this message of its first life (0: never).
const CRASH_AT: &str = "CELLFLOW_TEST_CRASH_AT";

/// The payload pattern repeats every 256 bytes, so that a debug build checks 6 MiB quickly.
fn pattern_block(sequence: u64) -> [u8; 256] {
    std::array::from_fn(|k| (k as u64).wrapping_mul(31).wrapping_add(sequence) as u8)
}

fn send_frame(tx: &ShmSender, sequence: u64, stop: &StopSignal) {
    let image = Image::new(WIDTH, HEIGHT, Encoding::Rgb8).frame_id("camera").timestamp_ns(sequence);
    let mut loan = tx.loan(image.layout().expect("layout").total_len()).expect("a sample");
    let block = pattern_block(sequence);
    image
        .build_in(loan.bytes_mut(), |pixels| {
            pixels.chunks_mut(256).for_each(|chunk| chunk.copy_from_slice(&block[..chunk.len()]))
        })
        .expect("fits");
    loan.send(stop).expect("sent");
}

/// Checks every byte of a frame; returns its sequence number.
fn check_frame(message: &MessageBuf) -> u64 {
    let view = ImageView::parse(message).expect("a valid image");
    let sequence = view.timestamp_ns;
    assert_eq!((view.image.width(), view.image.height()), (WIDTH, HEIGHT));
    let block = pattern_block(sequence);
    let pixels = view.image.bytes();
    assert_eq!(pixels.len(), (WIDTH * HEIGHT * 3) as usize);
    assert!(pixels.chunks(256).all(|chunk| chunk == &block[..chunk.len()]), "pixels of frame {sequence}");
    sequence
}

fn spec() -> EdgeSpec {
    EdgeSpec::new(2, QueuePolicy::DropOldest).max_message_len(8 << 20)
}

/// Not a test: the body of one process of the pipeline (or of a supervisor of it).
#[test]
#[ignore = "runs only as a child process of the pipeline tests"]
fn child_role() {
    let Ok(role) = std::env::var(ROLE) else { return };
    let var = |name: &str| std::env::var(name).unwrap_or_else(|_| panic!("{name} is not set"));
    let dir = PathBuf::from(var(DIR));
    if role == "supervisor" {
        return run_supervisor_process(&dir, &var(PREFIX), &var(INSTANCE));
    }
    let domain = ShmDomain::new(&var(PREFIX)).expect("prefix");
    let participant = domain.join(&InstanceId::parse(&var(INSTANCE)).expect("instance"), &role).expect("node");
    let stop = StopSignal::new();
    let started = Instant::now();
    let lifetime = Duration::from_secs(60);
    match role.as_str() {
        "camera" => {
            let tx = participant.sender(CAMERA_EDGE, spec()).expect("sender");
            let mut sequence = 0;
            while started.elapsed() < lifetime {
                send_frame(&tx, sequence, &stop);
                sequence += 1;
                std::thread::sleep(Duration::from_millis(30));
            }
        }
        "relay" => {
            let mut rx = participant.receiver(CAMERA_EDGE, spec()).expect("receiver");
            let tx = participant.sender(RELAY_EDGE, spec()).expect("sender");
            let crash_at: u64 = std::env::var(CRASH_AT).ok().and_then(|v| v.parse().ok()).unwrap_or(0);
            let crashed_before = dir.join("relay-crashed");
            let mut handled = 0;
            while started.elapsed() < lifetime {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(message) => {
                        check_frame(&message);
                        handled += 1;
                        if handled == crash_at && !crashed_before.exists() {
                            std::fs::write(&crashed_before, b"once").expect("marker");
                            std::process::abort();
                        }
                        tx.send_copy(&message, &stop).expect("forwarded");
                    }
                    Err(ShmRecvError::Empty) => {}
                    Err(e) => panic!("relay: {e}"),
                }
            }
        }
        "sink" => {
            let mut rx = participant.receiver(RELAY_EDGE, spec()).expect("receiver");
            let mut log = std::fs::File::create(dir.join("sink.log")).expect("sink log");
            while started.elapsed() < lifetime {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(message) => {
                        let sequence = check_frame(&message);
                        writeln!(log, "{sequence}").expect("log line");
                        log.flush().expect("flushed");
                    }
                    Err(ShmRecvError::Empty) => {}
                    Err(e) => panic!("sink: {e}"),
                }
            }
        }
        other => panic!("unknown role {other}"),
    }
}

fn role(name: &str, domain: &ShmDomain, instance: &InstanceId, dir: &Path, crash_at: u64) -> Command {
    let mut command = Command::new(std::env::current_exe().expect("test binary"));
    command
        .args(["--exact", "child_role", "--ignored", "--test-threads=1"])
        .env(ROLE, name)
        .env(PREFIX, domain.prefix())
        .env(INSTANCE, instance.as_str())
        .env(DIR, dir)
        .env(CRASH_AT, crash_at.to_string())
        .stdout(std::process::Stdio::null());
    command
}

fn pipeline(
    domain: &ShmDomain,
    instance: &InstanceId,
    dir: &Path,
    relay_restart: RestartPolicy,
    crash_at: u64,
) -> Supervisor {
    let process = |name: &'static str, restart: RestartPolicy| {
        let (domain, instance, dir) = (domain.clone(), instance.clone(), dir.to_path_buf());
        ProcessSpec {
            name: name.to_string(),
            command: Box::new(move || role(name, &domain, &instance, &dir, crash_at)),
            restart,
        }
    };
    Supervisor::new()
        .grace_period(Duration::from_secs(2))
        .shm_domain(domain.clone())
        .process(process("sink", RestartPolicy::Never))
        .process(process("relay", relay_restart))
        .process(process("camera", RestartPolicy::Never))
}

#[test]
fn three_processes_pass_6mib_frames_checked_on_arrival() {
    let dir = tempfile::tempdir().expect("temp dir");
    let domain = unique_domain("three");
    let instance = InstanceId::generate("three-processes");
    let supervisor = pipeline(&domain, &instance, dir.path(), RestartPolicy::Never, 0).start().expect("started");
    let frames = wait_for_frames(dir.path(), 10);
    assert!(frames.windows(2).all(|w| w[0] < w[1]), "in order (drop-oldest may skip): {frames:?}");
    let pids: Vec<u32> = supervisor.status().iter().map(pid).collect();
    supervisor.request_stop();
    let report = supervisor.wait();
    assert!(report.stopped);
    assert!(pids.iter().all(|&p| !alive(p)), "every child ended");
    assert_eq!(leftover_files(&domain), Vec::<String>::new());
}

#[test]
fn a_relay_aborting_on_its_10th_message_comes_back_under_on_failure() {
    let dir = tempfile::tempdir().expect("temp dir");
    let domain = unique_domain("crash");
    let instance = InstanceId::generate("crash-restart");
    let policy = RestartPolicy::OnFailure {
        max_restarts: 3,
        window: Duration::from_secs(60),
        backoff: Backoff { initial: Duration::from_millis(50), max: Duration::from_secs(1) },
    };
    let supervisor = pipeline(&domain, &instance, dir.path(), policy, 10).start().expect("started");
    let camera = pid(&status_of(&supervisor, "camera"));
    let sink = pid(&status_of(&supervisor, "sink"));
    let deadline = Instant::now() + PATIENCE;
    while status_of(&supervisor, "relay").restarts < 1 {
        assert!(Instant::now() < deadline, "the relay never crashed: {:?}", supervisor.status());
        std::thread::sleep(Duration::from_millis(10));
    }
    // The relay forwarded 9 frames before it aborted; frames after the restart prove it is back.
    let before = sink_log(dir.path()).len();
    let frames = wait_for_frames(dir.path(), before + 5);
    let relay = status_of(&supervisor, "relay");
    assert_eq!(relay.restarts, 1, "one crash, one restart");
    assert_eq!(relay.last_exit, Some(ExitReason::Signaled { signal: libc::SIGABRT }));
    assert!(matches!(relay.state, ProcessState::Running { .. }));
    assert_eq!(pid(&status_of(&supervisor, "camera")), camera, "the camera kept running");
    assert_eq!(pid(&status_of(&supervisor, "sink")), sink, "the sink kept running, it saw a gap");
    assert!(frames.windows(2).all(|w| w[0] < w[1]), "{frames:?}");
    supervisor.request_stop();
    assert!(supervisor.wait().stopped);
    assert_eq!(leftover_files(&domain), Vec::<String>::new());
}

static TERMINATE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_sigterm(_: libc::c_int) {
    TERMINATE.store(true, std::sync::atomic::Ordering::SeqCst);
}

/// A supervisor process: runs the pipeline, writes its children's pids, stops on SIGTERM.
fn run_supervisor_process(dir: &Path, prefix: &str, instance: &str) {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe { libc::signal(libc::SIGTERM, on_sigterm as *const () as libc::sighandler_t) };
    let domain = ShmDomain::new(prefix).expect("prefix");
    let instance = InstanceId::parse(instance).expect("instance");
    let supervisor = pipeline(&domain, &instance, dir, RestartPolicy::Never, 0).start().expect("started");
    let pids: Vec<String> = supervisor.status().iter().map(|s| pid(s).to_string()).collect();
    std::fs::write(dir.join("pids"), pids.join(" ")).expect("pid file");
    let stop = supervisor.stop_signal();
    while !TERMINATE.load(std::sync::atomic::Ordering::SeqCst) {
        if !stop.sleep(Duration::from_millis(10)) {
            break;
        }
    }
    supervisor.request_stop();
    let report = supervisor.wait();
    std::fs::write(dir.join("report"), format!("{}", report.stopped)).expect("report file");
}

#[test]
fn sigterm_to_the_supervisor_leaves_no_process_and_no_shared_memory_behind() {
    let dir = tempfile::tempdir().expect("temp dir");
    let domain = unique_domain("term");
    let instance = InstanceId::generate("sigterm");
    let mut supervisor = role("supervisor", &domain, &instance, dir.path(), 0).spawn().expect("supervisor process");
    wait_for_frames(dir.path(), 3);
    let pids: Vec<u32> = std::fs::read_to_string(dir.path().join("pids"))
        .expect("pid file")
        .split_whitespace()
        .map(|p| p.parse().expect("a pid"))
        .collect();
    assert_eq!(pids.len(), 3);
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe { libc::kill(supervisor.id() as libc::pid_t, libc::SIGTERM) };
    let status = supervisor.wait().expect("the supervisor ends");
    assert!(status.success(), "{status}");
    assert_eq!(std::fs::read_to_string(dir.path().join("report")).expect("report"), "true");
    assert!(pids.iter().all(|&p| !alive(p)), "no child outlived the supervisor");
    assert_eq!(leftover_files(&domain), Vec::<String>::new());
}
