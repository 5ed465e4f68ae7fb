//! `camera/replay`: a source that replays a recorded RGB-D sequence (TUM RGB-D layout, see
//! [`crate::tum`]) as `cellflow/RgbdFrame` messages, at a set rate or as fast as the graph
//! takes them (a full output queue blocks the send, which is the back-pressure).
//!
//! The sequence is opened and indexed in [`Replay::new`], so a wrong path, a malformed list or a
//! missing image is reported when the graph is built, before anything runs.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use cellflow_api::schemas::{Encoding, Intrinsics, RgbdFrame, type_names};
use cellflow_api::{
    InitContext, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType, Params,
    PortSpec, PortType, SourceState,
};

use cellflow_formats::intrinsics::read_intrinsics_json;
use cellflow_formats::png as png_codec;
use cellflow_formats::tum::{DEFAULT_DEPTH_SCALE, TumOptions, TumSequence};

/// The frame id every replayed frame carries.
pub const FRAME_ID: &str = "camera";

/// Where the intrinsics of a replay came from (reported in the first log line).
#[derive(Clone, Debug, PartialEq)]
enum IntrinsicsSource {
    File(PathBuf),
    Params,
}

pub struct Replay {
    sequence: TumSequence,
    intrinsics: Intrinsics,
    intrinsics_source: IntrinsicsSource,
    depth_scale: f64,
    /// Seconds between frames; `None` = as fast as the graph takes them.
    period: Option<Duration>,
    /// Index of the next frame to send, and one past the last.
    next: usize,
    end: usize,
    /// Frames this replay sends in all (`end - start`), for progress.
    total: u64,
    /// Put the sequence's `labels/` into the frames (off: the labels come from a segmenter).
    labels: bool,
    sent: u64,
    started: Option<Instant>,
}

fn float(min: f64) -> ParamType {
    ParamType::Float { min: Some(min), max: None }
}

fn other(err: impl std::error::Error + Send + Sync + 'static) -> OperatorError {
    OperatorError::other(err)
}

