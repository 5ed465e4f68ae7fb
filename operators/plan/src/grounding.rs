//! The grounding contract, checked in code on every reply before it can become part of a plan:
//! - every mark id exists in the `MarkSet` of the stage that produced it;
//! - every skill is in the library (the reply schema enumerates it, and decoding into
//!   [`crate::plan::Skill`] refuses anything else);
//! - the JSON validates against its schema (done by the client before these checks);
//! - every plan target resolves to a pixel inside its mask (eq. 3.23).
//!
//! The check functions return the reason as text, because the reason goes back to the model
//! verbatim (bounded repairs) before the stage is refused.

use cellflow_schemas::{Mark, MarkSet};

use crate::plan::PlanTarget;
use crate::replies::{CoarseReply, FineReply};

fn known(marks: &MarkSet) -> String {
    let ids: Vec<String> = marks.marks.iter().map(|m| m.id.to_string()).collect();
    if ids.is_empty() { "none".into() } else { ids.join(", ") }
}

fn find(marks: &MarkSet, id: u32) -> Option<&Mark> {
    marks.marks.iter().find(|m| m.id == id)
}

/// The coarse reply refers only to marks of the global view, every command's ROI is among
/// `roi_ids`, and every ROI has a fine view (`fine_views`: the global marks roi-view made a
/// view of; `None` when any mark will do).
pub fn check_coarse(reply: &CoarseReply, marks: &MarkSet, fine_views: Option<&[u32]>) -> Result<(), String> {
    let mut unknown: Vec<String> = Vec::new();
    let mut note = |field: &str, id: u32| {
        if find(marks, id).is_none() {
            unknown.push(format!("{field} {id}"));
        }
    };
    reply.mark_inventory.iter().for_each(|m| note("mark_inventory mark", m.mark_id));
    reply.resource_distribution.iter().for_each(|r| note("resource_distribution mark", r.mark_id));
    reply.commands.iter().for_each(|c| note("command roi_id", c.roi_id));
    reply.roi_ids.iter().for_each(|&id| note("roi_ids entry", id));
    if !unknown.is_empty() {
        return Err(format!(
            "these marks are not drawn on the image: {}; the marks are {}",
            unknown.join(", "),
            known(marks)
        ));
    }
    if let Some(command) = reply.commands.iter().find(|c| !reply.roi_ids.contains(&c.roi_id)) {
        return Err(format!(
            "command {:?} concerns mark {}, which is not in roi_ids",
            command.instruction, command.roi_id
        ));
    }
    if let Some(views) = fine_views {
        let missing: Vec<String> =
            reply.roi_ids.iter().filter(|id| !views.contains(id)).map(|id| id.to_string()).collect();
        if !missing.is_empty() {
            let have: Vec<String> = views.iter().map(|v| v.to_string()).collect();
            return Err(format!(
                "there is no close-up view of mark(s) {}; close-up views exist for marks {}",
                missing.join(", "),
                if have.is_empty() { "none".into() } else { have.join(", ") }
            ));
        }
    }
    Ok(())
}

/// The fine reply's target (and destination) are marks of the fine view it was asked about.
pub fn check_fine(reply: &FineReply, marks: &MarkSet) -> Result<(), String> {
    if find(marks, reply.target_mark_id).is_none() {
        return Err(format!(
            "target_mark_id {} is not drawn on this close-up view; its marks are {}",
            reply.target_mark_id,
            known(marks)
        ));
    }
    if let Some(destination) = reply.parameters.destination_mark_id
        && find(marks, destination).is_none()
    {
        return Err(format!(
            "destination_mark_id {destination} is not drawn on this close-up view; its marks are {}",
            known(marks)
        ));
    }
    Ok(())
}

/// A label image of a view: per pixel the id of the mark covering it (0: none), row-major.
#[derive(Clone, Copy, Debug)]
pub struct MarkLabels<'a> {
    pub width: u32,
    pub height: u32,
    pub ids: &'a [u16],
}

