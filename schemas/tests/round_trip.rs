//! Every message type built and read back: the view returns what the builder was given, and
//! pixel and point arrays are borrowed from the message buffer, not copied.

mod fixtures;

use cellflow_schemas::{
    CameraInfoView, Encoding, ImageMeta, ImageRef, ImageView, MessageBuf, MessageKind, PointCloudView, PoseView,
    RgbdFrameView, StructuredView, TextView, TickView, type_names,
};
use fixtures::*;

/// True when `inner` lies inside `msg`'s buffer (a borrowed view, not a copy).
fn borrowed_from(msg: &MessageBuf, inner: &[u8]) -> bool {
    let range = msg.bytes().as_ptr_range();
    range.start <= inner.as_ptr() && inner.as_ptr_range().end <= range.end
}

#[test]
fn every_sample_parses_as_its_own_kind_and_no_other() {
    for (name, kind, msg) in samples() {
        assert_eq!(msg.raw().unwrap().kind(), kind, "{name}");
        assert_eq!(msg.len() % 8, 0, "{name}: messages are padded to 8 bytes");
        parse_as(kind, &msg).unwrap_or_else(|e| panic!("{name}: {e}"));
        for other in MessageKind::ALL.into_iter().filter(|&k| k != kind) {
            assert!(parse_as(other, &msg).is_err(), "{name} parsed as {other:?}");
        }
    }
}

#[test]
fn type_names_are_stable() {
    let names: Vec<&str> = MessageKind::ALL.iter().map(|k| k.type_name()).collect();
    assert_eq!(
        names,
        [
            "cellflow/Image",
            "cellflow/CameraInfo",
            "cellflow/RgbdFrame",
            "cellflow/Pose",
            "cellflow/PointCloud",
            "cellflow/Text",
            "cellflow/Tick",
            "cellflow/Structured",
            "cellflow/Mesh",
            "cellflow/MarkSet"
        ]
    );
    for kind in MessageKind::ALL {
        assert_eq!(MessageKind::from_type_name(kind.type_name()), Some(kind));
        assert_eq!(MessageKind::from_wire(kind.to_wire()).unwrap(), kind);
    }
    assert_eq!(type_names::RGBD_FRAME, MessageKind::RgbdFrame.type_name());
}

#[test]
fn images_of_every_encoding() {
    for encoding in [Encoding::Rgb8, Encoding::Mono8, Encoding::Depth16, Encoding::Depth32f, Encoding::Label16] {
        let msg = image(encoding);
        let view = ImageView::parse(&msg).unwrap();
        assert_eq!((view.frame_id, view.timestamp_ns), ("camera", 42));
        let img = view.image;
        assert_eq!((img.width(), img.height(), img.encoding()), (3, 2, encoding));
        assert_eq!(img.bytes().len(), 6 * encoding.bytes_per_pixel());
        assert!(borrowed_from(&msg, img.bytes()), "{encoding:?} pixels are a view into the message");
        match encoding {
            Encoding::Rgb8 => assert_eq!(img.rgb8().unwrap()[1], [40, 53, 66]),
            Encoding::Mono8 => assert_eq!(img.mono8().unwrap()[2], 27),
            Encoding::Depth16 => {
                assert_eq!(img.depth_scale(), 1000.0, "Image::new defaults depth16 to millimetres");
                assert!(img.depth_m(0, 0).is_some());
            }
            Encoding::Depth32f => {
                assert_eq!(img.depth32f().unwrap(), &[0.5, 1.5, 2.5, 3.5, 4.5, 5.5]);
                assert_eq!(img.depth_m(1, 1), Some(4.5));
                assert_eq!(img.depth_m(3, 0), None, "outside the image");
            }
            Encoding::Label16 => assert_eq!(img.label16().unwrap().len(), 6),
        }
        // The typed accessors of other encodings refuse.
        if encoding != Encoding::Mono8 {
            assert!(img.mono8().is_err());
        }
    }
}

