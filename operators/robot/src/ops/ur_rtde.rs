//! `robot/ur-rtde`: runs checked trajectories on a Universal Robots controller over RTDE and
//! publishes the arm's `cellflow/RobotState`. The driver is [`crate::ur_rtde_sink`].
//!
//! It takes `cellflow/CheckedTrajectory` only — what `robot/safety` produced — so no planner can
//! be wired to the arm past the gate. The path is played back as joint setpoints; the arm must
//! be at the path's start (within the path's tolerance) or nothing moves.
//!
//! The operator is a source with an input: the engine delivers trajectories between polls, and
//! each poll publishes the state at `publish_hz`. The control loop runs on its own thread at the
//! controller rate.

use std::net::SocketAddr;
use std::time::Duration;

use cellflow_api::schemas::{CheckedTrajectoryMsg, MotionState, Structured, StructuredView, type_names};
use cellflow_api::{
    InitContext, Input, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType, QueuePolicy, SourceState,
};

use super::{host, port};
use crate::kinematics::ArmModel;
use crate::ur_rtde_sink::control_loop::{ControlLoop, SinkConfig};

/// The `robot/ur-rtde` operator.
pub struct UrRtdeSink {
    control: ControlLoop,
    publish_period: Duration,
    finish_after: u64,
    last_fault: Option<String>,
    started: std::time::Instant,
}

fn millis(params: &Params, name: &str) -> Result<Duration, ParamError> {
    Ok(Duration::from_millis(params.i64(name)?.max(0) as u64))
}

impl Operator for UrRtdeSink {
    fn spec() -> OperatorSpec {
        OperatorSpec::new(
            "robot/ur-rtde",
            OperatorKind::Source,
            "Runs checked joint paths on a UR arm over RTDE at the controller rate; publishes RobotState",
        )
        .input(
            PortSpec::new(
                "trajectory",
                PortType::Named(type_names::CHECKED_TRAJECTORY),
                "a joint path checked by robot/safety",
            )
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
            "model",
            ParamType::Choice(&["ur5", "ur5e", "ur10e"]),
            "ur5",
            "the arm: paths checked for another model are refused",
        ))
        .param(ParamSpec::with_default(
            "rate_hz",
            ParamType::Float { min: Some(0.0), max: Some(500.0) },
            0.0,
            "control rate (Hz); 0 = the controller's (500 e-Series, 125 CB3)",
        ))
        .param(ParamSpec::with_default(
            "watchdog_hz",
            ParamType::Float { min: Some(0.1), max: Some(500.0) },
            10.0,
            "RTDE watchdog minimum update rate (Hz); at most the control rate",
        ))
        .param(ParamSpec::with_default(
            "stale_setpoint_ms",
            ParamType::Int { min: Some(0), max: Some(1000) },
            0i64,
            "setpoint silence before the program holds the arm; 0 = 60 ms at normal priority, 2 cycles with realtime_priority",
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
            "settle_timeout_ms",
            ParamType::Int { min: Some(1), max: Some(60_000) },
            1000i64,
            "after the last setpoint, how long the arm may take to reach the path's end",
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
        let model = params.str("model")?;
        config.model = ArmModel::by_name(model)
            .ok_or_else(|| ParamError::Invalid { name: "model".into(), reason: format!("unknown model `{model}`") })?;
        let rate = params.f64("rate_hz")?;
        config.rate_hz = (rate > 0.0).then_some(rate);
        config.watchdog_hz = params.f64("watchdog_hz")?;
        let stale = millis(params, "stale_setpoint_ms")?;
        config.stale_limit = (!stale.is_zero()).then_some(stale);
        config.state_timeout = millis(params, "state_timeout_ms")?;
        config.settle_timeout = millis(params, "settle_timeout_ms")?;
        config.reconnect_max = millis(params, "reconnect_max_ms")?;
        let priority = params.i64("realtime_priority")?;
        config.realtime_priority = (priority > 0).then_some(priority as i32);
        let control = ControlLoop::start(config).map_err(|e| OperatorError::io("starting the RTDE control loop", e))?;
        Ok(UrRtdeSink {
            control,
            publish_period: Duration::from_secs_f64(1.0 / params.f64("publish_hz")?),
            finish_after: params.i64("finish_after")?.max(0) as u64,
            last_fault: None,
            started: std::time::Instant::now(),
        })
    }

    fn on_input(&mut self, input: Input<'_>, out: &mut Outputs<'_>) -> Result<(), OperatorError> {
        let view = StructuredView::parse(input.message)?;
        let msg: CheckedTrajectoryMsg = view.decode(type_names::CHECKED_TRAJECTORY)?;
        let path = msg.to_checked().map_err(|e| OperatorError::BadInput(format!("checked trajectory: {e}")))?;
        out.log(
            LogLevel::Info,
            format!("running {}: {} joint samples over {:.2} s", path.id, path.path.len(), path.duration()),
        );
        self.control.execute(path);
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
    use crate::kinematics::UR5;
    use crate::ur_sim::{HOME_JOINTS, SimClock, SimConfig, UrSim};
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{
        CheckedLimits, CheckedStart, JointSample, RobotStateMsg, StartSource, Trajectory, TrajectoryMsg, Waypoint,
    };
    use nalgebra::{Point3, Vector3};

    /// A joint path from home turning the base 0.05 rad, as a gate would send it.
    fn checked_from_home() -> CheckedTrajectoryMsg {
        let path: Vec<JointSample> = (0..=50)
            .map(|k| {
                let mut q = HOME_JOINTS;
                q[0] += 0.001 * k as f64;
                JointSample { time: 0.008 * k as f64, joints: q }
            })
            .collect();
        CheckedTrajectoryMsg {
            id: "test#1".into(),
            arm_model: "ur5".into(),
            tcp_offset: [0.0; 6],
            frame_id: "base".into(),
            source_frame_id: "base".into(),
            base_from_source: [0.0; 6],
            start: CheckedStart {
                joints: HOME_JOINTS,
                tolerance: 0.01,
                source: StartSource::Parameter,
                controller_time: None,
            },
            limits: CheckedLimits {
                max_tcp_speed: 1.0,
                max_tcp_acceleration: 2.5,
                max_joint_speed: UR5.max_joint_speed,
                max_joint_acceleration: 10.0,
                max_joint_step: 0.5,
                workspace: [-1.0, -1.0, 0.0, 1.0, 1.0, 1.2],
                collision_margin: None,
            },
            waypoint_count: 1,
            path,
        }
    }

    #[test]
    fn a_checked_path_moves_the_simulated_arm_and_the_node_finishes() {
        let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::RealTime)).unwrap();
        let spec = UrRtdeSink::spec();
        let params = spec
            .default_params()
            .with("rtde_port", i64::from(sim.rtde_addr().port()))
            .with("script_port", i64::from(sim.script_addr().port()))
            .with("finish_after", 1i64);
        let mut op = UrRtdeSink::new(&params, &InitContext::new("arm")).unwrap();
        let mut rec = RecordingEmitter::default();
        assert!(op.control.wait_until(Duration::from_secs(15), |s| s.connected));
        let checked = checked_from_home();
        let end = checked.path.last().unwrap().joints;
        let msg = Structured::encode(type_names::CHECKED_TRAJECTORY, &checked, 1).unwrap();
        op.on_input(Input { port: "trajectory", index: 0, message: &msg }, &mut rec.outputs(&spec)).unwrap();
        let mut polls = 0;
        while op.poll_source(&mut rec.outputs(&spec)).unwrap() == SourceState::Continue {
            // The harness does not sleep; pace the polls here, bounded.
            std::thread::sleep(Duration::from_millis(10));
            polls += 1;
            assert!(polls < 1500, "the node never finished: {:?}", op.control.state());
        }
        let last: RobotStateMsg =
            StructuredView::parse(&rec.sent.last().unwrap().1).unwrap().decode(type_names::ROBOT_STATE).unwrap();
        assert_eq!(last.trajectories_completed, 1);
        assert_eq!(last.trajectory_id.as_deref(), Some("test#1"));
        assert!((0..6).all(|j| (last.joints[j] - end[j]).abs() < 1e-9), "{:?} vs {end:?}", last.joints);
        assert!(rec.log_lines().iter().any(|l| l.contains("running test#1: 51 joint samples over 0.40 s")));
    }

