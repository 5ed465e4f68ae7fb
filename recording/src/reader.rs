//! Reading a recording: a walk over the file's records that knows where it is, so that a file
//! that does not read fails with the byte offset and the kind of the record where it stopped,
//! never with a panic.
//!
//! A key design decision: the top level of the file (magic, then `opcode u8 | length u64 |
//! body` records) is walked here, and only each record's body is handed to the `mcap` crate's
//! parsers (`parse_record`, `ChunkReader`, which checks chunk CRCs). The crate's own streams
//! say what is wrong but not where; the walk supplies the where.
//!
//! A file whose writer was killed has no summary and usually ends inside a chunk. Reading it
//! with [`ReadMode::UpToTruncation`] yields every message of every complete chunk and then
//! reports where the file stops ([`MessageStream::truncation`]).

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{self, Record, op};

use crate::RecordingError;

/// The eight bytes every MCAP file starts and ends with.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Opcode (1 B) and length (8 B) in front of every record.
const RECORD_PREFIX: usize = 9;

/// The name of a record kind, as the MCAP specification calls it.
pub fn record_kind(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        0x80..=0xff => "private",
        _ => "unknown",
    }
}

/// How far a reader goes in a file that ends early.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReadMode {
    /// The whole file must read, footer and closing magic included.
    Strict,
    /// Stop quietly where the file ends inside a record (a killed writer) and report it through
    /// [`MessageStream::truncation`]; a corrupt record is still an error.
    UpToTruncation,
}

/// An MCAP file, mapped into memory; clones share the map.
#[derive(Clone)]
pub struct RecordingFile {
    path: Arc<PathBuf>,
    bytes: Arc<Bytes>,
}

enum Bytes {
    Mapped(memmap2::Mmap),
    Empty,
}

impl RecordingFile {
    pub fn open(path: impl AsRef<Path>) -> Result<RecordingFile, RecordingError> {
        let path = Arc::new(path.as_ref().to_path_buf());
        let file = std::fs::File::open(&*path).map_err(|e| RecordingError::io(&path, e))?;
        let len = file.metadata().map_err(|e| RecordingError::io(&path, e))?.len();
        let bytes = if len == 0 {
            Bytes::Empty
        } else {
            // SAFETY: the map is read-only; a file truncated by someone else while it is mapped
            // is outside what this reader can defend against (as for any mapped reader).
            Bytes::Mapped(unsafe { memmap2::Mmap::map(&file) }.map_err(|e| RecordingError::io(&path, e))?)
        };
        Ok(RecordingFile { path, bytes: Arc::new(bytes) })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn bytes(&self) -> &[u8] {
        match &*self.bytes {
            Bytes::Mapped(map) => map,
            Bytes::Empty => &[],
        }
    }

    /// Every message in file order (the order the recorder wrote them: arrival order).
    pub fn messages(&self, mode: ReadMode) -> Result<MessageStream, RecordingError> {
        Walker::new(&self.path, self.bytes())?;
        Ok(MessageStream {
            file: self.clone(),
            at: MAGIC.len(),
            ended: false,
            mode,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            pending: VecDeque::new(),
            truncation: None,
            metadata: Vec::new(),
            chunks: 0,
            compressions: BTreeMap::new(),
            has_summary: false,
            finished: false,
        })
    }

    /// Reads the whole file: channels, counts, time span, metadata (`cellflow info`).
    pub fn info(&self, mode: ReadMode) -> Result<RecordingInfo, RecordingError> {
        let mut stream = self.messages(mode)?;
        let mut per_channel: BTreeMap<u16, ChannelStats> = BTreeMap::new();
        let mut messages = 0u64;
        let mut span: Option<(u64, u64)> = None;
        for message in &mut stream {
            let message = message?;
            messages += 1;
            let stats = per_channel.entry(message.channel.id).or_default();
            stats.count += 1;
            stats.bytes += message.data.len() as u64;
            stats.first_log_time = Some(stats.first_log_time.map_or(message.log_time, |t| t.min(message.log_time)));
            stats.last_log_time = Some(stats.last_log_time.map_or(message.log_time, |t| t.max(message.log_time)));
            span = Some(match span {
                None => (message.log_time, message.log_time),
                Some((a, b)) => (a.min(message.log_time), b.max(message.log_time)),
            });
        }
        let mut channels: Vec<(ChannelInfo, ChannelStats)> = stream
            .channels
            .values()
            .map(|c| ((**c).clone(), per_channel.get(&c.id).cloned().unwrap_or_default()))
            .collect();
        channels.sort_by(|a, b| a.0.topic.cmp(&b.0.topic));
        Ok(RecordingInfo {
            path: (*self.path).clone(),
            file_bytes: self.bytes().len() as u64,
            messages,
            span,
            channels,
            chunks: stream.chunks,
            compressions: stream.compressions.clone(),
            metadata: stream.metadata.clone(),
            has_summary: stream.has_summary,
            truncation: stream.truncation.clone(),
        })
    }
}

/// A channel as its record in the file declares it, with its schema.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

/// What one channel holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ChannelStats {
    pub count: u64,
    pub bytes: u64,
    pub first_log_time: Option<u64>,
    pub last_log_time: Option<u64>,
}

