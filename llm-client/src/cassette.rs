//! Cassettes: every exchange with a model kept as one JSON line (`key`, the full request body,
//! the full reply body), so that a session recorded against a real model can be replayed by
//! anyone, offline, and tests need no network.
//!
//! The key is the SHA-256 of the request body in canonical form (object keys sorted, no
//! whitespace: what `serde_json` writes for a `Value` without `preserve_order`), so the same
//! request replays the same reply whatever server it was recorded from. Headers, and with them
//! the API key, are never part of an entry.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::LlmError;

/// What a client does with its endpoint and its cassette.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CassetteMode {
    /// Call the endpoint; keep nothing.
    Live,
    /// Call the endpoint and append every successful exchange to the cassette.
    Record,
    /// Answer from the cassette only, with no network; a request not in it is an error.
    Replay,
}

impl CassetteMode {
    pub fn parse(word: &str) -> Option<CassetteMode> {
        match word {
            "live" => Some(CassetteMode::Live),
            "record" => Some(CassetteMode::Record),
            "replay" => Some(CassetteMode::Replay),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            CassetteMode::Live => "live",
            CassetteMode::Record => "record",
            CassetteMode::Replay => "replay",
        }
    }
}

/// One recorded exchange.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CassetteEntry {
    /// [`request_key`] of `request`.
    pub key: String,
    /// The request body as sent.
    pub request: Value,
    /// The reply body as received (a chat-completions object).
    pub reply: Value,
    /// Free text about where the entry came from (`recorded from <model>`, `hand-written`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// The stable hash of a request body: SHA-256 (hex) of its canonical JSON.
pub fn request_key(request: &Value) -> String {
    let canonical = serde_json::to_string(request).expect("a Value always serialises");
    let digest = Sha256::digest(canonical.as_bytes());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// A cassette file: loaded whole for replay, appended line by line when recording.
#[derive(Debug)]
pub struct Cassette {
    path: PathBuf,
    entries: HashMap<String, CassetteEntry>,
    writer: Option<Mutex<File>>,
}

impl Cassette {
    /// Loads `path` for replay. A line that is not an entry is an error naming the line; a
    /// key recorded twice answers with its last entry.
    pub fn open(path: &Path) -> Result<Cassette, LlmError> {
        let file = File::open(path).map_err(|source| LlmError::CassetteIo { path: path.to_path_buf(), source })?;
        let mut entries = HashMap::new();
        for (i, line) in BufReader::new(file).lines().enumerate() {
            let line = line.map_err(|source| LlmError::CassetteIo { path: path.to_path_buf(), source })?;
            if line.trim().is_empty() {
                continue;
            }
            let entry: CassetteEntry = serde_json::from_str(&line).map_err(|e| LlmError::CassetteFormat {
                path: path.to_path_buf(),
                line: i + 1,
                reason: e.to_string(),
            })?;
            let key = request_key(&entry.request);
            if key != entry.key {
                return Err(LlmError::CassetteFormat {
                    path: path.to_path_buf(),
                    line: i + 1,
                    reason: format!(
                        "key {} does not match its request (hash {key}); was the request edited?",
                        entry.key
                    ),
                });
            }
            entries.insert(key, entry);
        }
        Ok(Cassette { path: path.to_path_buf(), entries, writer: None })
    }

    /// Opens `path` for recording: created if missing, appended to if not (its entries are
    /// loaded too, so a recording session can also answer repeats).
    pub fn record_to(path: &Path) -> Result<Cassette, LlmError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .map_err(|source| LlmError::CassetteIo { path: path.to_path_buf(), source })?;
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|source| LlmError::CassetteIo { path: path.to_path_buf(), source })?;
        let mut cassette = Cassette::open(path)?;
        cassette.writer = Some(Mutex::new(file));
        Ok(cassette)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The recorded reply for request key `key`.
    pub fn lookup(&self, key: &str) -> Option<&CassetteEntry> {
        self.entries.get(key)
    }

    /// Appends `entry` as one line and flushes it (a crash loses at most the exchange in flight).
    pub fn append(&self, entry: &CassetteEntry) -> Result<(), LlmError> {
        let Some(writer) = &self.writer else {
            return Err(LlmError::Config(format!(
                "cassette {} is open for replay, not recording",
                self.path.display()
            )));
        };
        let mut line = serde_json::to_string(entry).expect("an entry always serialises");
        line.push('\n');
        let mut file = writer.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        file.write_all(line.as_bytes())
            .and_then(|()| file.flush())
            .map_err(|source| LlmError::CassetteIo { path: self.path.clone(), source })
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    #[test]
    fn key_ignores_object_key_order_but_not_content() {
        let a = json!({"model": "m", "messages": [{"role": "user", "content": "hi"}], "temperature": 0.1});
        let b: Value =
            serde_json::from_str(r#"{"temperature":0.1,"messages":[{"content":"hi","role":"user"}],"model":"m"}"#)
                .unwrap();
        assert_eq!(request_key(&a), request_key(&b));
        let c = json!({"model": "m", "messages": [{"role": "user", "content": "hi!"}], "temperature": 0.1});
        assert_ne!(request_key(&a), request_key(&c));
        assert_eq!(request_key(&a).len(), 64);
    }

    #[test]
    fn entries_round_trip_and_an_edited_request_is_caught() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/c.jsonl");
        let request = json!({"model": "m", "messages": []});
        let entry = CassetteEntry {
            key: request_key(&request),
            request: request.clone(),
            reply: json!({"choices": []}),
            note: Some("hand-written".into()),
        };
        Cassette::record_to(&path).unwrap().append(&entry).unwrap();
        let cassette = Cassette::open(&path).unwrap();
        assert_eq!(cassette.lookup(&entry.key), Some(&entry));
        assert!(Cassette::open(&path).unwrap().append(&entry).is_err(), "replay cassettes are read-only");

        let mut edited = entry.clone();
        edited.request = json!({"model": "other", "messages": []});
        std::fs::write(&path, serde_json::to_string(&edited).unwrap() + "\n").unwrap();
        let err = Cassette::open(&path).unwrap_err().to_string();
        assert!(err.contains("line 1") && err.contains("does not match"), "{err}");
        std::fs::write(&path, "not json\n").unwrap();
        assert!(matches!(Cassette::open(&path), Err(LlmError::CassetteFormat { line: 1, .. })));
    }
}
