//! The two ends of an edge crossing a process boundary inside a group process
//! ([`crate::group_process`]):
//!
//! - [`ShmOutlet`], on the producing side, is an [`Outlet`] of the producing node's output:
//!   the node's own thread loans samples from it (the output allocation hook) and publishes
//!   them, so a message built in a loan crosses without a copy;
//! - `shm/receive`, on the consuming side, is a source node the partition
//!   ([`crate::partition`]) adds to the consumer's share: it emits what arrives, read in place.
//!   It is registered only in the registry of a group process, never in `cellflow ops`.

use std::sync::Arc;
use std::time::Duration;

use cellflow_api::{
    InitContext, LentMemory, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType,
    Params, PortSpec, PortType, QueuePolicy, Registry, SourceState,
};

use super::{
    EdgeSpec, InstanceId, LoanCounters, ShmDomain, ShmDomainError, ShmEdgeCounters, ShmJoinError, ShmOpenError,
    ShmParticipant, ShmReceiver, ShmRecvError, ShmSample, ShmSendError, ShmSender,
};
use crate::executor::{Outlet, OutletCounters, OutletCounts, OutletError};
use crate::model::bounds::{MAX_QUEUE_DEPTH, MAX_SPIN_US};
use crate::stop_signal::StopSignal;

pub const RECEIVE_OP: &str = "shm/receive";

/// How long one wait of `shm/receive` lasts before the executor gets control back (so that a
/// stop is noticed within this time).
const RECEIVE_SLICE: Duration = Duration::from_millis(50);

const POLICIES: &[&str] = &["drop-oldest", "block"];

/// The largest message a bridge is told to carry: 4 GiB, far above any frame, low enough that
/// a segment of `depth` of them stays within the address space.
const MAX_MESSAGE_LEN_BOUND: i64 = 1 << 32;

fn edge_params(spec: OperatorSpec) -> OperatorSpec {
    spec.param(ParamSpec::required("prefix", ParamType::String, "shared-memory file prefix of the run"))
        .param(ParamSpec::required("instance", ParamType::String, "instance id of the run"))
        .param(ParamSpec::required("process", ParamType::String, "this process group"))
        .param(ParamSpec::required("edge", ParamType::String, "edge name, `FROM.OUTPUT-TO.INPUT`"))
        .param(ParamSpec::required(
            "depth",
            ParamType::Int { min: Some(1), max: Some(MAX_QUEUE_DEPTH as i64) },
            "queue depth",
        ))
        .param(ParamSpec::required("policy", ParamType::Choice(POLICIES), "queue policy"))
        .param(ParamSpec::required(
            "max_message_len",
            ParamType::Int { min: Some(64), max: Some(MAX_MESSAGE_LEN_BOUND) },
            "bytes",
        ))
        .param(ParamSpec::with_default(
            "spin_us",
            ParamType::Int { min: Some(0), max: Some(MAX_SPIN_US as i64) },
            0,
            "microseconds the receiver polls before it sleeps",
        ))
}

/// Opens this process's iceoryx2 node for one receiving bridge and the edge's spec, from the
/// parameters.
fn open_receiving(params: &Params) -> Result<(ShmParticipant, String, EdgeSpec), OperatorError> {
    let bad = |e: String| OperatorError::BadInput(e);
    let domain = ShmDomain::new(params.str("prefix")?).map_err(|e| bad(e.to_string()))?;
    let instance = InstanceId::parse(params.str("instance")?).map_err(|e| bad(e.to_string()))?;
    let edge = params.str("edge")?.to_string();
    let participant = domain
        .join(&instance, &format!("{}/receive/{edge}", params.str("process")?))
        .map_err(|e| bad(e.to_string()))?;
    let policy = QueuePolicy::parse(params.str("policy")?).unwrap_or(QueuePolicy::Block);
    let depth = usize::try_from(params.i64("depth")?).unwrap_or(1);
    let max_len = usize::try_from(params.i64("max_message_len")?).unwrap_or(super::DEFAULT_MAX_MESSAGE_LEN);
    let spin = Duration::from_micros(u64::try_from(params.i64("spin_us")?).unwrap_or(0));
    Ok((participant, edge, EdgeSpec::new(depth, policy).max_message_len(max_len).spin(spin)))
}

