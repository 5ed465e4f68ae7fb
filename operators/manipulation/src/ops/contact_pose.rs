//! `manipulation/contact-pose`: tool and part elements in, the pre-contact end-effector pose out
//! (a `cellflow/Pose`, world frame), and the elements forwarded with the solution attached
//! (`contact`), so `manipulation/trajectory` downstream plans through this very contact. The
//! solver is [`crate::contact`] (via [`crate::task::solve_contact`]).
//!
//! Elements for which no contact exists (one face where the screw needs two, parallel axes...),
//! or an element the contact rests on whose confidence is below `min_confidence`, stop here
//! with an error naming the object, the element and its evidence, and nothing is sent.

use cellflow_api::schemas::{ContactMsg, GeometricElementsMsg, Pose, PoseMsg, Structured, StructuredView, type_names};
use cellflow_api::{
    InitContext, Input, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamSpec, ParamType, Params,
    PortSpec, PortType,
};

use super::invalid;
use crate::contact::ScrewMode;
use crate::geometry::AffordanceLabel;
use crate::geometry::message::SceneElements;
use crate::task::{DEFAULT_MIN_CONFIDENCE, TaskParams, solve_contact};

pub struct ContactPoseOperator {
    /// `None`: the affordance the elements were extracted for.
    affordance: Option<AffordanceLabel>,
    params: TaskParams,
}

