//! The cost of recording a 30 Hz 1280×720 RGB + depth stream, and of replaying it at max rate.
//!
//! `cargo run --release -p cellflow-recording --example record_bench -- [SECONDS] [DIR]`
//!
//! For each compression (none, zstd) and encoding (native, both), frames are offered to the
//! recorder at 30 Hz from pre-built messages (so that making them costs nothing), and the
//! process's CPU time over the run is the recorder's cost: CPU % of one core, MB/s written,
//! drops. Then the file is read back as fast as possible (messages/s, decompression included).
//! Each file is deleted after it is measured.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use cellflow_recording::{
    ChannelEncoding, Compression, ReadMode, RecordOptions, RecordedPort, Recorder, RecordingFile,
};
use cellflow_schemas::{Encoding, Intrinsics, MessageBuf, RgbdFrame};

fn cpu_seconds() -> f64 {
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes the struct it is given.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

fn frames() -> Vec<MessageBuf> {
    let (w, h) = (1280u32, 720u32);
    let k = Intrinsics { width: w, height: h, fx: 900.0, fy: 900.0, cx: 640.0, cy: 360.0 };
    (0..8u32)
        .map(|i| {
            // A gradient with per-frame noise-like texture: compresses like a real scene, not like zeros.
            let colour: Vec<u8> =
                (0..w * h * 3).map(|p| ((p / 3 % w + p / (3 * w) + i * 7) ^ (p * 2654435761 >> 24)) as u8).collect();
            let depth: Vec<u8> = (0..w * h)
                .flat_map(|p| (800 + (p % w) as u16 + ((p * 40503 >> 20) & 7) as u16).to_le_bytes())
                .collect();
            RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 1000.0)
                .index(i as u64)
                .frame_id("camera")
                .timestamp_ns(1 + i as u64)
                .build_from(&colour, &depth, None)
                .unwrap()
        })
        .collect()
}

fn main() {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| std::env::temp_dir().display().to_string()));
    let frames = frames();
    let count = (seconds * 30.0) as usize;
    println!("{count} frames of 1280x720 rgb8 + depth16 ({:.2} MB each) at 30 Hz", frames[0].len() as f64 / 1e6);
    println!("compression encoding  cpu%_of_core  MB/s_in  MB/s_file  dropped  replay_msgs/s");
    for compression in [Compression::None, Compression::Zstd] {
        for encoding in [ChannelEncoding::Native, ChannelEncoding::Both] {
            let path = dir.join(format!("record-bench-{}-{}.mcap", compression.name(), encoding.name()));
            let port = RecordedPort { port: "camera.rgbd".into(), type_name: "cellflow/RgbdFrame".into(), encoding };
            let options = RecordOptions { compression, ..RecordOptions::default() };
            let cpu0 = cpu_seconds();
            let start = Instant::now();
            let recorder = Recorder::start(&path, options, vec![port], vec![]).unwrap();
            let tap = recorder.tap(0);
            for i in 0..count {
                let due = start + Duration::from_secs_f64(i as f64 / 30.0);
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
                tap.offer(&frames[i % frames.len()]);
            }
            drop(tap);
            let stats = recorder.finish().unwrap();
            let wall = start.elapsed().as_secs_f64();
            let cpu = cpu_seconds() - cpu0;
            let file_bytes = std::fs::metadata(&path).unwrap().len();

            let read_start = Instant::now();
            let file = RecordingFile::open(&path).unwrap();
            let read = file.messages(ReadMode::Strict).unwrap().map(|m| m.unwrap()).count();
            let replay_rate = read as f64 / read_start.elapsed().as_secs_f64();
            println!(
                "{:<11} {:<9} {:>12.1}  {:>7.1}  {:>9.1}  {:>7}  {:>13.0}",
                compression.name(),
                encoding.name(),
                100.0 * cpu / wall,
                stats.bytes as f64 / 1e6 / wall,
                file_bytes as f64 / 1e6 / wall,
                stats.dropped(),
                replay_rate
            );
            drop(file);
            let _ = std::fs::remove_file(&path);
        }
    }
}
