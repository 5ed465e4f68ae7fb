//! The stop-on-silence rules of the sink's control program, in simulated time: the simulator runs
//! in lockstep (a cycle happens only when the test says so), so the counts of cycles below are
//! exact on any machine, however loaded.

use std::io::Write;
use std::net::TcpStream;
use std::time::Duration;

use cellflow_robot::rtde::client::RtdeClient;
use cellflow_robot::rtde::recipe::{Recipe, Value};
use cellflow_robot::ur_rtde_sink::control_program::{ProgramParams, control_program, mode, program_state};
use cellflow_robot::ur_sim::{SimClock, SimConfig, UrSim};

const WAIT: Duration = Duration::from_secs(10);

struct Rig {
    sim: UrSim,
    client: RtdeClient,
    inputs: Recipe,
    params: ProgramParams,
    seq: i32,
    sent: u64,
}

impl Rig {
    fn new() -> Rig {
        Rig::with_program(|text| text)
    }

    /// A rig whose uploaded program is the sink's, changed by `edit`.
    fn with_program(edit: impl FnOnce(String) -> String) -> Rig {
        let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::Lockstep)).unwrap();
        let mut client = RtdeClient::connect(sim.rtde_addr(), WAIT).unwrap();
        client.negotiate_protocol_version().unwrap();
        let version = client.controller_version().unwrap();
        let params = ProgramParams::for_rate(version.control_rate_hz());
        client.setup_outputs(500.0, &["actual_q", "actual_qd", "runtime_state", "output_int_register_25"]).unwrap();
        let mut names = vec![params.sequence_register(), params.mode_register()];
        names.extend(params.pose_registers());
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let inputs = client.setup_inputs(&names).unwrap();
        client.start().unwrap();
        let mut script = TcpStream::connect(sim.script_addr()).unwrap();
        script.write_all(edit(control_program(&params)).as_bytes()).unwrap();
        drop(script);
        assert!(sim.wait_until(WAIT, |c| c.is_program_running()), "the program did not start");
        Rig { sim, client, inputs, params, seq: 0, sent: 0 }
    }

    /// Sends one setpoint and waits until the simulator has applied it (not yet stepped).
    fn send(&mut self, pose: [f64; 6]) {
        self.seq += 1;
        let mut values = vec![Value::Int32(self.seq), Value::Int32(mode::SERVO)];
        values.extend(pose.iter().map(|v| Value::Double(*v)));
        self.client.send(&self.inputs, &values).unwrap();
        self.sent += 1;
        assert!(self.sim.wait_for_inputs(self.sent, WAIT), "setpoint {} never arrived", self.seq);
    }

    /// One control cycle; returns (actual_q, actual_qd, runtime_state, program state) after it.
    fn cycle(&mut self) -> ([f64; 6], [f64; 6], u32, i32) {
        self.sim.step(1);
        let p = self.client.receive(WAIT).unwrap();
        let v = &p.values;
        (v[0].as_vector6d().unwrap(), v[1].as_vector6d().unwrap(), v[2].as_u32().unwrap(), v[3].as_i32().unwrap())
    }
}

#[test]
fn the_arm_stops_within_two_cycles_of_the_last_setpoint_and_the_watchdog_ends_the_program() {
    let mut rig = Rig::new();
    assert_eq!(rig.params.max_stale_cycles, 2);
    let mut pose = rig.sim.with_controller(|c| c.tcp_pose());
    // 100 cycles of a 0.1 m/s line along y: the arm follows every setpoint.
    for _ in 0..100 {
        pose[1] += 0.1 * rig.params.servo_time;
        rig.send(pose);
        let (_, qd, runtime, state) = rig.cycle();
        assert_eq!(runtime, 2, "program running");
        assert_eq!(state, program_state::SERVOING);
        assert!(qd.iter().any(|v| v.abs() > 1e-3), "the arm moves while setpoints arrive");
    }
    let reached = rig.sim.with_controller(|c| c.tcp_pose());
    assert!((reached[1] - pose[1]).abs() < 1e-9, "the last setpoint was reached: {} vs {}", reached[1], pose[1]);

    // The setpoints stop. Within two cycles the arm stands still, and it stays there.
    let (q1, _, _, _) = rig.cycle();
    let (q2, qd2, _, state2) = rig.cycle();
    assert_eq!(qd2, [0.0; 6], "joint speeds after two silent cycles");
    assert_eq!(state2, program_state::HOLDING);
    assert_eq!(q1, q2);
    for _ in 0..20 {
        let (q, qd, _, _) = rig.cycle();
        assert_eq!(q, q2, "the arm does not drift while held");
        assert_eq!(qd, [0.0; 6]);
    }

    // Nothing updates the watchdog register: at 10 Hz the program stops 100 ms (50 cycles)
    // after the last update, i.e. about 28 cycles from here.
    let mut stopped_after = None;
    for k in 1..=60 {
        let (_, _, runtime, _) = rig.cycle();
        if runtime != 2 {
            stopped_after = Some(k);
            break;
        }
    }
    let k = stopped_after.expect("the RTDE watchdog stopped the program");
    assert!((25..=32).contains(&k), "stopped {k} cycles after the hold began");
    assert!(rig.sim.with_controller(|c| c.log_lines().any(|l| l.contains("RTDE watchdog"))));
}

