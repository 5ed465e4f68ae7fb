//! Test operators and a graph builder for the executor tests. Operators report what they see
//! through named probes (channels looked up by a `probe` parameter), so a test can observe a
//! running graph without sleeping.

#![allow(dead_code)]

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

use cellflow_api::{
    InitContext, Input, MessageBuf, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType,
    Params, PortSpec, PortType, QueuePolicy, Registry, SourceState,
};
use cellflow_engine::model::{ErrorPolicy, Graph, InputSource, Node, NodeInput, NodeOutput};
use cellflow_schemas::{Encoding, Image, TickView};
use crossbeam_channel::{Receiver, Sender};

/// What a test operator saw.
#[derive(Clone, Debug, PartialEq)]
pub enum Seen {
    /// A source built message `seq` at `addr`.
    Built {
        node: String,
        seq: u64,
        addr: usize,
    },
    /// A source emitted everything it was asked to.
    SourceDone {
        node: String,
    },
    /// A node received message `seq` at `addr` on `port`.
    Received {
        node: String,
        port: String,
        seq: u64,
        addr: usize,
    },
    Stopped {
        node: String,
    },
}

fn probes() -> &'static Mutex<HashMap<String, Sender<Seen>>> {
    static PROBES: OnceLock<Mutex<HashMap<String, Sender<Seen>>>> = OnceLock::new();
    PROBES.get_or_init(Default::default)
}

fn gates() -> &'static Mutex<HashMap<String, Receiver<()>>> {
    static GATES: OnceLock<Mutex<HashMap<String, Receiver<()>>>> = OnceLock::new();
    GATES.get_or_init(Default::default)
}

/// A named probe; test operators with `probe: name` report into it. Names must be unique per test.
pub fn probe(name: &str) -> Receiver<Seen> {
    let (tx, rx) = crossbeam_channel::unbounded();
    probes().lock().unwrap().insert(name.to_string(), tx);
    rx
}

/// A named gate; a `test/collect` with `gate: name` blocks on its first message until the
/// returned sender is dropped.
pub fn gate(name: &str) -> Sender<()> {
    let (tx, rx) = crossbeam_channel::bounded(0);
    gates().lock().unwrap().insert(name.to_string(), rx);
    tx
}

fn probe_sender(params: &Params) -> Option<Sender<Seen>> {
    let name = params.opt_str("probe")?;
    probes().lock().unwrap().get(name).cloned()
}

fn report(probe: &Option<Sender<Seen>>, seen: Seen) {
    if let Some(p) = probe {
        let _ = p.send(seen);
    }
}

/// The sequence number a test message carries: its time stamp.
pub fn seq_of(message: &MessageBuf) -> u64 {
    message.raw().map(|r| r.timestamp_ns()).unwrap_or(u64::MAX)
}

/// A mono8 image of `bytes` pixels whose time stamp is `seq`.
pub fn test_message(seq: u64, bytes: usize) -> MessageBuf {
    Image::new(bytes as u32, 1, Encoding::Mono8)
        .timestamp_ns(seq)
        .build_with(|pixels| pixels.fill((seq % 251) as u8))
        .expect("a mono8 test image")
}

/// `test/count`: emits `count` messages of `bytes` bytes (`count < 0`: until stopped), every
/// `period_us` microseconds (0: as fast as the graph takes them).
pub struct CountSource {
    node: String,
    count: i64,
    bytes: usize,
    period: Duration,
    next: u64,
    probe: Option<Sender<Seen>>,
}

