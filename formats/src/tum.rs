//! The TUM RGB-D dataset layout (Sturm et al., IROS 2012), read and written as plain files:
//!
//! ```text
//! SEQ/rgb.txt            `timestamp path` per colour image (`#` starts a comment)
//! SEQ/depth.txt          `timestamp path` per depth image (16-bit PNG, 5000 units per metre)
//! SEQ/associations.txt   optional: `t_rgb rgb_path t_depth depth_path`, one line per frame
//! SEQ/groundtruth.txt    optional: `t tx ty tz qx qy qz qw`, camera-to-world (world_from_camera)
//! SEQ/labels/STEM.png    optional: 16-bit label map for the colour image rgb/STEM.png
//! SEQ/intrinsics.json    optional: Open3D PinholeCameraIntrinsic JSON (see [`crate::intrinsics`])
//! ```
//!
//! Without `associations.txt`, colour and depth images are paired as the TUM `associate.py`
//! tool does: every pair closer than the maximum difference (0.02 s) is a candidate, and
//! candidates are taken greedily, closest first, each image used once. Each frame's pose is the
//! ground-truth sample nearest to its colour time stamp, within the same tolerance.
//!
//! Time stamps are kept as integer nanoseconds, parsed from the decimal text, so that the
//! 16 significant digits of a TUM stamp survive (an `f64` would round them).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use cellflow_schemas::Intrinsics;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::intrinsics::{IntrinsicsError, write_intrinsics_json};
use crate::png::{self as png_codec, PngError};

/// Depth units per metre of the TUM RGB-D depth images.
pub const DEFAULT_DEPTH_SCALE: f64 = 5000.0;
/// The TUM tools' default maximum time difference when pairing streams: 0.02 s.
pub const DEFAULT_MAX_DIFFERENCE_NS: u64 = 20_000_000;

/// Parses a TUM time stamp (`1305031102.175304`, seconds) into nanoseconds, exactly.
/// Digits past the ninth decimal are ignored. Returns `None` for anything but digits and one dot.
pub fn parse_stamp(text: &str) -> Option<u64> {
    let (secs, frac) = text.split_once('.').unwrap_or((text, ""));
    if secs.is_empty() && frac.is_empty() {
        return None;
    }
    let all_digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if !all_digits(secs) || !all_digits(frac) {
        return None;
    }
    let secs: u64 = if secs.is_empty() { 0 } else { secs.parse().ok()? };
    let mut nanos: u64 = 0;
    for i in 0..9 {
        let digit = frac.as_bytes().get(i).map_or(0, |b| u64::from(b - b'0'));
        nanos = nanos * 10 + digit;
    }
    secs.checked_mul(1_000_000_000)?.checked_add(nanos)
}

/// Formats nanoseconds as TUM seconds: at least six decimals (as the dataset writes them), more
/// only when needed to keep the value exact.
pub fn format_stamp(ns: u64) -> String {
    let mut frac = format!("{:09}", ns % 1_000_000_000);
    while frac.len() > 6 && frac.ends_with('0') {
        frac.pop();
    }
    format!("{}.{frac}", ns / 1_000_000_000)
}

/// Why a sequence folder could not be opened and indexed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TumOpenError {
    /// The sequence path does not exist or is not a folder.
    #[error("{}: not a folder (expected a TUM RGB-D sequence with rgb.txt and depth.txt)", path.display())]
    NotAFolder { path: PathBuf },
    /// A list that the layout requires is absent.
    #[error("{}: missing (a TUM RGB-D sequence needs rgb.txt and depth.txt, or associations.txt)", path.display())]
    MissingList { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A line of a list that does not have the expected fields.
    #[error("{}:{line}: {reason}", path.display())]
    Malformed { path: PathBuf, line: usize, reason: String },
    /// An image named by a list that does not exist.
    #[error("{}:{line}: image {} does not exist", list.display(), image.display())]
    MissingImage { list: PathBuf, line: usize, image: PathBuf },
    /// Nothing to replay: no colour image found a depth image close enough in time.
    #[error("{}: no frames ({reason})", path.display())]
    NoFrames { path: PathBuf, reason: String },
}