impl Operator for Replay {
    fn spec() -> OperatorSpec {
        let d = Intrinsics::TUM_DEFAULT;
        OperatorSpec::new("camera/replay", OperatorKind::Source, "Replays an RGB-D sequence in the TUM RGB-D layout")
            .output(PortSpec::new(
                "rgbd",
                PortType::Named(type_names::RGBD_FRAME),
                "colour (rgb8) + depth (depth16) + optional labels, intrinsics, ground-truth world_from_camera",
            ))
            .param(ParamSpec::required(
                "path",
                ParamType::Path,
                "sequence folder: rgb.txt, depth.txt, optional associations.txt, groundtruth.txt, labels/",
            ))
            .param(ParamSpec::with_default(
                "fps",
                float(0.0),
                0.0,
                "frames per second; 0 = as fast as the graph takes them",
            ))
            .param(ParamSpec::with_default(
                "start",
                ParamType::Int { min: Some(0), max: None },
                0i64,
                "index of the first frame to replay",
            ))
            .param(ParamSpec::with_default(
                "max_frames",
                ParamType::Int { min: Some(0), max: None },
                0i64,
                "number of frames to replay; 0 = to the end",
            ))
            .param(ParamSpec::with_default(
                "depth_scale",
                float(1e-6),
                DEFAULT_DEPTH_SCALE,
                "depth units per metre in the depth PNGs (5000 for TUM RGB-D, 1000 for millimetres)",
            ))
            .param(ParamSpec::with_default(
                "intrinsics",
                ParamType::Path,
                "",
                "Open3D PinholeCameraIntrinsic JSON; empty = PATH/intrinsics.json if present, else fx/fy/cx/cy",
            ))
            .param(ParamSpec::with_default("fx", float(1e-6), d.fx, "focal length x (px), when no intrinsics file"))
            .param(ParamSpec::with_default("fy", float(1e-6), d.fy, "focal length y (px), when no intrinsics file"))
            .param(ParamSpec::with_default("cx", float(0.0), d.cx, "principal point x (px), when no intrinsics file"))
            .param(ParamSpec::with_default("cy", float(0.0), d.cy, "principal point y (px), when no intrinsics file"))
            .param(ParamSpec::with_default(
                "labels",
                ParamType::Bool,
                true,
                "attach the sequence's ground-truth labels/ to the frames; false = colour and depth only",
            ))
            .param(ParamSpec::with_default(
                "max_dt",
                ParamType::Float { min: Some(0.0), max: Some(1.0) },
                0.02,
                "largest time difference (s) when pairing colour with depth and frames with ground truth",
            ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<Replay, OperatorError> {
        let path = params.path("path")?;
        let options = TumOptions { max_difference_ns: (params.f64("max_dt")? * 1e9).round() as u64 };
        let sequence = TumSequence::open(&path, &options).map_err(other)?;

        let start = params.usize("start")?;
        if start >= sequence.len() {
            return Err(OperatorError::BadInput(format!(
                "start = {start} is past the last frame: {} has {} frames",
                path.display(),
                sequence.len()
            )));
        }
        let end = match params.usize("max_frames")? {
            0 => sequence.len(),
            n => sequence.len().min(start.saturating_add(n)),
        };

        // The first colour image gives the size every frame must have.
        let first = &sequence.frames()[start].rgb;
        let (width, height) = png_codec::read_size(first).map_err(other)?;
        let file = params.opt_path("intrinsics").or_else(|| sequence.intrinsics_file());
        let (intrinsics, intrinsics_source) = match file {
            Some(file) => {
                let intrinsics = read_intrinsics_json(&file).map_err(other)?;
                if (intrinsics.width, intrinsics.height) != (width, height) {
                    return Err(OperatorError::BadInput(format!(
                        "{} is for {}x{} images but {} is {width}x{height}",
                        file.display(),
                        intrinsics.width,
                        intrinsics.height,
                        first.display()
                    )));
                }
                (intrinsics, IntrinsicsSource::File(file))
            }
            None => {
                let intrinsics = Intrinsics {
                    width,
                    height,
                    fx: params.f64("fx")?,
                    fy: params.f64("fy")?,
                    cx: params.f64("cx")?,
                    cy: params.f64("cy")?,
                };
                intrinsics.validate().map_err(OperatorError::Message)?;
                (intrinsics, IntrinsicsSource::Params)
            }
        };

        let period = params.rate_period("fps")?;
        Ok(Replay {
            sequence,
            intrinsics,
            intrinsics_source,
            depth_scale: params.f64("depth_scale")?,
            period,
            next: start,
            end,
            total: (end - start) as u64,
            labels: match params.bool("labels") {
                Err(cellflow_api::ParamError::Missing(_)) => true,
                other => other?,
            },
            sent: 0,
            started: None,
        })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if self.next >= self.end {
            return Ok(SourceState::Done);
        }
        let started = *self.started.get_or_insert_with(|| {
            let k = self.intrinsics;
            let from = match &self.intrinsics_source {
                IntrinsicsSource::File(path) => path.display().to_string(),
                IntrinsicsSource::Params => "parameters".to_string(),
            };
            out.log(
                LogLevel::Info,
                format!(
                    "replaying {} frames from {} ({}x{}, fx {} fy {} cx {} cy {} from {from}; ground truth: {}; {} \
                     colour images without depth)",
                    self.end - self.next,
                    self.sequence.root().display(),
                    k.width,
                    k.height,
                    k.fx,
                    k.fy,
                    k.cx,
                    k.cy,
                    if self.sequence.has_groundtruth() { "yes" } else { "no" },
                    self.sequence.unmatched_rgb(),
                ),
            );
            Instant::now()
        });
        // Pace against the start time, not the previous frame, so decode time does not drift the rate.
        if let Some(period) = self.period {
            let due = started + period.mul_f64(self.sent as f64);
            let now = Instant::now();
            if due > now && !out.sleep(due - now) {
                return Ok(SourceState::Done);
            }
        }

        let index = self.next;
        let frame = &self.sequence.frames()[index];
        let (k, scale) = (self.intrinsics, self.depth_scale);
        // Advance first: a frame that cannot be read (missing, corrupt, another size or bit
        // depth) is reported — the error names its file — and skipped; the next poll replays
        // the next frame instead of failing on this one again.
        self.next += 1;
        let images = TumSequence::read_images(frame, Some((k.width, k.height)))
            .map_err(|e| OperatorError::BadInput(format!("frame {index} skipped: {e}")))?;
        let mut builder = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, scale)
            .index(index as u64)
            .frame_id(FRAME_ID)
            .timestamp_ns(frame.rgb_stamp_ns)
            .world_from_camera(frame.world_from_camera);
        let labels = images.labels.as_deref().filter(|_| self.labels).map(bytemuck::cast_slice::<u16, u8>);
        if labels.is_some() {
            builder = builder.with_labels();
        }
        // Built straight into the memory the engine lends for the output: a shared-memory
        // sample when the consumers are in other processes, so the frame crosses uncopied.
        let mut buffer = out.loan("rgbd", builder.layout()?.total_len())?;
        builder.build_in_from(buffer.bytes_mut(), &images.colour, bytemuck::cast_slice(&images.depth), labels)?;
        out.send_loan("rgbd", buffer)?;

        self.sent += 1;
        out.progress(self.sent, Some(self.total));
        Ok(if self.next >= self.end { SourceState::Done } else { SourceState::Continue })
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::RgbdFrameView;
    use nalgebra::{Isometry3, Vector3};

    use super::*;
    use cellflow_formats::intrinsics::write_intrinsics_json;
    use cellflow_formats::tum::{TumFrameData, TumWriter};

    fn run(replay: &mut Replay, recorder: &mut RecordingEmitter) {
        let spec = Replay::spec();
        let mut out = Outputs::new(&spec.outputs, recorder);
        for _ in 0..100 {
            if replay.poll_source(&mut out).unwrap() == SourceState::Done {
                return;
            }
        }
        panic!("replay did not finish");
    }

    /// Defaults as the engine fills them in, plus `path`.
    fn params(path: &std::path::Path) -> Params {
        let mut params = Params::new();
        for p in Replay::spec().params {
            if let Some(default) = p.default {
                params.set(p.name, default);
            }
        }
        params.with("path", path.to_str().unwrap())
    }

    fn write(root: &std::path::Path, frames: usize, labels: bool) {
        let (w, h) = (6u32, 4u32);
        let mut writer = TumWriter::create(root).unwrap();
        for i in 0..frames {
            let colour: Vec<u8> = (0..w * h * 3).map(|p| (p as usize + 40 * i) as u8).collect();
            let depth: Vec<u16> = (0..w * h).map(|p| 5000 + p as u16 + i as u16).collect();
            let label: Vec<u16> = vec![i as u16; (w * h) as usize];
            writer
                .write_frame(&TumFrameData {
                    rgb_stamp_ns: 10_000_000_000 + i as u64 * 100_000_000,
                    depth_stamp_ns: 10_000_000_000 + i as u64 * 100_000_000,
                    width: w,
                    height: h,
                    colour: &colour,
                    depth: &depth,
                    labels: labels.then_some(&label[..]),
                    world_from_camera: Some(Isometry3::new(Vector3::new(i as f64, 0.0, 0.0), Vector3::zeros())),
                })
                .unwrap();
        }
        writer.finish().unwrap();
    }

    #[test]
    fn emits_every_frame_with_pose_labels_and_default_intrinsics() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), 4, true);
        let mut replay = Replay::new(&params(dir.path()), &InitContext::new("cam")).unwrap();
        let mut recorder = RecordingEmitter::default();
        run(&mut replay, &mut recorder);
        assert_eq!(recorder.sent.len(), 4);
        assert_eq!(recorder.sent_loaned, 4, "every frame is built in memory the engine lends");
        assert_eq!(recorder.progress.last(), Some(&(4, Some(4))));
        assert_eq!(recorder.slept, Duration::ZERO, "fps 0 never sleeps");
        assert!(recorder.log_lines()[0].contains("replaying 4 frames"), "{:?}", recorder.logs);
        for (i, msg) in recorder.sent_on(0).enumerate() {
            let view = RgbdFrameView::parse(msg).unwrap();
            assert_eq!(view.index, i as u64);
            assert_eq!(view.frame_id, FRAME_ID);
            assert_eq!(view.timestamp_ns, 10_000_000_000 + i as u64 * 100_000_000);
            assert_eq!(view.intrinsics, Intrinsics { width: 6, height: 4, ..Intrinsics::TUM_DEFAULT });
            assert_eq!(view.depth.depth16().unwrap()[1], 5001 + i as u16);
            assert_eq!(view.depth.depth_scale(), 5000.0);
            assert!((view.depth.depth_m(0, 0).unwrap() - (5000 + i) as f32 / 5000.0).abs() < 1e-6);
            assert_eq!(view.colour.rgb8().unwrap()[0], [(40 * i) as u8, (40 * i + 1) as u8, (40 * i + 2) as u8]);
            assert_eq!(view.labels.unwrap().label16().unwrap()[5], i as u16);
            assert_eq!(view.world_from_camera.unwrap().translation.x, i as f64);
        }
        // labels: false leaves the ground truth out (a segmenter supplies them instead).
        let mut replay = Replay::new(&params(dir.path()).with("labels", false), &InitContext::new("cam")).unwrap();
        let mut recorder = RecordingEmitter::default();
        run(&mut replay, &mut recorder);
        assert_eq!(recorder.sent.len(), 4);
        assert!(recorder.sent_on(0).all(|m| RgbdFrameView::parse(m).unwrap().labels.is_none()));
    }