impl Operator for ContactPoseOperator {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "manipulation/contact-pose",
            OperatorKind::Transform,
            "Pre-contact end-effector pose for a movement affordance (hammer: normals opposed; screw: faces matched)",
        )
        .input(PortSpec::new("elements", PortType::Named(type_names::GEOMETRIC_ELEMENTS), "tool and part elements"))
        .output(PortSpec::new("pose", PortType::Named(type_names::POSE), "pre-contact TCP pose, world frame"))
        .output(PortSpec::new(
            "elements",
            PortType::Named(type_names::GEOMETRIC_ELEMENTS),
            "the input elements with the contact solution attached",
        ))
        .param(ParamSpec::with_default(
            "affordance",
            ParamType::Choice(&["auto", "hammer", "screw"]),
            "auto",
            "movement affordance; auto: the one the elements were extracted for (they must agree)",
        ))
        .param(ParamSpec::with_default(
            "gap",
            ParamType::Float { min: Some(0.0), max: Some(1.0) },
            0.05,
            "pre-contact distance: hammer face to part face, or screw clearance along the part axis (m)",
        ))
        .param(ParamSpec::with_default(
            "screw_mode",
            ParamType::Choice(&ScrewMode::NAMES),
            "across",
            "screwing: tool plane across the part axis (spanner) or tool axis along it (screwdriver)",
        ))
        .param(ParamSpec::with_default(
            "min_confidence",
            ParamType::Float { min: Some(0.0), max: Some(1.0) },
            DEFAULT_MIN_CONFIDENCE,
            "an element the contact rests on with a lower confidence refuses it, naming the element",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<ContactPoseOperator, OperatorError> {
        let affordance = match params.str("affordance")? {
            "auto" => None,
            name => Some(
                AffordanceLabel::from_name(name)
                    .filter(|a| a.is_functional())
                    .ok_or_else(|| invalid("affordance", format!("`{name}` is not auto, hammer or screw")))?,
            ),
        };
        let screw_mode = params.str("screw_mode")?;
        let screw_mode = ScrewMode::from_name(screw_mode)
            .ok_or_else(|| invalid("screw_mode", format!("`{screw_mode}` is not across or along")))?;
        let gap = params.f64("gap")?;
        let params = TaskParams {
            screw_mode,
            hammer_gap: gap,
            screw_clearance: gap,
            min_confidence: params.f64("min_confidence")?,
            ..TaskParams::default()
        };
        Ok(ContactPoseOperator { affordance, params })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = StructuredView::parse(input.message)?;
        let mut msg: GeometricElementsMsg = view.decode(type_names::GEOMETRIC_ELEMENTS)?;
        if let Some(wanted) = self.affordance
            && wanted != msg.function
        {
            return Err(OperatorError::BadInput(format!(
                "the elements were extracted for `{}` but this node solves `{wanted}`",
                msg.function
            )));
        }
        let bad = |e: &dyn std::fmt::Display| OperatorError::BadInput(format!("geometric elements: {e}"));
        let elements = SceneElements::from_msg(&msg).map_err(|e| bad(&e))?;
        let contact =
            solve_contact(elements.function, &elements.tool, &elements.part, &self.params).map_err(|e| bad(&e))?;
        let tcp = contact.end_effector(&elements.world_from_tcp_observed);
        msg.contact = Some(ContactMsg {
            tool_pre_contact: PoseMsg::from_isometry(&contact.pre_contact),
            tool_contact: PoseMsg::from_isometry(&contact.contact),
            tcp_pre_contact: PoseMsg::from_isometry(&tcp),
        });
        let pose = Pose {
            frame_from_child: tcp,
            frame_id: "world".into(),
            child_frame_id: "tcp_pre_contact".into(),
            timestamp_ns: view.timestamp_ns,
        };
        out.send("pose", pose.build())?;
        out.send("elements", Structured::encode(type_names::GEOMETRIC_ELEMENTS, &msg, view.timestamp_ns)?)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_api::MessageBuf;
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::PoseView;
    use nalgebra::{Isometry3, Point3, Vector3};

    use super::*;
    use crate::geometry::message::test_elements;
    use crate::ops::trajectory::TrajectoryOperator;

    fn elements(function: AffordanceLabel) -> MessageBuf {
        test_elements(function, [0.0, 1.0, 0.0])
    }

    fn run(params: &Params, message: &MessageBuf) -> (Result<(), OperatorError>, RecordingEmitter) {
        let spec = ContactPoseOperator::spec();
        let mut op = ContactPoseOperator::new(params, &InitContext::new("contact")).unwrap();
        let mut rec = RecordingEmitter::default();
        let result = op.on_input(Input { port: "elements", index: 0, message }, &mut rec.outputs(&spec));
        (result, rec)
    }

    #[test]
    fn hammering_puts_the_tool_face_opposite_the_part_face_a_gap_away() {
        let (result, rec) = run(&ContactPoseOperator::spec().default_params(), &elements(AffordanceLabel::Hammer));
        result.unwrap();
        assert_eq!(rec.sent.len(), 2);
        let tcp = PoseView::parse(&rec.sent[0].1).unwrap().frame_from_child;
        let forwarded: GeometricElementsMsg =
            StructuredView::parse(&rec.sent[1].1).unwrap().decode(type_names::GEOMETRIC_ELEMENTS).unwrap();
        let contact = forwarded.contact.unwrap();
        let tool = contact.tool_pre_contact.to_isometry("t").unwrap();
        // The tool's contact centre sits 5 cm above the nail head, its normal (+y) turned down.
        assert!((tool.translation.vector - Vector3::new(0.5, 0.0, 0.07)).norm() < 1e-12);
        assert!((tool.rotation * Vector3::y() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // The TCP keeps its offset to the tool: observed TCP − tool centre, rotated with the tool.
        let observed: Isometry3<f64> = forwarded.world_from_tcp_observed.to_isometry("o").unwrap();
        let offset = Point3::new(0.15 - 0.32, -0.05, 0.35 - 0.3);
        assert!((tcp.translation.vector - (tool * offset).coords).norm() < 1e-12);
        assert!(tcp.rotation.angle_to(&(tool.rotation * observed.rotation)) < 1e-12);
        assert_eq!(contact.tcp_pre_contact, PoseMsg::from_isometry(&tcp));
    }

    #[test]
    fn the_trajectory_node_plans_through_the_attached_contact() {
        // A contact 8 cm up instead of the trajectory node's default 5 cm: its stroke starts there.
        let params = ContactPoseOperator::spec().default_params().with("gap", 0.08);
        let (result, rec) = run(&params, &elements(AffordanceLabel::Hammer));
        result.unwrap();
        let spec = TrajectoryOperator::spec();
        let mut op = TrajectoryOperator::new(&spec.default_params(), &InitContext::new("trajectory")).unwrap();
        let mut out = RecordingEmitter::default();
        op.on_input(Input { port: "elements", index: 0, message: &rec.sent[1].1 }, &mut out.outputs(&spec)).unwrap();
        let t: cellflow_api::schemas::TrajectoryMsg =
            StructuredView::parse(&out.sent[0].1).unwrap().decode(type_names::TRAJECTORY).unwrap();
        let tcp_pre = PoseView::parse(&rec.sent[0].1).unwrap().frame_from_child;
        let through =
            t.waypoints.iter().any(|w| (Vector3::from(w.position) - tcp_pre.translation.vector).norm() < 1e-9);
        assert!(through, "the trajectory passes the pre-contact TCP pose");
    }

    #[test]
    fn impossible_or_mismatched_requests_are_errors() {
        let screw = ContactPoseOperator::spec().default_params().with("affordance", "screw");
        let (result, rec) = run(&screw, &elements(AffordanceLabel::Hammer));
        assert!(result.unwrap_err().to_string().contains("extracted for `hammer`"));
        assert!(rec.sent.is_empty());
        // Screwing needs two faces for the tangent (eq. 5.35); these elements have one.
        let (result, rec) = run(&ContactPoseOperator::spec().default_params(), &elements(AffordanceLabel::Screw));
        let err = result.unwrap_err().to_string();
        assert!(err.contains("tool") && err.contains("two contact faces"), "{err}");
        assert!(rec.sent.is_empty());
    }
}
