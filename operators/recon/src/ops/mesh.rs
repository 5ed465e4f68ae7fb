//! `recon/mesh`: mesh clean-up as its own node — drops connected pieces with fewer triangles
//! than `min_component` (the floating specks sensor noise leaves) and optionally recolours
//! labelled vertices by class (eq. 4.9). Marching cubes itself runs in `recon/tsdf`, which owns
//! the volume; the clean-up is done only here, visible in the graph and usable on any
//! `cellflow/Mesh` (a loaded or fused one). It costs one mesh copy into the cleaned message;
//! with nothing to do (`min_component: 0`, no semantic colours) the input goes on unchanged.

use cellflow_api::schemas::{MeshView, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType,
    Params, PortSpec, PortType,
};

use crate::{LabelPalette, Mesh};

pub struct MeshOperator {
    min_component: usize,
    semantic_colours: bool,
}

impl Operator for MeshOperator {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "recon/mesh",
            OperatorKind::Transform,
            "Cleans a mesh: removes small disconnected pieces, optionally colours vertices by class (eq. 4.9)",
        )
        .input(PortSpec::new("mesh", PortType::Named(type_names::MESH), "a triangle mesh"))
        .output(PortSpec::new("mesh", PortType::Named(type_names::MESH), "the cleaned mesh, same frame"))
        .param(ParamSpec::with_default(
            "min_component",
            ParamType::Int { min: Some(0), max: None },
            100i64,
            "drop connected pieces with fewer triangles than this (0 = keep all)",
        ))
        .param(ParamSpec::with_default(
            "semantic_colours",
            ParamType::Bool,
            false,
            "colour labelled vertices by class instead of by RGB",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<MeshOperator, OperatorError> {
        Ok(MeshOperator {
            min_component: params.usize("min_component")?,
            semantic_colours: params.bool("semantic_colours")?,
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = MeshView::parse(input.message)?;
        if self.min_component == 0 && !self.semantic_colours {
            out.send("mesh", input.message.clone())?;
            return Ok(());
        }
        let mut mesh = Mesh::from_view(&view);
        let removed = if self.min_component > 0 { mesh.remove_small_components(self.min_component) } else { 0 };
        if self.semantic_colours {
            mesh.apply_palette(&LabelPalette::generated());
        }
        out.log(
            LogLevel::Info,
            format!("{removed} triangles in small pieces removed; {} triangles left", mesh.triangle_count()),
        );
        out.send("mesh", mesh.to_message(view.frame_id, view.timestamp_ns)?)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;

    use super::*;

    #[test]
    fn small_pieces_are_removed() {
        let spec = MeshOperator::spec();
        let params = spec.default_params().with("min_component", 2i64);
        let mut op = MeshOperator::new(&params, &InitContext::new("mesh")).unwrap();
        let mesh = Mesh { labels: None, ..crate::mesh::two_islands() };
        let msg = mesh.to_message("world", 0).unwrap();
        let mut rec = RecordingEmitter::default();
        op.on_input(Input { port: "mesh", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        let (_, sent) = &rec.sent[0];
        let view = MeshView::parse(sent).unwrap();
        assert_eq!((view.triangles.len(), view.xyz.len(), view.frame_id), (2, 4, "world"));
    }

    #[test]
    fn with_nothing_to_do_the_mesh_goes_on_unchanged() {
        let spec = MeshOperator::spec();
        let params = spec.default_params().with("min_component", 0i64);
        let mut op = MeshOperator::new(&params, &InitContext::new("mesh")).unwrap();
        let msg = crate::mesh::two_islands().to_message("world", 0).unwrap();
        let mut rec = RecordingEmitter::default();
        op.on_input(Input { port: "mesh", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        assert_eq!(rec.sent[0].1.as_ptr(), msg.as_ptr(), "the same buffer");
    }
}
