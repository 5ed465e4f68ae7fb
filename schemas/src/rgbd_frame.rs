use bytemuck::{Pod, Zeroable};
use nalgebra::Isometry3;

use crate::image::{Encoding, ImageMeta, ImageRef};
use crate::pose::PoseMeta;
use crate::wire::{MessageLayout, RawMessage, WireError};
use crate::{Intrinsics, MessageBuf, MessageKind};

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct RgbdMeta {
    colour: ImageMeta,
    depth: ImageMeta,
    labels: ImageMeta,
    intrinsics: Intrinsics,
    world_from_camera: PoseMeta,
    has_pose: u32,
    _reserved: u32,
    index: u64,
}

/// Builder of `cellflow/RgbdFrame` messages: registered colour + depth (+ optional label16
/// image), the intrinsics they share, an optional ground-truth `world_from_camera` pose, the
/// frame index in its sequence, a time stamp and a frame id.
/// Sections: `[frame_id, colour, depth, labels]` (labels empty when absent).
#[derive(Clone, Debug)]
pub struct RgbdFrame {
    meta: RgbdMeta,
    frame_id: String,
    timestamp_ns: u64,
}

impl RgbdFrame {
    /// `colour` is rgb8 or mono8; `depth` is depth16 (with `depth_scale` units per metre) or depth32f.
    pub fn new(intrinsics: Intrinsics, colour: Encoding, depth: Encoding, depth_scale: f64) -> RgbdFrame {
        let (w, h) = (intrinsics.width, intrinsics.height);
        let depth_scale = if depth == Encoding::Depth32f { 1.0 } else { depth_scale };
        RgbdFrame {
            meta: RgbdMeta {
                colour: ImageMeta::new(w, h, colour, 1.0),
                depth: ImageMeta::new(w, h, depth, depth_scale),
                labels: ImageMeta::absent(),
                intrinsics,
                world_from_camera: PoseMeta::default(),
                has_pose: 0,
                _reserved: 0,
                index: 0,
            },
            frame_id: String::new(),
            timestamp_ns: 0,
        }
    }

    pub fn with_labels(mut self) -> RgbdFrame {
        let i = self.meta.intrinsics;
        self.meta.labels = ImageMeta::new(i.width, i.height, Encoding::Label16, 1.0);
        self
    }
    pub fn world_from_camera(mut self, pose: Option<Isometry3<f64>>) -> RgbdFrame {
        self.meta.has_pose = pose.is_some() as u32;
        self.meta.world_from_camera = pose.map(|p| PoseMeta::from_isometry(&p)).unwrap_or_default();
        self
    }
    pub fn index(mut self, index: u64) -> RgbdFrame {
        self.meta.index = index;
        self
    }
    pub fn frame_id(mut self, id: impl Into<String>) -> RgbdFrame {
        self.frame_id = id.into();
        self
    }
    pub fn timestamp_ns(mut self, t: u64) -> RgbdFrame {
        self.timestamp_ns = t;
        self
    }

    /// Where every part of the frame goes; `total_len()` is the size of the buffer to loan.
    pub fn layout(&self) -> Result<MessageLayout, WireError> {
        let labels = if self.meta.labels.is_absent() { 0 } else { self.meta.labels.byte_len()? };
        Ok(MessageLayout::new(
            MessageKind::RgbdFrame,
            size_of::<RgbdMeta>(),
            &[self.frame_id.len(), self.meta.colour.byte_len()?, self.meta.depth.byte_len()?, labels],
        ))
    }

    /// Builds the frame, letting `fill(colour, depth, labels)` write the pixels in place
    /// (`labels` is empty unless [`RgbdFrame::with_labels`] was called).
    pub fn build_with(&self, fill: impl FnOnce(&mut [u8], &mut [u8], &mut [u8])) -> Result<MessageBuf, WireError> {
        self.meta.intrinsics.validate()?;
        let layout = self.layout()?;
        Ok(layout.build_heap(bytemuck::bytes_of(&self.meta), self.timestamp_ns, |layout, dst| {
            let mut sections = layout.sections_mut(dst).into_iter();
            let mut next = || sections.next().expect("four sections");
            next().copy_from_slice(self.frame_id.as_bytes());
            let (colour, depth, labels) = (next(), next(), next());
            fill(colour, depth, labels);
        }))
    }

