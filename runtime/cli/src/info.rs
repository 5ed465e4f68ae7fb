//! `cellflow info FILE.mcap`: what a recording holds, like `mcap info`: channels with their
//! schemas, message counts, rates and time span, chunks and compression, how the run was made,
//! and whether the file is complete (a killed writer leaves no summary; it still reads up to its
//! last whole chunk).

use std::path::PathBuf;
use std::process::ExitCode;

use cellflow_recording::{META_GRAPH, META_RECORDING, ReadMode, RecordingFile, RecordingInfo};

#[derive(clap::Args)]
pub struct InfoArgs {
    /// The MCAP file.
    #[arg(value_name = "FILE")]
    file: PathBuf,
}

pub fn main(args: InfoArgs) -> anyhow::Result<ExitCode> {
    let info = match RecordingFile::open(&args.file).and_then(|f| f.info(ReadMode::UpToTruncation)) {
        Ok(info) => info,
        Err(err) => {
            eprintln!("error: {err}");
            return Ok(ExitCode::FAILURE);
        }
    };
    print!("{}", report(&info));
    Ok(ExitCode::SUCCESS)
}

fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

pub fn report(info: &RecordingInfo) -> String {
    let mut out = String::new();
    let line = |out: &mut String, text: String| {
        out.push_str(&text);
        out.push('\n');
    };
    line(&mut out, format!("file:      {} ({:.1} MB)", info.path.display(), info.file_bytes as f64 / 1e6));
    if let Some(graph) = info.metadata(META_GRAPH) {
        let name = graph.get("name").map_or("?", String::as_str);
        let path = graph.get("path").map_or("?", String::as_str);
        line(&mut out, format!("graph:     {name} ({path})"));
    }
    match info.span {
        Some((a, b)) => line(
            &mut out,
            format!(
                "span:      {:.3} s, log times {:.3} .. {:.3} (s since the Unix epoch)",
                seconds(b - a),
                seconds(a),
                seconds(b)
            ),
        ),
        None => line(&mut out, "span:      no messages".to_string()),
    }
    line(&mut out, format!("messages:  {}", info.messages));
    let compression: Vec<String> = info
        .compressions
        .iter()
        .map(|(name, n)| format!("{}: {n}", if name.is_empty() { "none" } else { name }))
        .collect();
    line(&mut out, format!("chunks:    {} ({})", info.chunks, compression.join(", ")));
    match (&info.truncation, info.has_summary) {
        (Some(cut), _) => line(
            &mut out,
            format!("complete:  no: {}; everything before it reads (the writer did not finish)", cut.message),
        ),
        (None, true) => line(&mut out, "complete:  yes (summary and footer)".to_string()),
        (None, false) => line(&mut out, "complete:  no summary".to_string()),
    }
    if let Some(recording) = info.metadata(META_RECORDING) {
        let dropped = recording.get("dropped").map_or("?", String::as_str);
        let policy = recording.get("policy").map_or("?", String::as_str);
        line(&mut out, format!("dropped:   {dropped} (policy {policy})"));
    }
    line(&mut out, "channels:".to_string());
    let width = info.channels.iter().map(|(c, _)| c.topic.len()).max().unwrap_or(5);
    let schema_width = info.channels.iter().map(|(c, _)| c.schema_name.len()).max().unwrap_or(6);
    for (channel, stats) in &info.channels {
        let rate = stats.rate_hz().map_or("-".to_string(), |hz| format!("{hz:.2} Hz"));
        line(
            &mut out,
            format!(
                "  ({:>3}) {:<width$}  {:>6} msgs  {:>10}  {:<schema_width$}  [{}/{}]",
                channel.id,
                channel.topic,
                stats.count,
                rate,
                channel.schema_name,
                channel.message_encoding,
                channel.schema_encoding
            ),
        );
    }
    out
}
