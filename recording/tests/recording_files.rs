//! The recorder and the reader against each other and against the `mcap` crate's own reader:
//! payloads come back byte for byte, the summary agrees with the content, and a file cut or
//! damaged anywhere is an error with an offset (or, cut, reads up to its last whole chunk),
//! never a panic.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use cellflow_recording::{
    ChannelEncoding, Compression, ReadMode, RecordOptions, RecordedPort, Recorder, RecordingError, RecordingFile,
};
use cellflow_schemas::{
    CameraInfo, Distortion, Encoding, Image, Intrinsics, Mesh, MessageBuf, PointCloud, Pose, RgbdFrame, Text,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

fn intrinsics() -> Intrinsics {
    Intrinsics { width: 8, height: 6, fx: 5.0, fy: 5.0, cx: 4.0, cy: 3.0 }
}

fn rgbd(i: u64) -> MessageBuf {
    let colour: Vec<u8> = (0..8 * 6 * 3).map(|p| (p as u64 + i) as u8).collect();
    let depth: Vec<u8> = (0..8 * 6u16).flat_map(|p| (p + 1000).wrapping_mul(i as u16 + 1).to_le_bytes()).collect();
    let pose = Isometry3::from_parts(Translation3::new(0.1 * i as f64, 0.0, 1.0), UnitQuaternion::identity());
    RgbdFrame::new(intrinsics(), Encoding::Rgb8, Encoding::Depth16, 5000.0)
        .world_from_camera(Some(pose))
        .index(i)
        .frame_id("camera")
        .timestamp_ns(1_000_000_000 + i * 33_000_000)
        .build_from(&colour, &depth, None)
        .unwrap()
}

fn ports() -> Vec<RecordedPort> {
    let port = |p: &str, t: &str| RecordedPort { port: p.into(), type_name: t.into(), encoding: ChannelEncoding::Both };
    vec![
        port("camera.rgbd", "cellflow/RgbdFrame"),
        port("camera.info", "cellflow/CameraInfo"),
        port("odom.pose", "cellflow/Pose"),
        port("cloud.points", "cellflow/PointCloud"),
        port("mesh.mesh", "cellflow/Mesh"),
        port("note.text", "cellflow/Text"),
        port("camera.image", "cellflow/Image"),
    ]
}

/// One message of each port, `frames` times; returns what was offered per port, in order.
fn record(path: &Path, compression: Compression, frames: u64) -> Vec<Vec<Vec<u8>>> {
    let options = RecordOptions { compression, chunk_size: 2048, queue: 1024, ..RecordOptions::default() };
    let metadata = vec![("cellflow.graph".to_string(), BTreeMap::from([("name".to_string(), "test".to_string())]))];
    let recorder = Recorder::start(path, options, ports(), metadata).unwrap();
    let taps: Vec<_> = (0..ports().len()).map(|i| recorder.tap(i)).collect();
    let mut sent = vec![Vec::new(); taps.len()];
    for i in 0..frames {
        let pose = Isometry3::from_parts(Translation3::new(i as f64, 2.0, 3.0), UnitQuaternion::identity());
        let messages = [
            rgbd(i),
            CameraInfo {
                intrinsics: intrinsics(),
                distortion: Distortion::plumb_bob([0.1, 0.0, 0.0, 0.0, 0.0]),
                frame_id: "camera".into(),
                timestamp_ns: 5 + i,
            }
            .build(),
            Pose {
                frame_from_child: pose,
                frame_id: "world".into(),
                child_frame_id: "camera".into(),
                timestamp_ns: 7 + i,
            }
            .build(),
            PointCloud::new(3).with_colour().timestamp_ns(9 + i).build_with(|parts| {
                parts.xyz.copy_from_slice(&[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]);
                if let Some(c) = parts.colour {
                    c.copy_from_slice(&[[255, 0, 0], [0, 255, 0], [0, 0, 255]]);
                }
            }),
            Mesh::from_slices(
                "world",
                11 + i,
                &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                None,
                None,
                &[[0, 1, 2]],
            )
            .unwrap(),
            Text::build(&format!("frame {i}"), 13 + i),
            Image::new(8, 6, Encoding::Mono8).timestamp_ns(15 + i).build_from(&[i as u8; 48]).unwrap(),
        ];
        for (k, message) in messages.iter().enumerate() {
            assert!(taps[k].offer(message), "queue of 1024 dropped a message");
            sent[k].push(message.bytes().to_vec());
        }
    }
    recorder.log("camera", foxglove::messages::log::Level::Info, "a log line");
    drop(taps);
    let stats = recorder.finish().unwrap();
    assert_eq!(stats.dropped(), 0);
    assert_eq!(stats.written(), frames * ports().len() as u64);
    sent
}

fn native_payloads(path: &Path, mode: ReadMode) -> BTreeMap<String, Vec<Vec<u8>>> {
    let file = RecordingFile::open(path).unwrap();
    let mut out: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for message in file.messages(mode).unwrap() {
        let message = message.unwrap();
        if cellflow_recording::native::is_native(&message.channel.message_encoding) {
            out.entry(message.channel.topic.clone()).or_default().push(message.data);
        }
    }
    out
}

#[test]
fn native_payloads_come_back_byte_for_byte_with_every_compression() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [Compression::None, Compression::Zstd, Compression::Lz4] {
        let path = dir.path().join(format!("run-{}.mcap", compression.name()));
        let sent = record(&path, compression, 20);
        let read = native_payloads(&path, ReadMode::Strict);
        for (port, sent) in ports().iter().zip(&sent) {
            assert_eq!(read.get(&port.port), Some(sent), "{} ({})", port.port, compression.name());
        }
        let info = RecordingFile::open(&path).unwrap().info(ReadMode::Strict).unwrap();
        assert!(info.has_summary && info.truncation.is_none());
        assert!(info.chunks > 1, "a 2 KiB chunk size makes many chunks, got {}", info.chunks);
        let expected = if compression == Compression::None { "" } else { compression.name() };
        assert_eq!(info.compressions.keys().collect::<Vec<_>>(), vec![expected]);
        assert_eq!(info.metadata("cellflow.graph").unwrap()["name"], "test");
        assert_eq!(info.metadata("cellflow.recording").unwrap()["dropped"], "0");
    }
}

