//! Targets of the file readers: PLY (from bytes), PNG, TUM RGB-D sequences and MCAP recordings
//! (from files, as the readers take paths: each input is written to a scratch folder first).

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use cellflow_formats::ply::{PlyVertices, read_ply, read_ply_mesh, write_ply};
use cellflow_formats::png::{read_gray16, read_raw, read_rgb8, read_size, write_gray16, write_mono8, write_rgb8};
use cellflow_formats::tum::{TumFrameData, TumOptions, TumSequence, TumWriter};
use cellflow_recording::{
    ChannelEncoding, Compression, ReadMode, RecordOptions, RecordedPort, Recorder, RecordingFile,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use tempfile::TempDir;

use super::wire;

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

thread_local! {
    /// One scratch folder per thread, removed when the thread ends.
    static SCRATCH: RefCell<Option<TempDir>> = const { RefCell::new(None) };
}

/// The thread's scratch folder (created on first use).
fn scratch() -> PathBuf {
    SCRATCH.with(|s| {
        s.borrow_mut()
            .get_or_insert_with(|| tempfile::tempdir().expect("a scratch folder for the fuzz inputs"))
            .path()
            .to_path_buf()
    })
}

fn write_input(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch().join(name);
    std::fs::write(&path, bytes).expect("the scratch folder is writable");
    path
}

// ---- PLY ----

/// Reads `input` as a PLY point cloud and as a PLY mesh.
pub fn run_ply(input: &[u8]) -> Result<(), String> {
    let cloud = read_ply(input).map_err(err);
    let mesh = read_ply_mesh(input).map_err(err);
    if let Ok(mesh) = &mesh {
        let n = mesh.vertices.xyz.len();
        if let Some(t) = mesh.triangles.iter().find(|t| t.iter().any(|&i| i as usize >= n)) {
            panic!("read_ply_mesh returned triangle {t:?} for {n} vertices");
        }
    }
    match (cloud, mesh) {
        (Err(e), Err(_)) => Err(e),
        _ => Ok(()),
    }
}

/// Binary PLY files written by the formats writer, and ASCII and big-endian variants.
pub fn ply_seeds() -> Vec<Vec<u8>> {
    let xyz = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let colour = [[255u8, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]];
    let normal = [[0.0f32, 0.0, 1.0]; 4];
    let label = [1u16, 1, 2, 2];
    let mut seeds = Vec::new();
    let full = PlyVertices { xyz: &xyz, colour: Some(&colour), normal: Some(&normal), label: Some(&label) };
    let bare = PlyVertices { xyz: &xyz, colour: None, normal: None, label: None };
    for (vertices, triangles) in [(&full, Some(&[[0u32, 1, 2], [0, 2, 3]][..])), (&bare, None)] {
        let mut out = Vec::new();
        write_ply(&mut out, "fuzz seed", "world", vertices, triangles).expect("a valid cloud");
        seeds.push(out);
    }
    seeds.push(
        b"ply\nformat ascii 1.0\ncomment frame_id world\nelement vertex 3\nproperty float x\nproperty float y\n\
          property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\n\
          property list uchar int vertex_indices\nend_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n3 0 1 2\n"
            .to_vec(),
    );
    let mut big = b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\n\
                    property double z\nend_header\n"
        .to_vec();
    for v in [0.5f64, 1.0, 2.0, 3.0, 4.0, 5.0] {
        big.extend(v.to_be_bytes());
    }
    seeds.push(big);
    seeds
}

// ---- PNG ----

/// Reads `input` as a PNG with every reader of the formats crate.
pub fn run_png(input: &[u8]) -> Result<(), String> {
    let path = write_input("input.png", input);
    let size = read_size(&path).map_err(err)?;
    let raw = read_raw(&path).map_err(err)?;
    if (raw.width, raw.height) != size {
        panic!("read_raw says {}x{}, read_size {size:?}", raw.width, raw.height);
    }
    let rgb = read_rgb8(&path).map(|_| ());
    let grey = read_gray16(&path, true).map(|_| ());
    rgb.or(grey).map_err(err)
}

pub fn png_seeds() -> Vec<Vec<u8>> {
    let dir = scratch();
    let rgb: Vec<u8> = (0..5 * 4 * 3).map(|i| (i * 7) as u8).collect();
    let values: Vec<u16> = (0..5 * 4).map(|i| i * 1000).collect();
    let files = [("seed_rgb.png", 0), ("seed_mono.png", 1), ("seed_gray16.png", 2)];
    for (name, kind) in files {
        let path = dir.join(name);
        match kind {
            0 => write_rgb8(&path, 5, 4, &rgb),
            1 => write_mono8(&path, 5, 4, &rgb[..20]),
            _ => write_gray16(&path, 5, 4, &values),
        }
        .expect("the PNG writer writes a valid image");
    }
    files.iter().map(|(name, _)| std::fs::read(dir.join(name)).expect("seed written")).collect()
}

// ---- TUM RGB-D ----

/// The four list files of a sequence, in one input: `rgb.txt`, `depth.txt`,
/// `associations.txt`, `groundtruth.txt`, separated by this line (a missing part is a missing
/// file).
const PART_SEPARATOR: &[u8] = b"\n%%%\n";
const TUM_FILES: [&str; 4] = ["rgb.txt", "depth.txt", "associations.txt", "groundtruth.txt"];

fn tum_root() -> PathBuf {
    let root = scratch().join("tum");
    if !root.join("rgb").is_dir() {
        write_tum_sequence(&root);
    }
    root
}

/// A three-frame sequence written by the TUM writer (with ground truth and associations).
fn write_tum_sequence(root: &Path) {
    let mut writer = TumWriter::create(root).expect("a scratch sequence");
    let (w, h) = (4u32, 3u32);
    let colour: Vec<u8> = (0..w * h * 3).map(|i| i as u8).collect();
    let depth: Vec<u16> = (0..w * h).map(|i| 5000 + i as u16).collect();
    for i in 0..3u64 {
        let pose = Isometry3::from_parts(Translation3::new(0.1 * i as f64, 0.0, 0.0), UnitQuaternion::identity());
        writer
            .write_frame(&TumFrameData {
                rgb_stamp_ns: 1_000_000_000 + i * 33_000_000,
                depth_stamp_ns: 1_000_000_000 + i * 33_000_000 + 1_000_000,
                width: w,
                height: h,
                colour: &colour,
                depth: &depth,
                labels: None,
                world_from_camera: Some(pose),
            })
            .expect("frame written");
    }
    writer.finish().expect("lists written");
}

fn split_parts(input: &[u8]) -> Vec<&[u8]> {
    let mut parts = Vec::new();
    let mut rest = input;
    while parts.len() < TUM_FILES.len() - 1 {
        match rest.windows(PART_SEPARATOR.len()).position(|w| w == PART_SEPARATOR) {
            Some(at) => {
                parts.push(&rest[..at]);
                rest = &rest[at + PART_SEPARATOR.len()..];
            }
            None => break,
        }
    }
    parts.push(rest);
    parts
}

/// Writes the input's lists into the scratch sequence (beside its images), opens it and reads
/// the images of its first frames.
pub fn run_tum(input: &[u8]) -> Result<(), String> {
    let root = tum_root();
    let parts = split_parts(input);
    for (i, name) in TUM_FILES.iter().enumerate() {
        let path = root.join(name);
        match parts.get(i) {
            Some(part) => std::fs::write(&path, part).expect("scratch writable"),
            None => {
                let _ = std::fs::remove_file(&path);
            }
        }
    }
    let sequence = TumSequence::open(&root, &TumOptions::default()).map_err(err)?;
    let _ = (sequence.len(), sequence.has_groundtruth(), sequence.unmatched_rgb(), sequence.intrinsics_file());
    for frame in sequence.frames().iter().take(3) {
        TumSequence::read_images(frame, Some((4, 3))).map_err(err)?;
    }
    Ok(())
}

pub fn tum_seeds() -> Vec<Vec<u8>> {
    let root = scratch().join("tum-seed");
    write_tum_sequence(&root);
    let read = |name: &str| std::fs::read(root.join(name)).ok();
    let lists: Vec<Option<Vec<u8>>> = TUM_FILES.iter().map(|n| read(n)).collect();
    let join = |parts: &[Option<Vec<u8>>]| -> Vec<u8> {
        parts.iter().map(|p| p.clone().unwrap_or_default()).collect::<Vec<_>>().join(PART_SEPARATOR)
    };
    let mut without_associations = lists.clone();
    without_associations[2] = Some(Vec::new());
    vec![join(&lists), join(&without_associations), join(&lists[..2])]
}

// ---- MCAP ----

/// Reads `input` as a recording: every message in both read modes (bounded), the summary,
/// and each native message through the wire decoders.
pub fn run_mcap(input: &[u8]) -> Result<(), String> {
    let path = write_input("input.mcap", input);
    let file = RecordingFile::open(&path).map_err(err)?;
    let stream = file.messages(ReadMode::UpToTruncation).map_err(err)?;
    for message in stream.take(256) {
        let message = message.map_err(err)?;
        if cellflow_recording::native::is_native(&message.channel.message_encoding) {
            let _ = wire::decode_message(&cellflow_schemas::MessageBuf::copy_from_slice(&message.data));
        }
    }
    file.info(ReadMode::Strict).map_err(err)?;
    Ok(())
}

/// Recordings written by the recorder: each compression, native and viewer channels.
pub fn mcap_seeds() -> Vec<Vec<u8>> {
    let messages = wire::seed_messages();
    let mut seeds = Vec::new();
    for compression in [Compression::None, Compression::Zstd, Compression::Lz4] {
        let path = scratch().join(format!("seed-{}.mcap", compression.name()));
        let ports = vec![
            RecordedPort { port: "a.text".into(), type_name: "cellflow/Text".into(), encoding: ChannelEncoding::Both },
            RecordedPort { port: "b.pose".into(), type_name: "cellflow/Pose".into(), encoding: ChannelEncoding::Both },
            RecordedPort {
                port: "c.image".into(),
                type_name: "cellflow/Image".into(),
                encoding: ChannelEncoding::Native,
            },
        ];
        let options = RecordOptions { compression, chunk_size: 512, queue: 64, ..RecordOptions::default() };
        let recorder = Recorder::start(&path, options, ports, vec![("fuzz".into(), [("k".into(), "v".into())].into())])
            .expect("a scratch recording");
        let find = |kind: cellflow_schemas::MessageKind| {
            messages
                .iter()
                .find(|m| cellflow_schemas::RawMessage::parse(m.bytes()).is_ok_and(|r| r.kind() == kind))
                .expect("a seed of each kind")
        };
        for (port, kind) in [
            (0, cellflow_schemas::MessageKind::Text),
            (1, cellflow_schemas::MessageKind::Pose),
            (2, cellflow_schemas::MessageKind::Image),
            (0, cellflow_schemas::MessageKind::Text),
        ] {
            recorder.tap(port).offer(find(kind));
        }
        recorder.finish().expect("recording finished");
        seeds.push(std::fs::read(&path).expect("seed recording"));
    }
    seeds
}
