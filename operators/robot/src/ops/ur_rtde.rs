//! `robot/ur-rtde`: streams trajectories to a Universal Robots controller over RTDE and publishes
//! the arm's `cellflow/RobotState`. The driver is [`crate::ur_rtde_sink`].
//!
//! The operator is a source with an input: the engine delivers trajectories between polls, and
//! each poll publishes the state at `publish_hz`. The control loop runs on its own thread at the
//! controller rate.

use std::net::SocketAddr;
use std::time::Duration;

use cellflow_api::schemas::{MotionState, Structured, StructuredView, TrajectoryMsg, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType, QueuePolicy, SourceState,
};

use super::{host, port};
use crate::ur_rtde_sink::control_loop::{ControlLoop, SinkConfig};
use crate::ur_rtde_sink::setpoint_stream::StreamLimits;

/// The `robot/ur-rtde` operator.
pub struct UrRtdeSink {
    control: ControlLoop,
    publish_period: Duration,
    finish_after: u64,
    last_fault: Option<String>,
    started: std::time::Instant,
}

fn float(params: &Params, name: &str) -> Result<f64, ParamError> {
    params.f64(name)
}

fn millis(params: &Params, name: &str) -> Result<Duration, ParamError> {
    Ok(Duration::from_millis(params.i64(name)?.max(0) as u64))
}