#[test]
fn rgbd_frames_with_and_without_optional_parts() {
    let msg = rgbd(true, true);
    let view = RgbdFrameView::parse(&msg).unwrap();
    assert_eq!((view.frame_id, view.index, view.timestamp_ns), ("camera", 7, 1_700_000_000_000_000_000));
    assert_eq!(view.intrinsics, small_intrinsics());
    assert_eq!(view.colour.rgb8().unwrap()[5], [15, 16, 17]);
    assert_eq!(view.depth.depth16().unwrap(), &[5000, 0, 65535, 1, 2, 3]);
    assert_eq!(view.depth.depth_m(0, 0), Some(1.0));
    assert_eq!(view.depth.depth_m(1, 0), None, "0 is no reading");
    assert_eq!(view.labels.unwrap().label16().unwrap(), &[0, 1, 2, 3, 4, 5]);
    let p = view.world_from_camera.unwrap();
    assert!((p.translation.vector - pose().translation.vector).norm() < 1e-15);
    assert!(p.rotation.angle_to(&pose().rotation) < 1e-12);
    assert!(borrowed_from(&msg, view.depth.bytes()) && borrowed_from(&msg, view.colour.bytes()));

    let bare_msg = rgbd(false, false);
    let bare = RgbdFrameView::parse(&bare_msg).unwrap();
    assert!(bare.labels.is_none() && bare.world_from_camera.is_none());
}

#[test]
fn point_clouds_with_and_without_optional_fields() {
    let msg = cloud(true);
    let view = PointCloudView::parse(&msg).unwrap();
    assert_eq!((view.frame_id, view.timestamp_ns, view.len()), ("map", 9, 2));
    assert_eq!(view.xyz, &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    assert_eq!(view.colour.unwrap(), &[[1, 2, 3], [4, 5, 6]]);
    assert_eq!(view.normal.unwrap()[1], [0.0, 1.0, 0.0]);
    assert_eq!(view.label.unwrap(), &[7, 8]);
    assert!(borrowed_from(&msg, bytemuck::cast_slice(view.xyz)));

    let bare_msg = cloud(false);
    let bare = PointCloudView::parse(&bare_msg).unwrap();
    assert!(bare.colour.is_none() && bare.normal.is_none() && bare.label.is_none());
    assert_eq!(bare.xyz.len(), 2);
}

#[test]
fn camera_info_pose_text_tick_structured() {
    let info_msg = camera_info();
    let info = CameraInfoView::parse(&info_msg).unwrap();
    assert_eq!((info.frame_id, info.timestamp_ns, info.intrinsics), ("camera", 5, small_intrinsics()));
    assert_eq!((info.distortion.model, info.distortion.coeffs[4]), (1, 0.05));

    let pose_msg = pose_message();
    let pose_view = PoseView::parse(&pose_msg).unwrap();
    assert_eq!((pose_view.frame_id, pose_view.child_frame_id, pose_view.timestamp_ns), ("world", "camera", 6));
    assert!(pose_view.frame_from_child.rotation.angle_to(&pose().rotation) < 1e-12);

    let text = cellflow_schemas::Text::build("héllo, cell", 3);
    assert_eq!(TextView::parse(&text).unwrap().text, "héllo, cell");

    let tick = TickView::parse(&cellflow_schemas::Tick::build(12, 13)).unwrap();
    assert_eq!((tick.count, tick.timestamp_ns), (12, 13));

    let msg = structured();
    let view = StructuredView::parse(&msg).unwrap();
    assert_eq!((view.schema, view.timestamp_ns), ("cellflow/Plan", 11));
    let value: serde_json::Value = view.decode("cellflow/Plan").unwrap();
    assert_eq!(value["tasks"][0]["mark"], 3);
    assert!(view.decode::<serde_json::Value>("cellflow/SemanticMap").is_err(), "schema names are checked");
}

/// Regression: `ImageRef::new` required rgb8 pixels to be 3-byte aligned (the pixel size), so a
/// well-formed rgb8 image was refused as "misaligned" depending on where the allocator put it.
#[test]
fn rgb8_pixels_need_no_alignment_but_16_bit_pixels_do() {
    let words = [0u64; 4];
    let bytes: &[u8] = bytemuck::cast_slice(&words);
    for offset in 0..4 {
        let rgb = ImageRef::new(ImageMeta::new(1, 1, Encoding::Rgb8, 1.0), &bytes[offset..offset + 3]);
        assert!(rgb.is_ok(), "rgb8 at offset {offset}: {rgb:?}");
    }
    let odd = ImageRef::new(ImageMeta::new(1, 1, Encoding::Depth16, 1000.0), &bytes[1..3]);
    assert!(odd.is_err(), "a u16 view of an odd address must be refused, not cast");
    let unaligned_f32 = ImageRef::new(ImageMeta::new(1, 1, Encoding::Depth32f, 1.0), &bytes[2..6]);
    assert!(unaligned_f32.is_err());
    // Many allocations: every rgb8 message parses, wherever it lands.
    for _ in 0..32 {
        assert!(ImageView::parse(&image(Encoding::Rgb8)).is_ok());
    }
}
