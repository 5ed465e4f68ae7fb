//! The stop-on-silence rules of the sink's control program, run by the simulator's URScript
//! interpreter from the program's text, in simulated time: the simulator runs in lockstep (a cycle
//! happens only when the test says so), so the counts of cycles below are exact on any machine,
//! however loaded.

use std::io::Write;
use std::net::TcpStream;
use std::time::Duration;

use cellflow_robot::rtde::client::RtdeClient;
use cellflow_robot::rtde::recipe::{Recipe, Value};
use cellflow_robot::ur_rtde_sink::control_program::{ProgramParams, control_program, mode, program_state};
use cellflow_robot::ur_sim::{Fault, SimClock, SimConfig, UrSim};

const WAIT: Duration = Duration::from_secs(10);

/// Joint 0 speed of the test motions (rad/s).
const SPEED: f64 = 0.2;

struct Rig {
    sim: UrSim,
    client: RtdeClient,
    inputs: Recipe,
    params: ProgramParams,
    seq: i32,
    sent: u64,
}

impl Rig {
    /// The sink's program for a loop in `SCHED_FIFO` (the short stale limit).
    fn realtime() -> Rig {
        Rig::with_program(ProgramParams::realtime_priority(500.0), |text| text)
    }

    /// The sink's program for a loop at normal priority (the default).
    fn normal() -> Rig {
        Rig::with_program(ProgramParams::normal_priority(500.0), |text| text)
    }

    /// A rig whose uploaded program is the sink's for `params`, changed by `edit`.
    fn with_program(params: ProgramParams, edit: impl FnOnce(String) -> String) -> Rig {
        let sim = UrSim::start(SimConfig::loopback_ephemeral(SimClock::Lockstep)).unwrap();
        let mut client = RtdeClient::connect(sim.rtde_addr(), WAIT).unwrap();
        client.negotiate_protocol_version().unwrap();
        assert_eq!(client.controller_version().unwrap().control_rate_hz(), 500.0);
        client.setup_outputs(500.0, &["actual_q", "actual_qd", "runtime_state", "output_int_register_25"]).unwrap();
        let mut names = vec![params.sequence_register(), params.mode_register()];
        names.extend(params.joint_registers());
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let inputs = client.setup_inputs(&names).unwrap();
        client.start().unwrap();
        let mut script = TcpStream::connect(sim.script_addr()).unwrap();
        script.write_all(edit(control_program(&params)).as_bytes()).unwrap();
        drop(script);
        assert!(sim.wait_until(WAIT, |c| c.is_program_running()), "the program did not start");
        let mut rig = Rig { sim, client, inputs, params, seq: 0, sent: 0 };
        // The program's first cycle (it reads the sequence register it starts from) comes
        // before the first setpoint, as with the sink, which waits for the program to run.
        let (_, _, runtime, state) = rig.cycle();
        assert_eq!((runtime, state), (2, program_state::IDLE));
        rig
    }

