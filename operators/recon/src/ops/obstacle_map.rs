//! `recon/obstacle-map`: the robot's obstacle map ([`obstacle_map`]) from a `cellflow/Mesh`,
//! read in place from the message, emitted as a mono8 image (PGM values, first row = top of the map) and as a structured
//! `cellflow/OccupancyGrid` (map_server's YAML fields plus the pixels), which `io/write-files`
//! writes as `NAME.pgm` + `NAME.yaml` for ROS map_server.

use cellflow_api::schemas::{Encoding, Image, MeshView, Structured, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType,
};

use crate::obstacle_map::{Cell, OCCUPANCY_GRID_SCHEMA, ObstacleMapOptions, UpAxis, obstacle_map};

pub struct ObstacleMapOperator {
    options: ObstacleMapOptions,
}

fn positive(min: f64) -> ParamType {
    ParamType::Float { min: Some(min), max: None }
}

impl Operator for ObstacleMapOperator {
    fn spec() -> OperatorSpec {
        let d = ObstacleMapOptions::default();
        OperatorSpec::new(
            "recon/obstacle-map",
            OperatorKind::Transform,
            "Occupancy grid for a robot of given diameter and height from a mesh (ROS map_server PGM + YAML)",
        )
        .input(PortSpec::new("mesh", PortType::Named(type_names::MESH), "the reconstructed scene"))
        .output(PortSpec::new(
            "grid",
            PortType::Named(OCCUPANCY_GRID_SCHEMA),
            "structured map: resolution, origin, thresholds, PGM pixels (io/write-files: NAME.pgm + NAME.yaml)",
        ))
        .output(PortSpec::new(
            "image",
            PortType::Named(type_names::IMAGE),
            "mono8 map image: 0 occupied, 254 free, 205 unknown; first row = top",
        ))
        .param(ParamSpec::with_default("resolution", positive(0.005), d.resolution, "cell edge (m)"))
        .param(ParamSpec::with_default("robot_diameter", positive(0.0), d.robot_diameter, "robot diameter (m)"))
        .param(ParamSpec::with_default("robot_height", positive(0.0), d.robot_height, "robot top above the floor (m)"))
        .param(ParamSpec::with_default(
            "clearance",
            positive(0.0),
            d.clearance,
            "surfaces lower than this above the floor are floor (m)",
        ))
        .param(ParamSpec::with_default("detect_floor", ParamType::Bool, true, "find the floor height in the mesh"))
        .param(ParamSpec::with_default(
            "floor_height",
            ParamType::Float { min: None, max: None },
            0.0,
            "floor height along `up` (m), when detect_floor is false",
        ))
        .param(ParamSpec::with_default(
            "up",
            ParamType::Choice(UpAxis::NAMES),
            "z",
            "world axis pointing up: z (ROS, camera/sim), -y (first-camera worlds), y",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<ObstacleMapOperator, OperatorError> {
        let up_name = params.str("up")?;
        let up = UpAxis::parse(up_name).ok_or_else(|| ParamError::Invalid {
            name: "up".into(),
            reason: format!("`{up_name}` is not z, -y or y"),
        })?;
        let options = ObstacleMapOptions {
            resolution: params.f64("resolution")?,
            robot_diameter: params.f64("robot_diameter")?,
            robot_height: params.f64("robot_height")?,
            clearance: params.f64("clearance")?,
            floor_height: if params.bool("detect_floor")? { None } else { Some(params.f64("floor_height")?) },
            up,
        };
        if options.robot_height <= options.clearance {
            return Err(ParamError::Invalid {
                name: "robot_height".into(),
                reason: format!("{} m must exceed the clearance {} m", options.robot_height, options.clearance),
            }
            .into());
        }
        Ok(ObstacleMapOperator { options })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = MeshView::parse(input.message)?;
        let grid = match obstacle_map(&view, &self.options) {
            Ok(grid) => grid,
            Err(e) => {
                // An empty or floorless map is reported, and nothing wrong is emitted.
                out.log(LogLevel::Warn, format!("no obstacle map from this mesh: {e}"));
                return Ok(());
            }
        };
        out.log(
            LogLevel::Info,
            format!(
                "{}x{} cells at {} m, floor at {:.3} m: {} occupied, {} free, {} unknown (robot {} m)",
                grid.width,
                grid.height,
                grid.resolution,
                grid.floor_height,
                grid.count(Cell::Occupied),
                grid.count(Cell::Free),
                grid.count(Cell::Unknown),
                self.options.robot_diameter
            ),
        );
        let message = grid.to_message(self.options.robot_diameter);
        let image = Image::new(grid.width as u32, grid.height as u32, Encoding::Mono8)
            .frame_id("map")
            .timestamp_ns(view.timestamp_ns)
            .build_with(|pixels| pixels.copy_from_slice(&message.pixels))?;
        out.send("grid", Structured::encode(OCCUPANCY_GRID_SCHEMA, &message, view.timestamp_ns)?)?;
        out.send("image", image)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{ImageView, StructuredView};

    use super::*;
    use crate::Mesh;
    use cellflow_api::schemas::OccupancyGridMsg;

    #[test]
    fn emits_grid_and_image_that_agree() {
        // A 2 m x 2 m floor quad with a 20 cm post in the middle.
        let mut mesh = Mesh {
            vertices: vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 2.0, 0.0], [0.0, 2.0, 0.0]],
            colours: vec![[9; 3]; 4],
            labels: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        mesh.vertices.extend([[0.9, 1.0, 0.0], [1.1, 1.0, 0.0], [1.0, 1.0, 1.0]]);
        mesh.colours.extend([[9; 3]; 3]);
        mesh.triangles.push([4, 5, 6]);
        let spec = ObstacleMapOperator::spec();
        let params = spec.default_params().with("robot_diameter", 0.4);
        let mut op = ObstacleMapOperator::new(&params, &InitContext::new("map")).unwrap();
        let msg = mesh.to_message("world", 3).unwrap();
        let mut rec = RecordingEmitter::default();
        op.on_input(Input { port: "mesh", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        assert_eq!(rec.sent.len(), 2);
        let grid: OccupancyGridMsg =
            StructuredView::parse(&rec.sent[0].1).unwrap().decode(OCCUPANCY_GRID_SCHEMA).unwrap();
        let image = ImageView::parse(&rec.sent[1].1).unwrap();
        assert_eq!(image.image.mono8().unwrap(), &grid.pixels[..]);
        assert!(grid.pixels.contains(&0) && grid.pixels.contains(&254));
        assert_eq!((grid.resolution, grid.negate), (0.05, 0));

        // A mesh with no floor: a warning, no output.
        let wall = Mesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            colours: vec![[0; 3]; 3],
            labels: None,
            triangles: vec![[0, 1, 2]],
        };
        let mut rec = RecordingEmitter::default();
        let msg = wall.to_message("world", 0).unwrap();
        op.on_input(Input { port: "mesh", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        assert!(rec.sent.is_empty() && rec.logs.iter().any(|(_, l)| l.contains("no floor")));
    }
}
