//! PNG files of cellflow, read and written: 8-bit colour, 8-bit grey and 16-bit single-channel
//! depth and labels (the TUM RGB-D layout, and what `io/write-files` writes), values unchanged.
//! Decoding checks colour type and bit depth, so a wrong file is an error naming it, never a
//! silently mis-scaled image. The TUM reader and writer ([`crate::tum`]) go through this module.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

/// Why a PNG file could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PngError {
    /// The file could not be opened or created.
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// The bytes are not a PNG the decoder understands.
    #[error("{}: not a readable PNG: {source}", path.display())]
    Decode { path: PathBuf, source: ::png::DecodingError },
    #[error("{}: cannot encode PNG: {source}", path.display())]
    Encode { path: PathBuf, source: ::png::EncodingError },
    /// A PNG whose pixel format is not what this kind of image needs (e.g. 8-bit depth).
    #[error("{}: {found}, expected {expected}", path.display())]
    Format { path: PathBuf, found: String, expected: &'static str },
    /// Pixel data that does not match the width and height given.
    #[error("{}: {found} pixel values for a {width}x{height} image", path.display())]
    Size { path: PathBuf, width: u32, height: u32, found: usize },
}

/// A decoded 8-bit RGB image, rows packed.
#[derive(Clone, Debug, PartialEq)]
pub struct Rgb8Image {
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes, R G B.
    pub pixels: Vec<u8>,
}

/// A decoded single-channel 16-bit image (depth or labels), rows packed, native-endian values.
#[derive(Clone, Debug, PartialEq)]
pub struct Gray16Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u16>,
}

fn open(path: &Path, transformations: png::Transformations) -> Result<png::Reader<BufReader<File>>, PngError> {
    let file = File::open(path).map_err(|source| PngError::Io { path: path.to_path_buf(), source })?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(transformations);
    decoder.read_info().map_err(|source| PngError::Decode { path: path.to_path_buf(), source })
}

fn decode_all(reader: &mut png::Reader<BufReader<File>>, path: &Path) -> Result<Vec<u8>, PngError> {
    let size = reader.output_buffer_size().ok_or_else(|| PngError::Format {
        path: path.to_path_buf(),
        found: "an image too large for memory".into(),
        expected: "an image that fits in memory",
    })?;
    let mut buf = vec![0u8; size];
    reader.next_frame(&mut buf).map_err(|source| PngError::Decode { path: path.to_path_buf(), source })?;
    Ok(buf)
}

fn describe(color: png::ColorType, depth: png::BitDepth) -> String {
    format!("{}-bit {color:?}", depth as u8)
}

/// Width and height from the PNG header, without decoding pixels.
pub fn read_size(path: &Path) -> Result<(u32, u32), PngError> {
    let reader = open(path, png::Transformations::IDENTITY)?;
    Ok(reader.info().size())
}

/// Reads a colour PNG as rgb8: grey, grey+alpha, RGBA and palette images are converted (alpha
/// dropped), 16-bit channels keep their high byte.
pub fn read_rgb8(path: &Path) -> Result<Rgb8Image, PngError> {
    let mut reader = open(path, png::Transformations::EXPAND | png::Transformations::STRIP_16)?;
    let (width, height) = reader.info().size();
    let (color, _) = reader.output_color_type();
    let data = decode_all(&mut reader, path)?;
    let pixels = match color {
        png::ColorType::Rgb => data,
        png::ColorType::Rgba => data.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        png::ColorType::Grayscale => data.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => data.chunks_exact(2).flat_map(|p| [p[0], p[0], p[0]]).collect(),
        png::ColorType::Indexed => {
            return Err(PngError::Format {
                path: path.to_path_buf(),
                found: "an unexpanded palette image".into(),
                expected: "a colour image",
            });
        }
    };
    Ok(Rgb8Image { width, height, pixels })
}

/// Reads a single-channel 16-bit PNG (TUM depth). With `widen_8bit`, 8-bit grey is accepted
/// too and widened (label maps are often stored with 8 bits).
pub fn read_gray16(path: &Path, widen_8bit: bool) -> Result<Gray16Image, PngError> {
    let transformations = if widen_8bit { png::Transformations::EXPAND } else { png::Transformations::IDENTITY };
    let mut reader = open(path, transformations)?;
    let (width, height) = reader.info().size();
    let (color, depth) = reader.output_color_type();
    let expected = if widen_8bit { "8- or 16-bit single-channel grey" } else { "16-bit single-channel grey" };
    let pixels = match (color, depth) {
        (png::ColorType::Grayscale, png::BitDepth::Sixteen) => {
            // PNG stores 16-bit samples big-endian.
            decode_all(&mut reader, path)?.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect()
        }
        (png::ColorType::Grayscale, png::BitDepth::Eight) if widen_8bit => {
            decode_all(&mut reader, path)?.into_iter().map(u16::from).collect()
        }
        (color, depth) => {
            return Err(PngError::Format { path: path.to_path_buf(), found: describe(color, depth), expected });
        }
    };
    Ok(Gray16Image { width, height, pixels })
}

