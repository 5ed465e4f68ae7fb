//! Debugging operators of cellflow: operators that observe a stream without changing it.
//! [`ops::print::Print`] is `debug/print`.

pub mod ops;

use cellflow_api::Registry;

/// Registers this family's operators: `debug/print`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::print::Print>();
}
