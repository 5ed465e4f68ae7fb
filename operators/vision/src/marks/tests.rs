//! The renderer's invariants (ids unique and area-ordered, label points inside their masks,
//! edges outside them, labels apart where there is room) and golden images compared with a
//! tolerance. `UPDATE_GOLDEN=1 cargo test -p cellflow-vision marks` rewrites the goldens.

use std::path::PathBuf;

use cellflow_schemas::{MaskProps, MaskSetBuilder, MaskSetView, MessageBuf};

use super::*;

const W: usize = 200;
const H: usize = 150;

/// A test picture: a smooth gradient, so drawn pixels stand out.
fn picture(w: usize, h: usize) -> Vec<[u8; 3]> {
    (0..w * h).map(|i| [(i % w * 255 / w) as u8, (i / w * 255 / h) as u8, 128]).collect()
}

fn bitmap(w: usize, h: usize, inside: impl Fn(usize, usize) -> bool) -> Vec<u8> {
    (0..w * h).map(|i| u8::from(inside(i % w, i / w))).collect()
}

/// Five masks: a big rectangle, a disc, an L (centroid outside it), a ring (centroid in the
/// hole), a small square; overlapping, so stored as runs.
fn masks() -> MessageBuf {
    let mut b = MaskSetBuilder::new(W as u32, H as u32).timestamp_ns(3);
    let p = MaskProps { level: 4, ..MaskProps::default() };
    b.push_bitmap(&bitmap(W, H, |x, y| (10..90).contains(&x) && (10..70).contains(&y)), p).unwrap();
    b.push_bitmap(&bitmap(W, H, |x, y| (x as f64 - 140.0).powi(2) + (y as f64 - 40.0).powi(2) < 900.0), p).unwrap();
    b.push_bitmap(
        &bitmap(W, H, |x, y| {
            ((20..30).contains(&x) && (80..140).contains(&y)) || ((20..90).contains(&x) && (130..140).contains(&y))
        }),
        p,
    )
    .unwrap();
    b.push_bitmap(
        &bitmap(W, H, |x, y| {
            let r2 = (x as f64 - 150.0).powi(2) + (y as f64 - 110.0).powi(2);
            (400.0..900.0).contains(&r2)
        }),
        p,
    )
    .unwrap();
    b.push_bitmap(&bitmap(W, H, |x, y| (100..106).contains(&x) && (100..106).contains(&y)), p).unwrap();
    b.build().unwrap()
}

fn render(msg: &MessageBuf, options: &RenderOptions) -> (Vec<[u8; 3]>, Rendered) {
    let view = MaskSetView::parse(msg).unwrap();
    let mut image = picture(W, H);
    let rendered = MarkRenderer::new().render(&mut image, W, H, &view, &[], options).unwrap();
    (image, rendered)
}

#[test]
fn ids_are_one_to_k_by_area_and_label_points_are_inside() {
    let msg = masks();
    let view = MaskSetView::parse(&msg).unwrap();
    let (_, rendered) = render(&msg, &RenderOptions::default());
    let ids: Vec<u32> = rendered.marks.iter().map(|m| m.id).collect();
    assert_eq!(ids, vec![1, 2, 3, 4, 5]);
    let areas: Vec<u32> = rendered.marks.iter().map(|m| m.area).collect();
    assert!(areas.windows(2).all(|a| a[0] >= a[1]), "{areas:?}");
    let mut masks_seen: Vec<u32> = rendered.marks.iter().map(|m| m.mask_index).collect();
    masks_seen.sort();
    assert_eq!(masks_seen, vec![0, 1, 2, 3, 4]);
    for m in &rendered.marks {
        let [x, y] = m.label_point;
        assert!(
            view.contains(m.mask_index as usize, x, y),
            "mark {} label {:?} is outside its mask",
            m.id,
            m.label_point
        );
    }
    // The L's and the ring's centroids are outside them: their label points moved inside.
    for mask in [2usize, 3] {
        let m = rendered.marks.iter().find(|m| m.mask_index == mask as u32).unwrap();
        let [cx, cy] = m.centroid;
        assert!(!view.contains(mask, cx.round() as u32, cy.round() as u32));
    }
    // Boxes are the masks' boxes as [x0, y0, x1, y1]; the inventory passes the MarkSet checks.
    for m in &rendered.marks {
        let [x, y, w, h] = view.masks[m.mask_index as usize].bbox;
        assert_eq!(m.bbox, [x, y, x + w, y + h]);
    }
    let inventory = cellflow_schemas::MarkSet {
        source_id: "t".into(),
        timestamp_ns: 3,
        image_width: W as u32,
        image_height: H as u32,
        parent_mark_id: None,
        parent_from_view: cellflow_schemas::ViewTransform::IDENTITY,
        view_source: cellflow_schemas::ViewSource::Whole,
        marks: rendered.marks.clone(),
    };
    inventory.build().unwrap();
}

