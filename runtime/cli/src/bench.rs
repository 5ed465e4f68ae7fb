//! `cellflow bench`: one-hop in-process latency and throughput through the executor's own edge
//! (`cellflow_engine::executor::edge`), for payloads from 64 B to a 6 MiB frame.
//!
//! Method. Latency: one message in flight at a time. The sender builds a `cellflow/Image` in a
//! fresh buffer (writing every payload byte), then reads `monotonic_ns()`, then sends; the
//! receiver reads `monotonic_ns()` as soon as `recv` returns, and only then checks every byte,
//! outside the timed span, and acknowledges. The span is thus the hop alone: queueing, the
//! consumer's wake-up, moving one `Arc`. Throughput: a pipelined stream over a queue of
//! `--queue` messages, from before the first build to the last arrival (building included).

use std::process::ExitCode;
use std::thread;
use std::time::Duration;

use anyhow::{Context, bail};
use cellflow_api::{MessageBuf, QueuePolicy};
use cellflow_engine::executor::{EdgeReceiver, edge};
use cellflow_engine::stop_signal::StopSignal;
use cellflow_schemas::{Encoding, Image, ImageView, monotonic_ns};
use serde::Serialize;

use crate::bench_stats::{Latency, human, summarize};

/// Latency target at every payload size, in microseconds.
const TARGET_P50_US: f64 = 10.0;
/// Throughput target at 64 B, messages per second.
const TARGET_SMALL_MSGS_PER_S: f64 = 1e6;
/// Queue depth of the latency runs: the default depth of an input port.
const LATENCY_QUEUE: usize = 4;
/// Upper bound of payload bytes built per throughput run, so that a 6 MiB run stays short.
const THROUGHPUT_BYTES_BUDGET: usize = 512 << 20;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Timed latency samples per payload size (after a warm-up of a tenth as many).
    #[arg(long, default_value_t = 2000)]
    messages: usize,
    /// Messages of the pipelined throughput stream (fewer for large payloads, at most 512 MiB in all).
    #[arg(long, default_value_t = 1_000_000)]
    throughput_messages: usize,
    /// Payload sizes, e.g. `64,64KiB,1MiB,6MiB` (suffixes B, KiB, MiB, GiB; also K, M, G);
    /// default `64,64KiB,1MiB,6MiB`, and `40MiB` too with `--cross-process`.
    #[arg(long, value_delimiter = ',', value_parser = parse_size)]
    sizes: Vec<usize>,
    /// Queue depth of the throughput stream.
    #[arg(long, default_value_t = 1024)]
    queue: usize,
    /// Idle pause before each latency sample, in microseconds. The consumer's wake-up cost grows
    /// with how long it has been idle (its CPU goes to sleep); an equal pause at every size shows
    /// that the payload size itself costs nothing.
    #[arg(long, default_value_t = 0)]
    gap_us: u64,
    /// Measure one hop between two processes through a shared-memory edge (iceoryx2) instead
    /// of two threads (`bench_shm.rs`; the sender is a child process of this binary).
    #[arg(long)]
    cross_process: bool,
    /// With `--cross-process`: how long the receiver polls before it sleeps on its wake-up
    /// event, in microseconds (0, the default of every edge: it sleeps at once).
    #[arg(long, default_value_t = 0, requires = "cross_process")]
    spin_us: u64,
}

/// Payload sizes when `--sizes` is not given.
const DEFAULT_SIZES: [usize; 4] = [64, 64 << 10, 1 << 20, 6 << 20];
const DEFAULT_CROSS_PROCESS_SIZES: [usize; 5] = [64, 64 << 10, 1 << 20, 6 << 20, 40 << 20];

#[derive(Serialize)]
struct BenchReport {
    edge: &'static str,
    latency_queue: usize,
    latency_gap_us: u64,
    throughput_queue: usize,
    results: Vec<SizeResult>,
    targets: Targets,
}

#[derive(Serialize)]
struct SizeResult {
    payload_bytes: usize,
    latency: Latency,
    throughput: Throughput,
}

#[derive(Serialize)]
struct Throughput {
    messages: usize,
    msgs_per_s: f64,
    mib_per_s: f64,
}

#[derive(Serialize)]
struct Targets {
    p50_us_at_every_size: f64,
    p50_met: bool,
    small_msgs_per_s: f64,
    small_throughput_met: Option<bool>,
}

