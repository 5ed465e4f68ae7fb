//! `io/mcap-replay`: a source that publishes the native channels of an MCAP recording
//! (`cellflow-recording`) as its outputs, so that the downstream half of a recorded run can be
//! re-run offline on exactly the bytes it saw.
//!
//! The graph file declares the outputs, one per replayed topic, named like the recorded port
//! (`outputs: { fragments.frame: cellflow/RgbdFrame }`; inputs read `replay.fragments.frame`).
//! Messages are sent in the file's order (the order they arrived at the recorder), paced by
//! their log times at `rate` (0: as fast as the consumers take them). The whole file is read
//! once when the node is built, so a corrupt or foreign file, a missing topic or a type that
//! differs from the declared one stops the graph before it starts, naming the file and offset.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use cellflow_api::{
    EmitError, InitContext, ListLen, LogLevel, MessageBuf, Operator, OperatorError, OperatorKind, OperatorSpec,
    Outputs, ParamError, ParamSpec, ParamType, Params, SourceState,
};
use cellflow_recording::{MessageStream, ReadMode, RecordingFile, native};

pub struct McapReplay {
    stream: MessageStream,
    path: String,
    /// Topics to replay; empty: every native channel.
    topics: BTreeSet<String>,
    /// Replay speed as a multiple of the recorded one; 0: as fast as possible.
    rate: f64,
    /// The part of the recording to replay, in ns of log time.
    window: (u64, u64),
    /// Log time and wall time of the first message sent.
    origin: Option<(u64, Instant)>,
    /// Topics the graph did not declare as outputs: skipped after the first try.
    undeclared: BTreeSet<String>,
    sent: u64,
    total: u64,
}

impl Operator for McapReplay {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("io/mcap-replay", OperatorKind::Source, "Replays the native channels of an MCAP recording")
            .variadic_outputs()
            .param(ParamSpec::required("path", ParamType::Path, "the MCAP file (`cellflow run --record`)"))
            .param(ParamSpec::with_default(
                "topics",
                ParamType::StringList { len: ListLen::any() },
                cellflow_api::ParamValue::List(vec![]),
                "native topics to replay (`node.output`); empty: every topic declared as an output",
            ))
            .param(ParamSpec::with_default(
                "rate",
                ParamType::Float { min: Some(0.0), max: Some(1000.0) },
                1.0,
                "speed as a multiple of the recorded one; 0: as fast as the consumers take it",
            ))
            .param(ParamSpec::with_default(
                "start_s",
                ParamType::Float { min: Some(0.0), max: Some(1e9) },
                0.0,
                "skip messages logged earlier than this, seconds after the first",
            ))
            .param(ParamSpec::with_default(
                "end_s",
                ParamType::Float { min: Some(0.0), max: Some(1e9) },
                0.0,
                "stop after messages logged this many seconds after the first; 0: to the end",
            ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<McapReplay, OperatorError> {
        let path = params.path("path")?;
        let bad = |reason: String| OperatorError::Param(ParamError::Invalid { name: "path".into(), reason });
        let file = RecordingFile::open(&path).map_err(|e| bad(e.to_string()))?;
        // A file whose writer was killed replays up to its last whole chunk.
        let info = file.info(ReadMode::UpToTruncation).map_err(|e| bad(e.to_string()))?;
        let natives: BTreeMap<&str, (&str, u64)> = info
            .channels
            .iter()
            .filter(|(c, _)| native::is_native(&c.message_encoding))
            .map(|(c, s)| (c.topic.as_str(), (c.schema_name.as_str(), s.count)))
            .collect();
        let topics: BTreeSet<String> = params.str_list("topics")?.into_iter().collect();
        for topic in &topics {
            if !natives.contains_key(topic.as_str()) {
                let available: Vec<&str> = natives.keys().copied().collect();
                return Err(OperatorError::Param(ParamError::Invalid {
                    name: "topics".into(),
                    reason: format!(
                        "{}: no native channel `{topic}` (it has: {})",
                        path.display(),
                        available.join(", ")
                    ),
                }));
            }
        }
        let seconds = |name: &str| -> Result<u64, OperatorError> { Ok((params.f64(name)? * 1e9) as u64) };
        let first = info.span.map_or(0, |(a, _)| a);
        let end = match seconds("end_s")? {
            0 => u64::MAX,
            end => first.saturating_add(end),
        };
        let total =
            natives.iter().filter(|(t, _)| topics.is_empty() || topics.contains(**t)).map(|(_, (_, n))| n).sum();
        Ok(McapReplay {
            stream: file.messages(ReadMode::UpToTruncation).map_err(|e| bad(e.to_string()))?,
            path: path.display().to_string(),
            topics,
            rate: params.f64("rate")?,
            window: (first.saturating_add(seconds("start_s")?), end),
            origin: None,
            undeclared: BTreeSet::new(),
            sent: 0,
            total,
        })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        for message in self.stream.by_ref() {
            let message = message.map_err(OperatorError::other)?;
            let topic = message.channel.topic.as_str();
            if !native::is_native(&message.channel.message_encoding)
                || (!self.topics.is_empty() && !self.topics.contains(topic))
                || self.undeclared.contains(topic)
                || message.log_time < self.window.0
            {
                continue;
            }
            if message.log_time > self.window.1 {
                return Ok(SourceState::Done);
            }
            let buf = MessageBuf::copy_from_slice(&message.data);
            if let Err(e) = buf.raw() {
                return Err(OperatorError::BadInput(format!(
                    "{}: message {} on `{topic}` (record at byte {}) is not a cellflow message: {e}",
                    self.path, message.sequence, message.offset
                )));
            }
            // Pace by log time: the first message goes at once, each later one when its
            // distance from the first, divided by the rate, has passed.
            let (first_log, first_wall) = *self.origin.get_or_insert((message.log_time, Instant::now()));
            if self.rate > 0.0 {
                let due = Duration::from_secs_f64(message.log_time.saturating_sub(first_log) as f64 * 1e-9 / self.rate);
                let wait = (first_wall + due).saturating_duration_since(Instant::now());
                if !wait.is_zero() && !out.sleep(wait) {
                    return Ok(SourceState::Done);
                }
            }
            match out.send(topic, buf) {
                Ok(()) => {
                    self.sent += 1;
                    out.progress(self.sent, Some(self.total));
                    return Ok(SourceState::Continue);
                }
                Err(EmitError::UnknownOutput(_)) => {
                    out.log(LogLevel::Debug, format!("`{topic}` is not an output of this node: skipped"));
                    self.undeclared.insert(topic.to_string());
                }
                Err(e) => return Err(e.into()),
            }
        }
        if let Some(cut) = self.stream.truncation() {
            out.log(LogLevel::Warn, format!("{}; replayed up to there", cut.message));
        }
        Ok(SourceState::Done)
    }
}