    /// Builds the frame from pixel bytes, each checked against the intrinsics and encodings.
    pub fn build_from(&self, colour: &[u8], depth: &[u8], labels: Option<&[u8]>) -> Result<MessageBuf, WireError> {
        self.check_parts(colour, depth, labels)?;
        self.build_with(|c, d, l| copy_parts((c, d, l), colour, depth, labels))
    }

    /// Builds the frame in memory the caller owns (a loaned shared-memory sample of exactly
    /// `layout()?.total_len()` bytes), letting `fill(colour, depth, labels)` write every pixel
    /// in place (see [`RgbdFrame::build_with`]).
    pub fn build_in(
        &self,
        dst: &mut [u8],
        fill: impl FnOnce(&mut [u8], &mut [u8], &mut [u8]),
    ) -> Result<(), WireError> {
        self.meta.intrinsics.validate()?;
        let layout = self.layout()?;
        if dst.len() != layout.total_len() {
            return Err(WireError::LengthMismatch { claimed: layout.total_len() as u64, actual: dst.len() });
        }
        layout.build_in(dst, bytemuck::bytes_of(&self.meta), self.timestamp_ns, |layout, dst| {
            let mut sections = layout.sections_mut(dst).into_iter();
            let mut next = || sections.next().expect("four sections");
            next().copy_from_slice(self.frame_id.as_bytes());
            let (colour, depth, labels) = (next(), next(), next());
            fill(colour, depth, labels);
        });
        Ok(())
    }

    /// [`RgbdFrame::build_in`] from pixel bytes, each checked as in [`RgbdFrame::build_from`].
    pub fn build_in_from(
        &self,
        dst: &mut [u8],
        colour: &[u8],
        depth: &[u8],
        labels: Option<&[u8]>,
    ) -> Result<(), WireError> {
        self.check_parts(colour, depth, labels)?;
        self.build_in(dst, |c, d, l| copy_parts((c, d, l), colour, depth, labels))
    }

    /// Checks pixel bytes against the intrinsics and encodings, so that copying them cannot panic.
    fn check_parts(&self, colour: &[u8], depth: &[u8], labels: Option<&[u8]>) -> Result<(), WireError> {
        let check = |what: &'static str, meta: &ImageMeta, got: usize| -> Result<(), WireError> {
            let expected = if meta.is_absent() { 0 } else { meta.byte_len()? };
            if expected != got {
                return Err(WireError::BadShape {
                    kind: "rgbd frame",
                    what,
                    expected: expected as u64,
                    found: got as u64,
                });
            }
            Ok(())
        };
        check("colour bytes", &self.meta.colour, colour.len())?;
        check("depth bytes", &self.meta.depth, depth.len())?;
        check("label bytes", &self.meta.labels, labels.map_or(0, |l| l.len()))
    }
}

/// Copies checked pixel bytes into a frame's sections.
fn copy_parts(dst: (&mut [u8], &mut [u8], &mut [u8]), colour: &[u8], depth: &[u8], labels: Option<&[u8]>) {
    dst.0.copy_from_slice(colour);
    dst.1.copy_from_slice(depth);
    if let Some(labels) = labels {
        dst.2.copy_from_slice(labels);
    }
}

/// A checked, borrowed view of a `cellflow/RgbdFrame` message.
#[derive(Clone, Copy, Debug)]
pub struct RgbdFrameView<'a> {
    pub frame_id: &'a str,
    pub timestamp_ns: u64,
    pub index: u64,
    pub intrinsics: Intrinsics,
    /// Ground-truth camera-to-world pose, when the sequence has one.
    pub world_from_camera: Option<Isometry3<f64>>,
    pub colour: ImageRef<'a>,
    pub depth: ImageRef<'a>,
    pub labels: Option<ImageRef<'a>>,
}

