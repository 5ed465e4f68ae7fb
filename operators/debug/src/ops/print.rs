//! `debug/print`: logs one line per message (type, size, time stamp and a short summary of its
//! content) and forwards the very same buffer, so it can sit on any edge without changing what
//! flows or copying it.

use cellflow_api::schemas::{
    CameraInfoView, ImageRef, ImageView, MessageKind, PointCloudView, PoseView, RgbdFrameView, StructuredView,
    TextView, TickView, WireError,
};
use cellflow_api::{
    InitContext, Input, LogLevel, MessageBuf, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec,
    ParamType, Params, PortSpec, PortType,
};
use nalgebra::Isometry3;

/// Longest text shown from a `Text` message.
const TEXT_PREVIEW_CHARS: usize = 60;

pub struct Print {
    every: u64,
    seen: u64,
}

fn size_text(bytes: usize) -> String {
    match bytes {
        b if b < 10 * 1024 => format!("{b} B"),
        b if b < 10 * 1024 * 1024 => format!("{:.1} KiB", b as f64 / 1024.0),
        b => format!("{:.1} MiB", b as f64 / (1024.0 * 1024.0)),
    }
}

fn image_text(image: &ImageRef<'_>) -> String {
    format!("{}x{} {}", image.width(), image.height(), image.encoding().name())
}

fn pose_text(pose: &Isometry3<f64>) -> String {
    let t = pose.translation.vector;
    let (roll, pitch, yaw) = pose.rotation.euler_angles();
    format!(
        "t=({:.3}, {:.3}, {:.3}) m rpy=({:.1}, {:.1}, {:.1})°",
        t.x,
        t.y,
        t.z,
        roll.to_degrees(),
        pitch.to_degrees(),
        yaw.to_degrees()
    )
}

/// A short, type-specific description of what a message holds.
fn content_text(msg: &MessageBuf, kind: MessageKind) -> Result<String, WireError> {
    Ok(match kind {
        MessageKind::Image => {
            let v = ImageView::parse(msg)?;
            format!("{} frame '{}'", image_text(&v.image), v.frame_id)
        }
        MessageKind::RgbdFrame => {
            let v = RgbdFrameView::parse(msg)?;
            let mut text =
                format!("frame #{} colour {} depth {}", v.index, image_text(&v.colour), image_text(&v.depth));
            if let Some(labels) = v.labels {
                text.push_str(&format!(" labels {}", image_text(&labels)));
            }
            match v.world_from_camera {
                Some(pose) => text.push_str(&format!(" world_from_camera {}", pose_text(&pose))),
                None => text.push_str(" no pose"),
            }
            text
        }
        MessageKind::PointCloud => {
            let v = PointCloudView::parse(msg)?;
            let fields: Vec<&str> =
                [("colour", v.colour.is_some()), ("normal", v.normal.is_some()), ("label", v.label.is_some())]
                    .into_iter()
                    .filter_map(|(name, present)| present.then_some(name))
                    .collect();
            let extra = if fields.is_empty() { String::new() } else { format!(" +{}", fields.join("+")) };
            format!("{} points{extra} frame '{}'", v.len(), v.frame_id)
        }
        MessageKind::Pose => {
            let v = PoseView::parse(msg)?;
            format!("{}_from_{} {}", v.frame_id, v.child_frame_id, pose_text(&v.frame_from_child))
        }
        MessageKind::CameraInfo => {
            let v = CameraInfoView::parse(msg)?;
            let k = v.intrinsics;
            format!("{}x{} fx {} fy {} cx {} cy {}", k.width, k.height, k.fx, k.fy, k.cx, k.cy)
        }
        MessageKind::Text => {
            let v = TextView::parse(msg)?;
            let mut preview: String = v.text.chars().take(TEXT_PREVIEW_CHARS).collect();
            if preview.len() < v.text.len() {
                preview.push('…');
            }
            format!("{preview:?}")
        }
        MessageKind::Structured => {
            let v = StructuredView::parse(msg)?;
            format!("schema {} ({} B of JSON)", v.schema, v.json.len())
        }
        MessageKind::Tick => format!("tick {}", TickView::parse(msg)?.count),
        other => other.type_name().to_string(),
    })
}

/// One line describing `msg`: `TYPE SIZE t=SECONDS CONTENT`; a malformed message says why.
pub fn describe(msg: &MessageBuf) -> String {
    let raw = match msg.raw() {
        Ok(raw) => raw,
        Err(err) => return format!("malformed message ({}): {err}", size_text(msg.len())),
    };
    let (kind, t) = (raw.kind(), raw.timestamp_ns());
    let head =
        format!("{} {} t={}.{:09}", kind.type_name(), size_text(msg.len()), t / 1_000_000_000, t % 1_000_000_000);
    match content_text(msg, kind) {
        Ok(content) => format!("{head} {content}"),
        Err(err) => format!("{head} malformed: {err}"),
    }
}

