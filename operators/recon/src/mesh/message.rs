//! [`Mesh`] and `cellflow/Mesh` messages: [`Mesh::to_message`] writes the wire form (one
//! copy), [`Mesh::view`] lends a mesh as the same borrowed [`MeshView`] a message gives, so the
//! algorithms that only read a mesh (`objects`, `obstacle_map`) take a view and never convert.

use cellflow_schemas::{MeshView, MessageBuf, WireError};

use super::triangle_mesh::Mesh;
use crate::integration::NO_LABEL;

impl Mesh {
    /// The mesh held by a `cellflow/Mesh` view; vertices without a colour are grey.
    pub fn from_view(view: &MeshView<'_>) -> Mesh {
        Mesh {
            vertices: view.xyz.to_vec(),
            colours: view.colour.map_or_else(|| vec![[128; 3]; view.xyz.len()], <[_]>::to_vec),
            labels: view.label.map(<[_]>::to_vec),
            triangles: view.triangles.to_vec(),
        }
    }

    /// The mesh as a borrowed view, as if it were a message in `frame_id`.
    pub fn view<'a>(&'a self, frame_id: &'a str, timestamp_ns: u64) -> MeshView<'a> {
        MeshView {
            frame_id,
            timestamp_ns,
            xyz: &self.vertices,
            colour: Some(&self.colours),
            label: self.labels.as_deref(),
            triangles: &self.triangles,
        }
    }

    /// The mesh as a `cellflow/Mesh` message in `frame_id`.
    pub fn to_message(&self, frame_id: &str, timestamp_ns: u64) -> Result<MessageBuf, WireError> {
        cellflow_schemas::Mesh::from_slices(
            frame_id,
            timestamp_ns,
            &self.vertices,
            Some(&self.colours),
            self.labels.as_deref(),
            &self.triangles,
        )
    }

    /// Whether any vertex carries a class label.
    pub fn has_labels(&self) -> bool {
        self.labels.as_ref().is_some_and(|l| l.iter().any(|&x| x != NO_LABEL))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_through_the_message() {
        let mesh = Mesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            colours: vec![[1, 2, 3]; 3],
            labels: Some(vec![4, 4, NO_LABEL]),
            triangles: vec![[0, 1, 2]],
        };
        let msg = mesh.to_message("world", 5).unwrap();
        let view = MeshView::parse(&msg).unwrap();
        assert_eq!(Mesh::from_view(&view), mesh);
        assert!(mesh.has_labels());
        let lent = mesh.view("world", 5);
        assert_eq!((lent.xyz, lent.label, lent.triangles), (view.xyz, view.label, view.triangles));
    }
}