    #[test]
    fn start_max_frames_fps_and_intrinsics_file() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), 5, false);
        let k = Intrinsics { width: 6, height: 4, fx: 5.0, fy: 6.0, cx: 2.5, cy: 1.5 };
        write_intrinsics_json(&dir.path().join("intrinsics.json"), &k).unwrap();
        let params = params(dir.path()).with("start", 1i64).with("max_frames", 3i64).with("fps", 10.0);
        let mut replay = Replay::new(&params, &InitContext::new("cam")).unwrap();
        let mut recorder = RecordingEmitter::default();
        run(&mut replay, &mut recorder);
        let indices: Vec<u64> = recorder.sent_on(0).map(|m| RgbdFrameView::parse(m).unwrap().index).collect();
        assert_eq!(indices, vec![1, 2, 3]);
        let view = RgbdFrameView::parse(&recorder.sent[0].1).unwrap();
        assert_eq!(view.intrinsics, k);
        assert!(view.labels.is_none());
        // Frames 2 and 3 are due 0.1 s and 0.2 s after the first: the sleeps cannot add up to more.
        assert!(recorder.slept <= Duration::from_millis(300), "{:?}", recorder.slept);
        assert!(recorder.slept > Duration::from_millis(100), "{:?}", recorder.slept);
        assert_eq!(recorder.progress, vec![(1, Some(3)), (2, Some(3)), (3, Some(3))]);
    }

    #[test]
    fn a_stop_during_the_pacing_sleep_ends_the_source() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), 3, false);
        let mut replay = Replay::new(&params(dir.path()).with("fps", 1.0), &InitContext::new("cam")).unwrap();
        let mut recorder = RecordingEmitter { stop: true, ..RecordingEmitter::default() };
        run(&mut replay, &mut recorder);
        assert_eq!(recorder.sent.len(), 1, "the first frame is due at once, the second after a stopped sleep");
    }

    #[test]
    fn bad_sequences_are_reported_by_new() {
        let dir = tempfile::tempdir().unwrap();
        let err = Replay::new(&params(&dir.path().join("missing")), &InitContext::new("cam")).err().unwrap();
        assert!(err.to_string().contains("missing") && err.to_string().contains("not a folder"), "{err}");

        write(dir.path(), 2, false);
        let err = Replay::new(&params(dir.path()).with("start", 2i64), &InitContext::new("cam")).err().unwrap();
        assert!(err.to_string().contains("start = 2"), "{err}");

        let k = Intrinsics { width: 640, height: 480, ..Intrinsics::TUM_DEFAULT };
        let file = dir.path().join("k.json");
        write_intrinsics_json(&file, &k).unwrap();
        let with_file = params(dir.path()).with("intrinsics", file.to_str().unwrap());
        let err = Replay::new(&with_file, &InitContext::new("cam")).err().unwrap();
        assert!(err.to_string().contains("640x480") && err.to_string().contains("6x4"), "{err}");
    }

    #[test]
    fn a_depth_image_of_the_wrong_size_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), 2, false);
        let replay = Replay::new(&params(dir.path()), &InitContext::new("cam")).unwrap();
        let depth = replay.sequence.frames()[1].depth.clone();
        png_codec::write_gray16(&depth, 2, 2, &[0; 4]).unwrap();
        let mut replay = replay;
        let mut recorder = RecordingEmitter::default();
        let spec = Replay::spec();
        let mut out = Outputs::new(&spec.outputs, &mut recorder);
        assert_eq!(replay.poll_source(&mut out).unwrap(), SourceState::Continue);
        let err = replay.poll_source(&mut out).unwrap_err();
        assert!(err.to_string().contains(&depth.display().to_string()) && err.to_string().contains("2x2"), "{err}");
    }
}
