//! Malformed buffers: truncated at every length, and headers that lie (total length, section
//! offsets and lengths, section count, kind, meta size, counts inside the meta block). Each must
//! give a `WireError` from the typed view — never a panic, never a read out of bounds. Every
//! parser is run on every corrupted buffer (`parse_with_all`), so a panic anywhere fails here.

mod fixtures;

use cellflow_schemas::{Encoding, MessageBuf, MessageKind, RawMessage, WireError};
use fixtures::*;

fn assert_err(name: &str, what: &str, kind: MessageKind, msg: &MessageBuf) -> WireError {
    match parse_with_all(kind, msg) {
        Ok(()) => panic!("{name}: {what} was accepted"),
        Err(e) => {
            assert!(!e.to_string().is_empty());
            e
        }
    }
}

#[test]
fn truncated_at_every_length() {
    for (name, kind, msg) in samples() {
        for len in 0..msg.len() {
            let short = MessageBuf::copy_from_slice(&msg.bytes()[..len]);
            let err = assert_err(name, &format!("a {len} B prefix"), kind, &short);
            let expected = if len < 32 {
                matches!(err, WireError::Truncated { .. })
            } else {
                matches!(err, WireError::LengthMismatch { .. })
            };
            assert!(expected, "{name} cut to {len} B: {err:?}");
        }
    }
}

#[test]
fn truncated_with_a_matching_total_len_is_still_caught() {
    // A shortened buffer whose header was "fixed" to agree: sections now run past the end.
    for (name, kind, msg) in samples() {
        let last_nonempty = msg.len() - 8;
        if last_nonempty < meta_offset(&msg) {
            continue;
        }
        let short = patched(&msg, |b| {
            b.truncate(last_nonempty);
            put_u64(b, TOTAL_LEN_OFFSET, last_nonempty as u64);
        });
        let _ = parse_with_all(kind, &short);
        let has_tail_section = (0..read_u32(msg.bytes(), SECTION_COUNT_OFFSET) as usize).any(|i| {
            let at = TABLE_OFFSET + 16 * i;
            read_u64(msg.bytes(), at) + read_u64(msg.bytes(), at + 8) > last_nonempty as u64
        });
        if has_tail_section {
            let err = assert_err(name, "a section past the end", kind, &short);
            assert!(matches!(err, WireError::SectionOutOfBounds { .. }), "{name}: {err:?}");
        }
    }
}

#[test]
fn a_lying_total_len() {
    for (name, kind, msg) in samples() {
        let len = msg.len() as u64;
        for claimed in [0, 31, len - 8, len + 8, u64::MAX] {
            let lie = patched(&msg, |b| put_u64(b, TOTAL_LEN_OFFSET, claimed));
            let err = assert_err(name, &format!("total_len {claimed}"), kind, &lie);
            assert!(matches!(err, WireError::LengthMismatch { .. }), "{name}: {err:?}");
        }
        // Extra bytes after the message, header unchanged.
        let longer = patched(&msg, |b| b.extend_from_slice(&[0; 8]));
        assert!(matches!(assert_err(name, "trailing bytes", kind, &longer), WireError::LengthMismatch { .. }));
    }
}

#[test]
fn section_offsets_and_lengths_out_of_bounds() {
    for (name, kind, msg) in samples() {
        let len = msg.len() as u64;
        let count = read_u32(msg.bytes(), SECTION_COUNT_OFFSET) as usize;
        for i in 0..count {
            let at = TABLE_OFFSET + 16 * i;
            let lies: [(&str, u64, u64); 6] = [
                ("offset at the end", len, 8),
                ("length past the end", read_u64(msg.bytes(), at), len),
                ("offset + length overflows", u64::MAX - 7, 16),
                ("huge length", 8, u64::MAX),
                ("offset inside the header", 0, 8),
                ("offset inside the section table", TABLE_OFFSET as u64, 8),
            ];
            for (what, offset, section_len) in lies {
                let lie = patched(&msg, |b| {
                    put_u64(b, at, offset);
                    put_u64(b, at + 8, section_len);
                });
                let err = assert_err(name, &format!("section {i}: {what}"), kind, &lie);
                assert!(
                    matches!(err, WireError::SectionOutOfBounds { index, .. } if index == i),
                    "{name}: {what}: {err:?}"
                );
            }
            // A section moved off the 8-byte grid (still in bounds).
            let offset = read_u64(msg.bytes(), at);
            let section_len = read_u64(msg.bytes(), at + 8);
            if section_len > 0 && offset + 1 + section_len <= len {
                let lie = patched(&msg, |b| put_u64(b, at, offset + 1));
                let err = assert_err(name, &format!("section {i} misaligned"), kind, &lie);
                assert!(matches!(err, WireError::Misaligned { .. }), "{name}: {err:?}");
            }
            // A section shorter or longer than its neighbours allow: may still be a valid
            // message (a shorter frame id), but must never panic.
            for delta in [-1i64, 1, 8] {
                let lie = patched(&msg, |b| put_u64(b, at + 8, section_len.saturating_add_signed(delta)));
                let _ = parse_with_all(kind, &lie);
            }
        }
    }
}

