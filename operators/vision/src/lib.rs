//! Perception operators of cellflow (chapter 3, §3.2.3): the multi-granularity parsing that turns
//! an image into numbered, pixel-grounded marks a planner can refer to.
//!
//! - [`segmentation`]: hierarchical RGB-D graph segmentation without model weights, levels 1..6
//!   (`vision/segment`, [`ops::segment`]);
//! - [`marks`]: the Set-of-Mark renderer of eqs. 3.15–3.18 (`vision/marks`, [`ops::marks`]);
//! - [`roi`]: fine views of regions of interest, eqs. 3.8–3.10 (`vision/roi-view`,
//!   [`ops::roi_view`]);
//! - [`sam`]: the SAM export contract and the automatic mask generator with the filters of
//!   §3.2.3, behind a decoder trait (the `vision/sam` operator comes with the ONNX inference
//!   library).
//!
//! Masks travel as `cellflow/MaskSet`, the inventory as `cellflow/MarkSet` (both in
//! `cellflow-schemas`). The algorithm folders are plain library code, usable without the
//! runtime; `ops/` holds only the operator wrappers.

pub mod image_input;
pub mod marks;
pub mod ops;
pub mod roi;
pub mod sam;
pub mod segmentation;
pub mod stamp_pairs;

use cellflow_api::Registry;

/// Registers this family's operators: `vision/segment`, `vision/marks`, `vision/roi-view`.
/// (`vision/sam` joins them with the ONNX inference library; [`sam`] is its model-free half.)
pub fn register(registry: &mut Registry) {
    registry.register::<ops::segment::Segment>();
    registry.register::<ops::marks::Marks>();
    registry.register::<ops::roi_view::RoiView>();
}
