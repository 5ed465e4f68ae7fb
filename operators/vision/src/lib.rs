//! Vision operators of cellflow.
//!
//! - [`lseg`]: open-vocabulary segmentation on the LSeg contract (§4.2.2): the label list and
//!   synonym groups ([`lseg::labels`]), the input tensor (normalisation, sides multiples of 32
//!   by padding or resizing: [`lseg::preprocess`]), cosine logits against the label
//!   embeddings and bilinear upsampling with the inverse of the fit ([`lseg::scoring`]), and
//!   the model + text encoder together ([`lseg::segmenter`]);
//! - [`ops::lseg::Lseg`] is `vision/lseg`.

pub mod lseg;
pub mod ops;

use cellflow_api::Registry;

/// Registers this family's operators: `vision/lseg`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::lseg::Lseg>();
}