impl Operator for CountSource {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/count", OperatorKind::Source, "counts")
            .output(PortSpec::new("out", PortType::Named("cellflow/Image"), "numbered images"))
            .param(ParamSpec::with_default("count", ParamType::Int { min: None, max: None }, 10i64, "how many"))
            .param(ParamSpec::with_default("bytes", ParamType::Int { min: Some(1), max: None }, 64i64, "size"))
            .param(ParamSpec::with_default("period_us", ParamType::Int { min: Some(0), max: None }, 0i64, "pace"))
            .param(ParamSpec::with_default("fail_build", ParamType::Bool, false, "constructor fails"))
            .param(ParamSpec::with_default("probe", ParamType::String, "", "probe name"))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Self, OperatorError> {
        if params.bool("fail_build")? {
            return Err(OperatorError::io(
                "opening data/missing",
                std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            ));
        }
        Ok(CountSource {
            node: ctx.node_id.clone(),
            count: params.i64("count")?,
            bytes: params.usize("bytes")?,
            period: Duration::from_micros(params.i64("period_us")? as u64),
            next: 0,
            probe: probe_sender(params),
        })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if self.count >= 0 && self.next >= self.count as u64 {
            report(&self.probe, Seen::SourceDone { node: self.node.clone() });
            return Ok(SourceState::Done);
        }
        if !self.period.is_zero() && !out.sleep(self.period) {
            return Ok(SourceState::Done);
        }
        let message = test_message(self.next, self.bytes);
        report(&self.probe, Seen::Built { node: self.node.clone(), seq: self.next, addr: message.as_ptr() as usize });
        out.send("out", message)?;
        self.next += 1;
        out.progress(self.next, (self.count >= 0).then_some(self.count as u64));
        Ok(SourceState::Continue)
    }
}

/// `test/pass`: forwards every message unchanged (the same buffer). With `fail_on: N` it fails on
/// the message with sequence number N (`mode: error` returns an error, `mode: panic` panics).
pub struct PassThrough {
    fail_on: i64,
    panic: bool,
    probe: Option<Sender<Seen>>,
    node: String,
}

impl Operator for PassThrough {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/pass", OperatorKind::Transform, "forwards")
            .input(PortSpec::new("in", PortType::Any, "anything"))
            .output(PortSpec::new("out", PortType::SameAs("in"), "the same"))
            .param(ParamSpec::with_default("fail_on", ParamType::Int { min: None, max: None }, -1i64, "seq"))
            .param(ParamSpec::with_default(
                "mode",
                ParamType::Choice(&["error", "panic", "panic-in-new"]),
                "error",
                "how it fails: an error or a panic on `fail_on`, or a panic in its constructor",
            ))
            .param(ParamSpec::with_default("probe", ParamType::String, "", "probe name"))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Self, OperatorError> {
        if params.str("mode")? == "panic-in-new" {
            panic!("test/pass was told to panic while it was built");
        }
        Ok(PassThrough {
            fail_on: params.i64("fail_on")?,
            panic: params.str("mode")? == "panic",
            probe: probe_sender(params),
            node: ctx.node_id.clone(),
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let seq = seq_of(input.message);
        report(
            &self.probe,
            Seen::Received {
                node: self.node.clone(),
                port: input.port.to_string(),
                seq,
                addr: input.message.as_ptr() as usize,
            },
        );
        if self.fail_on >= 0 && seq == self.fail_on as u64 {
            if self.panic {
                panic!("test/pass was told to panic on {seq}");
            }
            return Err(OperatorError::BadInput(format!("test/pass refuses message {seq}")));
        }
        out.send("out", input.message.clone())?;
        Ok(())
    }
}

/// `test/collect`: reports every message it receives on any input. With `gate: name` it waits
/// for that gate to open before handling its first message.
pub struct Collect {
    node: String,
    probe: Option<Sender<Seen>>,
    gate: Option<Receiver<()>>,
}

impl Operator for Collect {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/collect", OperatorKind::Sink, "collects")
            .variadic_inputs(PortType::Any)
            .param(ParamSpec::with_default("probe", ParamType::String, "", "probe name"))
            .param(ParamSpec::with_default("gate", ParamType::String, "", "gate name"))
    }

    fn new(params: &Params, ctx: &InitContext) -> Result<Self, OperatorError> {
        let gate = params.opt_str("gate").and_then(|name| gates().lock().unwrap().get(name).cloned());
        Ok(Collect { node: ctx.node_id.clone(), probe: probe_sender(params), gate })
    }

    fn on_input(&mut self, input: Input<'_>, _out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let seq = match TickView::parse(input.message) {
            Ok(tick) => tick.timestamp_ns,
            Err(_) => seq_of(input.message),
        };
        report(
            &self.probe,
            Seen::Received {
                node: self.node.clone(),
                port: input.port.to_string(),
                seq,
                addr: input.message.as_ptr() as usize,
            },
        );
        if let Some(gate) = self.gate.take() {
            let _ = gate.recv();
        }
        Ok(())
    }

    fn on_stop(&mut self, _out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        report(&self.probe, Seen::Stopped { node: self.node.clone() });
        Ok(())
    }
}

