//! PLY files (Turk 1994) of point clouds and triangle meshes, the form Open3D, MeshLab and
//! CloudCompare read and write.
//!
//! One writer ([`write_ply`]) for both: binary little-endian, vertex properties `float x y z`,
//! then, where present, `uchar red green blue`, `float nx ny nz` and `ushort label`, and for a
//! mesh `element face` with `property list uchar int vertex_indices` (the signed index type
//! Open3D writes). One reader ([`read_ply`], [`read_ply_mesh`]) for ascii and binary files of
//! either endianness, which reads what the writer writes and what those tools write.

mod read;
mod write;

pub use read::{PlyCloud, PlyMesh, PlyReadError, read_ply, read_ply_mesh};
pub use write::{PlyVertices, PlyWriteError, write_cloud, write_mesh, write_ply, write_ply_file};
