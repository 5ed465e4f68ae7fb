//! A [`Mesh`] as a PLY file, through the one PLY writer and reader of `cellflow-formats`
//! (binary little-endian; `float x y z`, `uchar red green blue`, `ushort label` when labelled,
//! faces as `list uchar int vertex_indices`): what Open3D, MeshLab and CloudCompare read.

use std::path::{Path, PathBuf};

use cellflow_formats::ply::{PlyReadError as FormatError, PlyVertices, PlyWriteError, read_ply_mesh, write_ply_file};

use super::triangle_mesh::Mesh;

/// Why a PLY file could not be read as a mesh.
#[derive(Debug, thiserror::Error)]
#[error("PLY {}: {source}", path.display())]
pub struct PlyReadError {
    pub path: PathBuf,
    pub source: FormatError,
}

/// Writes `mesh` to `path` as binary little-endian PLY.
pub fn write_ply(mesh: &Mesh, path: &Path) -> Result<(), PlyWriteError> {
    let vertices =
        PlyVertices { xyz: &mesh.vertices, colour: Some(&mesh.colours), normal: None, label: mesh.labels.as_deref() };
    write_ply_file(path, "cellflow-recon marching cubes", "world", &vertices, Some(&mesh.triangles))
}

/// Reads a PLY mesh (any layout the `cellflow-formats` reader takes) as a [`Mesh`]; vertices
/// without colour read as black.
pub fn read_ply(path: &Path) -> Result<Mesh, PlyReadError> {
    let err = |source| PlyReadError { path: path.to_path_buf(), source };
    let file = std::fs::File::open(path).map_err(|e| err(FormatError::Io(e)))?;
    let ply = read_ply_mesh(std::io::BufReader::new(file)).map_err(err)?;
    let colours = ply.vertices.colour.unwrap_or_else(|| vec![[0; 3]; ply.vertices.xyz.len()]);
    Ok(Mesh { vertices: ply.vertices.xyz, colours, labels: ply.vertices.label, triangles: ply.triangles })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_labelled_mesh_round_trips() {
        let mesh = Mesh {
            vertices: vec![[0.0, 0.5, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, -2.5]],
            colours: vec![[1, 2, 3], [4, 5, 6], [7, 8, 9]],
            labels: Some(vec![3, crate::NO_LABEL, 7]),
            triangles: vec![[0, 1, 2]],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.ply");
        write_ply(&mesh, &path).unwrap();
        assert_eq!(read_ply(&path).unwrap(), mesh);
        let bytes = std::fs::read(&path).unwrap();
        let header_end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        assert_eq!(bytes.len() - header_end, 3 * 17 + 13);
    }

    #[test]
    fn a_truncated_file_is_an_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.ply");
        std::fs::write(&path, b"ply\nformat binary_little_endian 1.0\nelement vertex 2\n").unwrap();
        let err = read_ply(&path).unwrap_err();
        assert!(err.to_string().contains("bad.ply"), "{err}");
    }
}