#[test]
fn edges_lie_outside_their_mask_within_the_kernel() {
    let msg = masks();
    let view = MaskSetView::parse(&msg).unwrap();
    let k = edge_kernel(W, H);
    assert_eq!(k, 2, "min(200, 150) / 256 + 2");
    assert_eq!(edge_kernel(1920, 1080), 6);
    // One mask alone, no labels in the way: every changed pixel is an edge pixel.
    let mut b = MaskSetBuilder::new(W as u32, H as u32);
    b.push_runs(view.runs_of(1).to_vec(), MaskProps::default());
    let one = b.build().unwrap();
    let one_view = MaskSetView::parse(&one).unwrap();
    let mut image = picture(W, H);
    let rendered = MarkRenderer::new().render(&mut image, W, H, &one_view, &[], &RenderOptions::default()).unwrap();
    let label = rendered.label_boxes[0];
    let original = picture(W, H);
    let mut edge_pixels = 0;
    for y in 0..H {
        for x in 0..W {
            let in_label = (x as i64) >= label[0]
                && (x as i64) < label[0] + label[2]
                && (y as i64) >= label[1]
                && (y as i64) < label[1] + label[3];
            if image[y * W + x] == original[y * W + x] || in_label {
                continue;
            }
            edge_pixels += 1;
            assert!(!one_view.contains(0, x as u32, y as u32), "edge pixel ({x}, {y}) inside the mask");
            assert_eq!(image[y * W + x], mark_colour(1));
            // Within the kernel's reach of the mask.
            let near = (-1i64..=1)
                .any(|dy| (-1i64..=1).any(|dx| one_view.contains(0, (x as i64 + dx) as u32, (y as i64 + dy) as u32)));
            assert!(near, "edge pixel ({x}, {y}) too far from the mask");
        }
    }
    assert!(edge_pixels > 100, "a disc of radius 30 has a ring of edge pixels ({edge_pixels})");
}

#[test]
fn labels_do_not_overlap_where_there_is_room() {
    // 30 small squares in a row, touching: their centred labels would overlap.
    let (w, h) = (400usize, 200usize);
    let mut b = MaskSetBuilder::new(w as u32, h as u32);
    for i in 0..30 {
        b.push_bitmap(
            &bitmap(w, h, |x, y| (i * 12..i * 12 + 12).contains(&x) && (90..102).contains(&y)),
            MaskProps::default(),
        )
        .unwrap();
    }
    let msg = b.build().unwrap();
    let view = MaskSetView::parse(&msg).unwrap();
    let mut image = picture(w, h);
    let rendered = MarkRenderer::new().render(&mut image, w, h, &view, &[], &RenderOptions::default()).unwrap();
    let boxes = &rendered.label_boxes;
    for i in 0..boxes.len() {
        for j in 0..i {
            let (a, b) = (boxes[i], boxes[j]);
            let overlap = a[0] < b[0] + b[2] && b[0] < a[0] + a[2] && a[1] < b[1] + b[3] && b[1] < a[1] + a[3];
            assert!(!overlap, "labels {} and {} overlap: {a:?} {b:?}", i + 1, j + 1);
        }
        let b = boxes[i];
        assert!(b[0] >= 0 && b[1] >= 0 && b[0] + b[2] <= w as i64 && b[1] + b[3] <= h as i64, "inside the image");
    }
}

#[test]
fn highlighted_classes_get_bold_edges_and_the_palette_is_fixed() {
    let msg = masks();
    let view = MaskSetView::parse(&msg).unwrap();
    let classes: Vec<Option<MaskClass>> = (0..5)
        .map(|i| Some(MaskClass { class: if i == 1 { "agv".into() } else { "floor".into() }, confidence: 0.9 }))
        .collect();
    let count_colour = |image: &[[u8; 3]], c: [u8; 3]| image.iter().filter(|&&p| p == c).count();
    let mut plain = picture(W, H);
    let r = MarkRenderer::new().render(&mut plain, W, H, &view, &classes, &RenderOptions::default()).unwrap();
    let disc_id = r.marks.iter().find(|m| m.mask_index == 1).unwrap().id;
    let options = RenderOptions { highlight: vec!["agv".into()], ..RenderOptions::default() };
    let mut bold = picture(W, H);
    let rb = MarkRenderer::new().render(&mut bold, W, H, &view, &classes, &options).unwrap();
    assert!(count_colour(&bold, mark_colour(disc_id)) > count_colour(&plain, mark_colour(disc_id)) + 100);
    assert_eq!(rb.marks[disc_id as usize - 1].class, Some(("agv".to_string(), 0.9)));
    assert_eq!(mark_colour(1), PALETTE[0]);
    assert_eq!(mark_colour(21), PALETTE[0]);
    // The same input renders the same bytes.
    let (again, _) = render(&msg, &RenderOptions::default());
    let (first, _) = render(&msg, &RenderOptions::default());
    assert_eq!(again, first);
}