impl ChannelStats {
    /// Messages per second over the channel's own span (none for fewer than two messages).
    pub fn rate_hz(&self) -> Option<f64> {
        let (a, b) = (self.first_log_time?, self.last_log_time?);
        (self.count > 1 && b > a).then(|| (self.count - 1) as f64 / ((b - a) as f64 * 1e-9))
    }
}

/// Where a truncated file stops: the offset and kind of the record it ends in.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    pub offset: u64,
    pub kind: &'static str,
    /// The error a strict read gives, in words.
    pub message: String,
}

/// Everything `cellflow info` prints.
#[derive(Clone, Debug)]
pub struct RecordingInfo {
    pub path: PathBuf,
    pub file_bytes: u64,
    pub messages: u64,
    /// First and last log time (ns since the Unix epoch).
    pub span: Option<(u64, u64)>,
    /// Sorted by topic.
    pub channels: Vec<(ChannelInfo, ChannelStats)>,
    pub chunks: u64,
    /// Chunks per compression (`""` is none).
    pub compressions: BTreeMap<String, u64>,
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// The writer finished: the file has a summary section and a footer.
    pub has_summary: bool,
    pub truncation: Option<Truncation>,
}

impl RecordingInfo {
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata.iter().find(|(n, _)| n == name).map(|(_, m)| m)
    }
}

/// One message as read from the file.
#[derive(Clone, Debug)]
pub struct RecordedMessage {
    pub channel: Arc<ChannelInfo>,
    pub sequence: u32,
    /// When the message arrived at the recorder (ns since the Unix epoch).
    pub log_time: u64,
    /// The message's own stamp.
    pub publish_time: u64,
    pub data: Vec<u8>,
    /// Offset of the record that holds it (the chunk, for messages in chunks).
    pub offset: u64,
}

/// The top-level records of a file, each with its offset.
struct Walker<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    at: usize,
    /// The footer and the closing magic were read.
    ended: bool,
}

struct TopRecord<'a> {
    offset: u64,
    opcode: u8,
    body: &'a [u8],
}

