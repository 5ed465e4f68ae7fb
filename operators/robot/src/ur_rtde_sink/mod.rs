//! The `robot/ur-rtde` driver's engine: streaming trajectories to a Universal Robots controller
//! over RTDE at the controller rate.
//!
//! - [`control_program`]: the URScript program uploaded to the script port and its registers;
//! - [`setpoint_stream`]: trajectory → one setpoint per controller cycle within the limits;
//! - [`control_loop`]: the real-time thread (connection, program, stop rules, reconnects).
//!
//! The control loop runs on its own thread at the controller rate, so neither the graph's
//! scheduling nor a slow consumer of the state delays a setpoint; the operator
//! (`crate::ops::ur_rtde`) only hands it trajectories and publishes its state.

pub mod control_loop;
pub mod control_program;
pub mod setpoint_stream;
