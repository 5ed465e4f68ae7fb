//! Outlets: a node output wired to shared-memory edges (`Executor::outlet`, `ShmOutlet`), in one
//! test process. Where the memory of `Outputs::loan` comes from, and what each edge counts:
//!
//! - an output whose consumers are all in other processes lends a sample of its first edge,
//!   published without a copy; a second such edge of the same output gets a copy;
//! - an output that also feeds an in-process consumer lends heap memory; the edge gets a copy;
//! - a loan larger than the edge carries is refused with an error that names the output.

use cellflow_api::{
    InitContext, Input, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType, Params,
    PortSpec, PortType, QueuePolicy, Registry, SourceState,
};
use cellflow_engine::executor::{Executor, Outcome, RunReport};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::shm::bridge::ShmOutlet;
use cellflow_engine::shm::{EdgeSpec, InstanceId, ShmDomain, ShmParticipant, ShmReceiver, ShmRecvError};
use cellflow_schemas::{Encoding, Image, ImageView, type_names};

mod process_support;
use process_support::*;

const MESSAGES: u64 = 5;

fn image(sequence: u64, width: u32) -> Image {
    Image::new(width, 4, Encoding::Mono8).timestamp_ns(sequence)
}

/// Sends `MESSAGES` small images, each built in a loan, on both of its outputs.
struct LoanSource {
    sequence: u64,
    width: u32,
}

impl Operator for LoanSource {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/loan-source", OperatorKind::Source, "images built in loans")
            .output(PortSpec::new("remote", PortType::Named(type_names::IMAGE), "to other processes only"))
            .output(PortSpec::new("mixed", PortType::Named(type_names::IMAGE), "in-process and to another"))
            .param(ParamSpec::with_default("width", ParamType::Int { min: Some(1), max: None }, 8i64, "pixels"))
    }
    fn new(params: &Params, _: &InitContext) -> Result<LoanSource, OperatorError> {
        Ok(LoanSource { sequence: 0, width: params.i64("width")? as u32 })
    }
    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if self.sequence == MESSAGES {
            return Ok(SourceState::Done);
        }
        // Counted before sending, so that a failed send does not repeat forever.
        let sequence = self.sequence;
        self.sequence += 1;
        for port in ["remote", "mixed"] {
            let image = image(sequence, self.width);
            let mut buffer = out.loan(port, image.layout()?.total_len())?;
            image.build_in(buffer.bytes_mut(), |pixels| pixels.fill(sequence as u8 + 1))?;
            out.send_loan(port, buffer)?;
        }
        Ok(SourceState::Continue)
    }
}

/// Checks each image it gets.
struct CheckImages;

impl Operator for CheckImages {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/check-images", OperatorKind::Sink, "checks images").input(PortSpec::new(
            "in",
            PortType::Named(type_names::IMAGE),
            "images",
        ))
    }
    fn new(_: &Params, _: &InitContext) -> Result<CheckImages, OperatorError> {
        Ok(CheckImages)
    }
    fn on_input(&mut self, input: Input<'_>, _: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = ImageView::parse(input.message)?;
        let expected = view.timestamp_ns as u8 + 1;
        if !view.image.bytes().iter().all(|&b| b == expected) {
            return Err(OperatorError::BadInput(format!("image {} is damaged", view.timestamp_ns)));
        }
        Ok(())
    }
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    registry.register::<LoanSource>().register::<CheckImages>();
    registry
}

const GRAPH: &str = "graph: outlets
nodes:
  src:
    op: test/loan-source
    params: { width: WIDTH }
  local:
    op: test/check-images
    inputs: { in: src.mixed }
";

const EDGES: [(&str, &str); 3] =
    [("remote", "src.remote-a.in"), ("remote", "src.remote-b.in"), ("mixed", "src.mixed-c.in")];

/// The consuming side of the edges, in this process: drop the receivers before the node.
struct Consumer {
    receivers: Vec<ShmReceiver>,
    _node: ShmParticipant,
    domain: ShmDomain,
}

impl Consumer {
    /// Closes every receiver and the node; returns the files the test left in `/dev/shm`.
    fn finish(self) -> Vec<String> {
        let Consumer { receivers, _node, domain } = self;
        drop(receivers);
        drop(_node);
        leftover_files(&domain)
    }
}

/// Runs the graph with the three edges of [`EDGES`] as outlets, each read here by a receiver.
fn run(test: &str, width: u32, spec: EdgeSpec) -> (RunReport, Consumer) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("graph.yaml");
    std::fs::write(&path, GRAPH.replace("WIDTH", &width.to_string())).expect("graph file");
    let graph = load_graph(&GraphSource::read(&path).expect("graph file"), &registry(), &[]).expect("a graph");
    let domain = unique_domain(test);
    let instance = InstanceId::generate(test);
    let consumer = domain.join(&instance, "consumer").expect("an iceoryx2 node");
    // Receivers first, so that `block` senders find them connected.
    let receivers: Vec<ShmReceiver> =
        EDGES.iter().map(|(_, edge)| consumer.receiver(edge, spec).expect("a receiver")).collect();
    let registry = registry();
    let mut executor = Executor::new(&graph, &registry);
    for (output, edge) in EDGES {
        let outlet = ShmOutlet::open(&domain, &instance, "producer", edge, spec).expect("an outlet");
        executor = executor.outlet("src", output, Box::new(outlet));
    }
    let report = executor.start().expect("started").wait();
    (report, Consumer { receivers, _node: consumer, domain })
}

