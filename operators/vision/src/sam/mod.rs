//! The promptable-segmenter path for users' weights: SAM's export contract ([`contract`]) and
//! its automatic mask generator with the filters of §3.2.3 ([`amg`]). The generator talks to a
//! [`amg::PromptDecoder`]; the ONNX session that implements it comes with the shared inference
//! library (`cellflow-inference`), and the `vision/sam` operator with it.

pub mod amg;
pub mod contract;

#[cfg(test)]
mod tests;
