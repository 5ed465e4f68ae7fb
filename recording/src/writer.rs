//! Writing a recording: taps on node outputs hand messages to a bounded queue, and one writer
//! thread turns them into MCAP (chunked, compressed, indexed, with a summary).
//!
//! A key design decision: recording never blocks a sensor path silently. A tap only clones the
//! message's `Arc` into the queue; when the queue is full the tap either drops the message and
//! counts it ([`OverflowPolicy::Drop`], the default) or waits ([`OverflowPolicy::Block`], for
//! runs where every message matters and the producer may slow down). Drops are counted per
//! port, shown live ([`Recorder::stats`]) and written into the file (`cellflow.recording`).
//!
//! Crash safety: chunks are built in memory and written whole (`disable_seeking`), and the
//! writer ends the open chunk and flushes at least every [`RecordOptions::flush_interval`], so a
//! writer killed at any moment leaves a file that reads up to its last complete chunk.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::viewer::log_level as log;
use cellflow_schemas::MessageBuf;
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use mcap::records::{MessageHeader, Metadata};

use crate::viewer::{self, ImageFormat, ViewerMessage};
use crate::{RecordingError, native};

/// Chunk compression.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Compression {
    None,
    #[default]
    Zstd,
    Lz4,
}

impl Compression {
    pub const NAMES: [&'static str; 3] = ["zstd", "lz4", "none"];

    pub fn parse(name: &str) -> Option<Compression> {
        match name {
            "none" => Some(Compression::None),
            "zstd" => Some(Compression::Zstd),
            "lz4" => Some(Compression::Lz4),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Compression::None => "none",
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
        }
    }

    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
        }
    }
}

/// Which channels a recorded port gets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ChannelEncoding {
    /// The cellflow buffer as it is (`cellflow/<Type>`): exact replay.
    Native,
    /// Foxglove well-known schemas (or JSON): for viewers.
    Foxglove,
    /// Both.
    #[default]
    Both,
}

impl ChannelEncoding {
    pub const NAMES: [&'static str; 3] = ["both", "native", "foxglove"];

    pub fn parse(name: &str) -> Option<ChannelEncoding> {
        match name {
            "native" => Some(ChannelEncoding::Native),
            "foxglove" => Some(ChannelEncoding::Foxglove),
            "both" => Some(ChannelEncoding::Both),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ChannelEncoding::Native => "native",
            ChannelEncoding::Foxglove => "foxglove",
            ChannelEncoding::Both => "both",
        }
    }

    fn native(self) -> bool {
        matches!(self, ChannelEncoding::Native | ChannelEncoding::Both)
    }

    fn viewer(self) -> bool {
        matches!(self, ChannelEncoding::Foxglove | ChannelEncoding::Both)
    }
}

/// What a tap does when the recorder's queue is full.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OverflowPolicy {
    /// Drop the new message and count it: the producer never waits for the disk.
    #[default]
    Drop,
    /// Make the producer wait for room: nothing is lost, the producer may slow down.
    Block,
}

impl OverflowPolicy {
    pub const NAMES: [&'static str; 2] = ["drop", "block"];

    pub fn parse(name: &str) -> Option<OverflowPolicy> {
        match name {
            "drop" => Some(OverflowPolicy::Drop),
            "block" => Some(OverflowPolicy::Block),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            OverflowPolicy::Drop => "drop",
            OverflowPolicy::Block => "block",
        }
    }
}

/// How a recording is written.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    pub compression: Compression,
    /// Target uncompressed chunk size in bytes (a chunk holds at least one message).
    pub chunk_size: u64,
    /// Messages the queue between the taps and the writer holds.
    pub queue: usize,
    pub policy: OverflowPolicy,
    /// The longest a written message waits in an open chunk before the chunk is closed and
    /// flushed to the file: what a crash can lose at most, for slow streams.
    pub flush_interval: Duration,
    pub images: ImageFormat,
}

impl Default for RecordOptions {
    fn default() -> RecordOptions {
        RecordOptions {
            compression: Compression::Zstd,
            chunk_size: 4 << 20,
            queue: 64,
            policy: OverflowPolicy::Drop,
            flush_interval: Duration::from_secs(1),
            images: ImageFormat::Raw,
        }
    }
}

/// One port to record.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordedPort {
    /// `node.output`: the native channel's topic.
    pub port: String,
    /// The port's message type name (`cellflow/RgbdFrame`).
    pub type_name: String,
    pub encoding: ChannelEncoding,
}

enum Job {
    Message { port: usize, log_time: u64, message: MessageBuf },
    Log { log_time: u64, level: log::Level, node: String, text: String },
    Finish,
}

#[derive(Default)]
struct PortCounters {
    offered: AtomicU64,
    dropped: AtomicU64,
    written: AtomicU64,
}

