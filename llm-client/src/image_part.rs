//! Images for a vision model: an `Image` message's pixels encoded as PNG or JPEG, then sent as
//! a base64 `data:` URL in an `image_url` part (the only form Ollama's `/v1` takes, and one a
//! cassette can hold).

use base64::Engine;
use cellflow_schemas::{Encoding, ImageRef};
use serde::{Deserialize, Serialize};

use crate::{ContentPart, ImageUrl};

/// OpenAI's `detail` level: `low` sends a 512 px thumbnail (cheap), `high` tiles the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageDetail {
    Low,
    High,
    Auto,
}

impl ImageDetail {
    pub fn parse(word: &str) -> Option<ImageDetail> {
        match word {
            "low" => Some(ImageDetail::Low),
            "high" => Some(ImageDetail::High),
            "auto" => Some(ImageDetail::Auto),
            _ => None,
        }
    }
}

/// The file format an image is sent in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageEncoding {
    /// Lossless: marks and thin outlines stay sharp (the default for marked images).
    Png,
    /// Lossy, `quality` 1..=100: smaller for photographs.
    Jpeg { quality: u8 },
}

impl ImageEncoding {
    fn mime(self) -> &'static str {
        match self {
            ImageEncoding::Png => "image/png",
            ImageEncoding::Jpeg { .. } => "image/jpeg",
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImageError {
    #[error("a {0} image cannot be sent to a vision model; send rgb8 or mono8")]
    Unsupported(&'static str),
    #[error("a {width}x{height} image is too large for JPEG (65535 px per side at most)")]
    TooWide { width: u32, height: u32 },
    #[error("the {format} of a {width}x{height} image is {bytes} B, more than the {limit} B allowed")]
    TooLarge { format: &'static str, width: u32, height: u32, bytes: usize, limit: usize },
    #[error("cannot encode the image as {format}: {reason}")]
    Encode { format: &'static str, reason: String },
}

/// Encodes `image` (rgb8 or mono8) and returns the file bytes, refusing anything over
/// `max_bytes` (the cap keeps a request, and its cassette line, bounded).
pub fn encode(image: &ImageRef<'_>, encoding: ImageEncoding, max_bytes: usize) -> Result<Vec<u8>, ImageError> {
    let (width, height) = (image.width(), image.height());
    let format = encoding.mime();
    let bytes = match (image.encoding(), encoding) {
        (Encoding::Rgb8 | Encoding::Mono8, ImageEncoding::Png) => {
            let colour =
                if image.encoding() == Encoding::Rgb8 { png::ColorType::Rgb } else { png::ColorType::Grayscale };
            let mut out = Vec::new();
            let mut encoder = png::Encoder::new(&mut out, width, height);
            encoder.set_color(colour);
            encoder.set_depth(png::BitDepth::Eight);
            let reason = |e: png::EncodingError| ImageError::Encode { format, reason: e.to_string() };
            let mut writer = encoder.write_header().map_err(reason)?;
            writer.write_image_data(image.bytes()).map_err(reason)?;
            writer.finish().map_err(reason)?;
            out
        }
        (Encoding::Rgb8 | Encoding::Mono8, ImageEncoding::Jpeg { quality }) => {
            let (Ok(w), Ok(h)) = (u16::try_from(width), u16::try_from(height)) else {
                return Err(ImageError::TooWide { width, height });
            };
            let colour = if image.encoding() == Encoding::Rgb8 {
                jpeg_encoder::ColorType::Rgb
            } else {
                jpeg_encoder::ColorType::Luma
            };
            let mut out = Vec::new();
            jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100))
                .encode(image.bytes(), w, h, colour)
                .map_err(|e| ImageError::Encode { format, reason: e.to_string() })?;
            out
        }
        (other, _) => return Err(ImageError::Unsupported(other.name())),
    };
    if bytes.len() > max_bytes {
        return Err(ImageError::TooLarge { format, width, height, bytes: bytes.len(), limit: max_bytes });
    }
    Ok(bytes)
}

/// `data:<mime>;base64,<...>` of `image` encoded as `encoding`.
pub fn data_url(image: &ImageRef<'_>, encoding: ImageEncoding, max_bytes: usize) -> Result<String, ImageError> {
    let bytes = encode(image, encoding, max_bytes)?;
    Ok(format!("data:{};base64,{}", encoding.mime(), base64::engine::general_purpose::STANDARD.encode(bytes)))
}

/// The `image_url` content part for `image`.
pub fn image_part(
    image: &ImageRef<'_>,
    encoding: ImageEncoding,
    detail: Option<ImageDetail>,
    max_bytes: usize,
) -> Result<ContentPart, ImageError> {
    Ok(ContentPart::ImageUrl { image_url: ImageUrl { url: data_url(image, encoding, max_bytes)?, detail } })
}

#[cfg(test)]
mod tests {
    use cellflow_schemas::ImageMeta;

    use super::*;

    fn gradient(width: u32, height: u32) -> Vec<u8> {
        (0..width * height * 3).map(|i| (i % 251) as u8).collect()
    }

    #[test]
    fn png_data_url_decodes_back_to_the_same_pixels() {
        let pixels = gradient(7, 5);
        let image = ImageRef::new(ImageMeta::new(7, 5, Encoding::Rgb8, 0.0), &pixels).unwrap();
        let url = data_url(&image, ImageEncoding::Png, 1 << 20).unwrap();
        let b64 = url.strip_prefix("data:image/png;base64,").expect("png data URL");
        let file = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(file)).read_info().unwrap();
        let mut out = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut out).unwrap();
        assert_eq!((info.width, info.height, info.color_type), (7, 5, png::ColorType::Rgb));
        assert_eq!(&out[..info.buffer_size()], &pixels[..]);
    }

    #[test]
    fn jpeg_starts_with_the_soi_marker_and_mono_works() {
        let pixels = vec![128u8; 16 * 8];
        let image = ImageRef::new(ImageMeta::new(16, 8, Encoding::Mono8, 0.0), &pixels).unwrap();
        let bytes = encode(&image, ImageEncoding::Jpeg { quality: 80 }, 1 << 20).unwrap();
        assert_eq!(&bytes[..2], &[0xFF, 0xD8]);
        let part = image_part(&image, ImageEncoding::Jpeg { quality: 80 }, Some(ImageDetail::High), 1 << 20).unwrap();
        let ContentPart::ImageUrl { image_url } = part else { panic!("an image part") };
        assert!(image_url.url.starts_with("data:image/jpeg;base64,"));
        assert_eq!(image_url.detail, Some(ImageDetail::High));
    }

    #[test]
    fn over_the_cap_and_depth_images_are_refused() {
        let pixels = gradient(64, 64);
        let image = ImageRef::new(ImageMeta::new(64, 64, Encoding::Rgb8, 0.0), &pixels).unwrap();
        let err = encode(&image, ImageEncoding::Png, 100).unwrap_err();
        assert!(matches!(err, ImageError::TooLarge { limit: 100, .. }), "{err}");
        let depth = vec![0u8; 4 * 4 * 2];
        let depth = ImageRef::new(ImageMeta::new(4, 4, Encoding::Depth16, 1000.0), &depth).unwrap();
        assert!(matches!(encode(&depth, ImageEncoding::Png, 1 << 20), Err(ImageError::Unsupported("depth16"))));
    }
}