#[test]
fn a_lying_section_count() {
    for (name, kind, msg) in samples() {
        let count = read_u32(msg.bytes(), SECTION_COUNT_OFFSET);
        let mut lies = vec![count + 1, u32::MAX, u32::MAX / 16 + 1, 1 << 28];
        if count > 0 {
            lies.push(count - 1);
            lies.push(0);
        }
        for claimed in lies {
            let lie = patched(&msg, |b| put_u32(b, SECTION_COUNT_OFFSET, claimed));
            assert_err(name, &format!("section_count {claimed}"), kind, &lie);
        }
    }
}

#[test]
fn a_wrong_kind() {
    for (name, kind, msg) in samples() {
        for other in MessageKind::ALL.into_iter().filter(|&k| k != kind) {
            let lie = patched(&msg, |b| put_u16(b, KIND_OFFSET, other.to_wire()));
            assert!(RawMessage::parse(lie.bytes()).is_ok(), "the envelope alone is still valid");
            let err = assert_err(name, &format!("kind {other:?}"), kind, &lie);
            assert!(matches!(err, WireError::WrongKind { .. }), "{name}: {err:?}");
            // Parsed as the kind it now claims, its meta or sections do not fit (or, for the
            // kinds that share a shape, it is read as that shape) — without panicking.
            let _ = parse_with_all(other, &lie);
        }
        for unknown in [0u16, 999, u16::MAX] {
            let lie = patched(&msg, |b| put_u16(b, KIND_OFFSET, unknown));
            let err = assert_err(name, &format!("kind {unknown}"), kind, &lie);
            assert_eq!(err, WireError::UnknownKind(unknown), "{name}");
        }
    }
}

#[test]
fn a_wrong_meta_size() {
    for (name, kind, msg) in samples() {
        let meta_len = read_u32(msg.bytes(), META_LEN_OFFSET);
        let mut lies = vec![meta_len + 8, meta_len + 1, u32::MAX];
        if meta_len >= 8 {
            lies.extend([meta_len - 8, 0]);
        }
        for claimed in lies {
            let lie = patched(&msg, |b| put_u32(b, META_LEN_OFFSET, claimed));
            assert_err(name, &format!("meta_len {claimed}"), kind, &lie);
        }
    }
}

#[test]
fn bad_magic_version_and_alignment() {
    for (name, kind, msg) in samples() {
        let lie = patched(&msg, |b| b[0] = b'X');
        assert!(matches!(assert_err(name, "magic", kind, &lie), WireError::BadMagic { .. }));
        let lie = patched(&msg, |b| put_u16(b, 4, 2));
        assert!(matches!(assert_err(name, "version", kind, &lie), WireError::BadVersion { found: 2 }));

        // The same bytes one byte off the 8-byte grid: refused, not cast.
        let mut words = vec![0u64; msg.len() / 8 + 1];
        let raw: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        raw[1..1 + msg.len()].copy_from_slice(msg.bytes());
        let err = RawMessage::parse(&raw[1..1 + msg.len()]).unwrap_err();
        assert!(matches!(err, WireError::Invalid { .. }), "{name}: {err:?}");
    }
}

/// A named change to a message's bytes.
type Patch = Box<dyn Fn(&mut Vec<u8>)>;

