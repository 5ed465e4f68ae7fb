//! Object centres of the semantic map (§4.2.2). The thesis takes "all vertices belonging to the
//! same object [which] have the same RGB value" and averages their coordinates to get the
//! object's centre — one centre per colour, so two chairs would give one centre between them.
//! Here each class is split into connected instances first: the class's vertices are dropped
//! into a voxel grid of `gap`-sized cells and cells touching across a face, edge or corner
//! (26-neighbourhood) form one instance. Two pieces of one class less than about one cell
//! apart are one instance; farther apart, two. Each instance then gets the thesis' centre
//! (the mean of its vertices) and its axis-aligned extent.

use std::collections::HashMap;

use cellflow_schemas::{MeshView, SemanticMap, SemanticObject};

use crate::integration::NO_LABEL;

/// Options of [`find_objects`].
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectsOptions {
    /// Cell edge of the clustering grid (m); pieces farther apart than this are separate
    /// instances. Default 0.05 m.
    pub gap: f64,
    /// Instances with fewer vertices are dropped (label noise, specks). Default 50.
    pub min_vertices: usize,
    /// Class ids that are not objects (e.g. floor and walls). Default none.
    pub skip: Vec<u16>,
}

impl Default for ObjectsOptions {
    fn default() -> ObjectsOptions {
        ObjectsOptions { gap: 0.05, min_vertices: 50, skip: Vec::new() }
    }
}

/// Class id → name: label id `i + 1` is `names[i]` (0 is "nothing"), as the simulated cell's
/// `classes.txt` and scene file number them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClassNames {
    pub names: Vec<String>,
}

impl ClassNames {
    /// From the class names in label order.
    pub fn new(names: impl IntoIterator<Item = impl Into<String>>) -> ClassNames {
        ClassNames { names: names.into_iter().map(Into::into).collect() }
    }

    /// The class name of `label`: its listed name, else `class_<id>`.
    pub fn name(&self, label: u16) -> String {
        (label as usize)
            .checked_sub(1)
            .and_then(|i| self.names.get(i))
            .cloned()
            .unwrap_or_else(|| format!("class_{label}"))
    }

    /// The label id of a class name.
    pub fn label(&self, name: &str) -> Option<u16> {
        self.names.iter().position(|n| n == name).map(|i| i as u16 + 1)
    }
}

/// The 26 neighbours of a cell.
fn neighbours() -> impl Iterator<Item = [i32; 3]> {
    (-1..=1).flat_map(|x| (-1..=1).flat_map(move |y| (-1..=1).map(move |z| [x, y, z]))).filter(|d| *d != [0, 0, 0])
}