/// Why the images of one frame could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TumReadError {
    #[error(transparent)]
    Png(#[from] PngError),
    /// An image whose size differs from the frame's colour image or from the intrinsics.
    #[error("{}: image is {}x{}, expected {}x{}", path.display(), found.0, found.1, expected.0, expected.1)]
    Size { path: PathBuf, found: (u32, u32), expected: (u32, u32) },
}

/// Why a sequence could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TumWriteError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Png(#[from] PngError),
    #[error(transparent)]
    Intrinsics(#[from] IntrinsicsError),
}

/// How a sequence is indexed.
#[derive(Clone, Copy, Debug)]
pub struct TumOptions {
    /// Largest time difference when pairing colour with depth and frames with ground truth.
    pub max_difference_ns: u64,
}

impl Default for TumOptions {
    fn default() -> TumOptions {
        TumOptions { max_difference_ns: DEFAULT_MAX_DIFFERENCE_NS }
    }
}

/// One frame of a sequence: which files to read and the pose that goes with it.
#[derive(Clone, Debug, PartialEq)]
pub struct TumFrame {
    pub rgb_stamp_ns: u64,
    pub rgb: PathBuf,
    pub depth_stamp_ns: u64,
    pub depth: PathBuf,
    /// `labels/STEM.png` when the sequence has a label map for this colour image.
    pub labels: Option<PathBuf>,
    /// Camera-to-world pose from `groundtruth.txt`, when a sample lies close enough in time.
    pub world_from_camera: Option<Isometry3<f64>>,
}

/// The decoded images of one frame, all of one size.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameImages {
    pub width: u32,
    pub height: u32,
    /// Packed R G B bytes.
    pub colour: Vec<u8>,
    /// Raw depth units (metres = value / depth scale; 0 = no reading).
    pub depth: Vec<u16>,
    pub labels: Option<Vec<u16>>,
}

/// An indexed TUM RGB-D sequence. Opening it reads the lists, pairs the streams and checks that
/// every image file exists, so that a broken sequence is reported before anything is replayed.
#[derive(Clone, Debug)]
pub struct TumSequence {
    root: PathBuf,
    frames: Vec<TumFrame>,
    has_groundtruth: bool,
    unmatched_rgb: usize,
}

/// One `timestamp path` entry of a list file.
struct ListEntry {
    stamp_ns: u64,
    path: PathBuf,
    line: usize,
}

/// The non-comment lines of a list file, split into fields, with their 1-based line numbers.
fn read_records(path: &Path, fields: usize, what: &str) -> Result<Vec<(usize, Vec<String>)>, TumOpenError> {
    let text = std::fs::read_to_string(path).map_err(|source| TumOpenError::Io { path: path.into(), source })?;
    let mut records = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let content = line.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let parts: Vec<String> = content.split_whitespace().map(str::to_string).collect();
        if parts.len() != fields {
            return Err(TumOpenError::Malformed {
                path: path.into(),
                line: i + 1,
                reason: format!("expected `{what}` ({fields} fields), found {} fields", parts.len()),
            });
        }
        records.push((i + 1, parts));
    }
    Ok(records)
}

fn stamp_field(path: &Path, line: usize, text: &str) -> Result<u64, TumOpenError> {
    parse_stamp(text).ok_or_else(|| TumOpenError::Malformed {
        path: path.into(),
        line,
        reason: format!("`{text}` is not a time stamp in seconds"),
    })
}

fn read_list(path: &Path) -> Result<Vec<ListEntry>, TumOpenError> {
    let mut entries = Vec::new();
    for (line, parts) in read_records(path, 2, "timestamp path")? {
        entries.push(ListEntry { stamp_ns: stamp_field(path, line, &parts[0])?, path: PathBuf::from(&parts[1]), line });
    }
    entries.sort_by_key(|e| e.stamp_ns);
    Ok(entries)
}

/// Ground truth samples sorted by time.
struct GroundTruth {
    stamps: Vec<u64>,
    poses: Vec<Isometry3<f64>>,
}

