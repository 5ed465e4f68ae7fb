//! `robot/ur-sim`: runs the UR controller simulator ([`crate::ur_sim`]) inside a graph, on
//! 127.0.0.1 by default, and publishes the simulated arm's `cellflow/RobotState`, so a graph can
//! wire `robot/ur-rtde` to it as to a real arm. The controller's own log lines (program started,
//! watchdog, the script's `textmsg`) become the node's info log.
//!
//! The node ends by itself, so a graph with a simulator ends when its work is done: once its
//! last RTDE client has been gone for `idle_grace_ms` (with `end_when_clients_leave`; the grace
//! lets a client reconnect), or after `run_for_s`.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use cellflow_api::schemas::{Structured, type_names};
use cellflow_api::{
    InitContext, LogLevel, Operator, OperatorError, OperatorKind, OperatorSpec, Outputs, ParamError, ParamSpec,
    ParamType, Params, PortSpec, PortType, SourceState,
};

use super::{host, port};
use crate::kinematics::ArmModel;
use crate::ur_sim::{SimConfig, UrSim};

pub struct UrSimOperator {
    sim: UrSim,
    publish_period: Duration,
    started: Instant,
    log_seen: u64,
    end_when_clients_leave: bool,
    idle_grace: Duration,
    run_for: Option<Duration>,
    /// A client has been connected.
    had_clients: bool,
    /// Since when no client is connected (after one was).
    alone_since: Option<Instant>,
}

impl Operator for UrSimOperator {
    fn spec() -> OperatorSpec {
        let port_type = ParamType::Int { min: Some(0), max: Some(65535) };
        OperatorSpec::new(
            "robot/ur-sim",
            OperatorKind::Source,
            "UR controller simulator (RTDE, dashboard, script port) with UR5 kinematics; publishes RobotState",
        )
        .output(PortSpec::new("state", PortType::Named(type_names::ROBOT_STATE), "the simulated arm"))
        .param(ParamSpec::with_default("host", ParamType::String, "127.0.0.1", "address to listen on"))
        .param(ParamSpec::with_default("rtde_port", port_type.clone(), 30004i64, "RTDE port (0 = any free)"))
        .param(ParamSpec::with_default("dashboard_port", port_type.clone(), 29999i64, "dashboard port"))
        .param(ParamSpec::with_default("script_port", port_type, 30003i64, "script port"))
        .param(ParamSpec::with_default("model", ParamType::Choice(&["ur5", "ur5e", "ur10e"]), "ur5", "arm model"))
        .param(ParamSpec::with_default(
            "publish_hz",
            ParamType::Float { min: Some(0.1), max: Some(500.0) },
            20.0,
            "RobotState messages per second",
        ))
        .param(ParamSpec::with_default(
            "end_when_clients_leave",
            ParamType::Bool,
            true,
            "end the node once the last RTDE client has gone (after idle_grace_ms)",
        ))
        .param(ParamSpec::with_default(
            "idle_grace_ms",
            ParamType::Int { min: Some(0), max: Some(600_000) },
            1000i64,
            "how long no client may be connected before the node ends (a client may reconnect)",
        ))
        .param(ParamSpec::with_default(
            "run_for_s",
            ParamType::Float { min: Some(0.0), max: Some(1e6) },
            0.0,
            "end the node after this long (s); 0 = no limit",
        ))
    }

    fn new(params: &Params, _ctx: &InitContext) -> Result<Self, OperatorError> {
        let host = host(params)?;
        let mut config = SimConfig::on_host(host);
        let model = params.str("model")?;
        config.model = ArmModel::by_name(model)
            .ok_or_else(|| ParamError::Invalid { name: "model".into(), reason: format!("unknown model `{model}`") })?;
        config.rtde_addr = SocketAddr::new(host, port(params, "rtde_port")?);
        config.dashboard_addr = SocketAddr::new(host, port(params, "dashboard_port")?);
        config.script_addr = SocketAddr::new(host, port(params, "script_port")?);
        let sim = UrSim::start(config).map_err(OperatorError::other)?;
        let run_for = params.f64("run_for_s")?;
        Ok(UrSimOperator {
            sim,
            publish_period: Duration::from_secs_f64(1.0 / params.f64("publish_hz")?),
            started: Instant::now(),
            log_seen: 0,
            end_when_clients_leave: params.bool("end_when_clients_leave")?,
            idle_grace: Duration::from_millis(u64::try_from(params.i64("idle_grace_ms")?).unwrap_or(0)),
            run_for: (run_for > 0.0).then(|| Duration::from_secs_f64(run_for)),
            had_clients: false,
            alone_since: None,
        })
    }