impl<'a> Walker<'a> {
    fn new(path: &'a Path, bytes: &'a [u8]) -> Result<Walker<'a>, RecordingError> {
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            let found = if bytes.is_empty() {
                "nothing (the file is empty)".to_string()
            } else {
                format!("{:02x?}", &bytes[..bytes.len().min(MAGIC.len())])
            };
            return Err(RecordingError::NotMcap { path: path.display().to_string(), found });
        }
        Ok(Walker { path, bytes, at: MAGIC.len(), ended: false })
    }

    fn path(&self) -> String {
        self.path.display().to_string()
    }

    fn next_record(&mut self) -> Option<Result<TopRecord<'a>, RecordingError>> {
        if self.ended {
            return None;
        }
        let offset = self.at as u64;
        let left = self.bytes.len() - self.at;
        if left == 0 {
            self.ended = true;
            return Some(Err(RecordingError::Truncated {
                path: self.path(),
                offset,
                kind: "footer",
                need: RECORD_PREFIX as u64,
                available: 0,
            }));
        }
        let opcode = self.bytes[self.at];
        if left < RECORD_PREFIX {
            self.ended = true;
            return Some(Err(RecordingError::Truncated {
                path: self.path(),
                offset,
                kind: record_kind(opcode),
                need: RECORD_PREFIX as u64,
                available: left as u64,
            }));
        }
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&self.bytes[self.at + 1..self.at + RECORD_PREFIX]);
        let len = u64::from_le_bytes(len_bytes);
        let available = (left - RECORD_PREFIX) as u64;
        if len > available {
            self.ended = true;
            return Some(Err(RecordingError::Truncated {
                path: self.path(),
                offset,
                kind: record_kind(opcode),
                need: len.saturating_add(RECORD_PREFIX as u64),
                available: left as u64,
            }));
        }
        let start = self.at + RECORD_PREFIX;
        let end = start + len as usize;
        self.at = end;
        if opcode == op::FOOTER {
            self.ended = true;
            let rest = &self.bytes[end..];
            if rest.len() < MAGIC.len() && MAGIC.starts_with(rest) {
                return Some(Err(RecordingError::Truncated {
                    path: self.path(),
                    offset: end as u64,
                    kind: "closing magic",
                    need: MAGIC.len() as u64,
                    available: rest.len() as u64,
                }));
            }
            if rest != MAGIC {
                let kind = "footer";
                let reason = if rest.len() < MAGIC.len() {
                    format!("the closing magic is cut short ({} of 8 B)", rest.len())
                } else if &rest[..MAGIC.len()] != MAGIC {
                    "the footer is not followed by the closing magic".to_string()
                } else {
                    format!("{} B follow the closing magic", rest.len() - MAGIC.len())
                };
                return Some(Err(RecordingError::Corrupt { path: self.path(), offset, kind, reason }));
            }
        }
        Some(Ok(TopRecord { offset, opcode, body: &self.bytes[start..end] }))
    }
}

/// Messages in file order; schemas, channels, chunks and metadata are taken in on the way.
pub struct MessageStream {
    file: RecordingFile,
    /// Where the next top-level record starts, and whether the walk has ended.
    at: usize,
    ended: bool,
    mode: ReadMode,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    schemas: HashMap<u16, (String, String)>,
    /// Messages of the chunk being read, with the chunk's offset.
    pending: VecDeque<RecordedMessage>,
    truncation: Option<Truncation>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    chunks: u64,
    compressions: BTreeMap<String, u64>,
    has_summary: bool,
    finished: bool,
}

impl MessageStream {
    /// Where the file stopped early, once the stream has ended (only in
    /// [`ReadMode::UpToTruncation`]).
    pub fn truncation(&self) -> Option<&Truncation> {
        self.truncation.as_ref()
    }

    /// The channels declared so far, by id.
    pub fn channels(&self) -> impl Iterator<Item = &Arc<ChannelInfo>> {
        self.channels.values()
    }