#[test]
fn setpoints_resume_motion_only_while_they_keep_coming() {
    let mut rig = Rig::new();
    let mut pose = rig.sim.with_controller(|c| c.tcp_pose());
    pose[2] -= 0.0002;
    rig.send(pose);
    let (_, qd, _, _) = rig.cycle();
    assert!(qd.iter().any(|v| v.abs() > 1e-4));
    // No new setpoint: the registers keep the old sequence number and mode "servo", which is not
    // a fresh setpoint: one more servo cycle to the same target (stale 1), then a hold.
    rig.cycle();
    let (_, qd, _, state) = rig.cycle();
    assert_eq!((qd, state), ([0.0; 6], program_state::HOLDING));
    // A fresh setpoint moves it again.
    pose[2] -= 0.0002;
    rig.send(pose);
    let (_, qd, _, state) = rig.cycle();
    assert_eq!(state, program_state::SERVOING);
    assert!(qd.iter().any(|v| v.abs() > 1e-4));
}

/// A line along y at 0.1 m/s for `cycles` cycles, one setpoint per cycle.
fn servo_line(rig: &mut Rig, pose: &mut [f64; 6], cycles: usize) {
    for _ in 0..cycles {
        pose[1] += 0.1 * rig.params.servo_time;
        rig.send(*pose);
        let (_, _, _, state) = rig.cycle();
        assert_eq!(state, program_state::SERVOING);
    }
}

#[test]
fn the_simulator_runs_the_script_as_written() {
    // Without its stale check the program servos on to the last setpoint forever: the simulator
    // must run that text, not a copy of what the program is meant to do.
    let mut rig = Rig::with_program(|text| {
        let edited = text.replace("if mode == 1 and stale < max_stale:", "if mode == 1:");
        assert_ne!(edited, text, "the stale check is in the program");
        edited
    });
    let mut pose = rig.sim.with_controller(|c| c.tcp_pose());
    servo_line(&mut rig, &mut pose, 20);
    for k in 0..30 {
        let (_, _, _, state) = rig.cycle();
        assert_eq!(state, program_state::SERVOING, "cycle {k} after the last setpoint");
    }
}

#[test]
fn a_short_gap_in_the_setpoints_does_not_hold_the_arm() {
    // 30 ms without a setpoint (a scheduling hiccup of a loop at normal priority) keeps the
    // program servoing to the last setpoint instead of toggling to a hold.
    let mut rig = Rig::new();
    let mut pose = rig.sim.with_controller(|c| c.tcp_pose());
    servo_line(&mut rig, &mut pose, 20);
    for k in 0..15 {
        let (_, qd, _, state) = rig.cycle();
        assert_eq!(state, program_state::SERVOING, "cycle {k} of the gap");
        assert_eq!(qd, [0.0; 6], "the arm stands at the last setpoint during the gap");
    }
    servo_line(&mut rig, &mut pose, 5);
}

#[test]
fn a_protective_stop_decelerates_the_arm() {
    let mut rig = Rig::new();
    let mut pose = rig.sim.with_controller(|c| c.tcp_pose());
    servo_line(&mut rig, &mut pose, 50);
    let speed = |qd: &[f64; 6]| qd.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let moving = speed(&rig.sim.with_controller(|c| c.joint_speeds()));
    rig.sim.inject(cellflow_robot::ur_sim::Fault::ProtectiveStop);
    let mut speeds = vec![moving];
    for _ in 0..200 {
        let (_, qd, _, _) = rig.cycle();
        speeds.push(speed(&qd));
        if speeds.last() == Some(&0.0) {
            break;
        }
    }
    assert_eq!(speeds.last(), Some(&0.0), "the arm stops: {speeds:?}");
    assert!(speeds.len() > 3, "the arm brakes over several cycles, not at once: {speeds:?}");
    for w in speeds.windows(2) {
        assert!(w[1] <= w[0], "the speed only falls while braking: {speeds:?}");
    }
}