    /// Sends one joint setpoint and waits until the simulator has applied it (not yet stepped).
    fn send(&mut self, q: [f64; 6]) {
        self.seq += 1;
        let mut values = vec![Value::Int32(self.seq), Value::Int32(mode::SERVO)];
        values.extend(q.iter().map(|v| Value::Double(*v)));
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

    fn joints(&self) -> [f64; 6] {
        self.sim.with_controller(|c| c.joints())
    }
}

/// Turns joint 0 at [`SPEED`] for `cycles` cycles, one setpoint per cycle; the arm follows each.
fn servo_line(rig: &mut Rig, q: &mut [f64; 6], cycles: usize) {
    for _ in 0..cycles {
        q[0] += SPEED * rig.params.servo_time;
        rig.send(*q);
        let (reached, qd, runtime, state) = rig.cycle();
        assert_eq!(runtime, 2, "program running");
        assert_eq!(state, program_state::SERVOING);
        assert_eq!(reached, *q, "the arm follows every setpoint");
        assert!(qd[0] > 0.0, "the arm moves while setpoints arrive");
    }
}

#[test]
fn with_realtime_priority_the_arm_holds_two_cycles_after_the_last_setpoint_and_the_watchdog_ends_the_program() {
    let mut rig = Rig::realtime();
    assert_eq!(rig.params.max_stale_cycles, 2);
    let mut q = rig.joints();
    servo_line(&mut rig, &mut q, 100);

    // The setpoints stop. Within two cycles the arm stands still, and it stays there.
    let (q1, _, _, _) = rig.cycle();
    let (q2, qd2, _, state2) = rig.cycle();
    assert_eq!(qd2, [0.0; 6], "joint speeds after two silent cycles");
    assert_eq!(state2, program_state::HOLDING);
    assert_eq!((q1, q2), (q, q), "held at the last setpoint");
    for _ in 0..20 {
        let (now, qd, _, _) = rig.cycle();
        assert_eq!(now, q2, "the arm does not drift while held");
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
    let mut rig = Rig::realtime();
    let mut q = rig.joints();
    servo_line(&mut rig, &mut q, 1);
    // No new setpoint: the registers keep the old sequence number and mode "servo", which is not
    // a fresh setpoint: one more servo cycle to the same target (stale 1), then a hold.
    rig.cycle();
    let (_, qd, _, state) = rig.cycle();
    assert_eq!((qd, state), ([0.0; 6], program_state::HOLDING));
    // A fresh setpoint moves it again.
    servo_line(&mut rig, &mut q, 3);
}

#[test]
fn the_simulator_runs_the_script_as_written() {
    // Without its stale check the program servos on to the last setpoint forever: the simulator
    // must run that text, not a copy of what the program is meant to do.
    let mut rig = Rig::with_program(ProgramParams::realtime_priority(500.0), |text| {
        let edited = text.replace("if mode == 1 and stale < max_stale:", "if mode == 1:");
        assert_ne!(edited, text, "the stale check is in the program");
        edited
    });
    let mut q = rig.joints();
    servo_line(&mut rig, &mut q, 20);
    for k in 0..30 {
        let (_, _, _, state) = rig.cycle();
        assert_eq!(state, program_state::SERVOING, "cycle {k} after the last setpoint");
    }
}

#[test]
fn a_short_gap_in_the_setpoints_does_not_hold_the_arm() {
    // 30 ms without a setpoint (a scheduling hiccup of a loop at normal priority) keeps the
    // program servoing to the last setpoint instead of toggling to a hold.
    let mut rig = Rig::normal();
    let mut q = rig.joints();
    servo_line(&mut rig, &mut q, 20);
    for k in 0..15 {
        let (now, qd, _, state) = rig.cycle();
        assert_eq!(state, program_state::SERVOING, "cycle {k} of the gap");
        assert_eq!((now, qd), (q, [0.0; 6]), "the arm stands at the last setpoint during the gap");
    }
    servo_line(&mut rig, &mut q, 5);
    // A silence as long as the limit does hold it: the limit's cycle is the first without servo.
    let limit = rig.params.max_stale_cycles as usize;
    let states: Vec<i32> = (0..limit).map(|_| rig.cycle().3).collect();
    assert_eq!(states[limit - 2], program_state::SERVOING, "{states:?}");
    assert_eq!(states[limit - 1], program_state::HOLDING, "{states:?}");
}

#[test]
fn a_protective_stop_decelerates_the_arm() {
    let mut rig = Rig::realtime();
    let mut q = rig.joints();
    servo_line(&mut rig, &mut q, 50);
    let speed = |qd: &[f64; 6]| qd.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let moving = speed(&rig.sim.with_controller(|c| c.joint_speeds()));
    rig.sim.inject(Fault::ProtectiveStop);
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
    // 0.2 rad/s at 10 rad/s²: 10 cycles.
    assert!((9..=12).contains(&(speeds.len() - 1)), "{speeds:?}");
}

#[test]
fn a_setpoint_that_jumps_stops_the_program_before_the_arm_moves() {
    let mut rig = Rig::realtime();
    let mut q = rig.joints();
    let start = q;
    q[1] += 0.3;
    rig.send(q);
    rig.cycle();
    let (now, _, runtime, state) = rig.cycle();
    assert_eq!(runtime, 1, "the program ended");
    assert_eq!(state, program_state::REFUSED);
    assert_eq!(now, start, "the arm never moved");
}
