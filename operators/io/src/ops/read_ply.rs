//! `io/read-ply`: a source that reads one PLY point cloud file ([`cellflow_formats::ply::read_ply`]) and emits
//! it once as a `cellflow/PointCloud`, then ends: the replay of a recorded or generated cloud,
//! e.g. an affordance-labelled one for `manipulation/geometry`.
//!
//! The file is read when the node is built, so a missing or malformed file stops the graph from
//! starting with an error naming the file, instead of failing mid-run.

use cellflow_api::schemas::PointCloud;
use cellflow_api::{
    InitContext, MessageBuf, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType, SourceState,
};

use cellflow_formats::ply::read_ply;

pub struct ReadPly {
    /// The message to send; `None` once sent.
    cloud: Option<MessageBuf>,
}

impl Operator for ReadPly {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("io/read-ply", OperatorKind::Source, "Emits the point cloud of a PLY file once")
            .output(PortSpec::new(
                "cloud",
                PortType::Named("cellflow/PointCloud"),
                "the file's vertices (xyz, colour, normals, labels)",
            ))
            .param(ParamSpec::required("path", ParamType::Path, "PLY file (ascii or binary)"))
            .param(ParamSpec::with_default(
                "frame_id",
                ParamType::String,
                "",
                "frame of the cloud; empty: the file's `comment frame_id`, else `world`",
            ))
            .param(ParamSpec::with_default(
                "timestamp_ns",
                ParamType::Int { min: Some(0), max: None },
                0i64,
                "time stamp of the message",
            ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<ReadPly, OperatorError> {
        let path = params.path("path")?;
        let file =
            std::fs::File::open(&path).map_err(|e| OperatorError::io(format!("opening {}", path.display()), e))?;
        let ply = read_ply(std::io::BufReader::new(file)).map_err(|e| {
            OperatorError::Param(ParamError::Invalid {
                name: "path".into(),
                reason: format!("{}: {e}", path.display()),
            })
        })?;
        let frame = match params.str("frame_id")? {
            "" if ply.frame_id.is_empty() => "world".to_string(),
            "" => ply.frame_id.clone(),
            given => given.to_string(),
        };
        let stamp = params.i64("timestamp_ns")?.max(0) as u64;
        let cloud = PointCloud::from_slices(
            &frame,
            stamp,
            &ply.xyz,
            ply.colour.as_deref(),
            ply.normal.as_deref(),
            ply.label.as_deref(),
        )?;
        Ok(ReadPly { cloud: Some(cloud) })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if let Some(cloud) = self.cloud.take() {
            out.send("cloud", cloud)?;
        }
        Ok(SourceState::Done)
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::PointCloudView;

    use super::*;

    #[test]
    fn emits_the_file_once_and_ends() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.ply");
        let text = "ply\nformat ascii 1.0\ncomment frame_id table\nelement vertex 2\nproperty float x\n\
                    property float y\nproperty float z\nproperty ushort label\nend_header\n0 0 1 2\n1 0 1 102\n";
        std::fs::write(&path, text).unwrap();
        let spec = ReadPly::spec();
        let params = spec.default_params().with("path", path.to_str().unwrap());
        let mut op = ReadPly::new(&params, &InitContext::new("cloud")).unwrap();
        let mut rec = RecordingEmitter::default();
        assert_eq!(op.poll_source(&mut rec.outputs(&spec)).unwrap(), SourceState::Done);
        assert_eq!(op.poll_source(&mut rec.outputs(&spec)).unwrap(), SourceState::Done);
        assert_eq!(rec.sent.len(), 1);
        let view = PointCloudView::parse(&rec.sent[0].1).unwrap();
        assert_eq!(view.frame_id, "table");
        assert_eq!(view.xyz, [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]);
        assert_eq!(view.label.unwrap(), [2, 102]);
    }

    #[test]
    fn a_missing_or_bad_file_is_an_error_naming_it() {
        let spec = ReadPly::spec();
        let params = spec.default_params().with("path", "/nonexistent/cloud.ply");
        let err = ReadPly::new(&params, &InitContext::new("cloud")).err().unwrap().to_string();
        assert!(err.contains("/nonexistent/cloud.ply"), "{err}");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.ply");
        std::fs::write(&path, "ply\nformat ascii 1.0\n").unwrap();
        let params = spec.default_params().with("path", path.to_str().unwrap());
        let err = ReadPly::new(&params, &InitContext::new("cloud")).err().unwrap().to_string();
        assert!(err.contains("bad.ply") && err.contains("end_header"), "{err}");
    }
}
