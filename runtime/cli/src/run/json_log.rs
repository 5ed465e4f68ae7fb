//! `--log-format json`: one JSON object per line on stdout, for machines. Every event carries
//! `t`, seconds since the run started (`stage-progress` events: `node`, `stage`, `done`,
//! `total`); the last line is the `summary`, whose nodes carry their last `stage`.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use cellflow_api::LogLevel;
use cellflow_engine::executor::{Event, GraphSnapshot, RunReport, StartError};
use serde_json::{Value, json};

use super::RunObserver;
use crate::check::LoadFailure;

pub struct JsonLog {
    started: Instant,
    /// Operator logs below this level are left out.
    min_level: LogLevel,
}

impl JsonLog {
    pub fn new(min_level: LogLevel) -> JsonLog {
        JsonLog { started: Instant::now(), min_level }
    }
}

impl RunObserver for JsonLog {
    fn event(&mut self, event: &Event) {
        if let Event::Log { level, .. } = event
            && *level < self.min_level
        {
            return;
        }
        let mut value =
            serde_json::to_value(event).unwrap_or_else(|e| json!({ "event": "unprintable", "error": e.to_string() }));
        if let Value::Object(fields) = &mut value {
            fields.insert("t".into(), json!(self.started.elapsed().as_secs_f64()));
        }
        write_line(&value);
    }

    fn refresh(&mut self, _snapshot: &GraphSnapshot) {}

    fn recording(&mut self, stats: &cellflow_recording::RecorderStats, closed: bool) {
        if closed {
            let mut value = crate::record::stats_json(stats);
            if let Value::Object(fields) = &mut value {
                fields.insert("t".into(), json!(self.started.elapsed().as_secs_f64()));
            }
            write_line(&value);
        }
    }

    fn finish(&mut self, report: &RunReport) {
        let mut value = serde_json::to_value(report).unwrap_or_else(|e| json!({ "error": e.to_string() }));
        if let Value::Object(fields) = &mut value {
            fields.insert("event".into(), json!("summary"));
        }
        write_line(&value);
    }
}

pub fn load_failed(file: &Path, failure: &LoadFailure) {
    write_line(&json!({
        "event": "load-failed",
        "file": file.display().to_string(),
        "problems": super::load_failure_lines(failure),
    }));
}

pub fn start_failed(graph: &str, error: &StartError) {
    let problems: Vec<String> = error.to_string().lines().map(str::to_string).collect();
    write_line(&json!({ "event": "start-failed", "graph": graph, "problems": problems }));
}

fn write_line(value: &Value) {
    let mut out = std::io::stdout().lock();
    // A closed stdout (a consumer that went away) must not stop the graph; there is nobody to tell.
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}