#[derive(Default)]
struct Shared {
    ports: Vec<PortCounters>,
    bytes: AtomicU64,
    viewer_errors: AtomicU64,
    failure: Mutex<Option<String>>,
}

/// The recorder: its writer thread, its queue and its counters.
pub struct Recorder {
    path: PathBuf,
    ports: Vec<RecordedPort>,
    options: RecordOptions,
    sender: Sender<Job>,
    thread: Option<JoinHandle<Result<(), RecordingError>>>,
    shared: Arc<Shared>,
    started: Instant,
}

/// The producer's end for one port: cheap to call from a node's thread.
#[derive(Clone)]
pub struct RecordTap {
    port: usize,
    sender: Sender<Job>,
    shared: Arc<Shared>,
    policy: OverflowPolicy,
}

/// Nanoseconds since the Unix epoch, never 0 (a zero log time confuses readers' chunk indexes).
pub fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(1, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)).max(1)
}

impl RecordTap {
    /// Queues `message` for the file, stamped with the time it arrived here. Returns false when
    /// it was dropped (queue full under [`OverflowPolicy::Drop`], or the writer has stopped).
    pub fn offer(&self, message: &MessageBuf) -> bool {
        let counters = &self.shared.ports[self.port];
        counters.offered.fetch_add(1, Ordering::Relaxed);
        let job = Job::Message { port: self.port, log_time: now_ns(), message: message.clone() };
        let sent = match self.policy {
            OverflowPolicy::Drop => match self.sender.try_send(job) {
                Ok(()) => true,
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
            },
            OverflowPolicy::Block => self.sender.send(job).is_ok(),
        };
        if !sent {
            counters.dropped.fetch_add(1, Ordering::Relaxed);
        }
        sent
    }
}

/// Live counters of one recorded port.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PortStats {
    pub port: String,
    /// Messages the port sent while recording.
    pub offered: u64,
    /// Of those, written to the file.
    pub written: u64,
    /// Of those, dropped (queue full, or the writer stopped).
    pub dropped: u64,
}

/// Live counters of the recorder.
#[derive(Clone, Debug, PartialEq)]
pub struct RecorderStats {
    pub path: PathBuf,
    pub ports: Vec<PortStats>,
    /// Message bytes handed to the file (native and viewer payloads, before compression).
    pub bytes: u64,
    /// Messages that could not be converted for viewers (their native copy is in the file).
    pub viewer_errors: u64,
    /// Why the writer stopped, when it failed.
    pub failure: Option<String>,
    pub elapsed: Duration,
}

impl RecorderStats {
    pub fn dropped(&self) -> u64 {
        self.ports.iter().map(|p| p.dropped).sum()
    }

    pub fn written(&self) -> u64 {
        self.ports.iter().map(|p| p.written).sum()
    }
}

