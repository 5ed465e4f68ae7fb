//! The PLY writer.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use cellflow_schemas::{MeshView, PointCloudView};

/// The per-vertex arrays of a cloud or mesh, borrowed. Every present array has one entry per
/// point of `xyz`.
#[derive(Clone, Copy, Debug, Default)]
pub struct PlyVertices<'a> {
    pub xyz: &'a [[f32; 3]],
    pub colour: Option<&'a [[u8; 3]]>,
    pub normal: Option<&'a [[f32; 3]]>,
    pub label: Option<&'a [u16]>,
}

/// Why a PLY file could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlyWriteError {
    #[error("writing the PLY: {0}")]
    Io(#[from] std::io::Error),
    #[error("cannot create PLY {}: {source}", path.display())]
    Create { path: PathBuf, source: std::io::Error },
    /// A per-vertex array whose length is not the number of points.
    #[error("{property} has {found} entries for {points} points")]
    Length { property: &'static str, found: usize, points: usize },
    /// A face names a vertex that does not exist, or more vertices than a signed `int` indexes.
    #[error("face {face}: index {index} is past the {points} vertices (or above i32::MAX)")]
    Index { face: usize, index: u32, points: usize },
}

/// Writes a binary little-endian PLY: the vertices and, when `triangles` is given, the faces.
/// `comment` (one line, e.g. who wrote the file) and a non-empty `frame_id` become header
/// comments (`comment frame_id NAME`, which [`super::read_ply`] reads back).
pub fn write_ply(
    mut out: impl Write,
    comment: &str,
    frame_id: &str,
    vertices: &PlyVertices<'_>,
    triangles: Option<&[[u32; 3]]>,
) -> Result<(), PlyWriteError> {
    let points = vertices.xyz.len();
    let check = |property: &'static str, found: Option<usize>| match found {
        Some(found) if found != points => Err(PlyWriteError::Length { property, found, points }),
        _ => Ok(()),
    };
    check("colour", vertices.colour.map(<[_]>::len))?;
    check("normal", vertices.normal.map(<[_]>::len))?;
    check("label", vertices.label.map(<[_]>::len))?;
    let max_index = points.min(i32::MAX as usize);
    for (face, t) in triangles.unwrap_or_default().iter().enumerate() {
        if let Some(&index) = t.iter().find(|&&i| i as usize >= max_index) {
            return Err(PlyWriteError::Index { face, index, points });
        }
    }

    let mut header = String::from("ply\nformat binary_little_endian 1.0\n");
    for line in [comment, &format!("frame_id {frame_id}")] {
        if !line.is_empty() && line != "frame_id " && !line.contains('\n') {
            header.push_str(&format!("comment {line}\n"));
        }
    }
    header.push_str(&format!("element vertex {points}\nproperty float x\nproperty float y\nproperty float z\n"));
    if vertices.colour.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    if vertices.normal.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if vertices.label.is_some() {
        header.push_str("property ushort label\n");
    }
    if let Some(triangles) = triangles {
        header.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\n", triangles.len()));
    }
    header.push_str("end_header\n");
    out.write_all(header.as_bytes())?;

    // Records are gathered in one buffer and written in 64 KiB pieces.
    let mut buffer = Vec::with_capacity(1 << 16);
    for i in 0..points {
        buffer.extend(vertices.xyz[i].iter().flat_map(|v| v.to_le_bytes()));
        if let Some(colour) = vertices.colour {
            buffer.extend_from_slice(&colour[i]);
        }
        if let Some(normal) = vertices.normal {
            buffer.extend(normal[i].iter().flat_map(|v| v.to_le_bytes()));
        }
        if let Some(label) = vertices.label {
            buffer.extend_from_slice(&label[i].to_le_bytes());
        }
        if buffer.len() > 60_000 {
            out.write_all(&buffer)?;
            buffer.clear();
        }
    }
    for t in triangles.unwrap_or_default() {
        buffer.push(3);
        // Checked above: every index fits a signed int.
        buffer.extend(t.iter().flat_map(|&i| (i as i32).to_le_bytes()));
        if buffer.len() > 60_000 {
            out.write_all(&buffer)?;
            buffer.clear();
        }
    }
    out.write_all(&buffer)?;
    out.flush()?;
    Ok(())
}

/// [`write_ply`] into a new file at `path` (buffered).
pub fn write_ply_file(
    path: &Path,
    comment: &str,
    frame_id: &str,
    vertices: &PlyVertices<'_>,
    triangles: Option<&[[u32; 3]]>,
) -> Result<(), PlyWriteError> {
    let file = std::fs::File::create(path).map_err(|source| PlyWriteError::Create { path: path.into(), source })?;
    write_ply(BufWriter::new(file), comment, frame_id, vertices, triangles)
}