fn encode(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), PngError> {
    let file = File::create(path).map_err(|source| PngError::Io { path: path.to_path_buf(), source })?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    encoder.set_compression(png::Compression::Fast);
    let encode_error = |source| PngError::Encode { path: path.to_path_buf(), source };
    let mut writer = encoder.write_header().map_err(encode_error)?;
    writer.write_image_data(data).map_err(encode_error)?;
    writer.finish().map_err(encode_error)
}

fn check_size(path: &Path, width: u32, height: u32, channels: usize, found: usize) -> Result<(), PngError> {
    if (width as usize) * (height as usize) * channels != found {
        return Err(PngError::Size { path: path.to_path_buf(), width, height, found: found / channels.max(1) });
    }
    Ok(())
}

/// Writes packed R G B bytes as an 8-bit RGB PNG.
pub fn write_rgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), PngError> {
    check_size(path, width, height, 3, rgb.len())?;
    encode(path, width, height, png::ColorType::Rgb, png::BitDepth::Eight, rgb)
}

/// Writes 8-bit grey values as a PNG.
pub fn write_mono8(path: &Path, width: u32, height: u32, grey: &[u8]) -> Result<(), PngError> {
    check_size(path, width, height, 1, grey.len())?;
    encode(path, width, height, png::ColorType::Grayscale, png::BitDepth::Eight, grey)
}

/// Writes 16-bit values (depth in sensor units, labels) as a 16-bit grey PNG, values unchanged.
pub fn write_gray16(path: &Path, width: u32, height: u32, values: &[u16]) -> Result<(), PngError> {
    check_size(path, width, height, 1, values.len())?;
    let be: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    encode(path, width, height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &be)
}

pub use png::{BitDepth, ColorType};

/// A PNG as stored: colour type, bit depth and the raw samples (16-bit ones big-endian, no
/// expansion), for checking what a writer wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct RawPng {
    pub width: u32,
    pub height: u32,
    pub colour_type: ColorType,
    pub bit_depth: BitDepth,
    pub samples: Vec<u8>,
}

/// Reads a PNG without any transformation.
pub fn read_raw(path: &Path) -> Result<RawPng, PngError> {
    let mut reader = open(path, png::Transformations::IDENTITY)?;
    let samples = decode_all(&mut reader, path)?;
    let info = reader.info();
    let (width, height) = (info.width, info.height);
    let (colour_type, bit_depth) = reader.output_color_type();
    Ok(RawPng { width, height, colour_type, bit_depth, samples })
}

/// Test helper of this module: colour type, bit depth and raw samples.
#[cfg(test)]
fn test_decode(path: &Path) -> (png::ColorType, png::BitDepth, Vec<u8>) {
    let raw = read_raw(path).unwrap();
    (raw.colour_type, raw.bit_depth, raw.samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::test_decode as decode;

    #[test]
    fn sixteen_bit_values_are_stored_unchanged() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.png");
        write_gray16(&path, 2, 1, &[0x1234, 65535]).unwrap();
        assert_eq!(decode(&path), (png::ColorType::Grayscale, png::BitDepth::Sixteen, vec![0x12, 0x34, 0xff, 0xff]));
        let path = dir.path().join("c.png");
        write_rgb8(&path, 1, 1, &[1, 2, 3]).unwrap();
        assert_eq!(decode(&path), (png::ColorType::Rgb, png::BitDepth::Eight, vec![1, 2, 3]));
    }

    #[test]
    fn wrong_sample_count_is_an_error() {
        let path = Path::new("never-written.png");
        let err = write_mono8(path, 2, 2, &[0; 3]).unwrap_err();
        assert!(matches!(err, PngError::Size { found: 3, .. }), "{err}");
        assert!(!path.exists());
    }

    #[test]
    fn rgb_and_gray16_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        let path = dir.path().join("c.png");
        write_rgb8(&path, 4, 3, &rgb).unwrap();
        assert_eq!(read_rgb8(&path).unwrap(), Rgb8Image { width: 4, height: 3, pixels: rgb });
        assert_eq!(read_size(&path).unwrap(), (4, 3));

        let depth: Vec<u16> = (0..12).map(|i| i * 5000 + 1).collect();
        let path = dir.path().join("d.png");
        write_gray16(&path, 4, 3, &depth).unwrap();
        assert_eq!(read_gray16(&path, false).unwrap().pixels, depth);
    }

    #[test]
    fn grey_colour_is_expanded_and_8bit_depth_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.png");
        write_mono8(&path, 2, 1, &[10, 200]).unwrap();
        assert_eq!(read_rgb8(&path).unwrap().pixels, vec![10, 10, 10, 200, 200, 200]);
        let err = read_gray16(&path, false).unwrap_err();
        assert!(matches!(err, PngError::Format { .. }), "{err}");
        assert!(err.to_string().contains("g.png") && err.to_string().contains("8-bit"), "{err}");
        assert_eq!(read_gray16(&path, true).unwrap().pixels, vec![10, 200]);
    }

    #[test]
    fn wrong_pixel_count_and_garbage_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.png");
        assert!(matches!(write_rgb8(&path, 2, 2, &[0; 5]), Err(PngError::Size { .. })));
        std::fs::write(&path, b"not a png").unwrap();
        assert!(matches!(read_rgb8(&path), Err(PngError::Decode { .. })));
        assert!(matches!(read_rgb8(&dir.path().join("missing.png")), Err(PngError::Io { .. })));
    }
}
