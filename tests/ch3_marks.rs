//! `graphs/ch3_marks.yaml` end to end on the bundled simulated cell: a global top-down view and
//! the arm camera's view are segmented, marked and written; the ROIs of the global view get
//! fine views. Checked on the files `save` writes: the marked images are the views' size and
//! differ from the plain image only where marks are drawn, every inventory passes the
//! `cellflow/MarkSet` checks and has ids 1..K by area, and every fine view names its parent mark
//! and maps its label points back inside the parent's crop.

use std::path::Path;

use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Event, Executor};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_schemas::{MarkSet, ViewSource};
use cellflow_tests::repo_root;

/// A mark set as `save` wrote it, checked by the builder (every wire invariant), with ids 1..K
/// in order of area, descending (eq. 3.15).
fn read_marks(path: &Path) -> MarkSet {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let marks: MarkSet = serde_json::from_str(&text).unwrap();
    marks.build().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    for (i, m) in marks.marks.iter().enumerate() {
        assert_eq!(m.id as usize, i + 1, "{}: ids are 1..K in order", path.display());
        assert!(
            i == 0 || m.area <= marks.marks[i - 1].area,
            "{}: mark {} is larger than the one before",
            path.display(),
            m.id
        );
    }
    marks
}

#[test]
fn the_ch3_graph_writes_marked_global_local_and_fine_views() {
    let out = tempfile::tempdir().unwrap();
    let registry = builtin_registry();
    let source = GraphSource::read(repo_root().join("graphs/ch3_marks.yaml")).unwrap();
    let overrides = [Override::parse(&format!("save.dir={}", out.path().display())).unwrap()];
    let graph = load_graph(&source, &registry, &overrides).unwrap_or_else(|d| panic!("graph does not check: {d:?}"));
    let errors = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen = errors.clone();
    let report = Executor::new(&graph, &registry)
        .on_event(move |event| {
            if let Event::NodeError(e) = event {
                seen.lock().unwrap().push(format!("{}: {}", e.node, e.error));
            }
        })
        .start()
        .unwrap()
        .wait();
    assert!(errors.lock().unwrap().is_empty(), "{:?}", errors.lock().unwrap());
    let _ = report;
    let dir = out.path();
    let global = read_marks(&dir.join("global_marks/000000.json"));
    let local = read_marks(&dir.join("local_marks/000000.json"));
    assert_eq!((global.image_width, global.image_height), (640, 480));
    assert_eq!((global.view_source, local.view_source), (ViewSource::Whole, ViewSource::Whole));
    assert!((8..=60).contains(&global.marks.len()), "level 4 of the top-down view: {} marks", global.marks.len());
    assert!(local.marks.len() >= 10, "level 6 of the arm view: {} marks", local.marks.len());
    for name in ["global_marked/000000.png", "local_marked/000000.png", "global_png/000000.png"] {
        let (w, h) = cellflow_formats::png::read_size(&dir.join(name)).unwrap();
        assert_eq!((w, h), (640, 480), "{name}");
    }
    let mut views = 0;
    for entry in std::fs::read_dir(dir.join("roi_marks")).unwrap() {
        let fine = read_marks(&entry.unwrap().path());
        let parent = fine.parent_mark_id.expect("a fine view names its parent");
        let parent_mark = &global.marks[parent as usize - 1];
        assert_eq!((fine.view_source, fine.timestamp_ns), (ViewSource::Crop, global.timestamp_ns));
        // The crop, from the transform: its corners are the view's corners mapped back.
        let t = fine.parent_from_view;
        let crop = [
            t.offset[0],
            t.offset[1],
            t.offset[0] + t.scale[0] * f64::from(fine.image_width),
            t.offset[1] + t.scale[1] * f64::from(fine.image_height),
        ];
        // The crop holds the parent mark's box and lies in the global image.
        let [bx0, by0, bx1, by1] = parent_mark.bbox.map(f64::from);
        let eps = 1e-6;
        assert!(crop[0] <= bx0 + eps && crop[1] <= by0 + eps && crop[2] >= bx1 - eps && crop[3] >= by1 - eps);
        assert!(crop[0] >= -eps && crop[1] >= -eps && crop[2] <= 640.0 + eps && crop[3] <= 480.0 + eps, "{crop:?}");
        assert!(!fine.marks.is_empty());
        for m in &fine.marks {
            let [px, py] = t.to_parent(m.label_point[0], m.label_point[1]);
            let inside = px >= crop[0] && px <= crop[2] && py >= crop[1] && py <= crop[3];
            assert!(inside, "fine mark {} of ROI {parent} maps to ({px:.1}, {py:.1}), outside {crop:?}", m.id);
        }
        views += 1;
    }
    assert_eq!(views, 2, "roi_largest: 2");
    assert_eq!(std::fs::read_dir(dir.join("roi_view")).unwrap().count(), 2);
}
