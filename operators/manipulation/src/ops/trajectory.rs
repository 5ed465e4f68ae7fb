//! `manipulation/trajectory`: geometric elements in, TCP trajectory out. A thin wrapper over
//! [`crate::task::plan_for_elements`]: each `cellflow/GeometricElements` message gives one
//! `cellflow/Trajectory` (world frame, TCP poses), or an error naming what was wrong with it.
//! When the message carries a contact solution (from `manipulation/contact-pose`), the motion
//! goes through it; otherwise this node solves the contact itself with its own gap parameters.

use cellflow_api::schemas::{GeometricElementsMsg, Structured, StructuredView, TrajectoryMsg, type_names};
use cellflow_api::{
    InitContext, Input, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType, Params,
    PortSpec, PortType,
};

use super::invalid;
use crate::contact::ScrewMode;
use crate::geometry::message::SceneElements;
use crate::task::{DEFAULT_MAX_TILT_DEG, DEFAULT_MIN_CONFIDENCE, Movement, TaskParams, plan_for_elements};

pub struct TrajectoryOperator {
    params: TaskParams,
}

const DISTANCE: ParamType = ParamType::Float { min: Some(0.0), max: Some(1.0) };
const SPEED: ParamType = ParamType::Float { min: Some(0.001), max: Some(2.0) };

impl Operator for TrajectoryOperator {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "manipulation/trajectory",
            OperatorKind::Transform,
            "Contact pose and task-aware trajectory (thesis Algorithms 1 and 2) from tool and part geometric elements",
        )
        .input(PortSpec::new("elements", PortType::Named(type_names::GEOMETRIC_ELEMENTS), "tool and part elements"))
        .output(PortSpec::new("trajectory", PortType::Named(type_names::TRAJECTORY), "TCP waypoints, world frame"))
        .param(ParamSpec::with_default(
            "movement",
            ParamType::Choice(&["auto", "straight", "circle"]),
            "auto",
            "movement affordance; auto: hammer → straight, screw → circle",
        ))
        .param(ParamSpec::with_default(
            "screw_mode",
            ParamType::Choice(&ScrewMode::NAMES),
            "across",
            "screwing: tool plane across the part axis (spanner) or tool axis along it (screwdriver)",
        ))
        .param(ParamSpec::with_default("hammer_gap", DISTANCE, 0.05, "pre-contact gap for hammering (m)"))
        .param(ParamSpec::with_default("screw_clearance", DISTANCE, 0.05, "pre-contact clearance for screwing (m)"))
        .param(ParamSpec::with_default("drive_depth", DISTANCE, 0.01, "Algorithm 1's d past the part contact (m)"))
        .param(ParamSpec::with_default(
            "circle_angle_deg",
            ParamType::Float { min: Some(2.0), max: Some(360.0) },
            30.0,
            "Algorithm 2's θ_max (degrees)",
        ))
        .param(ParamSpec::with_default("speed", SPEED, 0.1, "v_in of the movement (m/s)"))
        .param(ParamSpec::with_default("approach_speed", SPEED, 0.1, "speed of approach and retreat (m/s)"))
        .param(ParamSpec::with_default("standoff", DISTANCE, 0.05, "final straight approach length (m)"))
        .param(ParamSpec::with_default("retreat", DISTANCE, 0.05, "retreat length (m)"))
        .param(ParamSpec::with_default(
            "max_tilt_deg",
            ParamType::Float { min: Some(0.0), max: Some(90.0) },
            DEFAULT_MAX_TILT_DEG,
            "the movement follows the part axis up to this tilt from the vertical; beyond, refused (degrees)",
        ))
        .param(ParamSpec::with_default(
            "min_confidence",
            ParamType::Float { min: Some(0.0), max: Some(1.0) },
            DEFAULT_MIN_CONFIDENCE,
            "when this node solves the contact itself: elements below this confidence refuse it",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<TrajectoryOperator, OperatorError> {
        let movement = match params.str("movement")? {
            "auto" => None,
            name => Some(
                Movement::from_name(name)
                    .ok_or_else(|| invalid("movement", format!("`{name}` is not auto, straight or circle")))?,
            ),
        };
        let screw_mode = params.str("screw_mode")?;
        let screw_mode = ScrewMode::from_name(screw_mode)
            .ok_or_else(|| invalid("screw_mode", format!("`{screw_mode}` is not across or along")))?;
        Ok(TrajectoryOperator {
            params: TaskParams {
                movement,
                screw_mode,
                hammer_gap: params.f64("hammer_gap")?,
                screw_clearance: params.f64("screw_clearance")?,
                drive_depth: params.f64("drive_depth")?,
                circle_angle_deg: params.f64("circle_angle_deg")?,
                speed: params.f64("speed")?,
                approach_speed: params.f64("approach_speed")?,
                standoff: params.f64("standoff")?,
                retreat: params.f64("retreat")?,
                max_tilt_deg: params.f64("max_tilt_deg")?,
                min_confidence: params.f64("min_confidence")?,
            },
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = StructuredView::parse(input.message)?;
        let msg: GeometricElementsMsg = view.decode(type_names::GEOMETRIC_ELEMENTS)?;
        let bad = |e: &dyn std::fmt::Display| OperatorError::BadInput(format!("geometric elements: {e}"));
        let elements = SceneElements::from_msg(&msg).map_err(|e| bad(&e))?;
        let motion = plan_for_elements(&elements, &self.params).map_err(|e| bad(&e))?;
        let reply = TrajectoryMsg::from_trajectory("world", &motion.tcp_trajectory);
        out.send("trajectory", Structured::encode(type_names::TRAJECTORY, &reply, view.timestamp_ns)?)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::MessageBuf;
    use cellflow_api::harness::RecordingEmitter;

    use super::*;
    use crate::geometry::AffordanceLabel;
    use crate::geometry::message::test_elements;

    fn elements(tool_normal: [f64; 3]) -> MessageBuf {
        test_elements(AffordanceLabel::Hammer, tool_normal)
    }

    fn run(message: &MessageBuf) -> (Result<(), OperatorError>, RecordingEmitter) {
        let spec = TrajectoryOperator::spec();
        let mut op = TrajectoryOperator::new(&spec.default_params(), &InitContext::new("trajectory")).unwrap();
        let mut recorder = RecordingEmitter::default();
        let result = op.on_input(Input { port: "elements", index: 0, message }, &mut recorder.outputs(&spec));
        (result, recorder)
    }

    #[test]
    fn elements_in_trajectory_out() {
        let (result, recorder) = run(&elements([0.0, 1.0, 0.0]));
        result.unwrap();
        assert_eq!(recorder.sent.len(), 1);
        let view = StructuredView::parse(&recorder.sent[0].1).unwrap();
        assert_eq!(view.timestamp_ns, 42);
        let t: TrajectoryMsg = view.decode(type_names::TRAJECTORY).unwrap();
        assert_eq!(t.frame_id, "world");
        assert!(t.waypoints.len() > 20);
        assert!(t.joints.is_none());
    }

    #[test]
    fn a_bad_message_is_an_error_naming_the_field() {
        let (result, recorder) = run(&elements([0.0, 0.0, 0.0]));
        let err = result.unwrap_err().to_string();
        assert!(err.contains("tool.faces[0].normal"), "{err}");
        assert!(recorder.sent.is_empty());
        let wrong = Structured::encode("cellflow/Plan", &serde_json::json!({}), 0).unwrap();
        assert!(run(&wrong).0.is_err());
    }
}
