//! The operators of this family, one file each, named after the part of `op:` after the slash:
//! `op: manipulation/contact-pose` is [`contact_pose`]. Each holds the spec, the parameter
//! reading and the message plumbing; the algorithms are in the library modules.

pub mod contact_pose;
pub mod geometry;
pub mod trajectory;

use cellflow_api::{OperatorError, ParamError};

/// A parameter value the spec allows but this operator cannot use.
pub(crate) fn invalid(name: &str, reason: String) -> OperatorError {
    OperatorError::Param(ParamError::Invalid { name: name.to_string(), reason })
}
