//! The operators of this family, one file each, named after the part of `op:` after the slash:
//! `op: robot/ur-rtde` is [`ur_rtde`]. Each holds the spec, the parameter reading and the message
//! plumbing; the algorithms and drivers are in the library modules.

pub mod safety;
pub mod ur_rtde;
pub mod ur_sim;

use std::net::IpAddr;

use cellflow_api::{ParamError, Params};

/// A TCP port parameter.
pub(crate) fn port(params: &Params, name: &str) -> Result<u16, ParamError> {
    let v = params.i64(name)?;
    u16::try_from(v).map_err(|_| ParamError::Invalid { name: name.into(), reason: format!("{v} is not a TCP port") })
}

/// The `host` parameter as an address (no name resolution: a robot is addressed by IP).
pub(crate) fn host(params: &Params) -> Result<IpAddr, ParamError> {
    let h = params.str("host")?;
    h.parse().map_err(|_| ParamError::Invalid { name: "host".into(), reason: format!("`{h}` is not an IP address") })
}
