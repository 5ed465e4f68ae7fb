//! The `robot/ur-rtde` driver's engine: running checked joint paths on a Universal Robots
//! controller over RTDE at the controller rate.
//!
//! - [`control_program`]: the URScript program uploaded to the script port and its registers;
//! - [`joint_setpoints`]: a checked trajectory → one joint setpoint per controller cycle;
//! - [`control_loop`]: the real-time thread (connection, program, start check, stop rules,
//!   reconnects).
//!
//! The control loop runs on its own thread at the controller rate, so neither the graph's
//! scheduling nor a slow consumer of the state delays a setpoint; the operator
//! (`crate::ops::ur_rtde`) only hands it checked trajectories and publishes its state.

pub mod control_loop;
pub mod control_program;
pub mod joint_setpoints;
