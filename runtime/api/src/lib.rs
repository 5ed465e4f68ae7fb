//! The cellflow operator contract, and nothing else.
//!
//! An operator is a type that declares its ports and parameters ([`OperatorSpec`]) and reacts
//! to messages ([`Operator::on_input`]); a source drives itself ([`Operator::poll_source`]).
//! Operators are collected in a [`Registry`] by name, so that the engine can check a graph
//! before it runs and `cellflow ops` can list them.
//!
//! **Architecture invariant:** this crate knows nothing about graphs, threads, channels or
//! processes. The engine implements [`Emitter`]; operators only see [`Outputs`]. That is what
//! lets the same operator run in-process or in another process behind shared memory. An
//! operator that builds large messages asks for their memory first ([`Outputs::loan`], see
//! [`OutputBuffer`]), so that the engine can lend it shared memory when the output leaves the
//! process.

mod error;
pub mod harness;
mod operator;
mod output_buffer;
mod params;
mod registry;
mod spec;

pub use cellflow_schemas as schemas;
pub use cellflow_schemas::MessageBuf;
pub use error::{EmitError, OperatorError, ParamError};
pub use operator::{DynOperator, Emitter, InitContext, Input, LogLevel, Operator, Outputs, SourceState};
pub use output_buffer::{LentMemory, OutputBuffer, OutputMemory};
pub use params::{ParamValue, Params};
pub use registry::{OperatorEntry, Registry};
pub use spec::{
    ListLen, OperatorKind, OperatorSpec, ParamSpec, ParamType, PortSpec, PortType, PoseConvention,
    QUATERNION_NORM_TOLERANCE, QueuePolicy,
};
