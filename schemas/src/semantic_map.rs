use serde::{Deserialize, Serialize};

/// The payload of a `cellflow/SemanticMap` structured message ([`crate::Structured`]): the
/// objects of a reconstructed scene, each an instance of a semantic class with its centre and
/// extent (thesis §4.2.2). Small enough for JSON; a file sink writes it as `NAME.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SemanticMap {
    /// The frame the coordinates are in (the mesh's).
    pub frame_id: String,
    pub objects: Vec<SemanticObject>,
}

/// One object instance of a [`SemanticMap`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SemanticObject {
    /// Class id.
    pub label: u16,
    pub class: String,
    /// 0, 1, … within the class, largest instance first.
    pub instance: u32,
    /// Mean of the instance's vertices (the thesis' object centre), m.
    pub centre: [f64; 3],
    /// Axis-aligned bounds of its vertices, m.
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub vertex_count: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Structured, StructuredView, type_names};

    #[test]
    fn a_semantic_map_round_trips_as_a_structured_message() {
        let map = SemanticMap {
            frame_id: "world".into(),
            objects: vec![SemanticObject {
                label: 7,
                class: "chair".into(),
                instance: 1,
                centre: [1.0, 2.0, 0.25],
                min: [0.8, 1.8, 0.0],
                max: [1.2, 2.2, 0.5],
                vertex_count: 420,
            }],
        };
        let message = Structured::encode(type_names::SEMANTIC_MAP, &map, 5).unwrap();
        let view = StructuredView::parse(&message).unwrap();
        assert_eq!(view.decode::<SemanticMap>(type_names::SEMANTIC_MAP).unwrap(), map);
        assert!(view.decode::<SemanticMap>(type_names::OCCUPANCY_GRID).is_err(), "the schema name is checked");
    }
}
