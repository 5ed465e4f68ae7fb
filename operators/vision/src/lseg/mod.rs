//! LSeg (Li et al., ICLR 2022; thesis §4.2.2): an image encoder f(I) gives every pixel an
//! embedding F_ij in the text encoder's space; a pixel's class is the label whose text
//! embedding T_k is closest: logits_ijk = (1/t) · cos(F_ij, T_k), t = 0.07. The encoder runs at
//! stride 2 on an image whose sides are multiples of 32; the logits are upsampled bilinearly to
//! the full image.

pub mod labels;
pub mod preprocess;
pub mod scoring;
pub mod segmenter;

pub use labels::LabelSet;
pub use preprocess::{Fit, InputGeometry};
pub use scoring::Segmentation;
pub use segmenter::{LsegError, Segmenter, SegmenterConfig};
