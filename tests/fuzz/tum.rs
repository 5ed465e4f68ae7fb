//! The TUM RGB-D reader (`formats/src/tum.rs`): a sequence folder whose list files
//! (`associations.txt`, `rgb.txt`, `depth.txt`, `groundtruth.txt`) are the input, beside a few
//! real images (one size, another size, a file that is not a PNG) the lists may name. The
//! sequence is opened and every frame's images are read (those inside the folder: a list may
//! name any path, and reading the rest of the disk is not this test's business).
//!
//! Checked besides "no panic": frames come in colour time order, each image exists, a pose
//! attached to a frame is a finite rigid transform, and decoded images have the size of the
//! frame.

use std::path::{Component, Path, PathBuf};

use cellflow_formats::png::{write_gray16, write_rgb8};
use cellflow_formats::tum::{TumOptions, TumSequence};

use super::Target;
use super::engine::kind_of;
use super::png::scratch_file;

pub static TARGET: Target = Target {
    name: "tum",
    about: "TUM sequence folders with fuzzed list files; opened, paired and read",
    seeds,
    dictionary: &[
        "1700000000.000000 ",
        "1700000000.033333333 ",
        "rgb/a.png ",
        "depth/a.png ",
        "rgb/b.png ",
        "depth/big.png ",
        "rgb/junk.png ",
        "labels/a.png",
        "# comment\n",
        "\n",
        " 0 0 0 0 0 0 1\n",
        " 1e308 1e308 1e308 1e308 1e308 1e308 1e308\n",
        "18446744073.709551615",
        "99999999999999999999.9",
        ".",
    ],
    run,
};

const LISTS: [&str; 4] = ["associations.txt", "rgb.txt", "depth.txt", "groundtruth.txt"];

/// A sequence folder of this thread's own, with its images written once.
fn folder() -> PathBuf {
    let root = scratch_file("tum");
    if !root.join("rgb/a.png").is_file() {
        for dir in ["rgb", "depth", "labels"] {
            std::fs::create_dir_all(root.join(dir)).expect("a scratch folder");
        }
        write_rgb8(&root.join("rgb/a.png"), 3, 2, &[9; 18]).unwrap();
        write_rgb8(&root.join("rgb/b.png"), 3, 2, &[4; 18]).unwrap();
        write_gray16(&root.join("depth/a.png"), 3, 2, &[5000; 6]).unwrap();
        write_gray16(&root.join("depth/big.png"), 4, 2, &[1; 8]).unwrap();
        write_gray16(&root.join("labels/a.png"), 3, 2, &[1; 6]).unwrap();
        write_gray16(&root.join("labels/b.png"), 2, 2, &[1; 4]).unwrap();
        std::fs::write(root.join("rgb/junk.png"), b"not a png").unwrap();
    }
    root
}

fn inside(root: &Path, path: &Path) -> bool {
    path.strip_prefix(root).is_ok_and(|rest| rest.components().all(|c| matches!(c, Component::Normal(_))))
}

/// The first byte says which list files exist (bits 0–3, in `LISTS` order) and the pairing
/// tolerance (bits 4–5); the rest is the lists' text, separated by NUL bytes.
fn run(data: &[u8]) -> String {
    let Some((&mode, rest)) = data.split_first() else { return "empty".into() };
    let root = folder();
    let mut texts = rest.split(|&b| b == 0);
    for (i, name) in LISTS.iter().enumerate() {
        let path = root.join(name);
        let text = texts.next().unwrap_or_default();
        if mode & (1 << i) != 0 {
            std::fs::write(&path, text).expect("a list file");
        } else if path.exists() {
            std::fs::remove_file(&path).expect("a list file");
        }
    }
    let max_difference_ns = [20_000_000, 0, u64::MAX, 1][usize::from(mode >> 4) & 3];
    let sequence = match TumSequence::open(&root, &TumOptions { max_difference_ns }) {
        Ok(s) => s,
        Err(e) => return format!("open-{}", kind_of(&e)),
    };
    assert!(!sequence.is_empty(), "an opened sequence has frames");
    assert!(sequence.frames().windows(2).all(|w| w[0].rgb_stamp_ns <= w[1].rgb_stamp_ns), "colour time order");
    let mut outcome = String::from("open");
    for frame in sequence.frames().iter().take(8) {
        assert!(frame.rgb.is_file() && frame.depth.is_file(), "{frame:?}: images exist");
        if let Some(pose) = &frame.world_from_camera {
            let q = pose.rotation.coords;
            assert!(pose.translation.vector.iter().chain(q.iter()).all(|c| c.is_finite()), "{pose:?}");
            assert!((q.norm() - 1.0).abs() < 1e-9, "a unit rotation: {pose:?}");
        }
        if !(inside(&root, &frame.rgb) && inside(&root, &frame.depth)) {
            continue;
        }
        match TumSequence::read_images(frame, None) {
            Ok(images) => {
                let pixels = images.width as usize * images.height as usize;
                assert_eq!(images.colour.len(), pixels * 3);
                assert_eq!(images.depth.len(), pixels);
                assert!(images.labels.as_ref().is_none_or(|l| l.len() == pixels));
                outcome.push_str(" read");
            }
            Err(e) => outcome.push_str(&format!(" read-{}", kind_of(&e))),
        }
    }
    outcome
}

fn seeds() -> Vec<Vec<u8>> {
    let associations = "1700000000.000000 rgb/a.png 1700000000.000000 depth/a.png\n\
                        1700000000.033333333 rgb/b.png 1700000000.033333333 depth/a.png\n";
    let rgb = "# colour\n1700000000.000000 rgb/a.png\n1700000000.033333333 rgb/b.png\n";
    let depth = "1700000000.001000 depth/a.png\n1700000000.030000 depth/big.png\n";
    let truth = "# t tx ty tz qx qy qz qw\n1700000000.000000 1.2 0 1 -0.789 0.051 -0.040 0.611\n\
                 1700000000.033333333 1.2 0.1 1 0 0 0 1\n";
    let join = |parts: [&str; 4]| parts.join("\0").into_bytes();
    vec![
        [vec![0b1001u8], join([associations, "", "", truth])].concat(),
        [vec![0b1110u8], join(["", rgb, depth, truth])].concat(),
        [vec![0b0110u8 | 0x10], join(["", rgb, depth, ""])].concat(),
        [vec![0b1111u8 | 0x20], join([associations, rgb, depth, truth])].concat(),
    ]
}
