//! Text operators of cellflow. [`ops::encode::Encode`] is `text/encode`; the encoder itself
//! (tokenizer, ONNX model, pooling, cache) is `cellflow_inference::TextEncoder`.

pub mod ops;

use cellflow_api::Registry;

/// Registers this family's operators: `text/encode`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::encode::Encode>();
}