/// Counts and shapes inside the meta blocks that do not match the sections.
#[test]
fn lying_meta_blocks() {
    // Image meta: width, height (u32), encoding (u32), reserved, depth_scale.
    let img = image(Encoding::Rgb8);
    let meta = meta_offset(&img);
    let lies: Vec<(&str, Patch)> = vec![
        ("width + 1", Box::new(move |b| put_u32(b, meta, 4))),
        (
            "huge width and height",
            Box::new(move |b| {
                put_u32(b, meta, u32::MAX);
                put_u32(b, meta + 4, u32::MAX)
            }),
        ),
        ("unknown encoding", Box::new(move |b| put_u32(b, meta + 8, 77))),
        ("absent encoding", Box::new(move |b| put_u32(b, meta + 8, 0))),
        ("depth16 claimed for rgb8 bytes", Box::new(move |b| put_u32(b, meta + 8, 3))),
    ];
    for (what, lie) in &lies {
        assert_err("image", what, MessageKind::Image, &patched(&img, lie));
    }

    // Point cloud meta: count (u64), fields (u32).
    let cloud_msg = cloud(false);
    let meta = meta_offset(&cloud_msg);
    for count in [3, 1, u64::MAX, u64::MAX / 12 + 1, 1 << 61] {
        let lie = patched(&cloud_msg, |b| put_u64(b, meta, count));
        assert_err("cloud", &format!("count {count}"), MessageKind::PointCloud, &lie);
    }
    for fields in [1u32, 2, 4, 7] {
        let lie = patched(&cloud_msg, |b| put_u32(b, meta + 8, fields));
        assert_err("cloud", &format!("fields {fields} without their arrays"), MessageKind::PointCloud, &lie);
    }
    let full = cloud(true);
    let meta_full = meta_offset(&full);
    let lie = patched(&full, |b| put_u32(b, meta_full + 8, 0));
    assert_err("cloud", "arrays present but not declared", MessageKind::PointCloud, &lie);

    // RGB-D meta: colour, depth, labels image metas (24 B each), then intrinsics
    // (width, height, fx, fy, cx, cy), the pose (7 f64), has_pose, reserved, index.
    let frame = rgbd(true, true);
    let m = meta_offset(&frame);
    let intrinsics = m + 72;
    let pose = intrinsics + 40;
    let has_pose = pose + 56;
    let lies: Vec<(&str, Patch)> = vec![
        ("colour width + 1", Box::new(move |b| put_u32(b, m, 4))),
        ("colour encoding depth16", Box::new(move |b| put_u32(b, m + 8, 3))),
        ("depth encoding rgb8", Box::new(move |b| put_u32(b, m + 24 + 8, 1))),
        ("depth scale 0", Box::new(move |b| put_u64(b, m + 24 + 16, 0f64.to_bits()))),
        ("depth scale NaN", Box::new(move |b| put_u64(b, m + 24 + 16, f64::NAN.to_bits()))),
        ("labels absent but label bytes present", Box::new(move |b| put_u32(b, m + 48 + 8, 0))),
        ("labels as mono8", Box::new(move |b| put_u32(b, m + 48 + 8, 2))),
        ("intrinsics width differs from the images", Box::new(move |b| put_u32(b, intrinsics, 6))),
        ("intrinsics fx 0", Box::new(move |b| put_u64(b, intrinsics + 8, 0f64.to_bits()))),
        ("intrinsics cx infinite", Box::new(move |b| put_u64(b, intrinsics + 24, f64::INFINITY.to_bits()))),
        ("pose translation NaN", Box::new(move |b| put_u64(b, pose, f64::NAN.to_bits()))),
        ("pose quaternion zero", Box::new(move |b| (0..4).for_each(|k| put_u64(b, pose + 24 + 8 * k, 0)))),
    ];
    for (what, lie) in &lies {
        assert_err("rgbd", what, MessageKind::RgbdFrame, &patched(&frame, lie));
    }
    // Without has_pose, the pose bytes are ignored.
    let ignored = patched(&frame, |b| {
        put_u32(b, has_pose, 0);
        put_u64(b, pose, f64::NAN.to_bits());
    });
    assert!(parse_as(MessageKind::RgbdFrame, &ignored).is_ok());

    // Pose messages: a zero quaternion is not a rotation.
    let p = pose_message();
    let pm = meta_offset(&p);
    let lie = patched(&p, |b| (0..4).for_each(|k| put_u64(b, pm + 24 + 8 * k, 0)));
    assert_err("pose", "zero quaternion", MessageKind::Pose, &lie);
}