impl<'a> RgbdFrameView<'a> {
    pub fn parse(msg: &'a MessageBuf) -> Result<RgbdFrameView<'a>, WireError> {
        RgbdFrameView::parse_bytes(msg.bytes())
    }

    pub fn parse_bytes(bytes: &'a [u8]) -> Result<RgbdFrameView<'a>, WireError> {
        const KIND: &str = "rgbd frame";
        let raw = RawMessage::parse(bytes)?;
        let meta: RgbdMeta = raw.expect(MessageKind::RgbdFrame, 4)?;
        meta.intrinsics.validate()?;
        let section = |i| raw.section(i).expect("four sections checked").bytes;
        let colour = ImageRef::new(meta.colour, section(1))?;
        let depth = ImageRef::new(meta.depth, section(2))?;
        if !matches!(colour.encoding(), Encoding::Rgb8 | Encoding::Mono8) {
            return Err(WireError::Invalid { kind: KIND, what: format!("colour is {}", colour.encoding().name()) });
        }
        if !matches!(depth.encoding(), Encoding::Depth16 | Encoding::Depth32f) {
            return Err(WireError::Invalid { kind: KIND, what: format!("depth is {}", depth.encoding().name()) });
        }
        if depth.encoding() == Encoding::Depth16 && !(meta.depth.depth_scale > 0.0) {
            return Err(WireError::Invalid { kind: KIND, what: "depth scale must be positive".into() });
        }
        let labels = if meta.labels.is_absent() {
            if !section(3).is_empty() {
                return Err(WireError::Invalid { kind: KIND, what: "label bytes without a label image".into() });
            }
            None
        } else {
            let labels = ImageRef::new(meta.labels, section(3))?;
            labels.label16()?;
            Some(labels)
        };
        let (w, h) = (meta.intrinsics.width, meta.intrinsics.height);
        for (name, img) in [("colour", Some(colour)), ("depth", Some(depth)), ("labels", labels)] {
            if let Some(img) = img
                && (img.width(), img.height()) != (w, h)
            {
                return Err(WireError::Invalid {
                    kind: KIND,
                    what: format!("{name} is {}x{} but the intrinsics are {w}x{h}", img.width(), img.height()),
                });
            }
        }
        let world_from_camera = if meta.has_pose != 0 { Some(meta.world_from_camera.to_isometry()?) } else { None };
        Ok(RgbdFrameView {
            frame_id: raw.section_str(0, KIND)?,
            timestamp_ns: raw.timestamp_ns(),
            index: meta.index,
            intrinsics: meta.intrinsics,
            world_from_camera,
            colour,
            depth,
            labels,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn builder() -> RgbdFrame {
        let k = Intrinsics { width: 5, height: 3, fx: 4.0, fy: 4.0, cx: 2.0, cy: 1.0 };
        RgbdFrame::new(k, Encoding::Rgb8, Encoding::Depth16, 5000.0).with_labels().index(7).frame_id("cam")
    }

    #[test]
    fn building_in_dirty_memory_gives_the_bytes_of_a_heap_build() {
        let colour: Vec<u8> = (0..45).collect();
        let depth: Vec<u8> = (0..30).map(|i| 200 - i).collect();
        let labels = vec![9u8; 30];
        let frame = builder();
        let heap = frame.build_from(&colour, &depth, Some(&labels)).expect("heap build");
        // A reused shared-memory sample holds an earlier message's bytes: none may survive.
        let mut words = vec![u64::MAX; frame.layout().expect("layout").total_len() / 8];
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        frame.build_in_from(dst, &colour, &depth, Some(&labels)).expect("in-place build");
        assert_eq!(dst, heap.bytes());
        let view = RgbdFrameView::parse_bytes(dst).expect("a valid frame");
        assert_eq!((view.index, view.frame_id), (7, "cam"));
    }

    #[test]
    fn building_in_memory_of_the_wrong_size_or_from_wrong_parts_is_refused() {
        let frame = builder();
        let len = frame.layout().expect("layout").total_len();
        let mut words = vec![0u64; len / 8 + 1];
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        assert!(matches!(frame.build_in(dst, |_, _, _| {}), Err(WireError::LengthMismatch { .. })));
        let dst = &mut dst[..len];
        let short = frame.build_in_from(dst, &[0; 44], &[0; 30], Some(&[0; 30]));
        assert!(matches!(short, Err(WireError::BadShape { what: "colour bytes", .. })), "{short:?}");
    }
}