/// A `cellflow/PointCloud` as a PLY point cloud.
pub fn write_cloud(out: impl Write, comment: &str, cloud: &PointCloudView<'_>) -> Result<(), PlyWriteError> {
    let vertices = PlyVertices { xyz: cloud.xyz, colour: cloud.colour, normal: cloud.normal, label: cloud.label };
    write_ply(out, comment, cloud.frame_id, &vertices, None)
}

/// A `cellflow/Mesh` as a PLY triangle mesh.
pub fn write_mesh(out: impl Write, comment: &str, mesh: &MeshView<'_>) -> Result<(), PlyWriteError> {
    let vertices = PlyVertices { xyz: mesh.xyz, colour: mesh.colour, normal: None, label: mesh.label };
    write_ply(out, comment, mesh.frame_id, &vertices, Some(mesh.triangles))
}

#[cfg(test)]
mod tests {
    use cellflow_schemas::{Mesh, PointCloud};

    use super::*;
    use crate::ply::{read_ply, read_ply_mesh};

    fn body(bytes: &[u8]) -> (&str, &[u8]) {
        let end = b"end_header\n";
        let split = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        (std::str::from_utf8(&bytes[..split]).unwrap(), &bytes[split..])
    }

    #[test]
    fn a_cloud_declares_its_fields_and_interleaves_vertices() {
        let xyz = [[1.0f32, 2.0, 3.0], [-1.0, 0.5, 0.25]];
        let colour = [[255u8, 0, 7], [1, 2, 3]];
        let label = [9u16, 300];
        let msg = PointCloud::from_slices("map", 0, &xyz, Some(&colour), None, Some(&label)).unwrap();
        let cloud = PointCloudView::parse(&msg).unwrap();
        let mut bytes = Vec::new();
        write_cloud(&mut bytes, "test", &cloud).unwrap();
        let (header, body) = body(&bytes);
        assert!(header.contains("element vertex 2\n") && header.contains("comment frame_id map\n"));
        assert!(header.contains("property uchar red\n") && header.contains("property ushort label\n"));
        assert!(!header.contains("nx") && !header.contains("face"));
        assert_eq!(body.len(), 2 * (12 + 3 + 2));
        let second = &body[17..34];
        assert_eq!(f32::from_le_bytes(second[0..4].try_into().unwrap()), -1.0);
        assert_eq!(&second[12..15], &[1, 2, 3]);
        assert_eq!(u16::from_le_bytes(second[15..17].try_into().unwrap()), 300);
        let back = read_ply(&bytes[..]).unwrap();
        assert_eq!((back.frame_id.as_str(), back.xyz.as_slice()), ("map", &xyz[..]));
        assert_eq!(back.label.as_deref(), Some(&label[..]));
    }

    #[test]
    fn a_mesh_round_trips_with_faces_after_the_vertices() {
        let xyz = [[0.0f32, 0.5, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, -2.5]];
        let msg = Mesh::from_slices("world", 0, &xyz, Some(&[[1, 2, 3]; 3]), Some(&[3, 0, 7]), &[[0, 1, 2]]).unwrap();
        let mut bytes = Vec::new();
        write_mesh(&mut bytes, "", &MeshView::parse(&msg).unwrap()).unwrap();
        let (header, body) = body(&bytes);
        assert!(header.contains("element face 1\nproperty list uchar int vertex_indices\n"));
        assert_eq!(body.len(), 3 * 17 + 13);
        assert_eq!(body[51], 3);
        let mesh = read_ply_mesh(&bytes[..]).unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2]]);
        assert_eq!(mesh.vertices.xyz, xyz.to_vec());
        assert_eq!(mesh.vertices.colour, Some(vec![[1, 2, 3]; 3]));
        assert_eq!(mesh.vertices.label, Some(vec![3, 0, 7]));
    }

    #[test]
    fn inconsistent_arrays_and_bad_indices_are_refused() {
        let xyz = [[0.0f32; 3]; 2];
        let short = PlyVertices { xyz: &xyz, label: Some(&[1]), ..PlyVertices::default() };
        let err = write_ply(Vec::new(), "", "", &short, None).unwrap_err();
        assert!(matches!(err, PlyWriteError::Length { property: "label", found: 1, points: 2 }), "{err}");
        let vertices = PlyVertices { xyz: &xyz, ..PlyVertices::default() };
        let err = write_ply(Vec::new(), "", "", &vertices, Some(&[[0, 1, 2]])).unwrap_err();
        assert!(matches!(err, PlyWriteError::Index { face: 0, index: 2, .. }), "{err}");
    }
}
