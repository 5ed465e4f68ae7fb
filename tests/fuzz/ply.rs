//! The PLY reader (`formats/src/ply/`): bytes read as a cloud (`read_ply`) or a mesh
//! (`read_ply_mesh`), through a reader that hands them over in short pieces, as a pipe or a
//! slow disk does.
//!
//! Checked besides "no panic": every per-vertex array has one entry per point, every triangle
//! names an existing vertex, and what was read writes (`write_ply`) and reads back the same.

use std::io::Read;

use cellflow_formats::ply::{PlyCloud, PlyVertices, read_ply, read_ply_mesh, write_ply};

use super::Target;
use super::engine::kind_of;

pub static TARGET: Target = Target {
    name: "ply",
    about: "PLY files (ascii, binary both ends) read as clouds and meshes; read, written, read again",
    seeds,
    dictionary: &[
        "ply\n",
        "format ascii 1.0\n",
        "format binary_little_endian 1.0\n",
        "format binary_big_endian 1.0\n",
        "element vertex ",
        "element face ",
        "property float x\nproperty float y\nproperty float z\n",
        "property uchar red\nproperty uchar green\nproperty uchar blue\n",
        "property float nx\nproperty float ny\nproperty float nz\n",
        "property ushort label\n",
        "property list uchar int vertex_indices\n",
        "property list uint uint vertex_index\n",
        "property double ",
        "comment frame_id world\n",
        "end_header\n",
        "4294967295",
        "-1",
        "nan",
        "inf",
    ],
    run,
};

/// Hands out at most `piece` bytes per `read` call.
struct Trickle<'a> {
    bytes: &'a [u8],
    piece: usize,
}

impl Read for Trickle<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.piece.min(buf.len()).min(self.bytes.len());
        buf[..n].copy_from_slice(&self.bytes[..n]);
        self.bytes = &self.bytes[n..];
        Ok(n)
    }
}

fn consistent(cloud: &PlyCloud) {
    let n = cloud.xyz.len();
    assert!(cloud.colour.as_ref().is_none_or(|c| c.len() == n), "colours for {n} points");
    assert!(cloud.normal.as_ref().is_none_or(|c| c.len() == n), "normals for {n} points");
    assert!(cloud.label.as_ref().is_none_or(|c| c.len() == n), "labels for {n} points");
}

fn vertices(cloud: &PlyCloud) -> PlyVertices<'_> {
    PlyVertices {
        xyz: &cloud.xyz,
        colour: cloud.colour.as_deref(),
        normal: cloud.normal.as_deref(),
        label: cloud.label.as_deref(),
    }
}

/// The first byte picks cloud (even) or mesh (odd) and the piece size (the rest of its bits);
/// the rest is the file.
fn run(data: &[u8]) -> String {
    let Some((&mode, file)) = data.split_first() else { return "empty".into() };
    let piece = 1 + usize::from(mode >> 1) * 37;
    let input = Trickle { bytes: file, piece };
    if mode & 1 == 0 {
        match read_ply(input) {
            Ok(cloud) => {
                consistent(&cloud);
                let mut out = Vec::new();
                write_ply(&mut out, "fuzz", &cloud.frame_id, &vertices(&cloud), None).expect("a read cloud writes");
                let again = read_ply(&out[..]).expect("a written cloud reads");
                assert_eq!(format!("{again:?}"), format!("{cloud:?}"), "cloud round trip");
                "cloud ok".into()
            }
            Err(e) => format!("cloud {}", kind_of(&e)),
        }
    } else {
        match read_ply_mesh(input) {
            Ok(mesh) => {
                consistent(&mesh.vertices);
                let n = mesh.vertices.xyz.len();
                assert!(mesh.triangles.iter().flatten().all(|&i| (i as usize) < n), "triangles index {n} vertices");
                let mut out = Vec::new();
                write_ply(&mut out, "fuzz", &mesh.vertices.frame_id, &vertices(&mesh.vertices), Some(&mesh.triangles))
                    .expect("a read mesh writes");
                let again = read_ply_mesh(&out[..]).expect("a written mesh reads");
                assert_eq!(format!("{again:?}"), format!("{mesh:?}"), "mesh round trip");
                "mesh ok".into()
            }
            Err(e) => format!("mesh {}", kind_of(&e)),
        }
    }
}

fn seeds() -> Vec<Vec<u8>> {
    let xyz = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let full = PlyVertices {
        xyz: &xyz,
        colour: Some(&[[9, 8, 7]; 4]),
        normal: Some(&[[0.0, 0.0, 1.0]; 4]),
        label: Some(&[1, 2, 3, 4]),
    };
    let mut binary_mesh = Vec::new();
    write_ply(&mut binary_mesh, "seed", "world", &full, Some(&[[0, 1, 2], [0, 2, 3]])).unwrap();
    let mut binary_cloud = Vec::new();
    write_ply(&mut binary_cloud, "seed", "", &PlyVertices { xyz: &xyz, ..PlyVertices::default() }, None).unwrap();
    let ascii = b"ply\nformat ascii 1.0\ncomment frame_id map\nelement vertex 3\nproperty float x\nproperty float y\n\
property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty int label\n\
element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 255 0 0 1\n1 0 0 0 255 0 2\n\
0 1 0 0 0 255 3\n3 0 1 2\n"
        .to_vec();
    let mut big = b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\n\
property double z\nproperty short extra\nend_header\n"
        .to_vec();
    for v in [0.5f64, -1.0, 2.0] {
        big.extend_from_slice(&v.to_be_bytes());
    }
    big.extend_from_slice(&7i16.to_be_bytes());
    for v in [1.5f64, 1.0, -2.0] {
        big.extend_from_slice(&v.to_be_bytes());
    }
    big.extend_from_slice(&(-7i16).to_be_bytes());
    let shipped = std::fs::read(crate::repo_root().join("graphs/data/tum_tiny/scene_mesh.ply")).expect("a shipped PLY");
    vec![
        [vec![1u8], binary_mesh.clone()].concat(),
        [vec![0u8], binary_mesh].concat(),
        [vec![20u8], binary_cloud].concat(),
        [vec![3u8], ascii.clone()].concat(),
        [vec![0u8], ascii].concat(),
        [vec![8u8], big].concat(),
        [vec![255u8], shipped.clone()].concat(),
        [vec![0u8], shipped].concat(),
    ]
}