impl Operator for Print {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("debug/print", OperatorKind::Transform, "Logs a line per message and passes it on unchanged")
            .input(PortSpec::new("in", PortType::Any, "any message"))
            .output(PortSpec::new("out", PortType::SameAs("in"), "the same buffer, not a copy"))
            .param(ParamSpec::with_default(
                "every",
                ParamType::Int { min: Some(1), max: None },
                1i64,
                "log every Nth message (the first is always logged)",
            ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<Print, OperatorError> {
        let every = params.i64("every")?;
        let every = u64::try_from(every).ok().filter(|&n| n >= 1).ok_or_else(|| {
            OperatorError::Param(cellflow_api::ParamError::Invalid {
                name: "every".into(),
                reason: format!("{every} is not >= 1"),
            })
        })?;
        Ok(Print { every, seen: 0 })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        if self.seen.is_multiple_of(self.every) {
            let line = format!("#{} {}", self.seen, describe(input.message));
            let level = if input.message.raw().is_ok() { LogLevel::Info } else { LogLevel::Warn };
            out.log(level, line);
        }
        self.seen += 1;
        // Forward even a malformed message: a printer must not change what flows on the edge.
        out.send("out", input.message.clone())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {

    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{Encoding, Image, Intrinsics, PointCloud, RgbdFrame, Structured, Text};

    use super::*;

    fn feed_all(every: i64, messages: &[MessageBuf]) -> RecordingEmitter {
        let mut op = Print::new(&Params::new().with("every", every), &InitContext::new("print")).unwrap();
        let spec = Print::spec();
        let mut recorder = RecordingEmitter::default();
        let mut out = Outputs::new(&spec.outputs, &mut recorder);
        for message in messages {
            op.on_input(Input { port: "in", index: 0, message }, &mut out).unwrap();
        }
        recorder
    }

    #[test]
    fn forwards_the_same_buffer_and_logs_a_summary() {
        let k = Intrinsics { width: 4, height: 2, ..Intrinsics::TUM_DEFAULT };
        let frame = RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 5000.0)
            .index(7)
            .timestamp_ns(1_500_000_000)
            .world_from_camera(Some(Isometry3::translation(1.0, 2.0, 3.0)))
            .build_from(&[0; 24], &[0; 16], None)
            .unwrap();
        let image = Image::new(3, 2, Encoding::Mono8).frame_id("cam").build_from(&[0; 6]).unwrap();
        let cloud = PointCloud::from_slices("map", 0, &[[0.0; 3]; 5], Some(&[[0; 3]; 5]), None, None).unwrap();
        let text = Text::build("hello world", 0);
        let plan = Structured::encode("cellflow/Plan", &serde_json::json!({"tasks": []}), 0).unwrap();
        let messages = [frame, image, cloud, text, plan];
        let recorder = feed_all(1, &messages);

        assert_eq!(recorder.sent.len(), messages.len());
        for ((output, sent), original) in recorder.sent.iter().zip(&messages) {
            assert_eq!(*output, 0);
            assert_eq!(sent.as_ptr(), original.as_ptr(), "forwarded without a copy");
        }
        let logs = recorder.log_lines();
        assert!(logs[0].starts_with("#0 cellflow/RgbdFrame "), "{}", logs[0]);
        assert!(logs[0].contains("t=1.500000000 frame #7 colour 4x2 rgb8 depth 4x2 depth16"), "{}", logs[0]);
        assert!(logs[0].contains("t=(1.000, 2.000, 3.000) m"), "{}", logs[0]);
        assert!(logs[1].contains("3x2 mono8 frame 'cam'"), "{}", logs[1]);
        assert!(logs[2].contains("5 points +colour frame 'map'"), "{}", logs[2]);
        assert!(logs[3].ends_with("\"hello world\""), "{}", logs[3]);
        assert!(logs[4].contains("schema cellflow/Plan"), "{}", logs[4]);
    }

    #[test]
    fn every_n_logs_the_first_and_each_nth_but_forwards_all() {
        let messages: Vec<MessageBuf> = (0..7).map(|i| Text::build("x", i)).collect();
        let recorder = feed_all(3, &messages);
        assert_eq!(recorder.sent.len(), 7);
        let numbers: Vec<&str> = recorder.logs.iter().map(|(_, l)| l.split(' ').next().unwrap()).collect();
        assert_eq!(numbers, ["#0", "#3", "#6"]);
    }

    #[test]
    fn malformed_messages_are_described_and_still_forwarded() {
        let text = Text::build("hello", 0);
        let truncated = MessageBuf::copy_from_slice(&text.bytes()[..20]);
        let recorder = feed_all(1, &[truncated]);
        assert_eq!(recorder.sent.len(), 1);
        assert_eq!(recorder.logs[0].0, LogLevel::Warn);
        assert!(recorder.logs[0].1.contains("malformed message"), "{}", recorder.logs[0].1);
    }

    #[test]
    fn every_below_one_is_refused() {
        assert!(Print::new(&Params::new().with("every", 0i64), &InitContext::new("p")).is_err());
    }

    #[test]
    fn long_text_is_cut() {
        let long = "a".repeat(200);
        let line = describe(&Text::build(&long, 0));
        assert!(line.contains(&format!("{}…", "a".repeat(TEXT_PREVIEW_CHARS))), "{line}");
    }
}
