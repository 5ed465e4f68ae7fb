//! `cellflow/EncodedImage`: the bytes of an image file (PNG or JPEG) as a client outside
//! cellflow takes it (a VLM request, a web view), with the size of the image inside.
//! Sections: `[frame_id, data]`.

use bytemuck::{Pod, Zeroable};

use crate::wire::{MessageLayout, RawMessage, WireError};
use crate::{MessageBuf, MessageKind};

const KIND: &str = "encoded image";

/// The file format of the bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    Png,
    Jpeg,
}

impl ImageFormat {
    pub fn name(self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Jpeg => "jpeg",
        }
    }

    /// The file name extension (`png`, `jpg`).
    pub fn extension(self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Jpeg => "jpg",
        }
    }

    /// The MIME type (`image/png`), as data URLs and HTTP want it.
    pub fn mime(self) -> &'static str {
        match self {
            ImageFormat::Png => "image/png",
            ImageFormat::Jpeg => "image/jpeg",
        }
    }

    fn to_wire(self) -> u32 {
        match self {
            ImageFormat::Png => 1,
            ImageFormat::Jpeg => 2,
        }
    }

    fn from_wire(n: u32) -> Result<ImageFormat, WireError> {
        match n {
            1 => Ok(ImageFormat::Png),
            2 => Ok(ImageFormat::Jpeg),
            _ => Err(WireError::Invalid { kind: KIND, what: format!("unknown format {n}") }),
        }
    }

    /// The signature every file of this format starts with.
    fn magic(self) -> &'static [u8] {
        match self {
            ImageFormat::Png => b"\x89PNG\r\n\x1a\n",
            ImageFormat::Jpeg => b"\xff\xd8\xff",
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct EncodedImageMeta {
    width: u32,
    height: u32,
    format: u32,
    _reserved: u32,
}

/// Builder of `cellflow/EncodedImage` messages.
pub struct EncodedImage;

impl EncodedImage {
    /// A message holding `data`, a `format` file of a `width`×`height` image (its signature is
    /// checked, not the whole file).
    pub fn build(
        format: ImageFormat,
        width: u32,
        height: u32,
        data: &[u8],
        frame_id: &str,
        timestamp_ns: u64,
    ) -> Result<MessageBuf, WireError> {
        if !data.starts_with(format.magic()) {
            return Err(WireError::Invalid { kind: KIND, what: format!("the data is not a {} file", format.name()) });
        }
        let meta = EncodedImageMeta { width, height, format: format.to_wire(), _reserved: 0 };
        Ok(MessageLayout::build_from_parts(
            MessageKind::EncodedImage,
            bytemuck::bytes_of(&meta),
            timestamp_ns,
            &[frame_id.as_bytes(), data],
        ))
    }
}

/// A checked view of a `cellflow/EncodedImage` message.
#[derive(Clone, Copy, Debug)]
pub struct EncodedImageView<'a> {
    pub frame_id: &'a str,
    pub timestamp_ns: u64,
    pub format: ImageFormat,
    pub width: u32,
    pub height: u32,
    pub data: &'a [u8],
}

impl<'a> EncodedImageView<'a> {
    pub fn parse(msg: &'a MessageBuf) -> Result<EncodedImageView<'a>, WireError> {
        let raw = RawMessage::parse(msg.bytes())?;
        let meta: EncodedImageMeta = raw.expect(MessageKind::EncodedImage, 2)?;
        let format = ImageFormat::from_wire(meta.format)?;
        let data = raw.section(1).expect("two sections checked").bytes;
        if !data.starts_with(format.magic()) {
            return Err(WireError::Invalid { kind: KIND, what: format!("the data is not a {} file", format.name()) });
        }
        Ok(EncodedImageView {
            frame_id: raw.section_str(0, KIND)?,
            timestamp_ns: raw.timestamp_ns(),
            format,
            width: meta.width,
            height: meta.height,
            data,
        })
    }
}