    /// The metadata records read so far.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    fn corrupt(&self, offset: u64, kind: &'static str, reason: impl std::fmt::Display) -> RecordingError {
        RecordingError::Corrupt { path: self.file.path.display().to_string(), offset, kind, reason: reason.to_string() }
    }

    /// Takes in one record (top-level, or inside the chunk at `offset`).
    fn take(&mut self, record: Record<'_>, offset: u64, kind: &'static str) -> Result<(), RecordingError> {
        match record {
            Record::Schema { header, data: _ } => {
                if header.id == 0 {
                    return Err(self.corrupt(offset, kind, "a schema with id 0"));
                }
                self.schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(channel) => {
                let (schema_name, schema_encoding) = if channel.schema_id == 0 {
                    (String::new(), String::new())
                } else {
                    match self.schemas.get(&channel.schema_id) {
                        Some(s) => s.clone(),
                        None => {
                            let reason = format!(
                                "channel `{}` names schema {}, which comes nowhere before it",
                                channel.topic, channel.schema_id
                            );
                            return Err(self.corrupt(offset, kind, reason));
                        }
                    }
                };
                let info = ChannelInfo {
                    id: channel.id,
                    topic: channel.topic,
                    message_encoding: channel.message_encoding,
                    schema_name,
                    schema_encoding,
                    metadata: channel.metadata,
                };
                match self.channels.get(&info.id) {
                    Some(existing) if **existing != info => {
                        let reason = format!("channel {} is declared twice, differently (`{}`)", info.id, info.topic);
                        return Err(self.corrupt(offset, kind, reason));
                    }
                    Some(_) => {}
                    None => {
                        self.channels.insert(info.id, Arc::new(info));
                    }
                }
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id).cloned() else {
                    let reason = format!("a message on channel {}, which comes nowhere before it", header.channel_id);
                    return Err(self.corrupt(offset, kind, reason));
                };
                self.pending.push_back(RecordedMessage {
                    channel,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                    offset,
                });
            }
            Record::Metadata(records::Metadata { name, metadata }) => self.metadata.push((name, metadata)),
            Record::DataEnd(_) => self.has_summary = true,
            _ => {}
        }
        Ok(())
    }

    fn read_chunk(&mut self, offset: u64, body: &[u8]) -> Result<(), RecordingError> {
        let record = parse(op::CHUNK, body).map_err(|e| self.corrupt(offset, "chunk", e))?;
        let Record::Chunk { header, data } = record else {
            return Err(self.corrupt(offset, "chunk", "does not parse as a chunk"));
        };
        *self.compressions.entry(header.compression.clone()).or_default() += 1;
        self.chunks += 1;
        let content = decompress(&header, &data).map_err(|e| self.corrupt(offset, "chunk", e))?;
        if header.uncompressed_crc != 0 {
            let crc = crc32fast::hash(&content);
            if crc != header.uncompressed_crc {
                let reason = format!("CRC of its records is {crc:08x}, the chunk says {:08x}", header.uncompressed_crc);
                return Err(self.corrupt(offset, "chunk", reason));
            }
        }
        // The records inside, framed like the top level; every length is checked against what
        // the chunk holds before anything is read or allocated.
        let mut at = 0usize;
        while at < content.len() {
            let left = content.len() - at;
            let opcode = content[at];
            let kind = record_kind(opcode);
            let inside = |what: String| format!("at byte {at} of the chunk's records: {what}");
            if left < RECORD_PREFIX {
                return Err(self.corrupt(offset, kind, inside(format!("{left} B left, a record needs 9"))));
            }
            let len = u64::from_le_bytes(content[at + 1..at + RECORD_PREFIX].try_into().expect("8 bytes"));
            if len > (left - RECORD_PREFIX) as u64 {
                let what = format!("claims {len} B, the chunk has {} B left", left - RECORD_PREFIX);
                return Err(self.corrupt(offset, kind, inside(what)));
            }
            let body = &content[at + RECORD_PREFIX..at + RECORD_PREFIX + len as usize];
            let record = parse(opcode, body).map_err(|e| self.corrupt(offset, kind, inside(e)))?;
            self.take(record, offset, kind)?;
            at += RECORD_PREFIX + len as usize;
        }
        Ok(())
    }

    /// The data section's CRC (in the data end record) and the summary's (in the footer).
    fn check_crc(&self, bytes: &[u8], record: &Record<'_>, offset: u64) -> Result<(), RecordingError> {
        let (kind, saved, covered) = match record {
            Record::DataEnd(end) if end.data_section_crc != 0 => ("data end", end.data_section_crc, 0..offset as usize),
            Record::Footer(footer) if footer.summary_crc != 0 && footer.summary_start != 0 => {
                // From the summary's start through the footer's summary_offset_start field.
                let end = offset as usize + RECORD_PREFIX + 16;
                let start = footer.summary_start as usize;
                if start > offset as usize {
                    let reason = format!("the summary starts at byte {start}, after the footer");
                    return Err(self.corrupt(offset, "footer", reason));
                }
                ("footer", footer.summary_crc, start..end)
            }
            _ => return Ok(()),
        };
        let crc = crc32fast::hash(&bytes[covered.clone()]);
        if crc == saved {
            return Ok(());
        }
        let what = if kind == "footer" { "summary section" } else { "data section" };
        let reason = format!(
            "CRC of the {what} (bytes {}..{}) is {crc:08x}, the record says {saved:08x}",
            covered.start, covered.end
        );
        Err(self.corrupt(offset, kind, reason))
    }

    fn advance(&mut self) -> Result<bool, RecordingError> {
        let file = self.file.clone();
        let mut walker = Walker { path: &file.path, bytes: file.bytes(), at: self.at, ended: self.ended };
        let next = walker.next_record();
        (self.at, self.ended) = (walker.at, walker.ended);
        let Some(next) = next else { return Ok(false) };
        let record = match next {
            Ok(record) => record,
            Err(RecordingError::Truncated { offset, kind, .. }) if self.mode == ReadMode::UpToTruncation => {
                let message = next_err_text(&walker, offset, kind);
                self.truncation = Some(Truncation { offset, kind, message });
                return Ok(false);
            }
            Err(e) => return Err(e),
        };
        let TopRecord { offset, opcode, body } = record;
        let kind = record_kind(opcode);
        if opcode == op::CHUNK {
            self.read_chunk(offset, body)?;
        } else if opcode == op::HEADER && offset != MAGIC.len() as u64 {
            return Err(self.corrupt(offset, kind, "a second header"));
        } else {
            let parsed = parse(opcode, body).map_err(|e| self.corrupt(offset, kind, e))?;
            self.check_crc(file.bytes(), &parsed, offset)?;
            // Schemas and channels repeat in the summary; only those in the data section count
            // as the file's own (the summary copies are checked to agree).
            self.take(parsed, offset, kind)?;
        }
        Ok(true)
    }
}