#[test]
fn text_and_names_must_be_utf8() {
    for (name, kind, msg) in samples() {
        let count = read_u32(msg.bytes(), SECTION_COUNT_OFFSET) as usize;
        for i in 0..count {
            let at = TABLE_OFFSET + 16 * i;
            let (offset, len) = (read_u64(msg.bytes(), at) as usize, read_u64(msg.bytes(), at + 8) as usize);
            let is_text_section = matches!(
                (kind, i),
                (MessageKind::Text, 0)
                    | (MessageKind::Structured, 0)
                    | (MessageKind::Pose, 0 | 1)
                    | (MessageKind::MarkSet, 0 | 2)
                    | (
                        MessageKind::Image | MessageKind::CameraInfo | MessageKind::RgbdFrame | MessageKind::PointCloud,
                        0
                    )
            );
            if is_text_section && len > 0 {
                let lie = patched(&msg, |b| b[offset] = 0xff);
                let err = assert_err(name, &format!("section {i} not UTF-8"), kind, &lie);
                assert!(err.to_string().contains("UTF-8"), "{name}: {err}");
            }
        }
    }
}

/// Every byte of every header (envelope, section table, meta) set to a few extreme values, and
/// every byte of the small messages too: whatever the result, no parser may panic.
#[test]
fn no_single_byte_change_panics_any_parser() {
    for (_, kind, msg) in samples() {
        let header_end = meta_offset(&msg) + read_u32(msg.bytes(), META_LEN_OFFSET) as usize;
        let end = if msg.len() <= 512 { msg.len() } else { header_end };
        for at in 0..end {
            for value in [0x00u8, 0x01, 0x07, 0x80, 0xfe, 0xff] {
                let changed = patched(&msg, |b| b[at] = value);
                let _ = parse_with_all(kind, &changed);
            }
        }
    }
}

/// Mark sets whose meta or records break an invariant of `cellflow/MarkSet`: each is refused by
/// the view with a reason, never read as marks.
#[test]
fn lying_mark_sets() {
    let msg = mark_set(false);
    let meta = meta_offset(&msg);
    let marks_at = read_u64(msg.bytes(), TABLE_OFFSET + 16) as usize;
    // MarkRecord: id, mask_index, level, area, bbox[4], centroid[2], label_point[2], class, confidence.
    let record = 56;
    let lies: Vec<(&str, Patch)> = vec![
        ("mark_count + 1", Box::new(move |b| put_u32(b, meta + 8, 4))),
        ("mark_count 0", Box::new(move |b| put_u32(b, meta + 8, 0))),
        ("an image narrower than a bbox", Box::new(move |b| put_u32(b, meta, 7))),
        ("a NaN view offset", Box::new(move |b| put_u64(b, meta + 16, f64::NAN.to_bits()))),
        ("a negative view scale", Box::new(move |b| put_u64(b, meta + 32, (-1.0f64).to_bits()))),
        ("a repeated id", Box::new(move |b| put_u32(b, marks_at + record, 1))),
        ("id 0", Box::new(move |b| put_u32(b, marks_at, 0))),
        ("level 0", Box::new(move |b| put_u32(b, marks_at + 8, 0))),
        ("level 7", Box::new(move |b| put_u32(b, marks_at + 8, 7))),
        ("area 0", Box::new(move |b| put_u32(b, marks_at + 12, 0))),
        ("area above the bbox", Box::new(move |b| put_u32(b, marks_at + 12, 13))),
        ("an inverted bbox", Box::new(move |b| put_u32(b, marks_at + 16, 5))),
        ("a NaN centroid", Box::new(move |b| put_u32(b, marks_at + 32, f32::NAN.to_bits()))),
        ("a label point outside", Box::new(move |b| put_u32(b, marks_at + 40, 6))),
        ("a class beyond the vocabulary", Box::new(move |b| put_u32(b, marks_at + 48, 5))),
        ("a confidence above 1", Box::new(move |b| put_u32(b, marks_at + 52, 1.5f32.to_bits()))),
        ("a record cut short", Box::new(move |b| put_u64(b, TABLE_OFFSET + 16 + 8, 3 * record as u64 - 4))),
    ];
    assert!(parse_as(MessageKind::MarkSet, &msg).is_ok());
    for (what, lie) in &lies {
        assert_err("mark set", what, MessageKind::MarkSet, &patched(&msg, lie));
    }
}