/// o = (m(g), p(g)) (eq. 3.23): mark `id` of `marks` and its label point, a pixel inside the
/// mask. When the view's label image is given, the pixel is checked against it; without it the
/// guarantee is the `MarkSet` contract (the label point is chosen inside the mask, and the
/// view checks it lies inside the bbox).
pub fn resolve_target(marks: &MarkSet, id: u32, labels: Option<MarkLabels<'_>>) -> Result<PlanTarget, String> {
    let mark =
        find(marks, id).ok_or_else(|| format!("mark {id} is not in the inventory; its marks are {}", known(marks)))?;
    let [x, y] = mark.label_point;
    let [x0, y0, x1, y1] = mark.bbox;
    if !(x >= x0 && x < x1 && y >= y0 && y < y1) {
        return Err(format!("mark {id}: label point ({x}, {y}) is outside its bbox {:?}", mark.bbox));
    }
    if let Some(labels) = labels {
        if (labels.width, labels.height) != (marks.image_width, marks.image_height) {
            return Err(format!(
                "the label image is {}x{}, the marks are of a {}x{} image",
                labels.width, labels.height, marks.image_width, marks.image_height
            ));
        }
        let at = y as usize * labels.width as usize + x as usize;
        let found = labels.ids.get(at).copied();
        if found != Some(id as u16) {
            return Err(format!(
                "mark {id}: pixel ({x}, {y}) is labelled {found:?} in the label image, not inside the mask"
            ));
        }
    }
    Ok(PlanTarget {
        view_of_mark: marks.parent_mark_id,
        mark_id: id,
        pixel: [x, y],
        image_pixel: marks.parent_from_view.to_parent(x, y),
        point: None,
        class: mark.class.as_ref().map(|(c, _)| c.clone()),
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use cellflow_schemas::ViewTransform;

    use super::*;
    use crate::plan::{RobotRole, Skill, TaskMode};
    use crate::replies::{Command, FineParameters, MarkNote};

    /// A view with marks 1..=n, each a 10×10 square on a row, label point at its centre.
    pub(crate) fn squares(n: u32, parent: Option<u32>) -> MarkSet {
        MarkSet {
            source_id: "view".into(),
            timestamp_ns: 1,
            image_width: 10 * n,
            image_height: 10,
            parent_mark_id: parent,
            parent_from_view: if parent.is_some() {
                ViewTransform { offset: [100.0, 40.0], scale: [0.5, 0.5] }
            } else {
                ViewTransform::IDENTITY
            },
            marks: (1..=n)
                .map(|id| Mark {
                    id,
                    mask_index: id - 1,
                    level: 4,
                    area: 100,
                    bbox: [10 * (id - 1), 0, 10 * id, 10],
                    centroid: [10.0 * (id - 1) as f32 + 4.5, 4.5],
                    label_point: [10 * (id - 1) + 4, 4],
                    class: None,
                })
                .collect(),
        }
    }

    fn coarse(roi_ids: Vec<u32>, command_roi: u32) -> CoarseReply {
        CoarseReply {
            mark_inventory: vec![MarkNote { mark_id: 1, description: "arm".into() }],
            priority_assessment: "x".into(),
            resource_distribution: vec![],
            commands: vec![Command {
                robot: RobotRole::Manipulation,
                task: TaskMode::Picking,
                instruction: "pick".into(),
                roi_id: command_roi,
            }],
            roi_ids,
        }
    }

    #[test]
    fn coarse_marks_must_exist_be_selected_and_have_views() {
        let marks = squares(3, None);
        assert_eq!(check_coarse(&coarse(vec![2], 2), &marks, Some(&[2, 3])), Ok(()));
        let err = check_coarse(&coarse(vec![7], 7), &marks, None).unwrap_err();
        assert!(
            err.contains("command roi_id 7") && err.contains("roi_ids entry 7") && err.contains("1, 2, 3"),
            "{err}"
        );
        let err = check_coarse(&coarse(vec![2], 3), &marks, None).unwrap_err();
        assert!(err.contains("not in roi_ids"), "{err}");
        let err = check_coarse(&coarse(vec![1], 1), &marks, Some(&[2, 3])).unwrap_err();
        assert!(err.contains("no close-up view of mark(s) 1"), "{err}");
    }

    #[test]
    fn fine_target_and_destination_must_exist() {
        let marks = squares(2, Some(3));
        let reply = |target, destination| FineReply {
            action: Skill::Place,
            target_mark_id: target,
            parameters: FineParameters { resources: vec![], destination_mark_id: destination, note: String::new() },
        };
        assert_eq!(check_fine(&reply(1, Some(2)), &marks), Ok(()));
        assert!(check_fine(&reply(9, None), &marks).unwrap_err().contains("target_mark_id 9"));
        assert!(check_fine(&reply(1, Some(0)), &marks).unwrap_err().contains("destination_mark_id 0"));
    }

    #[test]
    fn targets_resolve_to_a_pixel_inside_the_mask_and_map_to_the_parent() {
        let marks = squares(2, Some(3));
        let target = resolve_target(&marks, 2, None).unwrap();
        assert_eq!((target.view_of_mark, target.mark_id, target.pixel), (Some(3), 2, [14, 4]));
        assert_eq!(target.image_pixel, [100.0 + 0.5 * 14.5, 40.0 + 0.5 * 4.5]);
        let mut ids = vec![0u16; 20 * 10];
        for y in 0..10 {
            for x in 0..20 {
                ids[y * 20 + x] = if x < 10 { 1 } else { 2 };
            }
        }
        let labels = MarkLabels { width: 20, height: 10, ids: &ids };
        assert!(resolve_target(&marks, 2, Some(labels)).is_ok());
        ids[4 * 20 + 14] = 0; // the label point is a hole in the mask
        let labels = MarkLabels { width: 20, height: 10, ids: &ids };
        assert!(resolve_target(&marks, 2, Some(labels)).unwrap_err().contains("not inside the mask"));
        assert!(resolve_target(&marks, 5, None).is_err());
    }
}
