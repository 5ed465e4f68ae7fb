//! `cellflow bench --cross-process`: one-hop **cross-process** latency and throughput through the
//! shared-memory edge (`cellflow_engine::shm`), for payloads from 64 B to a 40 MiB frame.
//!
//! Method. This process is the receiver; the sender is a child process running this binary's
//! hidden `bench-shm-sender` subcommand. Latency: one message in flight at a time. The sender
//! loans a sample, builds a `cellflow/Image` in it (writing every payload byte), then reads
//! `monotonic_ns()` (CLOCK_MONOTONIC is one clock for all processes of the machine) and writes
//! it into the message's envelope, then sends. The receiver reads `monotonic_ns()` as soon as
//! the message is in its hands: that is the *arrival* span (queueing, the wake-up of another
//! process, wrapping the sample as a `MessageBuf`; no byte is copied). Then it checks every
//! byte, outside that span, and reads the clock again: the *read-inclusive* span, which adds
//! one pass over the payload (memory bandwidth). Then it acknowledges over a second edge.
//! Throughput: a pipelined stream over a `block` queue (at most 256 MiB queued), from the
//! first send stamp to the last arrival; the receiver checks the first and last payload byte.

use std::process::{Child, Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::{Context, bail};
use cellflow_api::QueuePolicy;
use cellflow_engine::shm::{EdgeSpec, InstanceId, ShmDomain, ShmParticipant, ShmReceiver, ShmRecvError, ShmSender};
use cellflow_engine::stop_signal::StopSignal;
use cellflow_schemas::{Encoding, Image, ImageView, MessageBuf, MessageLayout, Tick, monotonic_ns};
use serde::Serialize;

use crate::bench_stats::{Latency, human, summarize};

/// Arrival p50 target at 6 MiB, microseconds.
const TARGET_P50_US_AT_6MIB: f64 = 20.0;
/// Queue depth of the latency runs: the default depth of an input port.
const LATENCY_QUEUE: usize = 4;
/// Payload bytes moved per latency run at most, so that a 40 MiB run stays short.
const LATENCY_BYTES_BUDGET: usize = 4 << 30;
/// Payload bytes moved per throughput run at most.
const THROUGHPUT_BYTES_BUDGET: usize = 2 << 30;
/// Queued bytes of the throughput stream at most (each queued sample is shared memory in use).
const THROUGHPUT_QUEUE_BYTES: usize = 256 << 20;
/// Queue depth of the throughput stream at most: every queued or held sample is a slot of the
/// sender's pool, twice over (the edge admits a restarted subscriber).
const MAX_STREAM_QUEUE: usize = 64;
/// How long either side waits for the other before it gives up.
const PEER_TIMEOUT: Duration = Duration::from_secs(20);

const DATA_EDGE: &str = "bench.out-bench.in";
const ACK_EDGE: &str = "bench.ack-bench.ack";
const STREAM_EDGE: &str = "bench.stream-bench.stream";

/// What `cellflow bench --cross-process` measures.
pub struct BenchShmArgs {
    json: bool,
    /// Timed latency samples per payload size (after a warm-up of a tenth as many); fewer for
    /// large payloads (at most 4 GiB per size in all, at least 50).
    messages: usize,
    /// Messages of the pipelined throughput stream (fewer for large payloads, at most 2 GiB).
    throughput_messages: usize,
    sizes: Vec<usize>,
    /// Queue depth of the throughput stream (at most 64, and at most 256 MiB queued).
    queue: usize,
    /// How long the receiver polls before it sleeps on the wake-up event (0: sleep at once).
    spin_us: u64,
}

impl BenchShmArgs {
    pub fn new(
        json: bool,
        messages: usize,
        throughput_messages: usize,
        sizes: Vec<usize>,
        queue: usize,
        spin_us: u64,
    ) -> BenchShmArgs {
        BenchShmArgs { json, messages, throughput_messages, sizes, queue, spin_us }
    }
}

/// The child's orders (hidden subcommand `bench-shm-sender`).
#[derive(clap::Args)]
pub struct SenderArgs {
    #[arg(long)]
    prefix: String,
    #[arg(long)]
    instance: String,
    #[arg(long)]
    size: usize,
    #[arg(long)]
    latency_messages: usize,
    #[arg(long)]
    throughput_messages: usize,
    #[arg(long)]
    queue: usize,
}

#[derive(Serialize)]
struct BenchReport {
    transport: &'static str,
    latency_queue: usize,
    receiver_spin_us: u64,
    results: Vec<SizeResult>,
    targets: Targets,
}

#[derive(Serialize)]
struct SizeResult {
    payload_bytes: usize,
    /// Send stamp (after the payload was written) to the message in the receiver's hands.
    arrival: Latency,
    /// Send stamp to the end of the receiver's check of every byte.
    read_inclusive: Latency,
    throughput: Throughput,
}

#[derive(Serialize)]
struct Throughput {
    messages: usize,
    queue: usize,
    msgs_per_s: f64,
    mib_per_s: f64,
}

#[derive(Serialize)]
struct Targets {
    arrival_p50_us_at_6mib: f64,
    met: Option<bool>,
}

pub fn main(args: BenchShmArgs) -> anyhow::Result<ExitCode> {
    if args.messages == 0 || args.throughput_messages == 0 || args.queue == 0 {
        bail!("--messages, --throughput-messages and --queue must be at least 1");
    }
    let domain = ShmDomain::default();
    let mut results = Vec::with_capacity(args.sizes.len());
    for &size in &args.sizes {
        if u32::try_from(size).is_err() {
            bail!("payload size {size} B is larger than one image row can be (4 GiB)");
        }
        let latency_messages = args.messages.min((LATENCY_BYTES_BUDGET / size).max(50));
        let throughput_messages = args.throughput_messages.min((THROUGHPUT_BYTES_BUDGET / size).max(50));
        let queue = args.queue.min(MAX_STREAM_QUEUE).min((THROUGHPUT_QUEUE_BYTES / size).max(2));
        let spin = Duration::from_micros(args.spin_us);
        let result = measure(&domain, size, latency_messages, throughput_messages, queue, spin)
            .with_context(|| format!("cross-process run at {}", human(size)))?;
        results.push(result);
    }
    let met = results.iter().find(|r| r.payload_bytes == 6 << 20).map(|r| r.arrival.p50_us <= TARGET_P50_US_AT_6MIB);
    let report = BenchReport {
        transport: "cellflow_engine::shm (iceoryx2 0.10 publish-subscribe, [u8] slices, loaned samples)",
        latency_queue: LATENCY_QUEUE,
        receiver_spin_us: args.spin_us,
        results,
        targets: Targets { arrival_p50_us_at_6mib: TARGET_P50_US_AT_6MIB, met },
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(ExitCode::SUCCESS)
}

/// The message of `size` payload bytes: a one-row mono8 image.
fn image(size: usize, seq: u64) -> Image {
    Image::new(size as u32, 1, Encoding::Mono8).timestamp_ns(seq)
}

/// Byte `k` of message `seq`: `(seq + 7 k) mod 256`. It repeats every 256 bytes, so writing and
/// checking go block by block (memcpy and memcmp speed, as a real producer and consumer would).
fn pattern(seq: u64, k: usize) -> u8 {
    (seq as usize).wrapping_add(k.wrapping_mul(7)) as u8
}

fn pattern_block(seq: u64) -> [u8; 256] {
    std::array::from_fn(|k| pattern(seq, k))
}

fn data_spec(size: usize, depth: usize) -> anyhow::Result<EdgeSpec> {
    let total = image(size, 0).layout()?.total_len();
    Ok(EdgeSpec::new(depth, QueuePolicy::Block).max_message_len(total))
}

/// Kills the child if the run fails half-way, so that no sender outlives the benchmark.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

fn measure(
    domain: &ShmDomain,
    size: usize,
    latency_messages: usize,
    throughput_messages: usize,
    queue: usize,
    spin: Duration,
) -> anyhow::Result<SizeResult> {
    let instance = InstanceId::generate(&format!("bench-{size}"));
    let participant = domain.join(&instance, "receiver")?;
    let mut data = participant.receiver(DATA_EDGE, data_spec(size, LATENCY_QUEUE)?.spin(spin))?;
    let mut stream = participant.receiver(STREAM_EDGE, data_spec(size, queue)?)?;
    let ack = participant.sender(ACK_EDGE, EdgeSpec::new(1, QueuePolicy::Block).max_message_len(256))?;
    let warmup = (latency_messages / 10).max(1);

    let child = Command::new(std::env::current_exe().context("the path of this binary")?)
        .arg("bench-shm-sender")
        .args(["--prefix", &domain.prefix(), "--instance", instance.as_str()])
        .args(["--size", &size.to_string(), "--queue", &queue.to_string()])
        .args(["--latency-messages", &(warmup + latency_messages).to_string()])
        .args(["--throughput-messages", &throughput_messages.to_string()])
        .stdin(Stdio::null())
        .spawn()
        .context("cannot start the sender process")?;
    let mut child = ChildGuard(child);

    let never = StopSignal::new();
    let mut arrival_ns = Vec::with_capacity(latency_messages);
    let mut read_ns = Vec::with_capacity(latency_messages);
    for seq in 0..(warmup + latency_messages) as u64 {
        let message = receive(&mut data, &mut child)?;
        let arrived = monotonic_ns();
        let sent = message.raw()?.timestamp_ns();
        check_every_byte(&message, size, seq)?;
        let read = monotonic_ns();
        drop(message);
        if seq >= warmup as u64 {
            arrival_ns.push(arrived.saturating_sub(sent));
            read_ns.push(read.saturating_sub(sent));
        }
        ack.send_copy(&Tick::build(seq, arrived), &never)?;
    }

    let mut first_sent = None;
    let mut last_arrival = 0;
    for seq in 0..throughput_messages as u64 {
        let message = receive(&mut stream, &mut child)?;
        last_arrival = monotonic_ns();
        let raw = message.raw()?;
        first_sent.get_or_insert(raw.timestamp_ns());
        check_ends(&message, size, seq)?;
    }
    let status = child.0.wait()?;
    if !status.success() {
        bail!("the sender process ended with {status}");
    }
    let seconds = last_arrival.saturating_sub(first_sent.unwrap_or(last_arrival)).max(1) as f64 * 1e-9;
    Ok(SizeResult {
        payload_bytes: size,
        arrival: summarize(arrival_ns),
        read_inclusive: summarize(read_ns),
        throughput: Throughput {
            messages: throughput_messages,
            queue,
            msgs_per_s: throughput_messages.saturating_sub(1) as f64 / seconds,
            mib_per_s: (throughput_messages.saturating_sub(1) * size) as f64 / seconds / (1 << 20) as f64,
        },
    })
}

fn receive(rx: &mut ShmReceiver, child: &mut ChildGuard) -> anyhow::Result<MessageBuf> {
    match rx.recv_timeout(PEER_TIMEOUT) {
        Ok(message) => Ok(message),
        Err(ShmRecvError::Empty | ShmRecvError::Closed) => {
            let status = child.0.try_wait().ok().flatten();
            bail!("the sender stopped sending (exit status: {status:?})")
        }
        Err(e) => Err(e.into()),
    }
}

fn check_every_byte(message: &MessageBuf, size: usize, seq: u64) -> anyhow::Result<()> {
    let view = ImageView::parse(message)?;
    let pixels = view.image.bytes();
    let block = pattern_block(seq);
    if pixels.len() != size || !pixels.chunks(256).all(|chunk| chunk == &block[..chunk.len()]) {
        bail!("message {seq} arrived with the wrong bytes");
    }
    Ok(())
}

/// The first and last bytes only: checking every byte would make the stream a memory benchmark.
fn check_ends(message: &MessageBuf, size: usize, seq: u64) -> anyhow::Result<()> {
    let view = ImageView::parse(message)?;
    let pixels = view.image.bytes();
    if pixels.len() != size || pixels[0] != pattern(seq, 0) || pixels[size - 1] != pattern(seq, size - 1) {
        bail!("stream message {seq} arrived with the wrong bytes");
    }
    Ok(())
}

/// The child: sends the latency messages one at a time (waiting for each acknowledgement), then
/// the throughput stream.
pub fn sender_main(args: SenderArgs) -> anyhow::Result<ExitCode> {
    let domain = ShmDomain::new(&args.prefix)?;
    let participant: ShmParticipant = domain.join(&InstanceId::parse(&args.instance)?, "sender")?;
    let data = participant.sender(DATA_EDGE, data_spec(args.size, LATENCY_QUEUE)?)?;
    let stream = participant.sender(STREAM_EDGE, data_spec(args.size, args.queue)?)?;
    let mut ack = participant.receiver(ACK_EDGE, EdgeSpec::new(1, QueuePolicy::Block).max_message_len(256))?;
    let never = StopSignal::new();
    for seq in 0..args.latency_messages as u64 {
        send_stamped(&data, args.size, seq, true, &never)?;
        ack.recv_timeout(PEER_TIMEOUT).context("no acknowledgement from the receiver")?;
    }
    for seq in 0..args.throughput_messages as u64 {
        send_stamped(&stream, args.size, seq, false, &never)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Builds message `seq` in a loaned sample, writing every payload byte, then stamps the send
/// time into its envelope and sends it.
fn send_stamped(tx: &ShmSender, size: usize, seq: u64, every_byte: bool, interrupt: &StopSignal) -> anyhow::Result<()> {
    let image = image(size, seq);
    let mut loan = tx.loan(image.layout()?.total_len())?;
    let bytes = loan.bytes_mut();
    image.build_in(bytes, |pixels| {
        if every_byte {
            let block = pattern_block(seq);
            pixels.chunks_mut(256).for_each(|chunk| chunk.copy_from_slice(&block[..chunk.len()]));
        } else {
            // The stream writes every byte too (a memset), and the two the receiver checks.
            pixels.fill(0);
            pixels[0] = pattern(seq, 0);
            pixels[size - 1] = pattern(seq, size - 1);
        }
    })?;
    MessageLayout::set_timestamp(bytes, monotonic_ns());
    loan.send(interrupt)?;
    Ok(())
}

fn print_table(report: &BenchReport) {
    println!("one hop between two processes through {}", report.transport);
    println!(
        "latency: one message in flight, queue {}, receiver polls {} µs before it sleeps; throughput: pipelined block queue",
        report.latency_queue, report.receiver_spin_us
    );
    println!();
    println!(
        "{:>8}  {:>7}  {:>9}  {:>9}  {:>9}  {:>11}  {:>11}  {:>7}  {:>11}  {:>9}",
        "payload", "samples", "p50 µs", "p99 µs", "max µs", "read p50", "read p99", "queue", "msg/s", "MiB/s"
    );
    for r in &report.results {
        println!(
            "{:>8}  {:>7}  {:>9.2}  {:>9.2}  {:>9.2}  {:>11.2}  {:>11.2}  {:>7}  {:>11.0}  {:>9.0}",
            human(r.payload_bytes),
            r.arrival.samples,
            r.arrival.p50_us,
            r.arrival.p99_us,
            r.arrival.max_us,
            r.read_inclusive.p50_us,
            r.read_inclusive.p99_us,
            r.throughput.queue,
            r.throughput.msgs_per_s,
            r.throughput.mib_per_s
        );
    }
    println!();
    match report.targets.met {
        Some(met) => println!(
            "target arrival p50 <= {TARGET_P50_US_AT_6MIB} µs at 6 MiB: {}",
            if met { "met" } else { "NOT met" }
        ),
        None => {
            println!("target arrival p50 <= {TARGET_P50_US_AT_6MIB} µs at 6 MiB: not measured (6MiB not in --sizes)")
        }
    }
}