/// The object instances of a labelled mesh, ordered by class id, then largest first, in the
/// mesh's frame. An unlabelled mesh has none.
pub fn find_objects(mesh: &MeshView<'_>, classes: &ClassNames, options: &ObjectsOptions) -> SemanticMap {
    let mut objects = Vec::new();
    let frame_id = mesh.frame_id.to_string();
    let Some(labels) = mesh.label else {
        return SemanticMap { frame_id, objects };
    };
    let gap = if options.gap.is_finite() && options.gap > 0.0 { options.gap } else { 0.05 };
    // Vertices of each class, in cells.
    let mut by_class: HashMap<u16, HashMap<[i32; 3], Vec<u32>>> = HashMap::new();
    for (i, (&label, v)) in labels.iter().zip(mesh.xyz).enumerate() {
        if label == NO_LABEL || label == 0 || options.skip.contains(&label) {
            continue;
        }
        let cell = v.map(|c| (c as f64 / gap).floor() as i32);
        by_class.entry(label).or_default().entry(cell).or_default().push(i as u32);
    }
    let mut class_ids: Vec<u16> = by_class.keys().copied().collect();
    class_ids.sort_unstable();
    for label in class_ids {
        let cells = &by_class[&label];
        // Flood fill over occupied cells (in sorted order, so the result does not depend on
        // hash order).
        let mut keys: Vec<[i32; 3]> = cells.keys().copied().collect();
        keys.sort_unstable();
        let mut component: HashMap<[i32; 3], usize> = HashMap::with_capacity(keys.len());
        let mut members: Vec<Vec<u32>> = Vec::new();
        for start in keys {
            if component.contains_key(&start) {
                continue;
            }
            let id = members.len();
            members.push(Vec::new());
            let mut stack = vec![start];
            component.insert(start, id);
            while let Some(cell) = stack.pop() {
                members[id].extend_from_slice(&cells[&cell]);
                for d in neighbours() {
                    let next = [cell[0] + d[0], cell[1] + d[1], cell[2] + d[2]];
                    if cells.contains_key(&next) && !component.contains_key(&next) {
                        component.insert(next, id);
                        stack.push(next);
                    }
                }
            }
        }
        let mut instances: Vec<SemanticObject> = members
            .into_iter()
            .filter(|m| m.len() >= options.min_vertices.max(1))
            .map(|m| {
                let (mut sum, mut min, mut max) = ([0.0; 3], [f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
                for &i in &m {
                    let v = mesh.xyz[i as usize];
                    for k in 0..3 {
                        let c = v[k] as f64;
                        sum[k] += c;
                        min[k] = min[k].min(c);
                        max[k] = max[k].max(c);
                    }
                }
                SemanticObject {
                    label,
                    class: classes.name(label),
                    instance: 0,
                    centre: sum.map(|s| s / m.len() as f64),
                    min,
                    max,
                    vertex_count: m.len(),
                }
            })
            .collect();
        instances.sort_by(|a, b| b.vertex_count.cmp(&a.vertex_count).then(a.centre[0].total_cmp(&b.centre[0])));
        for (i, o) in instances.iter_mut().enumerate() {
            o.instance = i as u32;
        }
        objects.extend(instances);
    }
    SemanticMap { frame_id, objects }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mesh;

    /// A grid of vertices (spacing 1 cm) over a box's faces, labelled `label`.
    fn add_box_surface(mesh: &mut Mesh, min: [f32; 3], max: [f32; 3], label: u16) {
        let labels = mesh.labels.get_or_insert_with(Vec::new);
        let step = 0.01f32;
        let n = |k: usize| ((max[k] - min[k]) / step).round() as usize;
        for i in 0..=n(0) {
            for j in 0..=n(1) {
                for l in 0..=n(2) {
                    let on_face = i == 0 || i == n(0) || j == 0 || j == n(1) || l == 0 || l == n(2);
                    if on_face {
                        mesh.vertices.push([
                            min[0] + i as f32 * step,
                            min[1] + j as f32 * step,
                            min[2] + l as f32 * step,
                        ]);
                        mesh.colours.push([0; 3]);
                        labels.push(label);
                    }
                }
            }
        }
    }

    #[test]
    fn two_chairs_are_two_instances_with_their_own_centres() {
        let classes = ClassNames::new(["floor", "wall", "chair", "table"]);
        let (floor, chair, table) = (1, classes.label("chair").unwrap(), classes.label("table").unwrap());
        let mut mesh = Mesh::default();
        add_box_surface(&mut mesh, [0.0, 0.0, -0.02], [3.0, 2.0, 0.0], floor);
        add_box_surface(&mut mesh, [0.5, 0.5, 0.0], [0.9, 0.9, 0.45], chair);
        add_box_surface(&mut mesh, [1.5, 0.5, 0.0], [1.9, 0.9, 0.45], chair);
        add_box_surface(&mut mesh, [1.0, 1.2, 0.0], [2.0, 1.8, 0.7], table);
        // A speck of chair label on the table (label noise): too small to be an object.
        mesh.vertices.push([1.5, 1.5, 0.7]);
        mesh.colours.push([0; 3]);
        mesh.labels.as_mut().unwrap().push(chair);
        let map =
            find_objects(&mesh.view("world", 0), &classes, &ObjectsOptions { skip: vec![floor], ..Default::default() });
        assert_eq!(map.frame_id, "world");
        let chairs: Vec<&SemanticObject> = map.objects.iter().filter(|o| o.class == "chair").collect();
        assert_eq!(chairs.len(), 2, "{:?}", map.objects);
        let mut centres: Vec<[f64; 3]> = chairs.iter().map(|o| o.centre).collect();
        centres.sort_by(|a, b| a[0].total_cmp(&b[0]));
        for (centre, x) in centres.iter().zip([0.7, 1.7]) {
            assert!((centre[0] - x).abs() < 1e-3 && (centre[1] - 0.7).abs() < 1e-3, "{centre:?}");
            assert!((centre[2] - 0.225).abs() < 0.01, "{centre:?}");
        }
        assert_eq!(chairs.iter().map(|o| o.instance).collect::<Vec<_>>().len(), 2);
        let table = map.objects.iter().find(|o| o.class == "table").unwrap();
        assert!((table.min[0] - 1.0).abs() < 1e-6 && (table.max[2] - 0.7).abs() < 1e-6);
        assert!(map.objects.iter().all(|o| o.label != floor), "skipped classes stay out");
    }

    #[test]
    fn touching_pieces_join_and_an_unlabelled_mesh_has_no_objects() {
        let classes = ClassNames::new(["chair"]);
        let mut mesh = Mesh::default();
        add_box_surface(&mut mesh, [0.0, 0.0, 0.0], [0.4, 0.4, 0.4], 1);
        add_box_surface(&mut mesh, [0.42, 0.0, 0.0], [0.8, 0.4, 0.4], 1); // 2 cm apart: one instance
        let map = find_objects(&mesh.view("world", 0), &classes, &ObjectsOptions::default());
        assert_eq!(map.objects.len(), 1);
        assert_eq!(map.objects[0].class, "chair");
        assert_eq!(ClassNames::default().name(7), "class_7");
        mesh.labels = None;
        assert!(find_objects(&mesh.view("world", 0), &classes, &ObjectsOptions::default()).objects.is_empty());
    }
}