impl Operator for UrRtdeSink {
    fn spec() -> OperatorSpec {
        let positive_up_to = |max: f64| ParamType::Float { min: Some(1e-6), max: Some(max) };
        OperatorSpec::new(
            "robot/ur-rtde",
            OperatorKind::Source,
            "Streams trajectories to a UR arm over RTDE at the controller rate; publishes RobotState",
        )
        .input(
            PortSpec::new("trajectory", PortType::Named(type_names::TRAJECTORY), "TCP waypoints, robot base frame")
                .queue(4, QueuePolicy::Block),
        )
        .output(PortSpec::new("state", PortType::Named(type_names::ROBOT_STATE), "arm and driver state"))
        .param(ParamSpec::with_default("host", ParamType::String, "127.0.0.1", "controller IP address"))
        .param(ParamSpec::with_default(
            "rtde_port",
            ParamType::Int { min: Some(1), max: Some(65535) },
            30004i64,
            "RTDE port",
        ))
        .param(ParamSpec::with_default(
            "script_port",
            ParamType::Int { min: Some(1), max: Some(65535) },
            30003i64,
            "URScript port the control program is sent to",
        ))
        .param(ParamSpec::with_default(
            "rate_hz",
            ParamType::Float { min: Some(0.0), max: Some(500.0) },
            0.0,
            "control rate (Hz); 0 = the controller's (500 e-Series, 125 CB3)",
        ))
        .param(ParamSpec::with_default("max_tcp_speed", positive_up_to(3.0), 0.25, "TCP speed limit (m/s)"))
        .param(ParamSpec::with_default(
            "max_tcp_acceleration",
            positive_up_to(20.0),
            1.2,
            "TCP acceleration limit (m/s²)",
        ))
        .param(ParamSpec::with_default("max_angular_speed", positive_up_to(10.0), 1.0, "tool rotation limit (rad/s)"))
        .param(ParamSpec::with_default(
            "watchdog_hz",
            ParamType::Float { min: Some(0.1), max: Some(500.0) },
            10.0,
            "RTDE watchdog minimum update rate (Hz); at most the control rate",
        ))
        .param(ParamSpec::with_default(
            "publish_hz",
            ParamType::Float { min: Some(0.1), max: Some(1000.0) },
            50.0,
            "RobotState messages per second",
        ))
        .param(ParamSpec::with_default(
            "state_timeout_ms",
            ParamType::Int { min: Some(1), max: Some(60_000) },
            50i64,
            "no state for this long: stalled data, the arm is held",
        ))
        .param(ParamSpec::with_default(
            "reconnect_max_ms",
            ParamType::Int { min: Some(10), max: Some(600_000) },
            2000i64,
            "longest back-off between reconnection attempts (starts at 100 ms, doubles)",
        ))
        .param(ParamSpec::with_default(
            "realtime_priority",
            ParamType::Int { min: Some(0), max: Some(99) },
            0i64,
            "SCHED_FIFO priority of the control thread (0 = normal scheduling; needs CAP_SYS_NICE)",
        ))
        .param(ParamSpec::with_default(
            "finish_after",
            ParamType::Int { min: Some(0), max: None },
            0i64,
            "end the node after this many completed trajectories (0 = run until the graph stops)",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<Self, OperatorError> {
        let ip = host(params)?;
        let mut config = SinkConfig::new(
            SocketAddr::new(ip, port(params, "rtde_port")?),
            SocketAddr::new(ip, port(params, "script_port")?),
        );
        let rate = float(params, "rate_hz")?;
        config.rate_hz = (rate > 0.0).then_some(rate);
        config.limits = StreamLimits {
            max_tcp_speed: float(params, "max_tcp_speed")?,
            max_tcp_acceleration: float(params, "max_tcp_acceleration")?,
            max_angular_speed: float(params, "max_angular_speed")?,
        };
        config.watchdog_hz = float(params, "watchdog_hz")?;
        config.state_timeout = millis(params, "state_timeout_ms")?;
        config.reconnect_max = millis(params, "reconnect_max_ms")?;
        let priority = params.i64("realtime_priority")?;
        config.realtime_priority = (priority > 0).then_some(priority as i32);
        let control = ControlLoop::start(config).map_err(|e| OperatorError::io("starting the RTDE control loop", e))?;
        Ok(UrRtdeSink {
            control,
            publish_period: Duration::from_secs_f64(1.0 / float(params, "publish_hz")?),
            finish_after: params.i64("finish_after")?.max(0) as u64,
            last_fault: None,
            started: std::time::Instant::now(),
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = StructuredView::parse(input.message)?;
        let msg: TrajectoryMsg = view.decode(type_names::TRAJECTORY)?;
        let trajectory = msg.to_trajectory().map_err(|e| OperatorError::BadInput(format!("trajectory: {e}")))?;
        out.log(LogLevel::Info, format!("streaming a trajectory of {} waypoints", trajectory.waypoints.len()));
        self.control.execute(trajectory);
        Ok(())
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if !out.sleep(self.publish_period) {
            return Ok(SourceState::Done);
        }
        let state = self.control.state();
        if state.last_fault != self.last_fault {
            if let Some(f) = &state.last_fault {
                out.log(LogLevel::Warn, f.clone());
            }
            self.last_fault = state.last_fault.clone();
        }
        let ns = self.started.elapsed().as_nanos() as u64;
        out.send("state", Structured::encode(type_names::ROBOT_STATE, &state, ns)?)?;
        let finished = self.finish_after > 0
            && state.trajectories_completed >= self.finish_after
            && matches!(state.motion, MotionState::Idle);
        Ok(if finished { SourceState::Done } else { SourceState::Continue })
    }

    fn on_stop(&mut self, _out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        self.control.hold();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::rotation_vector::isometry_from_ur_pose;
    use nalgebra::Vector3;

    #[test]
    fn a_trajectory_message_moves_the_simulated_arm_and_the_node_finishes() {
        use crate::ur_sim::{SimClock, SimConfig, UrSim};
        use cellflow_api::harness::RecordingEmitter;
        use cellflow_api::schemas::{RobotStateMsg, Trajectory, Waypoint};
        use nalgebra::Point3;

        let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::RealTime)).unwrap();
        let spec = UrRtdeSink::spec();
        let params = spec
            .default_params()
            .with("rtde_port", i64::from(sim.rtde_addr().port()))
            .with("script_port", i64::from(sim.script_addr().port()))
            .with("finish_after", 1i64);
        let mut op = UrRtdeSink::new(&params, &InitContext::new("arm")).unwrap();
        let mut rec = RecordingEmitter::default();
        assert!(op.control.wait_until(Duration::from_secs(15), |s| s.connected && s.program_running));
        let start = isometry_from_ur_pose(&sim.with_controller(|c| c.tcp_pose())).unwrap();
        let target = Point3::from(start.translation.vector + Vector3::new(0.0, 0.0, -0.02));
        let t = Trajectory { waypoints: vec![Waypoint { position: target, orientation: start.rotation, speed: 0.1 }] };
        let msg = Structured::encode(type_names::TRAJECTORY, &TrajectoryMsg::from_trajectory("base", &t), 1).unwrap();
        op.on_input(Input { port: "trajectory", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        let mut polls = 0;
        while op.poll_source(&mut rec.outputs(&spec)).unwrap() == SourceState::Continue {
            // The harness does not sleep; pace the polls here, bounded.
            std::thread::sleep(Duration::from_millis(10));
            polls += 1;
            assert!(polls < 1500, "the node never finished");
        }
        let last: RobotStateMsg =
            StructuredView::parse(&rec.sent.last().unwrap().1).unwrap().decode(type_names::ROBOT_STATE).unwrap();
        assert_eq!(last.trajectories_completed, 1);
        assert!((Point3::new(last.tcp_pose[0], last.tcp_pose[1], last.tcp_pose[2]) - target).norm() < 1e-4);
        assert!(rec.log_lines().iter().any(|l| l.contains("streaming a trajectory of 1 waypoints")));
        // A malformed message is a clear error, not a crash.
        let bad = Structured::encode(type_names::TRAJECTORY, &serde_json::json!({"frame_id": 3}), 2).unwrap();
        assert!(op.on_input(Input { port: "trajectory", index: 0, message: &bad }, &mut rec.outputs(&spec)).is_err());
    }

    #[test]
    fn bad_parameters_are_reported_before_anything_starts() {
        let spec = UrRtdeSink::spec();
        let params = spec.default_params().with("host", "robot.local");
        let err = UrRtdeSink::new(&params, &InitContext::new("arm")).err().expect("a host name is refused");
        assert!(err.to_string().contains("not an IP address"), "{err}");
    }
}