#[test]
fn the_mcap_crate_reads_the_summary_and_it_agrees_with_the_content() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    record(&path, Compression::Zstd, 10);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("the file has a summary");
    let stats = summary.stats.as_ref().expect("statistics record");
    let streamed: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().map(|m| m.unwrap()).collect();
    assert_eq!(stats.message_count, streamed.len() as u64);
    assert_eq!(stats.channel_count as usize, summary.channels.len());
    assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
    assert!(stats.message_start_time > 0, "log times are never 0");
    // Every channel's count in the statistics matches what is in the chunks.
    for (id, count) in &stats.channel_message_counts {
        assert_eq!(streamed.iter().filter(|m| m.channel.id == *id).count() as u64, *count);
    }
    // Seven native channels, and the viewer channels (RGB-D alone gives four and /tf).
    let topics: Vec<&str> = summary.channels.values().map(|c| c.topic.as_str()).collect();
    for topic in [
        "camera.rgbd",
        "/camera/rgbd/color",
        "/camera/rgbd/depth",
        "/camera/rgbd/calibration",
        "/tf",
        "/camera/info",
        "/odom/pose",
        "/cloud/points",
        "/mesh/mesh",
        "/note/text",
        "/camera/image",
        "/log",
    ] {
        assert!(topics.contains(&topic), "{topic} missing from {topics:?}");
    }
    // The Foxglove channels decode with the schemas' own prost types.
    use prost::Message;
    let depth = streamed.iter().find(|m| m.channel.topic == "/camera/rgbd/depth").unwrap();
    let image = foxglove::messages::RawImage::decode(&depth.data[..]).unwrap();
    assert_eq!((image.width, image.height, image.encoding.as_str(), image.step), (8, 6, "16UC1", 16));
    let schema = depth.channel.schema.as_ref().unwrap();
    assert_eq!((schema.name.as_str(), schema.encoding.as_str()), ("foxglove.RawImage", "protobuf"));
    let cloud = streamed.iter().find(|m| m.channel.topic == "/cloud/points").unwrap();
    let cloud = foxglove::messages::PointCloud::decode(&cloud.data[..]).unwrap();
    assert_eq!(cloud.data.len(), 3 * cloud.point_stride as usize);
}