/// Why the producing end of a crossing edge could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ShmOutletError {
    #[error(transparent)]
    Domain(#[from] ShmDomainError),
    #[error(transparent)]
    Join(#[from] ShmJoinError),
    #[error(transparent)]
    Open(#[from] ShmOpenError),
}

/// The producing end of a crossing edge, as an [`Outlet`] of the producer's output.
pub struct ShmOutlet {
    /// Taken by `close`; declared before the participant, so it goes first.
    sender: Option<ShmSender>,
    edge: String,
    counters: Arc<ShmOutletCounters>,
    _participant: ShmParticipant,
}

impl ShmOutlet {
    /// Opens edge `edge` of run `instance` in `domain` as process `process`'s producing end
    /// (its own iceoryx2 node, so that dead-node cleanup removes exactly this end's resources).
    pub fn open(
        domain: &ShmDomain,
        instance: &InstanceId,
        process: &str,
        edge: &str,
        spec: EdgeSpec,
    ) -> Result<ShmOutlet, ShmOutletError> {
        let participant = domain.join(instance, &format!("{process}/send/{edge}"))?;
        let mut sender = participant.sender(edge, spec)?;
        // Going down with the process (a panic elsewhere in it, a stop) leaves a gap, not an end;
        // `close` says otherwise when the producer finished.
        sender.set_end_on_drop(false);
        let counters =
            Arc::new(ShmOutletCounters { edge: sender.counters().clone(), loans: sender.loan_counters().clone() });
        Ok(ShmOutlet { sender: Some(sender), edge: edge.to_string(), counters, _participant: participant })
    }

    fn sender(&self) -> Result<&ShmSender, OutletError> {
        self.sender.as_ref().ok_or_else(|| OutletError::Failed("the edge is closed".into()))
    }
}

fn outlet_error(error: ShmSendError) -> OutletError {
    match error {
        ShmSendError::Interrupted => OutletError::Interrupted,
        other => OutletError::Failed(other.to_string()),
    }
}

impl Outlet for ShmOutlet {
    fn edge(&self) -> &str {
        &self.edge
    }

    fn loan(&self, len: usize) -> Result<Box<dyn LentMemory>, OutletError> {
        let sample = self.sender()?.loan_sample(len).map_err(outlet_error)?;
        Ok(Box::new(sample))
    }

    fn send_lent(&self, memory: Box<dyn LentMemory>, interrupt: &StopSignal) -> Result<(), OutletError> {
        let sender = self.sender()?;
        if !memory.as_any().is::<ShmSample>() {
            return sender.send_copy_of(memory.bytes(), interrupt).map_err(outlet_error);
        }
        let sample = *memory.into_any().downcast::<ShmSample>().expect("checked to be a sample");
        // A sample of another edge (a loan of another port) is copied by the sender.
        sender.send_sample(sample, interrupt).map_err(outlet_error)
    }

    fn send_copy(&self, bytes: &[u8], interrupt: &StopSignal) -> Result<(), OutletError> {
        self.sender()?.send_copy_of(bytes, interrupt).map_err(outlet_error)
    }

    fn counters(&self) -> Arc<dyn OutletCounters> {
        self.counters.clone()
    }

    fn close(mut self: Box<Self>, end_of_stream: bool) {
        if let Some(sender) = self.sender.take()
            && end_of_stream
        {
            sender.finish();
        }
    }
}

/// The sender's two sets of counters, as one [`OutletCounters`].
struct ShmOutletCounters {
    edge: Arc<ShmEdgeCounters>,
    loans: Arc<LoanCounters>,
}

impl OutletCounters for ShmOutletCounters {
    fn counts(&self) -> OutletCounts {
        OutletCounts {
            sent: self.edge.sent(),
            dropped: self.edge.dropped(),
            loaned: self.loans.loaned(),
            copied: self.loans.copied(),
        }
    }
}

/// The consuming side of a crossing edge: emits on `out` what arrives in shared memory. The
/// message is the sample itself, read in place.
pub struct ShmReceive {
    receiver: ShmReceiver,
    _participant: ShmParticipant,
}

impl Operator for ShmReceive {
    fn spec() -> OperatorSpec {
        // `Any` on an output: the partition copies the real type from the producer's node.
        edge_params(
            OperatorSpec::new(RECEIVE_OP, OperatorKind::Source, "receives an edge's messages from another process")
                .output(PortSpec::new("out", PortType::Any, "the producer's messages")),
        )
    }

    fn new(params: &Params, _: &InitContext) -> Result<ShmReceive, OperatorError> {
        let (participant, edge, spec) = open_receiving(params)?;
        let receiver = participant.receiver(&edge, spec).map_err(|e| OperatorError::BadInput(e.to_string()))?;
        Ok(ShmReceive { receiver, _participant: participant })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        match self.receiver.recv_timeout(RECEIVE_SLICE) {
            Ok(message) => {
                out.send("out", message)?;
                Ok(SourceState::Continue)
            }
            // A quiet or crashed producer is a gap, not an end: the executor asks again.
            Err(ShmRecvError::Empty) => Ok(SourceState::Continue),
            Err(ShmRecvError::Closed) => Ok(SourceState::Done),
            Err(ShmRecvError::TooManyHeld { held }) => {
                // Downstream still holds every sample this edge may lend; give it time.
                out.sleep(Duration::from_millis(1));
                out.log(cellflow_api::LogLevel::Debug, format!("{held} messages held downstream"));
                Ok(SourceState::Continue)
            }
            Err(e) => Err(OperatorError::BadInput(format!("edge `{}`: {e}", self.receiver.edge()))),
        }
    }
}

/// Adds the `shm/receive` bridge operator to a group process's registry.
pub fn register(registry: &mut Registry) {
    registry.register::<ShmReceive>();
}