impl GroundTruth {
    fn read(path: &Path) -> Result<GroundTruth, TumOpenError> {
        let mut samples = Vec::new();
        for (line, parts) in read_records(path, 8, "timestamp tx ty tz qx qy qz qw")? {
            let stamp = stamp_field(path, line, &parts[0])?;
            let mut v = [0.0f64; 7];
            for (slot, text) in v.iter_mut().zip(&parts[1..]) {
                *slot = text.parse().ok().filter(|x: &f64| x.is_finite()).ok_or_else(|| TumOpenError::Malformed {
                    path: path.into(),
                    line,
                    reason: format!("`{text}` is not a finite number"),
                })?;
            }
            let [tx, ty, tz, qx, qy, qz, qw] = v;
            let q = Quaternion::new(qw, qx, qy, qz);
            if q.norm() < 1e-9 {
                return Err(TumOpenError::Malformed {
                    path: path.into(),
                    line,
                    reason: "the quaternion is zero".into(),
                });
            }
            let pose = Isometry3::from_parts(Translation3::new(tx, ty, tz), UnitQuaternion::from_quaternion(q));
            samples.push((stamp, pose));
        }
        samples.sort_by_key(|s| s.0);
        let (stamps, poses) = samples.into_iter().unzip();
        Ok(GroundTruth { stamps, poses })
    }

    /// The sample nearest to `stamp`, if within `tolerance`.
    fn nearest(&self, stamp: u64, tolerance: u64) -> Option<Isometry3<f64>> {
        let at = self.stamps.partition_point(|&s| s < stamp);
        [at.checked_sub(1), Some(at)]
            .into_iter()
            .flatten()
            .filter(|&i| i < self.stamps.len())
            .min_by_key(|&i| self.stamps[i].abs_diff(stamp))
            .filter(|&i| self.stamps[i].abs_diff(stamp) <= tolerance)
            .map(|i| self.poses[i])
    }
}