#[test]
fn a_file_cut_anywhere_reads_up_to_its_last_whole_chunk_or_names_where_it_stops() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let sent = record(&path, Compression::Lz4, 6);
    let whole = std::fs::read(&path).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut previous = 0;
    for len in (0..whole.len()).step_by(97).chain([whole.len() - 1, whole.len() - 8]) {
        std::fs::write(&cut_path, &whole[..len]).unwrap();
        let file = RecordingFile::open(&cut_path).unwrap();
        match file.messages(ReadMode::Strict) {
            Err(RecordingError::NotMcap { .. }) => assert!(len < 8, "cut at {len}"),
            Err(other) => panic!("cut at {len}: {other}"),
            Ok(stream) => {
                let error = stream.filter_map(Result::err).next().expect("a cut file is an error in strict mode");
                let offset = error.offset().expect("the error names an offset");
                assert!(offset <= len as u64, "cut at {len}: offset {offset}");
                assert!(error.to_string().contains(&format!("byte {offset}")), "{error}");
            }
        }
        // Up to truncation: a prefix of what was sent, never less than before the cut grew.
        if len >= 8 {
            let read = native_payloads(&cut_path, ReadMode::UpToTruncation);
            let count: usize = read.values().map(Vec::len).sum();
            assert!(count >= previous, "cut at {len}: {count} messages, {previous} at a shorter cut");
            previous = count;
            for (port, sent) in ports().iter().zip(&sent) {
                let got = read.get(&port.port).map_or(&[][..], Vec::as_slice);
                assert_eq!(got, &sent[..got.len()], "{} cut at {len}", port.port);
            }
        }
    }
    assert_eq!(previous, sent.iter().map(Vec::len).sum::<usize>(), "the summary-less prefix holds every message");
}

#[test]
fn damaged_and_foreign_files_are_errors_with_offset_and_kind_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    record(&path, Compression::Zstd, 4);
    let whole = std::fs::read(&path).unwrap();
    let bad = dir.path().join("bad.mcap");
    let mut missed = Vec::new();
    for at in (8..whole.len()).step_by(13) {
        let mut damaged = whole.clone();
        damaged[at] ^= 0x5a;
        std::fs::write(&bad, &damaged).unwrap();
        let file = RecordingFile::open(&bad).unwrap();
        match file.info(ReadMode::Strict) {
            // `info` reads the summary and the chunk indexes; a flip elsewhere (inside a chunk's
            // payload) must then be found by reading the messages.
            Ok(_) => {
                let read_whole =
                    file.messages(ReadMode::Strict).map(|messages| messages.collect::<Result<Vec<_>, _>>());
                if matches!(read_whole, Ok(Ok(_))) {
                    missed.push(at);
                }
            }
            Err(e) => {
                assert!(e.offset().is_some(), "{e}");
                let text = e.to_string();
                assert!(text.contains("record at byte") || text.contains("truncated at byte"), "{text}");
            }
        }
    }
    // Chunks, the data section and the summary all carry CRCs: no flipped byte goes unnoticed.
    assert!(missed.is_empty(), "flips at {missed:?} of {} B were read as a good file", whole.len());

    std::fs::write(&bad, b"PK\x03\x04 this is a zip file, not MCAP").unwrap();
    let e = RecordingFile::open(&bad).unwrap().info(ReadMode::Strict).unwrap_err();
    assert!(matches!(e, RecordingError::NotMcap { .. }), "{e}");
    assert!(e.to_string().contains("not an MCAP file"), "{e}");
    std::fs::write(&bad, b"").unwrap();
    let e = RecordingFile::open(&bad).unwrap().info(ReadMode::Strict).unwrap_err();
    assert!(e.to_string().contains("empty"), "{e}");
}

#[test]
fn a_full_queue_drops_and_counts_under_drop_and_loses_nothing_under_block() {
    let dir = tempfile::tempdir().unwrap();
    let port = vec![RecordedPort {
        port: "camera.rgbd".into(),
        type_name: "cellflow/RgbdFrame".into(),
        encoding: ChannelEncoding::Native,
    }];
    for policy in [cellflow_recording::OverflowPolicy::Drop, cellflow_recording::OverflowPolicy::Block] {
        let path = dir.path().join(format!("{}.mcap", policy.name()));
        let options = RecordOptions {
            queue: 1,
            policy,
            compression: Compression::Zstd,
            flush_interval: Duration::from_millis(10),
            ..RecordOptions::default()
        };
        let recorder = Recorder::start(&path, options, port.clone(), vec![]).unwrap();
        let tap = recorder.tap(0);
        let offered = 300;
        let accepted = (0..offered).filter(|&i| tap.offer(&rgbd(i))).count() as u64;
        drop(tap);
        let stats = recorder.finish().unwrap();
        assert_eq!(stats.ports[0].offered, offered);
        assert_eq!(stats.ports[0].dropped, offered - accepted);
        assert_eq!(stats.ports[0].written, accepted);
        let info = RecordingFile::open(&path).unwrap().info(ReadMode::Strict).unwrap();
        assert_eq!(info.messages, accepted);
        assert_eq!(info.metadata("cellflow.recording").unwrap()["dropped"], (offered - accepted).to_string());
        if policy == cellflow_recording::OverflowPolicy::Block {
            assert_eq!(accepted, offered, "block loses nothing");
        }
    }
}
