//! Malformed observations give typed errors and leave the volume as it was; bad pixels are skipped.

mod common;

use cellflow_recon::{ColourPixels, DepthPixels, IntegrateError, Observation, ObservationError, Tsdf, TsdfOptions};
use cellflow_schemas::{Encoding, Intrinsics, RgbdFrame, RgbdFrameView};
use cellflow_test_support::look_at;
use cellflow_test_support::table_top::{SMALL_CAMERA, table_top};
use common::observation;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

fn volume() -> Tsdf {
    TsdfOptions::new().voxel_size(0.02).truncation(0.06).depth_range(0.1, 2.0).build().unwrap()
}

fn pose() -> Isometry3<f64> {
    look_at(Point3::new(0.4, 0.15, 0.8), Point3::new(1.2, 0.15, 0.15))
}

#[test]
fn intrinsics_not_matching_the_image_size_are_refused() {
    let frame = table_top().render(&pose());
    let mut obs = observation(&frame, true);
    obs.intrinsics = Intrinsics { width: 640, height: 480, ..SMALL_CAMERA };
    let mut tsdf = volume();
    let err = tsdf.integrate(&obs).unwrap_err();
    assert!(
        matches!(
            err,
            IntegrateError::Observation(ObservationError::WrongSize { image: "depth", expected: 307_200, .. })
        ),
        "{err}"
    );
    assert!(err.to_string().contains("640x480"), "{err}");
    assert_eq!(tsdf.block_count(), 0);

    // A colour or label image of another size than the depth.
    let short = vec![[0u8; 3]; 10];
    let obs = Observation { colour: Some(ColourPixels::Rgb8(&short)), ..observation(&frame, false) };
    assert!(matches!(
        tsdf.integrate(&obs),
        Err(IntegrateError::Observation(ObservationError::WrongSize { image: "colour", .. }))
    ));
    let labels = vec![1u16; 7];
    let obs = Observation { labels: Some(&labels), ..observation(&frame, false) };
    assert!(matches!(
        tsdf.integrate(&obs),
        Err(IntegrateError::Observation(ObservationError::WrongSize { image: "labels", .. }))
    ));
}

#[test]
fn unusable_cameras_scales_and_poses_are_refused() {
    let frame = table_top().render(&pose());
    let mut tsdf = volume();
    let obs = Observation { intrinsics: Intrinsics { fx: 0.0, ..SMALL_CAMERA }, ..observation(&frame, false) };
    assert!(matches!(tsdf.integrate(&obs), Err(IntegrateError::Observation(ObservationError::BadIntrinsics(_)))));
    let obs = Observation { intrinsics: Intrinsics { cx: f64::NAN, ..SMALL_CAMERA }, ..observation(&frame, false) };
    assert!(matches!(tsdf.integrate(&obs), Err(IntegrateError::Observation(ObservationError::BadIntrinsics(_)))));

    let raw = vec![1000u16; frame.depth.len()];
    for scale in [0.0, -5.0, f64::INFINITY, f64::NAN] {
        let obs = Observation {
            depth: DepthPixels::Units { pixels: &raw, units_per_metre: scale },
            ..observation(&frame, false)
        };
        assert!(matches!(tsdf.integrate(&obs), Err(IntegrateError::Observation(ObservationError::BadDepthScale(_)))));
    }

    let nan_pose = Isometry3::from_parts(Translation3::new(f64::NAN, 0.0, 0.0), UnitQuaternion::identity());
    let obs = Observation { world_from_camera: nan_pose, ..observation(&frame, false) };
    assert!(matches!(tsdf.integrate(&obs), Err(IntegrateError::Observation(ObservationError::BadPose))));
    assert_eq!(tsdf.block_count(), 0);
}

#[test]
fn an_all_zero_or_all_nan_depth_frame_adds_nothing() {
    let frame = table_top().render(&pose());
    let mut tsdf = volume();
    for value in [0.0f32, f32::NAN, f32::INFINITY, -1.0, 5.0] {
        let depth = vec![value; frame.depth.len()];
        let obs = Observation { depth: DepthPixels::Metres(&depth), ..observation(&frame, true) };
        let err = tsdf.integrate(&obs).unwrap_err();
        assert!(matches!(err, IntegrateError::NoValidDepth { .. }), "{value}: {err}");
    }
    assert_eq!(tsdf.block_count(), 0);
    // The volume still works afterwards.
    assert!(tsdf.integrate(&observation(&frame, true)).unwrap().valid_pixels > 0);
}

