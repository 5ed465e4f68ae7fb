//! SDU's ur_rtde Python client (PyPI `ur-rtde` 1.6.5, pinned in
//! `tools/ur_rtde_client_test/requirements.txt`) against `robot/ur-sim`: `RTDEReceiveInterface`
//! with its default variable set, `RTDEControlInterface` uploading its own control script, which
//! the simulator's URScript interpreter runs as uploaded, `moveJ`, `moveL`, `servoL`, `servoStop`
//! and `stopScript` (see `tools/ur_rtde_client_test/drive_sim.py`).
//!
//! The client's constructors take no ports, so the simulator listens on UR's fixed ports
//! (30004, 29999, 30003) on 127.0.0.1. The venv lives in Cargo's test temp dir and is reused. The
//! test is skipped, with a message on stderr, only when pip cannot reach the package registry.

use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use cellflow_robot::ur_sim::{SimConfig, UrSim};

fn tools_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/ur_rtde_client_test")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Words pip prints when it cannot reach the index (as opposed to a broken package or venv, or a
/// Python for which no wheel exists: those fail the test).
fn registry_unreachable(pip_output: &str) -> bool {
    [
        "Temporary failure in name resolution",
        "Network is unreachable",
        "Failed to establish a new connection",
        "Max retries exceeded",
        "connection timed out",
        "ProxyError",
    ]
    .iter()
    .any(|w| pip_output.contains(w))
}

/// A venv with ur_rtde installed, or `None` (with the reason printed) when the registry is out
/// of reach.
fn venv_python() -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ur_rtde_venv");
    let python = venv.join("bin/python");
    let importable = |p: &Path| {
        Command::new(p).args(["-c", "import rtde_control, rtde_receive"]).output().is_ok_and(|o| o.status.success())
    };
    if python.exists() && importable(&python) {
        return Some(python);
    }
    let made = Command::new("python3").args(["-m", "venv"]).arg(&venv).output().expect("python3 runs");
    assert!(made.status.success(), "python3 -m venv failed: {}", text(&made));
    let pip = Command::new(&python)
        .args(["-m", "pip", "install", "--disable-pip-version-check", "-q", "-r"])
        .arg(tools_dir().join("requirements.txt"))
        .output()
        .expect("pip runs");
    if !pip.status.success() {
        let out = text(&pip);
        if registry_unreachable(&out) {
            eprintln!("SKIPPED ur_rtde client test: pip cannot reach the package registry:\n{out}");
            return None;
        }
        panic!("pip install of ur-rtde failed for another reason:\n{out}");
    }
    assert!(importable(&python), "ur_rtde installed but not importable");
    Some(python)
}

#[test]
fn sdu_ur_rtde_client_drives_the_simulator() {
    let Some(python) = venv_python() else { return };
    let config = SimConfig::on_host(IpAddr::V4(Ipv4Addr::LOCALHOST));
    let sim = match UrSim::start(config) {
        Ok(s) => s,
        Err(e) => panic!("the ur_rtde client needs UR's fixed ports on 127.0.0.1, which are taken: {e}"),
    };
    let started = Instant::now();
    let mut child = Command::new(&python)
        .arg(tools_dir().join("drive_sim.py"))
        .arg("127.0.0.1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the driver script starts");
    // Bounded: the script takes a few seconds; a hang is a failure, not a stuck test run.
    let limit = Duration::from_secs(90);
    while child.try_wait().expect("waitable").is_none() {
        if started.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!("the ur_rtde driver did not finish within {limit:?}:\n{}", text(&out));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().expect("output");
    let log: Vec<String> = sim.with_controller(|c| c.log_lines().map(str::to_string).collect());
    let all = text(&out);
    assert!(out.status.success(), "ur_rtde driver failed:\n{all}\nsimulator log:\n{}", log.join("\n"));
    assert!(all.contains("ur_rtde client: all checks passed"), "{all}");
    assert!(log.iter().any(|l| l.contains("program rtde_control started")), "{log:?}");
    // The script ran as uploaded, through the interpreter: its own messages are in the log, to
    // its last line, and none of its threads stopped with an error.
    assert!(log.iter().any(|l| l == "RTDE Control Script Terminated"), "{log:?}");
    assert!(!log.iter().any(|l| l.contains("stopped: runtime error")), "{log:?}");
    eprintln!("{all}");
}
