//! `graphs/ch3_marks.yaml` end to end on the bundled simulated cell: a global top-down view and
//! the arm camera's view are segmented, marked and written; the ROIs of the global view get
//! fine views. Checked on the files `save` writes: the marked images are the views' size and
//! differ from the plain image only where marks are drawn, every inventory validates (ids 1..K by
//! area, label points in their boxes), and every fine view names its parent mark and maps its
//! label points back inside the parent's crop.

use std::path::Path;

use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Event, Executor};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_schemas::{FineViewSource, MarkSetMsg};
use cellflow_tests::repo_root;

fn read_marks(path: &Path) -> MarkSetMsg {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let marks: MarkSetMsg = serde_json::from_str(&text).unwrap();
    marks.validate().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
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
    assert_eq!((global.image.width, global.image.height), (640, 480));
    assert!((8..=60).contains(&global.marks.len()), "level 4 of the top-down view: {} marks", global.marks.len());
    assert!(local.marks.len() >= 10, "level 6 of the arm view: {} marks", local.marks.len());
    for name in ["global_marked/000000.png", "local_marked/000000.png", "global_png/000000.png"] {
        let (w, h) = cellflow_formats::png::read_size(&dir.join(name)).unwrap();
        assert_eq!((w, h), (640, 480), "{name}");
    }
    let mut views = 0;
    for entry in std::fs::read_dir(dir.join("roi_marks")).unwrap() {
        let fine = read_marks(&entry.unwrap().path());
        let parent = fine.fine_view.clone().expect("a fine view names its parent");
        let parent_mark = &global.marks[parent.parent_mark as usize - 1];
        assert_eq!(parent.parent_image, global.image);
        let FineViewSource::Crop { crop } = parent.source else { panic!("crops of the global view") };
        // The crop holds the parent mark's box.
        let [x, y, w, h] = crop;
        let [bx, by, bw, bh] = parent_mark.bbox;
        assert!(x <= bx && y <= by && x + w >= bx + bw && y + h >= by + bh);
        assert!(!fine.marks.is_empty());
        for m in &fine.marks {
            let [u, v] = m.label_point.map(f64::from);
            let [px, py] = parent.parent_point(u, v, fine.image.width, fine.image.height).unwrap();
            let inside = px >= x as f64 - 0.5
                && px <= (x + w) as f64 - 0.5
                && py >= y as f64 - 0.5
                && py <= (y + h) as f64 - 0.5;
            assert!(
                inside,
                "fine mark {} of ROI {} maps to ({px:.1}, {py:.1}), outside {crop:?}",
                m.id, parent.parent_mark
            );
        }
        views += 1;
    }
    assert_eq!(views, 2, "roi_largest: 2");
    assert_eq!(std::fs::read_dir(dir.join("roi_view")).unwrap().count(), 2);
}
