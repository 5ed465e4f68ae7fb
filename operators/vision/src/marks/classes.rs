//! A class for each mask from a per-pixel class map (what `vision/lseg` or any dense
//! classifier produces): the class most of the mask's pixels have, with the fraction of its
//! pixels that have it as the confidence. Pixels of class 0 (none) do not vote.

use std::collections::HashMap;

use cellflow_schemas::MaskSetView;

use super::MaskClass;

/// Why the classes could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ClassMapError {
    #[error("the class map is {found} pixels, the masks' image {expected}")]
    Size { expected: usize, found: usize },
    #[error("class id {id} has no name ({names} names given)")]
    UnknownClass { id: u16, names: usize },
}

/// One entry per mask; `names[i]` is class id `i + 1`.
pub fn classes_from_map(
    masks: &MaskSetView<'_>,
    class_ids: &[u16],
    names: &[String],
) -> Result<Vec<Option<MaskClass>>, ClassMapError> {
    let n = masks.width as usize * masks.height as usize;
    if class_ids.len() != n {
        return Err(ClassMapError::Size { expected: n, found: class_ids.len() });
    }
    let w = masks.width as usize;
    let mut out = Vec::with_capacity(masks.len());
    for i in 0..masks.len() {
        let mut votes: HashMap<u16, u64> = HashMap::new();
        masks.for_each_span(i, |y, a, b| {
            for &c in &class_ids[y as usize * w + a as usize..y as usize * w + b as usize] {
                if c != 0 {
                    *votes.entry(c).or_default() += 1;
                }
            }
        });
        let best = votes.into_iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)));
        out.push(match best {
            None => None,
            Some((id, count)) => {
                let name = names.get(id as usize - 1).ok_or(ClassMapError::UnknownClass { id, names: names.len() })?;
                Some(MaskClass { class: name.clone(), confidence: count as f64 / masks.masks[i].area as f64 })
            }
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_schemas::{MaskProps, MaskSetBuilder};

    #[test]
    fn the_majority_class_wins_with_its_share() {
        let mut b = MaskSetBuilder::new(4, 1);
        b.push_bitmap(&[1, 1, 1, 1], MaskProps::default()).unwrap();
        let msg = b.build().unwrap();
        let view = MaskSetView::parse(&msg).unwrap();
        let names = vec!["floor".to_string(), "agv".to_string()];
        let c = classes_from_map(&view, &[2, 2, 1, 2], &names).unwrap();
        assert_eq!(c[0], Some(MaskClass { class: "agv".into(), confidence: 0.75 }));
        assert_eq!(classes_from_map(&view, &[0; 4], &names).unwrap()[0], None);
        assert!(matches!(classes_from_map(&view, &[3; 4], &names), Err(ClassMapError::UnknownClass { id: 3, .. })));
        assert!(matches!(classes_from_map(&view, &[1; 3], &names), Err(ClassMapError::Size { .. })));
    }
}