/// The largest chunk this reader decompresses (a chunk holds at least one message; the
/// largest cellflow messages, a dense cloud or a 4K RGB-D frame, are far below this).
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// The records of a chunk, uncompressed; the size the chunk claims bounds every allocation.
fn decompress<'d>(header: &records::ChunkHeader, data: &'d [u8]) -> Result<Cow<'d, [u8]>, String> {
    let size = header.uncompressed_size;
    if size > MAX_CHUNK_BYTES {
        return Err(format!("claims {size} B of records, more than the {MAX_CHUNK_BYTES} B a chunk may hold here"));
    }
    let size = size as usize;
    match header.compression.as_str() {
        "" if data.len() == size => Ok(Cow::Borrowed(data)),
        "" => Err(format!("uncompressed, {} B of records where it claims {size}", data.len())),
        "zstd" => {
            let content = zstd::bulk::decompress(data, size).map_err(|e| format!("zstd: {e}"))?;
            if content.len() != size {
                return Err(format!("zstd gave {} B where the chunk claims {size}", content.len()));
            }
            Ok(Cow::Owned(content))
        }
        "lz4" => {
            use std::io::Read;
            let decoder = lz4::Decoder::new(data).map_err(|e| format!("lz4: {e}"))?;
            let mut content = Vec::with_capacity(size);
            decoder.take(size as u64 + 1).read_to_end(&mut content).map_err(|e| format!("lz4: {e}"))?;
            if content.len() != size {
                return Err(format!("lz4 gave {} B where the chunk claims {size}", content.len()));
            }
            Ok(Cow::Owned(content))
        }
        other => Err(format!("unknown compression `{other}`")),
    }
}

/// `mcap`'s record parser, with any panic inside it (a length it trusts) turned into an error.
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'static>, String> {
    match std::panic::catch_unwind(|| mcap::read::parse_record(opcode, body).map(Record::into_owned)) {
        Ok(Ok(record)) => Ok(record),
        Ok(Err(e)) => Err(e.to_string()),
        Err(_) => Err("the record's lengths do not fit its bytes".to_string()),
    }
}

fn next_err_text(walker: &Walker, offset: u64, kind: &'static str) -> String {
    format!("{}: the file ends inside the {kind} record at byte {offset}", walker.path())
}

impl Iterator for MessageStream {
    type Item = Result<RecordedMessage, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(message) = self.pending.pop_front() {
                return Some(Ok(message));
            }
            if self.finished {
                return None;
            }
            match self.advance() {
                Ok(true) => {}
                Ok(false) => {
                    self.finished = true;
                    return None;
                }
                Err(e) => {
                    self.finished = true;
                    return Some(Err(e));
                }
            }
        }
    }
}
