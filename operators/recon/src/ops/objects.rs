//! `recon/objects`: the semantic map ([`find_objects`]) of a labelled `cellflow/Mesh`, read in
//! place from the message, as a structured `cellflow/SemanticMap` (objects: label, class,
//! instance, centre, extent, vertex count) that `io/write-files` writes as JSON.

use cellflow_api::schemas::{MeshView, Structured, type_names};
use cellflow_api::{
    InitContext, Input, ListLen, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError,
    ParamSpec, ParamType, ParamValue, Params, PortSpec, PortType,
};

use crate::NO_LABEL;
use crate::objects::{ClassNames, ObjectsOptions, find_objects};

pub struct ObjectsOperator {
    classes: ClassNames,
    options: ObjectsOptions,
}

impl Operator for ObjectsOperator {
    fn spec() -> OperatorSpec {
        let d = ObjectsOptions::default();
        OperatorSpec::new(
            "recon/objects",
            OperatorKind::Transform,
            "Object instances per semantic class (connected pieces) with centre and extent, from a labelled mesh",
        )
        .input(PortSpec::new("mesh", PortType::Named(type_names::MESH), "a mesh with per-vertex class labels"))
        .output(PortSpec::new(
            "objects",
            PortType::Named(type_names::SEMANTIC_MAP),
            "structured semantic map: objects with label, class, instance, centre, min, max, vertex_count",
        ))
        .param(ParamSpec::with_default(
            "classes",
            ParamType::StringList { len: ListLen::any() },
            ParamValue::List(Vec::new()),
            "class names in label order: label id i+1 is the i-th (as camera/sim's classes.txt); others: class_<id>",
        ))
        .param(ParamSpec::with_default(
            "skip_classes",
            ParamType::StringList { len: ListLen::any() },
            ParamValue::List(Vec::new()),
            "class names that are not objects, e.g. [floor, wall]",
        ))
        .param(ParamSpec::with_default(
            "gap",
            ParamType::Float { min: Some(0.001), max: None },
            d.gap,
            "pieces of one class farther apart than this (m) are separate instances",
        ))
        .param(ParamSpec::with_default(
            "min_vertices",
            ParamType::Int { min: Some(1), max: None },
            d.min_vertices as i64,
            "smaller instances are dropped",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<ObjectsOperator, OperatorError> {
        let classes = ClassNames::new(params.str_list("classes")?);
        let mut skip = Vec::new();
        for name in params.str_list("skip_classes")? {
            let label = classes.label(&name).ok_or_else(|| ParamError::Invalid {
                name: "skip_classes".into(),
                reason: format!("`{name}` is not in classes ({})", classes.names.join(", ")),
            })?;
            skip.push(label);
        }
        let options = ObjectsOptions { gap: params.f64("gap")?, min_vertices: params.usize("min_vertices")?, skip };
        Ok(ObjectsOperator { classes, options })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = MeshView::parse(input.message)?;
        if !view.label.is_some_and(|labels| labels.iter().any(|&l| l != NO_LABEL)) {
            out.log(LogLevel::Warn, "the mesh has no class labels: the semantic map is empty".to_string());
        }
        let map = find_objects(&view, &self.classes, &self.options);
        out.log(LogLevel::Info, format!("{} objects found", map.objects.len()));
        let summary: Vec<String> = map.objects.iter().map(|o| format!("{} {}", o.class, o.instance)).collect();
        out.log(LogLevel::Debug, format!("instances: {}", summary.join(", ")));
        out.send("objects", Structured::encode(type_names::SEMANTIC_MAP, &map, view.timestamp_ns)?)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{SemanticMap, StructuredView};

    use super::*;
    use crate::Mesh;

    #[test]
    fn names_classes_and_refuses_unknown_skips() {
        let spec = ObjectsOperator::spec();
        let params = spec
            .default_params()
            .with("classes", ["floor", "chair"])
            .with("skip_classes", ["floor"])
            .with("min_vertices", 1i64);
        let mut op = ObjectsOperator::new(&params, &InitContext::new("objects")).unwrap();
        let mesh = Mesh {
            vertices: vec![
                [0.0; 3],
                [0.01, 0.0, 0.0],
                [0.0, 0.01, 0.0],
                [3.0, 0.0, 0.0],
                [3.01, 0.0, 0.0],
                [3.0, 0.01, 0.0],
            ],
            colours: vec![[0; 3]; 6],
            labels: Some(vec![2, 2, 2, 2, 2, 1]),
            triangles: vec![[0, 1, 2], [3, 4, 5]],
        };
        let msg = mesh.to_message("world", 0).unwrap();
        let mut rec = RecordingEmitter::default();
        op.on_input(Input { port: "mesh", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        let map: SemanticMap = StructuredView::parse(&rec.sent[0].1).unwrap().decode(type_names::SEMANTIC_MAP).unwrap();
        assert_eq!(map.objects.len(), 2);
        assert!(map.objects.iter().all(|o| o.class == "chair"));
        assert_eq!(map.frame_id, "world");

        let bad = spec.default_params().with("classes", ["floor"]).with("skip_classes", ["wall"]);
        let err = ObjectsOperator::new(&bad, &InitContext::new("objects")).err().unwrap();
        assert!(err.to_string().contains("wall"), "{err}");
    }
}