/// `test/stages`: a source that logs a line with its own node id in front, a plain line, then
/// reports the stage `loop closures` from 0 to 3 of 3, and ends.
pub struct Stages {
    node: String,
}

impl Operator for Stages {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/stages", OperatorKind::Source, "reports a stage").output(PortSpec::new(
            "out",
            PortType::Named("cellflow/Image"),
            "nothing",
        ))
    }

    fn new(_: &Params, ctx: &InitContext) -> Result<Self, OperatorError> {
        Ok(Stages { node: ctx.node_id.clone() })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        out.log(cellflow_api::LogLevel::Info, format!("{}: prefixed by the operator", self.node));
        out.log(cellflow_api::LogLevel::Info, "plain");
        for done in 0..=3 {
            out.stage_progress("loop closures", done, Some(3));
        }
        Ok(SourceState::Done)
    }
}

pub fn registry() -> Registry {
    let mut registry = Registry::new();
    registry.register::<CountSource>().register::<PassThrough>().register::<Collect>().register::<Stages>();
    registry
}

/// A graph under construction, nodes added in topological order.
pub struct GraphBuilder {
    graph: Graph,
}

impl GraphBuilder {
    pub fn new(name: &str) -> GraphBuilder {
        GraphBuilder { graph: Graph { name: name.to_string(), nodes: vec![], record: None } }
    }

    /// Adds a node; parameters not given take their defaults, as the loader would fill them in.
    pub fn node(mut self, id: &str, op: &str, mut params: Params) -> GraphBuilder {
        let mut outputs = vec![];
        if let Some(entry) = registry().get(op) {
            for spec in &entry.spec.params {
                if let (None, Some(default)) = (params.get(spec.name), &spec.default) {
                    params.set(spec.name, default.clone());
                }
            }
            outputs = entry
                .spec
                .outputs
                .iter()
                .map(|o| NodeOutput { name: o.name.into(), type_name: "cellflow/Image".into() })
                .collect();
        }
        self.graph.nodes.push(Node {
            id: id.into(),
            op: op.into(),
            params,
            inputs: vec![],
            outputs,
            on_error: ErrorPolicy::Continue,
            deploy: Default::default(),
        });
        self
    }

    pub fn on_error(mut self, policy: ErrorPolicy) -> GraphBuilder {
        self.graph.nodes.last_mut().expect("a node first").on_error = policy;
        self
    }

    /// Wires input `port` of the last node to `from` (`node.output`).
    pub fn input(self, port: &str, from: &str, queue: usize, policy: QueuePolicy) -> GraphBuilder {
        let (node, output) = from.split_once('.').expect("node.output");
        let source = InputSource::Node { node: node.into(), output: output.into() };
        self.input_from(port, source, queue, policy)
    }

    pub fn timer(self, port: &str, period: Duration, queue: usize) -> GraphBuilder {
        self.input_from(port, InputSource::Timer(period), queue, QueuePolicy::DropOldest)
    }

    fn input_from(mut self, port: &str, source: InputSource, queue: usize, policy: QueuePolicy) -> GraphBuilder {
        let type_name = match source {
            InputSource::Timer(_) => "cellflow/Tick",
            InputSource::Node { .. } => "cellflow/Image",
        };
        self.graph.nodes.last_mut().expect("a node first").inputs.push(NodeInput {
            name: port.into(),
            source,
            type_name: type_name.into(),
            queue,
            policy,
            feedback: false,
            spin: Duration::ZERO,
        });
        self
    }

    pub fn build(self) -> Graph {
        self.graph
    }
}

/// Receives from `probe` until `done` says stop or nothing arrives for 10 s (a hung test fails
/// instead of hanging forever).
pub fn collect_until(probe: &Receiver<Seen>, mut done: impl FnMut(&Seen) -> bool) -> Vec<Seen> {
    let mut seen = Vec::new();
    while let Ok(s) = probe.recv_timeout(Duration::from_secs(10)) {
        let stop = done(&s);
        seen.push(s);
        if stop {
            break;
        }
    }
    seen
}

pub fn received_by(seen: &[Seen], node: &str) -> Vec<(u64, usize)> {
    seen.iter()
        .filter_map(|s| match s {
            Seen::Received { node: n, seq, addr, .. } if n == node => Some((*seq, *addr)),
            _ => None,
        })
        .collect()
}