/// Takes every message of one receiver, checked, until the sender's end of stream.
fn drain(receiver: &mut ShmReceiver) -> Vec<u64> {
    let mut sequences = Vec::new();
    loop {
        match receiver.recv_timeout(PATIENCE) {
            Ok(message) => {
                let view = ImageView::parse(&message).expect("an image");
                assert!(view.image.bytes().iter().all(|&b| b == view.timestamp_ns as u8 + 1), "intact");
                sequences.push(view.timestamp_ns);
            }
            Err(ShmRecvError::Closed) => return sequences,
            Err(e) => panic!("{}: {e}", receiver.edge()),
        }
    }
}

fn counts(report: &RunReport, edge: &str) -> (u64, u64, u64) {
    let src = report.node("src").expect("src");
    let outlet = src.outlets.iter().find(|o| o.edge == edge).unwrap_or_else(|| panic!("outlet {edge}"));
    (outlet.counts.sent, outlet.counts.loaned, outlet.counts.copied)
}

#[test]
fn the_first_edge_of_an_all_remote_output_lends_its_samples_the_others_get_copies() {
    let spec = EdgeSpec::new(8, QueuePolicy::Block).max_message_len(1 << 16);
    let (report, mut consumer) = run("outlets", 8, spec);
    assert_eq!(report.outcome, Outcome::Completed, "{report:?}");
    for receiver in &mut consumer.receivers {
        assert_eq!(drain(receiver), (0..MESSAGES).collect::<Vec<_>>(), "{}", receiver.edge());
    }
    // `remote` feeds two other processes: the first edge publishes the loaned sample.
    assert_eq!(counts(&report, "src.remote-a.in"), (MESSAGES, MESSAGES, 0));
    assert_eq!(counts(&report, "src.remote-b.in"), (MESSAGES, 0, MESSAGES));
    // `mixed` also feeds `local` in this process: heap memory, shared in-process, copied out.
    assert_eq!(counts(&report, "src.mixed-c.in"), (MESSAGES, 0, MESSAGES));
    let local = report.node("local").expect("local");
    assert_eq!((local.messages_in, local.errors), (MESSAGES, 0));
    assert_eq!(report.node("src").expect("src").messages_out, 2 * MESSAGES);
    assert_eq!(consumer.finish(), Vec::<String>::new());
}

#[test]
fn a_loan_larger_than_the_edge_carries_is_an_error_naming_the_output() {
    let spec = EdgeSpec::new(2, QueuePolicy::DropOldest).max_message_len(256);
    let (report, consumer) = run("outlets_big", 256, spec);
    let src = report.node("src").expect("src");
    assert_eq!(src.errors, MESSAGES, "every poll failed at its first loan");
    let error = src.last_error.clone().expect("an error");
    assert!(error.contains("output `remote`") && error.contains("src.remote-a.in"), "{error}");
    assert_eq!(counts(&report, "src.remote-a.in"), (0, 0, 0));
    assert_eq!(consumer.finish(), Vec::<String>::new());
}

#[test]
fn a_sample_sent_on_an_edge_it_was_not_loaned_from_is_copied_and_counted_so() {
    use cellflow_api::LentMemory;
    use cellflow_engine::stop_signal::StopSignal;

    let domain = unique_domain("foreign");
    let node = domain.join(&InstanceId::generate("foreign"), "p").expect("an iceoryx2 node");
    let spec = EdgeSpec::new(2, QueuePolicy::DropOldest).max_message_len(1 << 12);
    let mut rx = node.receiver("a.out-b.in", spec).expect("receiver");
    let (own, other) = (node.sender("a.out-b.in", spec).expect("sender"), node.sender("c.out-d.in", spec).expect("s"));
    let image = image(3, 8);
    let mut sample = other.loan_sample(image.layout().expect("layout").total_len()).expect("a sample");
    image.build_in(sample.bytes_mut(), |pixels| pixels.fill(4)).expect("fits");
    own.send_sample(sample, &StopSignal::new()).expect("sent");
    let message = rx.recv_timeout(PATIENCE).expect("a message");
    assert_eq!(ImageView::parse(&message).expect("an image").image.bytes(), &[4; 32]);
    assert_eq!((own.loan_counters().loaned(), own.loan_counters().copied()), (0, 1));
    assert_eq!(other.counters().sent(), 0, "the other edge sent nothing");
    drop((message, rx, own, other, node));
    assert_eq!(leftover_files(&domain), Vec::<String>::new());
}
