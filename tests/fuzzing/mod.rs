//! Fuzz targets of cellflow's parsers and decoders on the stable toolchain, and the harness
//! that runs them (see `docs/decisions.md`, "Fuzzing on stable").
//!
//! Each [`Target`] takes bytes and returns `Ok` or a typed error's text; a panic is a crash.
//! Raw-byte targets parse the bytes as the file or stream itself; structured targets (suffix
//! `-gen` or `-edits`) read the bytes with `arbitrary` as choices that build a well-formed-ish
//! input (a graph over the registry's operators, a URScript program, an RTDE session, header
//! edits of a valid message), which gets past the first syntax check far more often.
//!
//! - the bounded run in the test suite: `cargo test -p cellflow-tests --test fuzz`;
//! - the long run: `cargo run --release -p cellflow-tests --example fuzz -- --target all --seconds 60`;
//! - regressions: inputs in `tests/fuzz_regressions/<target>/`, replayed by the bounded run.

pub mod files;
pub mod graph;
pub mod harness;
pub mod robot;
pub mod wire;

use cellflow_schemas::MessageKind;
pub use harness::{Crash, Report, Target, execute, fuzz, regression_inputs, save_crashes};

/// Where saved crash inputs become regression tests: `<this folder>/<target>/<file>`.
pub fn regressions_dir() -> std::path::PathBuf {
    crate::repo_root().join("tests").join("fuzz_regressions")
}

macro_rules! wire_target {
    ($name:literal, $kind:expr, $what:literal) => {
        Target {
            name: $name,
            what: $what,
            max_len: 16 * 1024,
            seeds: || wire::seeds_of($kind),
            run: |bytes| wire::run_kind($kind, bytes),
        }
    };
}

/// Every target, in report order.
pub fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "graph-yaml",
            what: "graph file text → loader (YAML parse, shape, registry resolve)",
            max_len: 16 * 1024,
            seeds: graph::yaml_seeds,
            run: graph::run_yaml,
        },
        Target {
            name: "graph-gen",
            what: "graphs over the registry's operators, ports and params (arbitrary) → loader",
            max_len: 4 * 1024,
            seeds: Vec::new,
            run: graph::run_generated,
        },
        wire_target!("wire-image", MessageKind::Image, "cellflow/Image bytes → ImageView and pixel accessors"),
        wire_target!("wire-camera-info", MessageKind::CameraInfo, "cellflow/CameraInfo bytes → CameraInfoView"),
        wire_target!("wire-rgbd-frame", MessageKind::RgbdFrame, "cellflow/RgbdFrame bytes → RgbdFrameView, images"),
        wire_target!("wire-pose", MessageKind::Pose, "cellflow/Pose bytes → PoseView"),
        wire_target!("wire-point-cloud", MessageKind::PointCloud, "cellflow/PointCloud bytes → PointCloudView"),
        wire_target!("wire-text", MessageKind::Text, "cellflow/Text bytes → TextView"),
        wire_target!("wire-tick", MessageKind::Tick, "cellflow/Tick bytes → TickView"),
        wire_target!(
            "wire-structured",
            MessageKind::Structured,
            "cellflow/Structured bytes → view, JSON decode of each schema, its checks"
        ),
        wire_target!("wire-mesh", MessageKind::Mesh, "cellflow/Mesh bytes → MeshView (indices in range)"),
        wire_target!("wire-mark-set", MessageKind::MarkSet, "cellflow/MarkSet bytes → MarkSetView"),
        wire_target!("wire-mask-set", MessageKind::MaskSet, "cellflow/MaskSet bytes → MaskSetView, runs and spans"),
        wire_target!("wire-encoded-image", MessageKind::EncodedImage, "cellflow/EncodedImage bytes → EncodedImageView"),
        Target {
            name: "wire-edits",
            what: "valid messages with header fields edited (arbitrary) → the view of their kind",
            max_len: 512,
            seeds: Vec::new,
            run: wire::run_header_edits,
        },
        Target {
            name: "rtde-stream",
            what: "RTDE byte stream → framing, both directions' messages, recipe unpack",
            max_len: 8 * 1024,
            seeds: robot::stream_seeds,
            run: robot::run_stream,
        },
        Target {
            name: "rtde-gen",
            what: "RTDE sessions of messages (arbitrary), encoded → framing and decode",
            max_len: 4 * 1024,
            seeds: Vec::new,
            run: robot::run_session,
        },
        Target {
            name: "urscript",
            what: "URScript text → compiler → interpreter on the controller simulator (12 cycles)",
            max_len: 16 * 1024,
            seeds: robot::script_seeds,
            run: robot::run_script,
        },
        Target {
            name: "urscript-gen",
            what: "URScript programs of the subset (arbitrary) → compiler → interpreter",
            max_len: 4 * 1024,
            seeds: Vec::new,
            run: robot::run_generated_script,
        },
        Target {
            name: "ply",
            what: "PLY bytes → read_ply, read_ply_mesh",
            max_len: 16 * 1024,
            seeds: files::ply_seeds,
            run: files::run_ply,
        },
        Target {
            name: "png",
            what: "PNG file → read_size, read_raw, read_rgb8, read_gray16",
            max_len: 16 * 1024,
            seeds: files::png_seeds,
            run: files::run_png,
        },
        Target {
            name: "tum",
            what: "TUM RGB-D lists (rgb, depth, associations, groundtruth) → TumSequence::open, read_images",
            max_len: 8 * 1024,
            seeds: files::tum_seeds,
            run: files::run_tum,
        },
        Target {
            name: "mcap",
            what: "MCAP file → RecordingFile messages (both modes), info, native payload decode",
            max_len: 32 * 1024,
            seeds: files::mcap_seeds,
            run: files::run_mcap,
        },
    ]
}