    #[test]
    fn an_unchecked_trajectory_or_a_bad_path_is_refused_and_nothing_moves() {
        let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::RealTime)).unwrap();
        let spec = UrRtdeSink::spec();
        let params = spec
            .default_params()
            .with("rtde_port", i64::from(sim.rtde_addr().port()))
            .with("script_port", i64::from(sim.script_addr().port()));
        let mut op = UrRtdeSink::new(&params, &InitContext::new("arm")).unwrap();
        let mut rec = RecordingEmitter::default();
        let give = |op: &mut UrRtdeSink, rec: &mut RecordingEmitter, msg| {
            op.on_input(Input { port: "trajectory", index: 0, message: &msg }, &mut rec.outputs(&spec))
        };
        // A planner's trajectory is not what the arm takes, even sent on its port.
        let start = UR5.forward(&HOME_JOINTS);
        let target = Point3::from(start.translation.vector + Vector3::new(0.0, 0.0, -0.02));
        let t = Trajectory { waypoints: vec![Waypoint { position: target, orientation: start.rotation, speed: 0.1 }] };
        let unchecked =
            Structured::encode(type_names::TRAJECTORY, &TrajectoryMsg::from_trajectory("base", &t), 1).unwrap();
        let err = give(&mut op, &mut rec, unchecked).unwrap_err().to_string();
        assert!(err.contains(type_names::CHECKED_TRAJECTORY), "{err}");
        // A checked path with a jump in it (edited after the gate) is refused at decoding.
        let mut jumping = checked_from_home();
        jumping.path[20].joints[1] += 0.5;
        let bad = Structured::encode(type_names::CHECKED_TRAJECTORY, &jumping, 2).unwrap();
        let err = give(&mut op, &mut rec, bad).unwrap_err().to_string();
        assert!(err.contains("path[20].joints: joint 1 would turn at"), "{err}");
        // A malformed message is a clear error, not a crash.
        let junk = Structured::encode(type_names::CHECKED_TRAJECTORY, &serde_json::json!({"id": 3}), 3).unwrap();
        assert!(give(&mut op, &mut rec, junk).is_err());
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(sim.with_controller(|c| c.joints()), HOME_JOINTS);
        assert!(!sim.with_controller(|c| c.is_program_running()), "nothing was uploaded");
    }

    #[test]
    fn bad_parameters_are_reported_before_anything_starts() {
        let spec = UrRtdeSink::spec();
        let params = spec.default_params().with("host", "robot.local");
        let err = UrRtdeSink::new(&params, &InitContext::new("arm")).err().expect("a host name is refused");
        assert!(err.to_string().contains("not an IP address"), "{err}");
    }
}