/// Pairs colour and depth entries as TUM's `associate.py` does: candidates within `max_diff`,
/// taken greedily by increasing time difference, each entry used at most once.
/// Returns `(rgb index, depth index)` pairs sorted by colour time.
fn associate(rgb: &[ListEntry], depth: &[ListEntry], max_diff: u64) -> Vec<(usize, usize)> {
    let mut candidates = Vec::new();
    for (i, r) in rgb.iter().enumerate() {
        let from = depth.partition_point(|d| d.stamp_ns < r.stamp_ns.saturating_sub(max_diff));
        for (j, d) in depth.iter().enumerate().skip(from) {
            let diff = d.stamp_ns.abs_diff(r.stamp_ns);
            if d.stamp_ns > r.stamp_ns && diff > max_diff {
                break;
            }
            if diff <= max_diff {
                candidates.push((diff, i, j));
            }
        }
    }
    candidates.sort_unstable();
    let (mut rgb_used, mut depth_used) = (vec![false; rgb.len()], vec![false; depth.len()]);
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !rgb_used[i] && !depth_used[j] {
            rgb_used[i] = true;
            depth_used[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_unstable();
    pairs
}

impl TumSequence {
    /// Reads and indexes the sequence in `root`.
    pub fn open(root: &Path, options: &TumOptions) -> Result<TumSequence, TumOpenError> {
        if !root.is_dir() {
            return Err(TumOpenError::NotAFolder { path: root.into() });
        }
        let associations = root.join("associations.txt");
        // Each frame: (rgb stamp, rgb path, depth stamp, depth path, list it came from, line).
        let mut entries: Vec<(u64, PathBuf, u64, PathBuf, PathBuf, usize)> = Vec::new();
        let mut unmatched_rgb = 0;
        if associations.is_file() {
            for (line, p) in read_records(&associations, 4, "t_rgb rgb_path t_depth depth_path")? {
                let t_rgb = stamp_field(&associations, line, &p[0])?;
                let t_depth = stamp_field(&associations, line, &p[2])?;
                entries.push((t_rgb, p[1].clone().into(), t_depth, p[3].clone().into(), associations.clone(), line));
            }
            entries.sort_by_key(|e| e.0);
        } else {
            let (rgb_list, depth_list) = (root.join("rgb.txt"), root.join("depth.txt"));
            for list in [&rgb_list, &depth_list] {
                if !list.is_file() {
                    return Err(TumOpenError::MissingList { path: list.clone() });
                }
            }
            let rgb = read_list(&rgb_list)?;
            let depth = read_list(&depth_list)?;
            let pairs = associate(&rgb, &depth, options.max_difference_ns);
            unmatched_rgb = rgb.len() - pairs.len();
            for (i, j) in pairs {
                let (r, d) = (&rgb[i], &depth[j]);
                entries.push((r.stamp_ns, r.path.clone(), d.stamp_ns, d.path.clone(), rgb_list.clone(), r.line));
            }
            if entries.is_empty() {
                return Err(TumOpenError::NoFrames {
                    path: root.into(),
                    reason: format!(
                        "{} colour and {} depth images, none within {} s of each other",
                        rgb.len(),
                        depth.len(),
                        options.max_difference_ns as f64 * 1e-9
                    ),
                });
            }
        }
        if entries.is_empty() {
            return Err(TumOpenError::NoFrames { path: root.into(), reason: "associations.txt lists none".into() });
        }

        let groundtruth_path = root.join("groundtruth.txt");
        let groundtruth = if groundtruth_path.is_file() { Some(GroundTruth::read(&groundtruth_path)?) } else { None };
        let labels_dir = root.join("labels");
        let has_labels = labels_dir.is_dir();

        let mut frames = Vec::with_capacity(entries.len());
        for (rgb_stamp_ns, rgb, depth_stamp_ns, depth, list, line) in entries {
            let (rgb, depth) = (root.join(rgb), root.join(depth));
            for image in [&rgb, &depth] {
                if !image.is_file() {
                    return Err(TumOpenError::MissingImage { list, line, image: image.clone() });
                }
            }
            let labels = match rgb.file_name() {
                Some(name) if has_labels => Some(labels_dir.join(name)).filter(|p| p.is_file()),
                _ => None,
            };
            let world_from_camera =
                groundtruth.as_ref().and_then(|gt| gt.nearest(rgb_stamp_ns, options.max_difference_ns));
            frames.push(TumFrame { rgb_stamp_ns, rgb, depth_stamp_ns, depth, labels, world_from_camera });
        }
        Ok(TumSequence { root: root.into(), frames, has_groundtruth: groundtruth.is_some(), unmatched_rgb })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Frames in colour time order.
    pub fn frames(&self) -> &[TumFrame] {
        &self.frames
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn has_groundtruth(&self) -> bool {
        self.has_groundtruth
    }

    /// Colour images that found no depth image within the maximum difference (dropped).
    pub fn unmatched_rgb(&self) -> usize {
        self.unmatched_rgb
    }

    /// `intrinsics.json` inside the sequence, if there is one.
    pub fn intrinsics_file(&self) -> Option<PathBuf> {
        Some(self.root.join("intrinsics.json")).filter(|p| p.is_file())
    }

    /// Decodes the colour, depth and label images of `frame`, checking that they share one
    /// size and, when `expected` is given, that it is that size.
    pub fn read_images(frame: &TumFrame, expected: Option<(u32, u32)>) -> Result<FrameImages, TumReadError> {
        let colour = png_codec::read_rgb8(&frame.rgb)?;
        let size = (colour.width, colour.height);
        let check = |path: &Path, found: (u32, u32), expected: (u32, u32)| {
            if found == expected { Ok(()) } else { Err(TumReadError::Size { path: path.into(), found, expected }) }
        };
        if let Some(expected) = expected {
            check(&frame.rgb, size, expected)?;
        }
        let depth = png_codec::read_gray16(&frame.depth, false)?;
        check(&frame.depth, (depth.width, depth.height), size)?;
        let labels = match &frame.labels {
            Some(path) => {
                let labels = png_codec::read_gray16(path, true)?;
                check(path, (labels.width, labels.height), size)?;
                Some(labels.pixels)
            }
            None => None,
        };
        Ok(FrameImages { width: size.0, height: size.1, colour: colour.pixels, depth: depth.pixels, labels })
    }
}

/// One frame to write: its images (one size) and, optionally, its ground-truth pose.
#[derive(Clone, Copy, Debug)]
pub struct TumFrameData<'a> {
    pub rgb_stamp_ns: u64,
    pub depth_stamp_ns: u64,
    pub width: u32,
    pub height: u32,
    /// Packed R G B bytes.
    pub colour: &'a [u8],
    /// Raw depth units (5000 per metre for TUM).
    pub depth: &'a [u16],
    pub labels: Option<&'a [u16]>,
    pub world_from_camera: Option<Isometry3<f64>>,
}

/// Writes a sequence in the TUM RGB-D layout, frame by frame; the lists are written by
/// [`TumWriter::finish`]. Images go to `rgb/STAMP.png`, `depth/STAMP.png`, `labels/STAMP.png`.
pub struct TumWriter {
    root: PathBuf,
    write_associations: bool,
    rgb: String,
    depth: String,
    associations: String,
    groundtruth: String,
    has_groundtruth: bool,
}

impl TumWriter {
    /// Creates `root` (and parents) with `rgb/` and `depth/` in it.
    pub fn create(root: &Path) -> Result<TumWriter, TumWriteError> {
        for dir in [root.join("rgb"), root.join("depth")] {
            std::fs::create_dir_all(&dir).map_err(|source| TumWriteError::Io { path: dir.clone(), source })?;
        }
        Ok(TumWriter {
            root: root.into(),
            write_associations: true,
            rgb: "# color images\n# timestamp filename\n".into(),
            depth: "# depth maps\n# timestamp filename\n".into(),
            associations: String::new(),
            groundtruth: "# ground truth trajectory (world_from_camera)\n# timestamp tx ty tz qx qy qz qw\n".into(),
            has_groundtruth: false,
        })
    }

    /// Leaves out `associations.txt`, so readers must pair the streams by time stamp.
    pub fn without_associations(mut self) -> TumWriter {
        self.write_associations = false;
        self
    }

    pub fn write_frame(&mut self, frame: &TumFrameData<'_>) -> Result<(), TumWriteError> {
        let rgb_name = format!("rgb/{}.png", format_stamp(frame.rgb_stamp_ns));
        let depth_name = format!("depth/{}.png", format_stamp(frame.depth_stamp_ns));
        let (w, h) = (frame.width, frame.height);
        png_codec::write_rgb8(&self.root.join(&rgb_name), w, h, frame.colour)?;
        png_codec::write_gray16(&self.root.join(&depth_name), w, h, frame.depth)?;
        if let Some(labels) = frame.labels {
            let dir = self.root.join("labels");
            std::fs::create_dir_all(&dir).map_err(|source| TumWriteError::Io { path: dir.clone(), source })?;
            png_codec::write_gray16(&dir.join(format!("{}.png", format_stamp(frame.rgb_stamp_ns))), w, h, labels)?;
        }
        let (t_rgb, t_depth) = (format_stamp(frame.rgb_stamp_ns), format_stamp(frame.depth_stamp_ns));
        // Writing to a String cannot fail.
        let _ = writeln!(self.rgb, "{t_rgb} {rgb_name}");
        let _ = writeln!(self.depth, "{t_depth} {depth_name}");
        let _ = writeln!(self.associations, "{t_rgb} {rgb_name} {t_depth} {depth_name}");
        if let Some(pose) = frame.world_from_camera {
            self.has_groundtruth = true;
            let _ = writeln!(self.groundtruth, "{}", pose_line(frame.rgb_stamp_ns, &pose));
        }
        Ok(())
    }

    /// Writes `intrinsics.json` (Open3D format) into the sequence.
    pub fn write_intrinsics(&self, intrinsics: &Intrinsics) -> Result<(), TumWriteError> {
        Ok(write_intrinsics_json(&self.root.join("intrinsics.json"), intrinsics)?)
    }

    /// Writes the lists and returns the sequence folder.
    pub fn finish(self) -> Result<PathBuf, TumWriteError> {
        let mut files = vec![("rgb.txt", &self.rgb), ("depth.txt", &self.depth)];
        if self.write_associations {
            files.push(("associations.txt", &self.associations));
        }
        if self.has_groundtruth {
            files.push(("groundtruth.txt", &self.groundtruth));
        }
        for (name, text) in files {
            let path = self.root.join(name);
            std::fs::write(&path, text).map_err(|source| TumWriteError::Io { path, source })?;
        }
        Ok(self.root)
    }
}

/// One `groundtruth.txt` line: `t tx ty tz qx qy qz qw`. Numbers use Rust's shortest exact
/// decimal form, so reading the line back gives the same `f64`s.
pub fn pose_line(stamp_ns: u64, pose: &Isometry3<f64>) -> String {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion().coords;
    format!("{} {} {} {} {} {} {} {}", format_stamp(stamp_ns), t.x, t.y, t.z, q.x, q.y, q.z, q.w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_parse_exactly_and_format_back() {
        assert_eq!(parse_stamp("1305031102.175304"), Some(1_305_031_102_175_304_000));
        assert_eq!(parse_stamp("1.5"), Some(1_500_000_000));
        assert_eq!(parse_stamp("7"), Some(7_000_000_000));
        assert_eq!(parse_stamp("0.1234567891"), Some(123_456_789));
        for bad in ["", ".", "1.2.3", "-1.0", "1e3", "abc", "99999999999999999999"] {
            assert_eq!(parse_stamp(bad), None, "{bad}");
        }
        assert_eq!(format_stamp(1_305_031_102_175_304_000), "1305031102.175304");
        assert_eq!(format_stamp(1_000_000_007), "1.000000007");
        assert_eq!(parse_stamp(&format_stamp(1_000_000_007)), Some(1_000_000_007));
    }

    fn entries(stamps_ms: &[u64]) -> Vec<ListEntry> {
        stamps_ms.iter().map(|&ms| ListEntry { stamp_ns: ms * 1_000_000, path: PathBuf::new(), line: 0 }).collect()
    }

    #[test]
    fn association_is_greedy_closest_first_and_respects_the_limit() {
        // rgb 0 ms and 10 ms both want depth 8 ms; rgb 10 (2 ms away) wins, rgb 0 takes depth -.
        let rgb = entries(&[100, 110, 200, 300]);
        let depth = entries(&[95, 108, 212, 400]);
        let pairs = associate(&rgb, &depth, 20_000_000);
        assert_eq!(pairs, vec![(0, 0), (1, 1), (2, 2)]);
        let pairs = associate(&rgb, &depth, 5_000_000);
        assert_eq!(pairs, vec![(0, 0), (1, 1)]);
        let contested = associate(&entries(&[100, 110]), &entries(&[108]), 20_000_000);
        assert_eq!(contested, vec![(1, 0)]);
    }

    #[test]
    fn nearest_ground_truth_within_tolerance() {
        let gt = GroundTruth {
            stamps: vec![100, 200, 300],
            poses: (0..3).map(|i| Isometry3::translation(i as f64, 0.0, 0.0)).collect(),
        };
        assert_eq!(gt.nearest(240, 50).unwrap().translation.x, 1.0);
        assert_eq!(gt.nearest(260, 50).unwrap().translation.x, 2.0);
        assert_eq!(gt.nearest(10, 50), None);
        assert_eq!(gt.nearest(351, 50), None);
        assert_eq!(gt.nearest(0, 100).unwrap().translation.x, 0.0);
    }

    fn write_sequence(root: &Path, associations: bool, frames: usize) -> Vec<(Vec<u8>, Vec<u16>, Isometry3<f64>)> {
        let (w, h) = (4u32, 3u32);
        let mut writer = TumWriter::create(root).unwrap();
        if !associations {
            writer = writer.without_associations();
        }
        let mut written = Vec::new();
        for i in 0..frames {
            let colour: Vec<u8> = (0..w * h * 3).map(|p| (p as usize * 11 + i) as u8).collect();
            let depth: Vec<u16> = (0..w * h).map(|p| (p as usize * 1000 + i) as u16).collect();
            let labels: Vec<u16> = (0..w * h).map(|p| (p % 3) as u16).collect();
            let pose = Isometry3::new(
                nalgebra::Vector3::new(0.1 * i as f64, -0.2, 1.5),
                nalgebra::Vector3::new(0.0, 0.05 * i as f64, 0.01),
            );
            let rgb_stamp_ns = 1_000_000_000 + i as u64 * 33_333_000;
            writer
                .write_frame(&TumFrameData {
                    rgb_stamp_ns,
                    depth_stamp_ns: rgb_stamp_ns + 4_000_000,
                    width: w,
                    height: h,
                    colour: &colour,
                    depth: &depth,
                    labels: Some(&labels),
                    world_from_camera: Some(pose),
                })
                .unwrap();
            written.push((colour, depth, pose));
        }
        writer.finish().unwrap();
        written
    }

    #[test]
    fn writer_and_reader_round_trip_with_and_without_associations() {
        for associations in [true, false] {
            let dir = tempfile::tempdir().unwrap();
            let written = write_sequence(dir.path(), associations, 5);
            assert_eq!(dir.path().join("associations.txt").is_file(), associations);
            let seq = TumSequence::open(dir.path(), &TumOptions::default()).unwrap();
            assert_eq!(seq.len(), 5);
            assert!(seq.has_groundtruth());
            for (frame, (colour, depth, pose)) in seq.frames().iter().zip(&written) {
                assert_eq!(frame.depth_stamp_ns, frame.rgb_stamp_ns + 4_000_000);
                let images = TumSequence::read_images(frame, Some((4, 3))).unwrap();
                assert_eq!(&images.colour, colour);
                assert_eq!(&images.depth, depth);
                assert_eq!(images.labels.as_ref().unwrap()[..3], [0, 1, 2]);
                let read = frame.world_from_camera.unwrap();
                assert!((read.translation.vector - pose.translation.vector).norm() < 1e-12);
                assert!(read.rotation.angle_to(&pose.rotation) < 1e-12);
            }
        }
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        write_sequence(dir.path(), false, 3);
        let rgb = dir.path().join("rgb.txt");
        let mut text = std::fs::read_to_string(&rgb).unwrap();
        text.push_str("12.0 rgb/x.png extra\n");
        std::fs::write(&rgb, &text).unwrap();
        let err = TumSequence::open(dir.path(), &TumOptions::default()).unwrap_err();
        // Two header comments + three frames, then the bad line.
        assert!(matches!(err, TumOpenError::Malformed { line: 6, .. }), "{err}");
        assert!(err.to_string().contains("rgb.txt:6"), "{err}");

        std::fs::write(&rgb, text.replace("12.0 rgb/x.png extra", "soon rgb/x.png")).unwrap();
        let err = TumSequence::open(dir.path(), &TumOptions::default()).unwrap_err();
        assert!(err.to_string().contains("`soon` is not a time stamp"), "{err}");

        // 1.07 s is the closest colour stamp to the third depth image (1.070666 s), so it takes it.
        std::fs::write(&rgb, text.replace("12.0 rgb/x.png extra", "1.07 rgb/x.png")).unwrap();
        let err = TumSequence::open(dir.path(), &TumOptions::default()).unwrap_err();
        assert!(matches!(err, TumOpenError::MissingImage { line: 6, .. }), "{err}");
    }

    #[test]
    fn missing_folder_and_lists_are_reported() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope");
        assert!(matches!(TumSequence::open(&missing, &TumOptions::default()), Err(TumOpenError::NotAFolder { .. })));
        let err = TumSequence::open(dir.path(), &TumOptions::default()).unwrap_err();
        assert!(matches!(err, TumOpenError::MissingList { .. }) && err.to_string().contains("rgb.txt"), "{err}");
    }

    #[test]
    fn depth_of_another_size_or_bit_depth_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        write_sequence(dir.path(), true, 1);
        let seq = TumSequence::open(dir.path(), &TumOptions::default()).unwrap();
        let frame = &seq.frames()[0];
        png_codec::write_gray16(&frame.depth, 2, 2, &[1, 2, 3, 4]).unwrap();
        let err = TumSequence::read_images(frame, None).unwrap_err();
        assert!(matches!(err, TumReadError::Size { found: (2, 2), expected: (4, 3), .. }), "{err}");
        png_codec::write_mono8(&frame.depth, 4, 3, &[0; 12]).unwrap();
        let err = TumSequence::read_images(frame, None).unwrap_err();
        assert!(err.to_string().contains("8-bit"), "{err}");
        let err = TumSequence::read_images(frame, Some((640, 480))).unwrap_err();
        assert!(matches!(err, TumReadError::Size { expected: (640, 480), .. }), "{err}");
    }
}
