//! Perception operators of cellflow.
//!
//! Chapter 3 (§3.2.3), the multi-granularity parsing that turns an image into numbered,
//! pixel-grounded marks a planner can refer to:
//! - [`segmentation`]: hierarchical RGB-D graph segmentation without model weights, levels 1..6
//!   (`vision/segment`, [`ops::segment`]);
//! - [`marks`]: the Set-of-Mark renderer of eqs. 3.15–3.18 (`vision/marks`, [`ops::marks`]);
//! - [`roi`]: fine views of regions of interest, eqs. 3.8–3.10 (`vision/roi-view`,
//!   [`ops::roi_view`]);
//! - [`sam`]: the SAM export contract and the automatic mask generator with the filters of
//!   §3.2.3, behind a decoder trait (no `vision/sam` operator yet).
//!
//! Chapter 4 (§4.2.2), open-vocabulary semantics:
//! - [`lseg`]: segmentation on the LSeg contract: the label list and synonym groups
//!   ([`lseg::labels`]), the input tensor (normalisation, sides multiples of 32 by padding or
//!   resizing: [`lseg::preprocess`]), cosine logits against the label embeddings and bilinear
//!   upsampling with the inverse of the fit ([`lseg::scoring`]), and the model + text encoder
//!   together ([`lseg::segmenter`]); [`ops::lseg::Lseg`] is `vision/lseg`.
//!
//! Masks travel as `cellflow/MaskSet`, the inventory as `cellflow/MarkSet` (both in
//! `cellflow-schemas`). The algorithm folders are plain library code, usable without the
//! runtime; `ops/` holds only the operator wrappers.

pub mod image_input;
pub mod lseg;
pub mod marks;
pub mod ops;
pub mod roi;
pub mod sam;
pub mod segmentation;
pub mod stamp_pairs;

use cellflow_api::Registry;

/// Registers this family's operators: `vision/segment`, `vision/marks`, `vision/roi-view`,
/// `vision/lseg`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::segment::Segment>();
    registry.register::<ops::marks::Marks>();
    registry.register::<ops::roi_view::RoiView>();
    registry.register::<ops::lseg::Lseg>();
}
