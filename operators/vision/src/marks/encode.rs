//! The marked image as a file's bytes for clients outside cellflow (a VLM request takes PNG or
//! JPEG): PNG through the `png` crate, JPEG through `jpeg-encoder`.

use cellflow_schemas::ImageFormat;

/// Why an image could not be encoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    #[error("{format} encoder: {reason}")]
    Encoder { format: &'static str, reason: String },
}

/// Encodes packed rgb8 pixels; `jpeg_quality` is 1..=100.
pub fn encode(
    format: ImageFormat,
    rgb: &[u8],
    width: u32,
    height: u32,
    jpeg_quality: u8,
) -> Result<Vec<u8>, EncodeError> {
    let fail = |reason: String| EncodeError::Encoder { format: format.name(), reason };
    let mut out = Vec::new();
    match format {
        ImageFormat::Png => {
            let mut encoder = png::Encoder::new(&mut out, width, height);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            // Fast settings: this runs on every frame.
            encoder.set_compression(png::Compression::Fast);
            let mut writer = encoder.write_header().map_err(|e| fail(e.to_string()))?;
            writer.write_image_data(rgb).map_err(|e| fail(e.to_string()))?;
            writer.finish().map_err(|e| fail(e.to_string()))?;
        }
        ImageFormat::Jpeg => {
            let (w, h) = (u16::try_from(width), u16::try_from(height));
            let (Ok(w), Ok(h)) = (w, h) else {
                return Err(fail(format!("{width}x{height} is larger than JPEG's 65535 pixels a side")));
            };
            let encoder = jpeg_encoder::Encoder::new(&mut out, jpeg_quality.clamp(1, 100));
            encoder.encode(rgb, w, h, jpeg_encoder::ColorType::Rgb).map_err(|e| fail(e.to_string()))?;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_formats_start_with_their_signature() {
        let rgb = vec![100u8; 8 * 4 * 3];
        assert!(encode(ImageFormat::Png, &rgb, 8, 4, 90).unwrap().starts_with(b"\x89PNG"));
        assert!(encode(ImageFormat::Jpeg, &rgb, 8, 4, 90).unwrap().starts_with(b"\xff\xd8\xff"));
        assert!(encode(ImageFormat::Png, &rgb, 9, 4, 90).is_err(), "wrong pixel count");
    }
}