pub fn main(mut args: BenchArgs) -> anyhow::Result<ExitCode> {
    if args.messages == 0 || args.throughput_messages == 0 {
        bail!("--messages and --throughput-messages must be at least 1");
    }
    if args.cross_process {
        let sizes = if args.sizes.is_empty() { DEFAULT_CROSS_PROCESS_SIZES.to_vec() } else { args.sizes };
        let options = crate::bench_shm::BenchShmArgs::new(
            args.json,
            args.messages,
            args.throughput_messages,
            sizes,
            args.queue,
            args.spin_us,
        );
        return crate::bench_shm::main(options);
    }
    if args.sizes.is_empty() {
        args.sizes = DEFAULT_SIZES.to_vec();
    }
    let mut results = Vec::with_capacity(args.sizes.len());
    for &size in &args.sizes {
        if u32::try_from(size).is_err() {
            bail!("payload size {size} B is larger than one image row can be (4 GiB)");
        }
        let gap = Duration::from_micros(args.gap_us);
        let latency =
            measure_latency(size, args.messages, gap).with_context(|| format!("latency at {}", human(size)))?;
        let count = args.throughput_messages.min((THROUGHPUT_BYTES_BUDGET / size.max(1)).max(50));
        let throughput =
            measure_throughput(size, count, args.queue).with_context(|| format!("throughput at {}", human(size)))?;
        results.push(SizeResult { payload_bytes: size, latency, throughput });
    }
    let targets = Targets {
        p50_us_at_every_size: TARGET_P50_US,
        p50_met: results.iter().all(|r| r.latency.p50_us <= TARGET_P50_US),
        small_msgs_per_s: TARGET_SMALL_MSGS_PER_S,
        small_throughput_met: results
            .iter()
            .find(|r| r.payload_bytes == 64)
            .map(|r| r.throughput.msgs_per_s >= TARGET_SMALL_MSGS_PER_S),
    };
    let report = BenchReport {
        edge: "cellflow_engine::executor::edge (crossbeam bounded channel of Arc'd buffers)",
        latency_queue: LATENCY_QUEUE,
        latency_gap_us: args.gap_us,
        throughput_queue: args.queue,
        results,
        targets,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(ExitCode::SUCCESS)
}

/// A message of `size` payload bytes, every byte set to the sequence number's low byte.
fn build(size: usize, seq: u64) -> anyhow::Result<MessageBuf> {
    Ok(Image::new(size as u32, 1, Encoding::Mono8).build_with(|pixels| pixels.fill(seq as u8))?)
}

/// Checks that `message` is the `seq`-th one, byte for byte.
fn check(message: &MessageBuf, size: usize, seq: u64) -> anyhow::Result<()> {
    let view = ImageView::parse(message)?;
    let pixels = view.image.bytes();
    if pixels.len() != size || pixels.iter().any(|&b| b != seq as u8) {
        bail!("message {seq} arrived with the wrong bytes");
    }
    Ok(())
}

fn measure_latency(size: usize, samples: usize, gap: Duration) -> anyhow::Result<Latency> {
    let warmup = (samples / 10).max(1);
    let total = warmup + samples;
    let (tx, rx) = edge(LATENCY_QUEUE, QueuePolicy::Block);
    let (ack_tx, ack_rx) = crossbeam_channel::bounded::<u64>(1);
    let receiver = thread::Builder::new().name("bench-rx".into()).spawn(move || -> anyhow::Result<()> {
        for seq in 0..total as u64 {
            let message = rx.recv().context("the sender ended early")?;
            let arrived = monotonic_ns();
            check(&message, size, seq)?;
            drop(message);
            ack_tx.send(arrived).context("the sender ended early")?;
        }
        Ok(())
    })?;

    let never = StopSignal::new();
    let mut spans_ns = Vec::with_capacity(samples);
    for seq in 0..total as u64 {
        if !gap.is_zero() {
            thread::sleep(gap);
        }
        let message = build(size, seq)?;
        let sent = monotonic_ns();
        tx.send(message, &never)?;
        let Ok(arrived) = ack_rx.recv() else { break };
        if seq >= warmup as u64 {
            spans_ns.push(arrived.saturating_sub(sent));
        }
    }
    drop(tx);
    receiver.join().map_err(|_| anyhow::anyhow!("the receiver thread panicked"))??;
    if spans_ns.len() != samples {
        bail!("only {} of {samples} messages came back", spans_ns.len());
    }
    Ok(summarize(spans_ns))
}

fn measure_throughput(size: usize, count: usize, queue: usize) -> anyhow::Result<Throughput> {
    let (tx, rx) = edge(queue, QueuePolicy::Block);
    let receiver = thread::Builder::new().name("bench-rx".into()).spawn(move || drain(rx, size, count))?;
    let never = StopSignal::new();
    let start = monotonic_ns();
    for seq in 0..count as u64 {
        tx.send(build(size, seq)?, &never)?;
    }
    drop(tx);
    let last_arrival = receiver.join().map_err(|_| anyhow::anyhow!("the receiver thread panicked"))??;
    let seconds = last_arrival.saturating_sub(start).max(1) as f64 * 1e-9;
    Ok(Throughput {
        messages: count,
        msgs_per_s: count as f64 / seconds,
        mib_per_s: (count * size) as f64 / seconds / (1 << 20) as f64,
    })
}

/// Receives `count` messages, checking each; returns the arrival time of the last.
fn drain(rx: EdgeReceiver, size: usize, count: usize) -> anyhow::Result<u64> {
    let mut last = 0;
    for seq in 0..count as u64 {
        let message = rx.recv().context("the sender ended early")?;
        last = monotonic_ns();
        // The first and last bytes only: checking every byte would make this a memory benchmark.
        let view = ImageView::parse(&message)?;
        let pixels = view.image.bytes();
        if pixels.len() != size || pixels.first() != Some(&(seq as u8)) || pixels.last() != Some(&(seq as u8)) {
            bail!("message {seq} arrived with the wrong bytes");
        }
    }
    Ok(last)
}

fn print_table(report: &BenchReport) {
    println!("one hop through {}", report.edge);
    println!(
        "latency: one message in flight, queue {}, idle gap {} µs; throughput: pipelined, queue {}",
        report.latency_queue, report.latency_gap_us, report.throughput_queue
    );
    println!();
    println!(
        "{:>9}  {:>8}  {:>9}  {:>9}  {:>9}  {:>10}  {:>13}  {:>10}",
        "payload", "samples", "p50 µs", "p99 µs", "max µs", "stream", "msg/s", "MiB/s"
    );
    for r in &report.results {
        println!(
            "{:>9}  {:>8}  {:>9.2}  {:>9.2}  {:>9.2}  {:>10}  {:>13.0}  {:>10.0}",
            human(r.payload_bytes),
            r.latency.samples,
            r.latency.p50_us,
            r.latency.p99_us,
            r.latency.max_us,
            r.throughput.messages,
            r.throughput.msgs_per_s,
            r.throughput.mib_per_s
        );
    }
    println!();
    let mark = |met: bool| if met { "met" } else { "NOT met" };
    println!("target p50 <= {TARGET_P50_US} µs at every size: {}", mark(report.targets.p50_met));
    match report.targets.small_throughput_met {
        Some(met) => println!("target >= 1 M msg/s at 64 B: {}", mark(met)),
        None => println!("target >= 1 M msg/s at 64 B: not measured (64 not in --sizes)"),
    }
}

/// Parses `64`, `64B`, `64KiB`, `1MiB`, `6M`, `1.5MiB`.
fn parse_size(text: &str) -> Result<usize, String> {
    let text = text.trim();
    let split = text.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(text.len());
    let (number, unit) = text.split_at(split);
    let value: f64 = number.parse().map_err(|_| format!("`{text}` is not a size like 64, 64KiB or 6MiB"))?;
    let scale = match unit.trim() {
        "" | "B" => 1.0,
        "K" | "KiB" | "k" => 1024.0,
        "M" | "MiB" => 1024.0 * 1024.0,
        "G" | "GiB" => 1024.0 * 1024.0 * 1024.0,
        other => return Err(format!("unknown size unit `{other}` in `{text}` (use B, KiB, MiB or GiB)")),
    };
    let bytes = value * scale;
    if !(1.0..=u32::MAX as f64).contains(&bytes) || bytes.fract() != 0.0 {
        return Err(format!("`{text}` must be a whole number of bytes between 1 B and 4 GiB"));
    }
    Ok(bytes as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_binary_units_and_bad_ones_are_refused() {
        assert_eq!(parse_size("64"), Ok(64));
        assert_eq!(parse_size("64KiB"), Ok(64 << 10));
        assert_eq!(parse_size("6MiB"), Ok(6 << 20));
        assert_eq!(parse_size("1.5K"), Ok(1536));
        assert!(parse_size("6 parsecs").is_err());
        assert!(parse_size("0").is_err());
        assert!(parse_size("").is_err());
    }

    #[test]
    fn a_short_run_measures_every_size_and_checks_the_bytes() {
        let latency = measure_latency(4096, 20, Duration::ZERO).expect("latency run");
        assert_eq!(latency.samples, 20);
        assert!(latency.p50_us <= latency.p99_us && latency.p99_us <= latency.max_us);
        let throughput = measure_throughput(64, 500, 8).expect("throughput run");
        assert_eq!(throughput.messages, 500);
        assert!(throughput.msgs_per_s > 0.0);
    }
}