impl Recorder {
    /// Creates the file, writes the header, the channels and `metadata` (name and key/value
    /// pairs: the graph, its parameters, overrides), and starts the writer thread.
    pub fn start(
        path: impl AsRef<Path>,
        options: RecordOptions,
        ports: Vec<RecordedPort>,
        metadata: Vec<(String, BTreeMap<String, String>)>,
    ) -> Result<Recorder, RecordingError> {
        let path = path.as_ref().to_path_buf();
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| RecordingError::io(parent, e))?;
        }
        let file = File::create(&path).map_err(|e| RecordingError::io(&path, e))?;
        let mut write_options = mcap::WriteOptions::new()
            .compression(options.compression.to_mcap())
            .chunk_size(Some(options.chunk_size))
            .library(format!("cellflow {}", env!("CARGO_PKG_VERSION")))
            // Chunks built in memory and written whole: a killed writer leaves no half chunk
            // with placeholder lengths, only a cut-off tail.
            .disable_seeking(true);
        if options.compression == Compression::Zstd {
            // One thread: the recorder's cost stays on its own thread, measurable and bounded.
            write_options = write_options.compression_threads(0);
        }
        let mut mcap = write_options
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| RecordingError::write(&path, e))?;
        for (name, values) in &metadata {
            mcap.write_metadata(&Metadata { name: name.clone(), metadata: values.clone() })
                .map_err(|e| RecordingError::write(&path, e))?;
        }
        let mut writer = FileWriter {
            path: path.clone(),
            mcap,
            ports: Vec::with_capacity(ports.len()),
            viewer_channels: HashMap::new(),
            viewer_schemas: HashMap::new(),
            sequences: HashMap::new(),
            images: options.images,
            scratch: Vec::new(),
        };
        for port in &ports {
            let native = if port.encoding.native() { Some(writer.native_channel(port)?) } else { None };
            writer.ports.push(PortChannels {
                port: port.port.clone(),
                type_name: port.type_name.clone(),
                native,
                viewer: port.encoding.viewer(),
            });
        }
        // Channels and metadata reach the file at once: a file killed before its first chunk
        // still names what it was recording.
        writer.mcap.flush().map_err(|e| RecordingError::write(&path, e))?;

        let shared =
            Arc::new(Shared { ports: ports.iter().map(|_| PortCounters::default()).collect(), ..Shared::default() });
        let (sender, receiver) = crossbeam_channel::bounded(options.queue.max(1));
        let thread_shared = shared.clone();
        let thread_options = options.clone();
        let thread = std::thread::Builder::new()
            .name("cf:recorder".into())
            .spawn(move || writer.run(receiver, &thread_options, &thread_shared))
            .map_err(|e| RecordingError::io(&path, e))?;
        Ok(Recorder { path, ports, options, sender, thread: Some(thread), shared, started: Instant::now() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn ports(&self) -> &[RecordedPort] {
        &self.ports
    }

    pub fn options(&self) -> &RecordOptions {
        &self.options
    }

    /// The tap for port number `index` of [`Recorder::ports`].
    pub fn tap(&self, index: usize) -> RecordTap {
        RecordTap { port: index, sender: self.sender.clone(), shared: self.shared.clone(), policy: self.options.policy }
    }

    /// Records an engine log line on `/log` (`foxglove.Log`). Dropped, not waited for, when
    /// the queue is full: a log line never slows a node.
    pub fn log(&self, node: &str, level: log::Level, text: &str) {
        let _ = self.sender.try_send(Job::Log {
            log_time: now_ns(),
            level,
            node: node.to_string(),
            text: text.to_string(),
        });
    }

    pub fn stats(&self) -> RecorderStats {
        let ports = self
            .ports
            .iter()
            .zip(&self.shared.ports)
            .map(|(p, c)| PortStats {
                port: p.port.clone(),
                offered: c.offered.load(Ordering::Relaxed),
                written: c.written.load(Ordering::Relaxed),
                dropped: c.dropped.load(Ordering::Relaxed),
            })
            .collect();
        RecorderStats {
            path: self.path.clone(),
            ports,
            bytes: self.shared.bytes.load(Ordering::Relaxed),
            viewer_errors: self.shared.viewer_errors.load(Ordering::Relaxed),
            failure: self.shared.failure.lock().map(|f| f.clone()).unwrap_or(None),
            elapsed: self.started.elapsed(),
        }
    }

    /// Writes what is queued, the drop counts (`cellflow.recording` metadata) and the summary,
    /// and closes the file. Messages offered after this are dropped and counted.
    pub fn finish(mut self) -> Result<RecorderStats, RecordingError> {
        // Waits for room even under `drop`: the end must reach the writer.
        let _ = self.sender.send(Job::Finish);
        let result = match self.thread.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(RecordingError::write(&self.path, "the writer thread panicked")),
            None => Ok(()),
        };
        let stats = self.stats();
        result.map(|()| stats)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Some(thread) = self.thread.take() {
            let _ = self.sender.send(Job::Finish);
            let _ = thread.join();
        }
    }
}

struct PortChannels {
    port: String,
    type_name: String,
    native: Option<u16>,
    viewer: bool,
}

struct FileWriter {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    ports: Vec<PortChannels>,
    /// Viewer channels by topic, made when their first message comes.
    viewer_channels: HashMap<String, u16>,
    viewer_schemas: HashMap<String, u16>,
    sequences: HashMap<u16, u32>,
    images: ImageFormat,
    scratch: Vec<ViewerMessage>,
}

impl FileWriter {
    fn failed(&self, e: impl std::fmt::Display) -> RecordingError {
        RecordingError::write(&self.path, e)
    }

    fn native_channel(&mut self, port: &RecordedPort) -> Result<u16, RecordingError> {
        let schema = self
            .mcap
            .add_schema(&port.type_name, native::ENCODING, &native::schema_data(&port.type_name))
            .map_err(|e| self.failed(e))?;
        let metadata = native::channel_metadata(&port.port, &port.type_name);
        self.mcap.add_channel(schema, &port.port, native::ENCODING, &metadata).map_err(|e| self.failed(e))
    }