#[test]
fn zero_masks_many_masks_and_mismatched_sizes() {
    let empty = MaskSetBuilder::new(W as u32, H as u32).build().unwrap();
    let (image, rendered) = render(&empty, &RenderOptions::default());
    assert!(rendered.marks.is_empty());
    assert_eq!(image, picture(W, H), "nothing drawn");
    // 10 000 one-pixel masks on a 100×100 image: every pixel a mask, no panic, ids 1..10 000.
    let mut b = MaskSetBuilder::new(100, 100);
    for p in 0..10_000u32 {
        b.push_runs(vec![[p, 1]], MaskProps::default());
    }
    let many = b.build().unwrap();
    let view = MaskSetView::parse(&many).unwrap();
    let mut image = picture(100, 100);
    let rendered = MarkRenderer::new().render(&mut image, 100, 100, &view, &[], &RenderOptions::default()).unwrap();
    assert_eq!(rendered.marks.len(), 10_000);
    assert_eq!(rendered.marks.last().unwrap().id, 10_000);
    // Masks of another size than the image, and a pixel buffer of the wrong length.
    let big = MaskSetBuilder::new(400, 300).build().unwrap();
    let view = MaskSetView::parse(&big).unwrap();
    let mut image = picture(W, H);
    let err = MarkRenderer::new().render(&mut image, W, H, &view, &[], &RenderOptions::default()).unwrap_err();
    assert!(err.to_string().contains("400x300"), "{err}");
    let view = MaskSetView::parse(&empty).unwrap();
    let err = MarkRenderer::new().render(&mut image[..10], W, H, &view, &[], &RenderOptions::default()).unwrap_err();
    assert!(matches!(err, MarkError::Pixels { .. }));
    // An empty image with no masks.
    let none = MaskSetBuilder::new(0, 0).build().unwrap();
    let view = MaskSetView::parse(&none).unwrap();
    let r = MarkRenderer::new().render(&mut [], 0, 0, &view, &[], &RenderOptions::default()).unwrap();
    assert!(r.marks.is_empty());
}

fn golden_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name)
}

/// Compares with a golden PNG: at most 0.5 % of pixels may differ by more than 48 in a
/// channel (antialiasing of another rasteriser version), and the mean difference stays under 1.
fn check_golden(name: &str, image: &[[u8; 3]], w: usize, h: usize) {
    let path = golden_path(name);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        cellflow_formats::png::write_rgb8(&path, w as u32, h as u32, image.as_flattened()).unwrap();
        return;
    }
    let golden = cellflow_formats::png::read_rgb8(&path)
        .unwrap_or_else(|e| panic!("{e} (run with UPDATE_GOLDEN=1 to create it)"));
    assert_eq!((golden.width as usize, golden.height as usize), (w, h));
    let mut far = 0usize;
    let mut total = 0u64;
    for (a, b) in image.as_flattened().chunks_exact(3).zip(golden.pixels.chunks_exact(3)) {
        let d = (0..3).map(|k| (a[k] as i32 - b[k] as i32).unsigned_abs()).max().unwrap();
        total += d as u64;
        far += usize::from(d > 48);
    }
    let (far_frac, mean) = (far as f64 / (w * h) as f64, total as f64 / (w * h) as f64);
    assert!(far_frac <= 0.005 && mean < 1.0, "{name}: {far} pixels differ ({far_frac:.4}), mean {mean:.3}");
}

#[test]
fn golden_marks() {
    let msg = masks();
    let (image, _) = render(&msg, &RenderOptions::default());
    check_golden("marks_edges_labels.png", &image, W, H);
    let (filled, _) = render(&msg, &RenderOptions { fill_opacity: 0.4, ..RenderOptions::default() });
    check_golden("marks_filled.png", &filled, W, H);
}

#[test]
fn the_label_image_names_each_mark_inside_its_mask() {
    let msg = masks();
    let view = MaskSetView::parse(&msg).unwrap();
    let (_, rendered) = render(&msg, &RenderOptions::default());
    let ids = mark_label_image(&view, &rendered.marks).unwrap();
    for m in &rendered.marks {
        let [x, y] = m.label_point;
        assert_eq!(ids[y as usize * W + x as usize] as u32, m.id, "mark {}", m.id);
    }
    // Every labelled pixel lies in the mask its id names.
    for (i, &id) in ids.iter().enumerate() {
        if id != 0 {
            let mask = rendered.marks[id as usize - 1].mask_index as usize;
            assert!(view.contains(mask, (i % W) as u32, (i / W) as u32));
        }
    }
    let bad = Mark { mask_index: 9, ..rendered.marks[0].clone() };
    assert!(matches!(mark_label_image(&view, &[bad]), Err(MarkError::NoMask { mask: 9, .. })));
}