    fn poll_source(&mut self, out: &mut Outputs<'_>) -> Result<SourceState, OperatorError> {
        if !out.sleep(self.publish_period) {
            return Ok(SourceState::Done);
        }
        let (state, lines) = self.sim.with_controller(|c| {
            let lines = c.log_lines_after(self.log_seen);
            self.log_seen = c.log_total();
            (c.robot_state(), lines)
        });
        for l in lines {
            out.log(LogLevel::Info, l);
        }
        let ns = self.started.elapsed().as_nanos() as u64;
        out.send("state", Structured::encode(type_names::ROBOT_STATE, &state, ns)?)?;
        if let Some(limit) = self.run_for
            && self.started.elapsed() >= limit
        {
            out.log(LogLevel::Info, format!("ran for {:.1} s; ending", limit.as_secs_f64()));
            return Ok(self.finish(out));
        }
        if self.sim.connection_count() > 0 {
            self.had_clients = true;
            self.alone_since = None;
        } else if self.had_clients && self.end_when_clients_leave {
            let since = *self.alone_since.get_or_insert_with(Instant::now);
            if since.elapsed() >= self.idle_grace {
                let ms = self.idle_grace.as_millis();
                out.log(LogLevel::Info, format!("the last client has been gone for {ms} ms; ending"));
                return Ok(self.finish(out));
            }
        }
        Ok(SourceState::Continue)
    }
}

impl UrSimOperator {
    /// The summary line of a run.
    fn finish(&self, out: &mut Outputs<'_>) -> SourceState {
        let (time, program) = self.sim.with_controller(|c| (c.time(), c.program_name().to_string()));
        out.log(
            LogLevel::Info,
            format!(
                "simulated {time:.1} s of controller time, {} RTDE connections, last program {program}",
                self.sim.connections_accepted()
            ),
        );
        SourceState::Done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_api::harness::RecordingEmitter;
    use cellflow_api::schemas::{RobotStateMsg, StructuredView};

    #[test]
    fn publishes_the_simulated_arm_on_free_ports() {
        let spec = UrSimOperator::spec();
        let params =
            spec.default_params().with("rtde_port", 0i64).with("dashboard_port", 0i64).with("script_port", 0i64);
        let mut op = UrSimOperator::new(&params, &InitContext::new("sim")).unwrap();
        let mut rec = RecordingEmitter::default();
        assert_eq!(op.poll_source(&mut rec.outputs(&spec)).unwrap(), SourceState::Continue);
        let msg = &rec.sent[0].1;
        let state: RobotStateMsg = StructuredView::parse(msg).unwrap().decode(type_names::ROBOT_STATE).unwrap();
        assert!(!state.program_running);
        assert!((state.joints[1] - crate::ur_sim::HOME_JOINTS[1]).abs() < 1e-12);
    }

    fn poll_until_done(op: &mut UrSimOperator, rec: &mut RecordingEmitter, limit: std::time::Duration) -> bool {
        let spec = UrSimOperator::spec();
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            if op.poll_source(&mut rec.outputs(&spec)).unwrap() == SourceState::Done {
                return true;
            }
            // The harness does not sleep; pace the polls here.
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }

    #[test]
    fn ends_when_its_last_client_has_left() {
        let spec = UrSimOperator::spec();
        let params = spec
            .default_params()
            .with("rtde_port", 0i64)
            .with("dashboard_port", 0i64)
            .with("script_port", 0i64)
            .with("idle_grace_ms", 100i64);
        let mut op = UrSimOperator::new(&params, &InitContext::new("sim")).unwrap();
        let mut rec = RecordingEmitter::default();
        // Nobody came yet: it serves on.
        assert!(!poll_until_done(&mut op, &mut rec, Duration::from_millis(300)));
        let mut client = crate::rtde::client::RtdeClient::connect(op.sim.rtde_addr(), Duration::from_secs(5)).unwrap();
        client.negotiate_protocol_version().unwrap();
        assert!(!poll_until_done(&mut op, &mut rec, Duration::from_millis(300)), "a client is connected");
        drop(client);
        assert!(poll_until_done(&mut op, &mut rec, Duration::from_secs(10)), "the last client left");
        assert!(rec.log_lines().iter().any(|l| l.contains("last client")), "{:?}", rec.log_lines());
    }

    #[test]
    fn ends_after_its_run_time() {
        let spec = UrSimOperator::spec();
        let params = spec
            .default_params()
            .with("rtde_port", 0i64)
            .with("dashboard_port", 0i64)
            .with("script_port", 0i64)
            .with("run_for_s", 0.2);
        let mut op = UrSimOperator::new(&params, &InitContext::new("sim")).unwrap();
        let mut rec = RecordingEmitter::default();
        assert!(poll_until_done(&mut op, &mut rec, Duration::from_secs(10)));
    }
}