    fn viewer_channel(&mut self, topic: &str, schema: &viewer::ViewerSchema) -> Result<u16, RecordingError> {
        if let Some(&id) = self.viewer_channels.get(topic) {
            return Ok(id);
        }
        let schema_id = match self.viewer_schemas.get(&schema.name) {
            Some(&id) => id,
            None => {
                let id =
                    self.mcap.add_schema(&schema.name, schema.encoding, &schema.data).map_err(|e| self.failed(e))?;
                self.viewer_schemas.insert(schema.name.clone(), id);
                id
            }
        };
        let id = self
            .mcap
            .add_channel(schema_id, topic, schema.message_encoding, &BTreeMap::new())
            .map_err(|e| self.failed(e))?;
        self.viewer_channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(&mut self, channel: u16, log_time: u64, publish_time: u64, data: &[u8]) -> Result<(), RecordingError> {
        let sequence = self.sequences.entry(channel).or_default();
        *sequence = sequence.wrapping_add(1);
        let header = MessageHeader { channel_id: channel, sequence: *sequence, log_time, publish_time };
        self.mcap.write_to_known_channel(&header, data).map_err(|e| self.failed(e))
    }

    fn record(
        &mut self,
        port: usize,
        log_time: u64,
        message: &MessageBuf,
        shared: &Shared,
    ) -> Result<(), RecordingError> {
        let publish_time = message.raw().map_or(0, |raw| raw.timestamp_ns());
        if let Some(channel) = self.ports[port].native {
            self.write(channel, log_time, publish_time, message.bytes())?;
            shared.bytes.fetch_add(message.len() as u64, Ordering::Relaxed);
        }
        if self.ports[port].viewer {
            let mut converted = std::mem::take(&mut self.scratch);
            converted.clear();
            let PortChannels { port: name, type_name, .. } = &self.ports[port];
            match viewer::encode(name, type_name, message, self.images, &mut converted) {
                Ok(()) => {
                    for item in &converted {
                        let channel = self.viewer_channel(&item.topic, &item.schema)?;
                        self.write(channel, log_time, publish_time, &item.data)?;
                        shared.bytes.fetch_add(item.data.len() as u64, Ordering::Relaxed);
                    }
                }
                Err(_) => {
                    shared.viewer_errors.fetch_add(1, Ordering::Relaxed);
                }
            }
            self.scratch = converted;
        }
        shared.ports[port].written.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn log(&mut self, log_time: u64, level: log::Level, node: &str, text: &str) -> Result<(), RecordingError> {
        let schema = viewer::log_schema();
        let channel = self.viewer_channel(viewer::LOG_TOPIC, &schema)?;
        let line = viewer::log_line(log_time, level, node, text);
        self.write(channel, log_time, log_time, &prost::Message::encode_to_vec(&line))
    }

    fn run(mut self, jobs: Receiver<Job>, options: &RecordOptions, shared: &Shared) -> Result<(), RecordingError> {
        let result = self.drain(&jobs, options, shared);
        if let Err(e) = &result
            && let Ok(mut failure) = shared.failure.lock()
        {
            *failure = Some(e.to_string());
        }
        // Whatever happened, end the file so that it reads: counts, summary, footer.
        let closed = self.close(options, shared);
        // Later offers fail at once (and count as drops): nobody listens any more.
        drop(jobs);
        result.and(closed)
    }

    fn drain(&mut self, jobs: &Receiver<Job>, options: &RecordOptions, shared: &Shared) -> Result<(), RecordingError> {
        let mut dirty = false;
        let mut next_flush = Instant::now() + options.flush_interval;
        loop {
            let wait = next_flush.saturating_duration_since(Instant::now());
            match jobs.recv_timeout(wait) {
                Ok(Job::Message { port, log_time, message }) => {
                    self.record(port, log_time, &message, shared)?;
                    dirty = true;
                }
                Ok(Job::Log { log_time, level, node, text }) => {
                    self.log(log_time, level, &node, &text)?;
                    dirty = true;
                }
                Ok(Job::Finish) | Err(RecvTimeoutError::Disconnected) => return Ok(()),
                Err(RecvTimeoutError::Timeout) => {}
            }
            if Instant::now() >= next_flush {
                if dirty {
                    self.mcap.flush().map_err(|e| self.failed(e))?;
                    dirty = false;
                }
                next_flush = Instant::now() + options.flush_interval;
            }
        }
    }

    fn close(&mut self, options: &RecordOptions, shared: &Shared) -> Result<(), RecordingError> {
        let mut counts = BTreeMap::from([
            ("compression".to_string(), options.compression.name().to_string()),
            ("policy".to_string(), options.policy.name().to_string()),
            ("queue".to_string(), options.queue.to_string()),
        ]);
        let mut dropped = 0;
        for (port, c) in self.ports.iter().zip(&shared.ports) {
            let d = c.dropped.load(Ordering::Relaxed);
            dropped += d;
            counts.insert(format!("offered.{}", port.port), c.offered.load(Ordering::Relaxed).to_string());
            counts.insert(format!("dropped.{}", port.port), d.to_string());
        }
        counts.insert("dropped".to_string(), dropped.to_string());
        counts.insert("viewer_errors".to_string(), shared.viewer_errors.load(Ordering::Relaxed).to_string());
        self.mcap
            .write_metadata(&Metadata { name: crate::META_RECORDING.to_string(), metadata: counts })
            .map_err(|e| self.failed(e))?;
        self.mcap.finish().map_err(|e| self.failed(e))?;
        Ok(())
    }
}
