//! Recording and replay as a user meets them, checked by readers that are not ours: a recorded
//! ch4 run opens in the Python `mcap` reader and decodes as Foxglove messages, replays through
//! `io/mcap-replay` into `recon/tsdf` with identical results (record → replay → record gives
//! the same native payloads), a writer killed with SIGKILL leaves a file that reads up to its
//! last whole chunk, and bad files are errors with a byte offset.
//!
//! Rerun's MCAP importer (`rerun mcap convert`, headless) sees the same run's images, camera
//! models, transforms, poses and logs; it keeps Foxglove scene updates (the meshes) as raw
//! messages without drawing them.
//!
//! The Python reader and the `rerun` command come from `.ci/install-mcap-readers.sh` (a venv in
//! `target/mcap-readers-venv`, or `CELLFLOW_MCAP_VENV`). Without them the test FAILS, so that CI
//! cannot pass without the independent readers; set `CELLFLOW_SKIP_PYTHON_READERS=1` to skip
//! those checks on a machine without Python.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use cellflow_recording::{ReadMode, RecordingFile, native};

fn cellflow() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cellflow"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().expect("the repository")
}

fn run_ok(command: &mut Command) -> Output {
    let output = command.output().expect("cellflow starts");
    assert!(
        output.status.success(),
        "{command:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// Native payloads per topic, in file order.
fn native_payloads(path: &Path) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut out: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for message in RecordingFile::open(path).unwrap().messages(ReadMode::Strict).unwrap() {
        let message = message.unwrap();
        if native::is_native(&message.channel.message_encoding) {
            out.entry(message.channel.topic.clone()).or_default().push(message.data);
        }
    }
    out
}

/// A program of the readers' venv (`bin/python`, `bin/rerun`).
fn reader(program: &str) -> Option<PathBuf> {
    let venv = std::env::var_os("CELLFLOW_MCAP_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("target/mcap-readers-venv"));
    let path = venv.join("bin").join(program);
    if path.exists() {
        return Some(path);
    }
    if std::env::var_os("CELLFLOW_SKIP_PYTHON_READERS").is_some() {
        eprintln!("SKIPPED the independent MCAP reader {program}: CELLFLOW_SKIP_PYTHON_READERS is set");
        return None;
    }
    panic!(
        "{} is missing: run .ci/install-mcap-readers.sh (the independent readers are part of this test)",
        path.display()
    );
}

fn python_reader() -> Option<PathBuf> {
    reader("python")
}

/// The ch4 graph on a few frames and coarse voxels, so that a debug build runs it in seconds.
const SMALL_CH4: [&str; 4] = ["--set", "camera.max_frames=4", "--set", "tsdf.voxel=0.02"];

#[test]
fn a_recorded_ch4_run_decodes_in_python_and_replays_into_tsdf_with_identical_results() {
    let dir = tempfile::tempdir().unwrap();
    let graph = repo().join("graphs/ch4_reconstruction.yaml");
    let recorded = dir.path().join("run.mcap");
    let first_out = dir.path().join("first");
    run_ok(
        cellflow()
            .arg("run")
            .arg(&graph)
            .args(SMALL_CH4)
            .arg("--set")
            .arg(format!("save.dir={}", first_out.display()))
            .arg("--record")
            .arg(&recorded),
    );

    // `cellflow info` lists every recorded output and the Foxglove channels.
    let info = run_ok(cellflow().arg("info").arg(&recorded));
    let info = String::from_utf8_lossy(&info.stdout);
    for needle in [
        "complete:  yes",
        "camera.rgbd",
        "fragments.frame",
        "tsdf.mesh",
        "/camera/rgbd/color",
        "foxglove.RawImage",
        "foxglove.SceneUpdate",
        "foxglove.CameraCalibration",
        "/tf",
        "/log",
        "dropped:   0",
    ] {
        assert!(info.contains(needle), "`{needle}` missing from cellflow info:\n{info}");
    }

    // The independent reader: every channel decodes, and the counts match the summary.
    if let Some(python) = python_reader() {
        let script = repo().join("runtime/cli/tests/python/read_recording.py");
        let output = run_ok(Command::new(python).arg(script).arg(&recorded));
        let report: serde_json::Value = serde_json::from_slice(&output.stdout).expect("the reader prints JSON");
        let topics = &report["topics"];
        assert_eq!(topics["camera.rgbd"]["count"], 4, "{report}");
        assert_eq!(topics["/camera/rgbd/color"]["last"], serde_json::json!([160, 120, "rgb8"]));
        assert_eq!(topics["/camera/rgbd/depth"]["last"], serde_json::json!([160, 120, "16UC1"]));
        assert_eq!(topics["/tsdf/mesh"]["schema"], "foxglove.SceneUpdate");
        assert!(topics["/log"]["count"].as_u64().unwrap() > 0);
        let metadata: Vec<&str> = report["metadata"].as_array().unwrap().iter().filter_map(|m| m.as_str()).collect();
        assert!(metadata.contains(&"cellflow.graph") && metadata.contains(&"cellflow.parameters"));
    }

    // Rerun's importer, headless: convert to its own format, then list what it made. Each
    // recorded Foxglove channel becomes an entity with Rerun's archetype columns.
    if let Some(rerun) = reader("rerun") {
        let rrd = dir.path().join("run.rrd");
        let home = dir.path().join("rerun-home");
        let rerun_command = |args: &[&std::ffi::OsStr]| {
            let mut command = Command::new(&rerun);
            // Its first start writes a config (and would offer analytics): keep it in the temp dir.
            command.env("HOME", &home).env("XDG_CONFIG_HOME", &home).env("XDG_DATA_HOME", &home).args(args);
            command
        };
        run_ok(&mut rerun_command(&[
            "mcap".as_ref(),
            "convert".as_ref(),
            recorded.as_os_str(),
            "-o".as_ref(),
            rrd.as_os_str(),
        ]));
        let printed = run_ok(&mut rerun_command(&["rrd".as_ref(), "print".as_ref(), rrd.as_os_str()]));
        let printed =
            format!("{}{}", String::from_utf8_lossy(&printed.stdout), String::from_utf8_lossy(&printed.stderr));
        for (entity, column) in [
            ("/camera/rgbd/color", "Image:buffer"),
            ("/camera/rgbd/depth", "Image:buffer"),
            ("/camera/rgbd/calibration", "Pinhole:image_from_camera"),
            ("/fragments/pose", "InstancePoses3D:translations"),
            ("/tf", "Transform3D:translation"),
            ("/log", "TextLog:text"),
        ] {
            assert!(
                printed.lines().any(|l| l.contains(&format!(" - {entity} - ")) && l.contains(column)),
                "Rerun's importer made no {column} at {entity}:\n{printed}"
            );
        }
    }

    // Replay the estimated frames and the LSeg label images into the recorded graph's downstream
    // half, recording again.
    let replayed = dir.path().join("replay.mcap");
    let second_out = dir.path().join("second");
    run_ok(
        cellflow()
            .args(["replay"])
            .arg(&recorded)
            .args([
                "--topics",
                "fragments.frame,fragments.pose,fragments.trajectory,fragments.report,lseg.labels",
                "--rate",
                "max",
                "--set",
            ])
            .arg(format!("save.dir={}", second_out.display()))
            .arg("--record")
            .arg(&replayed),
    );
    let first = native_payloads(&recorded);
    let second = native_payloads(&replayed);
    assert_eq!(second.get("replay.fragments.frame"), first.get("fragments.frame"), "the replayed bytes");
    assert_eq!(second.get("replay.fragments.pose"), first.get("fragments.pose"), "the replayed poses");
    assert_eq!(second.get("replay.lseg.labels"), first.get("lseg.labels"), "the replayed label images");
    for topic in ["tsdf.mesh", "mesh.mesh", "objects.objects", "obstacles.grid"] {
        assert!(first.contains_key(topic), "{topic} was recorded");
        let (a, b) = (&first[topic], second.get(topic).expect("replayed topic recorded"));
        assert_eq!(a.len(), b.len(), "{topic}: message counts");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            let first_difference = x.iter().zip(y.iter()).position(|(p, q)| p != q);
            assert!(
                x == y,
                "{topic} message {i}: the replay gives different bytes ({} vs {} bytes, first difference at {first_difference:?})",
                x.len(),
                y.len()
            );
        }
    }
    assert!(!second.contains_key("camera.rgbd"), "the camera and the fragments node are replaced");
    let mesh = |dir: &Path| std::fs::read(dir.join("mesh.ply")).expect("mesh.ply written");
    assert_eq!(mesh(&first_out), mesh(&second_out), "the files the run writes are identical");
}

#[test]
fn a_writer_killed_with_sigkill_leaves_a_file_that_reads_up_to_its_last_whole_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("slow.yaml");
    let data = repo().join("graphs/data/cell_small");
    std::fs::write(
        &graph,
        format!(
            "graph: slow-camera\nnodes:\n  camera:\n    op: camera/replay\n    params: {{ path: {}, fps: 10 }}\n",
            data.display()
        ),
    )
    .unwrap();
    let file = dir.path().join("killed.mcap");
    let mut child = cellflow()
        .arg("run")
        .arg(&graph)
        .arg("--record")
        .arg(&file)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("cellflow starts");
    // Wait until several chunks are on disk (each frame is about 270 kB of native and viewer
    // payload; a chunk closes at 4 MiB or after a second), then kill without warning.
    let started = Instant::now();
    while std::fs::metadata(&file).map_or(0, |m| m.len()) < 3_000_000 {
        assert!(started.elapsed() < Duration::from_secs(120), "the recording did not grow");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it was killed");
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().expect("SIGKILL");
    child.wait().unwrap();

    let recording = RecordingFile::open(&file).unwrap();
    assert!(recording.info(ReadMode::Strict).is_err(), "a killed writer leaves no footer");
    let info = recording.info(ReadMode::UpToTruncation).expect("the file reads up to where it stops");
    assert!(!info.has_summary);
    let frames = info.channels.iter().find(|(c, _)| c.topic == "camera.rgbd").map(|(_, s)| s.count).unwrap();
    assert!(frames >= 5, "{frames} frames readable");
    // Every readable native message is a whole, valid RGB-D frame.
    for message in recording.messages(ReadMode::UpToTruncation).unwrap() {
        let message = message.unwrap();
        if message.channel.topic == "camera.rgbd" {
            let buf = cellflow_schemas::MessageBuf::copy_from_slice(&message.data);
            cellflow_schemas::RgbdFrameView::parse(&buf).expect("a whole frame");
        }
    }
    let shown = run_ok(cellflow().arg("info").arg(&file));
    let shown = String::from_utf8_lossy(&shown.stdout);
    assert!(shown.contains("complete:  no"), "{shown}");
}

#[test]
fn info_on_foreign_cut_and_damaged_files_names_the_offset_and_record_kind() {
    let dir = tempfile::tempdir().unwrap();
    let foreign = dir.path().join("foreign.mcap");
    std::fs::write(&foreign, b"%PDF-1.7 not a recording").unwrap();
    let output = cellflow().arg("info").arg(&foreign).output().unwrap();
    assert!(!output.status.success());
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(text.contains("not an MCAP file") && text.contains("byte 0"), "{text}");
    assert!(!text.contains("panicked"), "{text}");

    let graph = dir.path().join("g.yaml");
    let data = repo().join("graphs/data/cell_small");
    std::fs::write(
        &graph,
        format!(
            "graph: g\nnodes:\n  camera:\n    op: camera/replay\n    params: {{ path: {}, max_frames: 3 }}\n",
            data.display()
        ),
    )
    .unwrap();
    let good = dir.path().join("good.mcap");
    run_ok(cellflow().arg("run").arg(&graph).arg("--record").arg(&good).args(["--topics", "camera.rgbd"]));
    let bytes = std::fs::read(&good).unwrap();
    let mut damaged = bytes.clone();
    damaged[bytes.len() / 2] ^= 0xff;
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, &damaged).unwrap();
    let output = cellflow().arg("info").arg(&bad).output().unwrap();
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && text.contains("record at byte"), "{text}");
    assert!(!text.contains("panicked"), "{text}");
    // A replay of a damaged file stops before the graph starts, naming the file.
    let output = cellflow().arg("replay").arg(&bad).arg(&graph).output().unwrap();
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && text.contains("bad.mcap"), "{text}");
}
