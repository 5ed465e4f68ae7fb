//! SDU's ur_rtde Python client (PyPI `ur-rtde` 1.6.5, pinned in
//! `tools/ur_rtde_client_test/requirements.txt`) against `robot/ur-sim`: `RTDEReceiveInterface`
//! with its default variable set, `RTDEControlInterface` uploading its own control script, which
//! the simulator's URScript interpreter runs as uploaded, `moveJ`, `moveL`, `servoL`, `servoStop`
//! and `stopScript` (see `tools/ur_rtde_client_test/drive_sim.py`).
//!
//! The client's constructors take no ports, so the simulator listens on UR's fixed ports
//! (30004, 29999, 30003) on 127.0.0.1.
//!
//! The client comes from a venv with the pinned requirements. `CELLFLOW_UR_RTDE_VENV` names one
//! (`.ci/run` installs it there before the tests): it must have the client, or the test fails.
//! Without that variable the test makes its own venv in Cargo's test temp dir with pip (reused
//! afterwards); when pip fails, for whatever reason, the test fails with pip's output. The one
//! way to skip it is to say so: `CELLFLOW_SKIP_OPTIONAL=ur_rtde_client` (a comma-separated list
//! of optional tests), which prints why on the terminal and records the skip for the summary
//! `.ci/run` prints.

use std::io::Write as _;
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

/// The name this optional test is skipped by.
const OPTIONAL_NAME: &str = "ur_rtde_client";

/// Whether `CELLFLOW_SKIP_OPTIONAL` names this test. A skip is printed on the terminal (past the
/// test harness's capture) and written to `<target>/tmp/optional-skips/`, where `.ci/run` counts
/// it in its summary.
fn skipped_by_request() -> bool {
    let list = std::env::var("CELLFLOW_SKIP_OPTIONAL").unwrap_or_default();
    if !list.split(',').any(|n| n.trim() == OPTIONAL_NAME) {
        return false;
    }
    let reason = format!("SKIPPED (optional) {OPTIONAL_NAME}: CELLFLOW_SKIP_OPTIONAL names it\n");
    let _ = std::io::stderr().write_all(reason.as_bytes());
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("optional-skips");
    std::fs::create_dir_all(&dir).expect("the skip record folder");
    std::fs::write(dir.join(OPTIONAL_NAME), reason).expect("the skip record");
    true
}

fn importable(python: &Path) -> bool {
    Command::new(python).args(["-c", "import rtde_control, rtde_receive"]).output().is_ok_and(|o| o.status.success())
}

/// How to get the client, for failure messages.
fn remedy() -> String {
    format!(
        "install the pinned client (`python3 -m venv DIR && DIR/bin/pip install -r {}`, then set \
         CELLFLOW_UR_RTDE_VENV=DIR), or skip this optional test with CELLFLOW_SKIP_OPTIONAL={OPTIONAL_NAME}",
        tools_dir().join("requirements.txt").display()
    )
}

/// The Python of a venv with ur_rtde: the one `CELLFLOW_UR_RTDE_VENV` names, or one made here.
fn venv_python() -> PathBuf {
    if let Some(venv) = std::env::var_os("CELLFLOW_UR_RTDE_VENV") {
        let python = Path::new(&venv).join("bin/python");
        assert!(
            importable(&python),
            "CELLFLOW_UR_RTDE_VENV={} has no importable ur_rtde client: {}",
            Path::new(&venv).display(),
            remedy()
        );
        return python;
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ur_rtde_venv");
    let python = venv.join("bin/python");
    if python.exists() && importable(&python) {
        return python;
    }
    let made = Command::new("python3").args(["-m", "venv"]).arg(&venv).output();
    let made = made.unwrap_or_else(|e| panic!("python3 does not run ({e}): {}", remedy()));
    assert!(made.status.success(), "python3 -m venv failed: {}\n{}", text(&made), remedy());
    let pip = Command::new(&python)
        .args(["-m", "pip", "install", "--disable-pip-version-check", "-q", "-r"])
        .arg(tools_dir().join("requirements.txt"))
        .output()
        .expect("pip runs");
    assert!(pip.status.success(), "pip install of the pinned ur-rtde failed:\n{}\n{}", text(&pip), remedy());
    assert!(importable(&python), "ur_rtde installed but not importable: {}", remedy());
    python
}

#[test]
fn sdu_ur_rtde_client_drives_the_simulator() {
    if skipped_by_request() {
        return;
    }
    let python = venv_python();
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
