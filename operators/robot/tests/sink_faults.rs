//! The `robot/ur-rtde` control loop against the simulator in real time, with injected faults.
//! Everything waits on conditions with generous bounds (seconds) and never asserts on how long
//! something took, so a loaded machine makes the tests slower, not flaky.

mod support;

use std::time::Duration;

use cellflow_robot::ur_sim::{Fault, SimClock, SimConfig};
use cellflow_schemas::MotionState;
use nalgebra::Vector3;
use support::{WAIT, at, checked_line, distance, end_position, rig, rig_with, still};

#[test]
fn a_trajectory_is_streamed_to_its_end() {
    let (sim, control) = rig();
    let start = control.state();
    assert!(!start.program_running, "nothing is uploaded before there is a trajectory");
    let t = checked_line(&start, Vector3::new(0.0, 0.0, -1.0), 0.05, 0.1);
    let target = end_position(&t);
    let end_joints = t.path.last().unwrap().joints;
    control.execute(t);
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed == 1), "{:?}", control.state());
    assert!(
        sim.wait_until(WAIT, |c| at(&c.tcp_pose(), &target)),
        "the arm ends where the trajectory says: {:?} vs {target}",
        sim.with_controller(|c| c.tcp_pose())
    );
    assert_eq!(sim.with_controller(|c| c.joints()), end_joints, "exactly the checked joints");
    assert!(still(&sim));
    assert_eq!(control.state().program_holds, 0, "the setpoints came in time");
}

#[test]
fn protective_stop_mid_trajectory_stops_the_sink_and_is_reported() {
    let (sim, control) = rig();
    let start = control.state();
    control.execute(checked_line(&start, Vector3::new(0.0, 1.0, 0.0), 0.15, 0.1));
    assert!(
        control.wait_until(WAIT, |s| distance(&s.tcp_pose, &start.tcp_pose) > 0.01),
        "the arm never moved: {:?}",
        control.state()
    );
    sim.inject(Fault::ProtectiveStop);
    assert!(
        control.wait_until(WAIT, |s| s.protective_stop
            && matches!(&s.motion, MotionState::Stopped { reason } if reason.contains("safety stop"))),
        "{:?}",
        control.state()
    );
    support::settled(&sim);
    assert!(still(&sim), "the arm stands still after the protective stop");
    let state = control.state();
    assert!(state.last_fault.is_some());
    assert_eq!(state.trajectories_completed, 0);
    // Clearing the stop does not resume the abandoned trajectory, nor start the program.
    sim.clear_safety_stops();
    assert!(control.wait_until(WAIT, |s| !s.protective_stop), "{:?}", control.state());
    assert!(still(&sim));
    assert!(!sim.with_controller(|c| c.is_program_running()));
}

#[test]
fn a_dropped_connection_reconnects_and_does_not_resume_without_a_new_command() {
    let (sim, control) = rig();
    let start = control.state();
    control.execute(checked_line(&start, Vector3::new(1.0, 0.0, 0.0), 0.15, 0.1));
    assert!(control.wait_until(WAIT, |s| distance(&s.tcp_pose, &start.tcp_pose) > 0.01), "{:?}", control.state());
    sim.inject(Fault::DropConnections);
    assert!(control.wait_until(WAIT, |s| s.reconnects >= 1 && s.connected), "no reconnection: {:?}", control.state());
    assert!(
        matches!(&control.state().motion, MotionState::Stopped { reason } if reason.contains("connection lost")),
        "{:?}",
        control.state()
    );
    support::settled(&sim);
    assert!(still(&sim), "no motion after the reconnection");
    std::thread::sleep(Duration::from_millis(200));
    assert!(still(&sim), "still no motion");
    // A new trajectory from where the arm is now moves it again, to where it says.
    let here = control.state();
    let t = checked_line(&here, Vector3::new(0.0, 0.0, 1.0), 0.03, 0.1);
    let target = end_position(&t);
    control.execute(t);
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed == 1), "{:?}", control.state());
    assert!(sim.wait_until(WAIT, |c| at(&c.tcp_pose(), &target)));
}

#[test]
fn stalled_controller_data_abandons_the_trajectory_and_holds() {
    let (sim, control) = rig();
    let start = control.state();
    control.execute(checked_line(&start, Vector3::new(0.0, -1.0, 0.0), 0.15, 0.1));
    assert!(control.wait_until(WAIT, |s| distance(&s.tcp_pose, &start.tcp_pose) > 0.01), "{:?}", control.state());
    // 1 s without state packages (the sink's stall threshold is 250 ms here).
    sim.inject(Fault::StallData { cycles: 500 });
    assert!(
        control
            .wait_until(WAIT, |s| matches!(&s.motion, MotionState::Stopped { reason } if reason.contains("stalled"))),
        "{:?}",
        control.state()
    );
    support::settled(&sim);
    assert!(still(&sim));
}

#[test]
fn a_cb3_controller_is_driven_at_125_hz() {
    let mut config = SimConfig::loopback_ephemeral(SimClock::RealTime);
    config.version = cellflow_robot::rtde::protocol::ControlVersion { major: 3, minor: 15, bugfix: 7, build: 0 };
    let (sim, control) = rig_with(config, |_| {});
    assert_eq!(sim.with_controller(|c| c.period), 0.008);
    // State packages come once per 8 ms controller cycle.
    let t0 = control.state().controller_time;
    assert!(control.wait_until(WAIT, |s| s.controller_time > t0));
    let steps = (control.state().controller_time / 0.008).round();
    assert!((control.state().controller_time - steps * 0.008).abs() < 1e-9);
    let t = checked_line(&control.state(), Vector3::new(0.0, 0.0, -1.0), 0.03, 0.1);
    let target = end_position(&t);
    control.execute(t);
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed == 1), "{:?}", control.state());
    assert!(sim.wait_until(WAIT, |c| at(&c.tcp_pose(), &target)));
}

#[test]
fn a_second_trajectory_while_one_runs_is_refused_and_the_first_goes_on() {
    let (sim, control) = rig();
    let start = control.state();
    let first = checked_line(&start, Vector3::new(0.0, 0.0, -1.0), 0.05, 0.1);
    let target = end_position(&first);
    let second = checked_line(&start, Vector3::new(0.0, 1.0, 0.0), 0.05, 0.1);
    let second_id = second.id.clone();
    control.execute(first);
    assert!(control.wait_until(WAIT, |s| matches!(s.motion, MotionState::Moving { waypoint, .. } if waypoint > 5)));
    control.execute(second);
    assert!(control.wait_until(WAIT, |s| s.trajectories_completed == 1), "{:?}", control.state());
    let fault = control.state().last_fault.unwrap_or_default();
    assert!(
        fault.starts_with(&format!("trajectory {second_id} refused:")) && fault.contains("still running"),
        "{fault}"
    );
    assert!(sim.wait_until(WAIT, |c| at(&c.tcp_pose(), &target)));
}
