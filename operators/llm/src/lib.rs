//! Language-model operators of cellflow. [`ops::chat::Chat`] is `llm/chat`: a prompt (and
//! optionally the latest image) in, the model's reply out, through the shared client of
//! `cellflow-llm-client` (the only crate that speaks HTTP to model servers).
//!
//! A key design decision: a reply is data. It goes out as `cellflow/Text` (and, with a
//! `response_schema`, only after validating against it); nothing here interprets it further.

pub mod exchange;
pub mod ops;

use cellflow_api::Registry;

/// Registers this family's operators: `llm/chat`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::chat::Chat>();
}