#[test]
fn nan_pixels_are_skipped_and_never_reach_a_voxel() {
    let frame = table_top().render(&pose());
    let mut depth = frame.depth.clone();
    for (i, d) in depth.iter_mut().enumerate() {
        if i % 3 == 0 {
            *d = f32::NAN;
        } else if i % 7 == 0 {
            *d = f32::NEG_INFINITY;
        }
    }
    let mut tsdf = volume();
    let obs = Observation { depth: DepthPixels::Metres(&depth), ..observation(&frame, true) };
    let stats = tsdf.integrate(&obs).unwrap();
    let usable =
        frame.depth.iter().enumerate().filter(|(i, d)| i % 3 != 0 && i % 7 != 0 && **d > 0.1 && **d < 2.0).count();
    assert_eq!(stats.valid_pixels, usable);
    assert!(tsdf.voxels().all(|(_, v)| v.tsdf.is_finite() && (-1.0..=1.0).contains(&v.tsdf)));
    assert!(tsdf.extract_mesh().vertices.iter().flatten().all(|c| c.is_finite()));
}

#[test]
fn bad_options_are_refused_with_their_name() {
    for (options, name) in [
        (TsdfOptions::new().voxel_size(0.0), "voxel_size"),
        (TsdfOptions::new().voxel_size(f64::NAN), "voxel_size"),
        (TsdfOptions::new().truncation(-0.01), "truncation"),
        (TsdfOptions::new().voxel_size(0.001).truncation(1.0), "truncation"),
        (TsdfOptions::new().voxel_size(1e-6), "voxel_size"),
        (TsdfOptions::new().depth_range(1.0, 0.5), "depth_max"),
        (TsdfOptions::new().depth_range(-1.0, 0.5), "depth_min"),
        (TsdfOptions::new().origin([0.0, f64::INFINITY, 0.0]), "origin"),
    ] {
        let err = options.build().err().expect("refused");
        assert_eq!(err.name, name);
    }
}

#[test]
fn a_depth16_rgbd_frame_message_integrates_like_metres() {
    let frame = table_top().render(&pose());
    let raw: Vec<u16> = frame.depth.iter().map(|d| (d * 5000.0).round() as u16).collect();
    let message = RgbdFrame::new(SMALL_CAMERA, Encoding::Rgb8, Encoding::Depth16, 5000.0)
        .with_labels()
        .world_from_camera(Some(frame.world_from_camera))
        .index(7)
        .build_from(
            bytemuck::cast_slice(&frame.colour),
            bytemuck::cast_slice(&raw),
            Some(bytemuck::cast_slice(&frame.labels)),
        )
        .unwrap();
    let view = RgbdFrameView::parse(&message).unwrap();
    let obs = Observation::from_frame(&view, None).unwrap();
    let mut from_message = volume();
    from_message.integrate(&obs).unwrap();

    let metres: Vec<f32> = raw.iter().map(|&r| (r as f64 / 5000.0) as f32).collect();
    let mut direct = volume();
    direct.integrate(&Observation { depth: DepthPixels::Metres(&metres), ..observation(&frame, true) }).unwrap();
    assert_eq!(from_message.block_count(), direct.block_count());
    let a: Vec<_> = from_message.voxels().collect();
    let b: Vec<_> = direct.voxels().collect();
    assert!(a == b, "the message path and the slice path disagree");

    // A frame without a pose and no pose given is an error naming the frame.
    let no_pose = RgbdFrame::new(SMALL_CAMERA, Encoding::Rgb8, Encoding::Depth16, 5000.0)
        .index(9)
        .build_from(bytemuck::cast_slice(&frame.colour), bytemuck::cast_slice(&raw), None)
        .unwrap();
    let view = RgbdFrameView::parse(&no_pose).unwrap();
    let err = Observation::from_frame(&view, None).unwrap_err();
    assert!(matches!(err, ObservationError::MissingPose { frame: 9 }), "{err}");
}
