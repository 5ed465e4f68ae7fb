//! Affordance labels of point clouds (thesis §5.3.1) and how one `cellflow/PointCloud` carries
//! the labels of two objects.
//!
//! Label encoding. The per-point label of an affordance-labelled cloud is
//! `100 · object + affordance`: object 0 is the held tool, 1 the part, and the affordance is
//! [`AffordanceLabel::index`] (0 none, 1 grasp, 2 hammer, 3 screw). So tool points are labelled
//! 0–3 and part points 100–103. One cloud keeps the two objects in one frame and one time stamp
//! (one camera view, one replayed file), which two messages would have to pair up again.

use serde::{Deserialize, Serialize};

/// Affordance classes of the thesis' JTPA model (§5.3.1): `none`, `grasp`, `hammer`, `screw`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AffordanceLabel {
    None,
    Grasp,
    Hammer,
    Screw,
}

impl AffordanceLabel {
    pub const ALL: [AffordanceLabel; 4] =
        [AffordanceLabel::None, AffordanceLabel::Grasp, AffordanceLabel::Hammer, AffordanceLabel::Screw];

    /// The label index in point cloud messages (0 none, 1 grasp, 2 hammer, 3 screw).
    pub fn index(self) -> u16 {
        match self {
            AffordanceLabel::None => 0,
            AffordanceLabel::Grasp => 1,
            AffordanceLabel::Hammer => 2,
            AffordanceLabel::Screw => 3,
        }
    }

    pub fn from_index(index: u16) -> Option<AffordanceLabel> {
        AffordanceLabel::ALL.into_iter().find(|l| l.index() == index)
    }

    pub fn name(self) -> &'static str {
        match self {
            AffordanceLabel::None => "none",
            AffordanceLabel::Grasp => "grasp",
            AffordanceLabel::Hammer => "hammer",
            AffordanceLabel::Screw => "screw",
        }
    }

    /// The label named `name` (`hammer`), as graph parameters write it.
    pub fn from_name(name: &str) -> Option<AffordanceLabel> {
        AffordanceLabel::ALL.into_iter().find(|l| l.name() == name)
    }

    /// Functional affordances (the ones with contact faces), as opposed to `grasp` and `none`.
    pub fn is_functional(self) -> bool {
        matches!(self, AffordanceLabel::Hammer | AffordanceLabel::Screw)
    }
}

impl std::fmt::Display for AffordanceLabel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Part labels are `PART_LABEL_OFFSET + affordance`; tool labels are the affordance itself.
pub const PART_LABEL_OFFSET: u16 = 100;

/// The two objects of one labelled cloud.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectRole {
    Tool,
    Part,
}

/// Decodes one per-point label; `None` for a label outside the encoding.
pub fn decode_label(label: u16) -> Option<(ObjectRole, AffordanceLabel)> {
    let role = match label / PART_LABEL_OFFSET {
        0 => ObjectRole::Tool,
        1 => ObjectRole::Part,
        _ => return None,
    };
    Some((role, AffordanceLabel::from_index(label % PART_LABEL_OFFSET)?))
}

/// The label of an `affordance` point of `role`.
pub fn encode_label(role: ObjectRole, affordance: AffordanceLabel) -> u16 {
    match role {
        ObjectRole::Tool => affordance.index(),
        ObjectRole::Part => PART_LABEL_OFFSET + affordance.index(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip_through_their_index_name_and_encoding() {
        for label in AffordanceLabel::ALL {
            assert_eq!(AffordanceLabel::from_index(label.index()), Some(label));
            assert_eq!(AffordanceLabel::from_name(label.name()), Some(label));
            for role in [ObjectRole::Tool, ObjectRole::Part] {
                assert_eq!(decode_label(encode_label(role, label)), Some((role, label)));
            }
        }
        assert_eq!(AffordanceLabel::from_index(4), None);
        assert_eq!(AffordanceLabel::from_name("spanner"), None);
        assert_eq!(decode_label(4), None);
        assert_eq!(decode_label(200), None);
        assert_eq!(encode_label(ObjectRole::Part, AffordanceLabel::Hammer), 102);
    }
}
