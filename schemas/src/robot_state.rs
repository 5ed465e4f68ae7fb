//! `cellflow/RobotState`: what an arm driver knows about the arm, as a JSON payload of
//! `cellflow/Structured` (published by `robot/ur-rtde` and `robot/ur-sim`, read by the safety
//! gate, which checks every trajectory from it, and by whoever records or plans from the arm's
//! state).

use serde::{Deserialize, Serialize};

/// What the driver is doing with motion commands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum MotionState {
    /// No trajectory: the arm holds.
    Idle,
    /// Streaming a checked trajectory: the setpoint is at sample `waypoint` of its `of` joint
    /// samples.
    Moving { waypoint: usize, of: usize },
    /// The last trajectory was abandoned; motion resumes only with a new trajectory.
    Stopped { reason: String },
}

/// `cellflow/RobotState` on the wire. Joint values are radians (base to wrist 3), speeds rad/s.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotStateMsg {
    /// Controller time of the data (s), or 0 when never connected.
    pub controller_time: f64,
    pub connected: bool,
    /// The control program runs on the controller.
    pub program_running: bool,
    pub joints: [f64; 6],
    pub joint_speeds: [f64; 6],
    /// TCP pose in the robot base frame, URScript style `[x, y, z, rx, ry, rz]`.
    pub tcp_pose: [f64; 6],
    pub safety_status_bits: u32,
    pub robot_status_bits: u32,
    pub runtime_state: u32,
    pub protective_stop: bool,
    pub emergency_stop: bool,
    pub motion: MotionState,
    /// Trajectories streamed to their end since the driver started.
    pub trajectories_completed: u64,
    pub reconnects: u64,
    /// The most recent fault, if any (connection lost, safety stop, program stopped, stalled data).
    pub last_fault: Option<String>,
    /// Id of the checked trajectory being run, or of the last one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory_id: Option<String>,
    /// How often the control program held the arm because setpoints stopped coming (stale).
    #[serde(default)]
    pub program_holds: u64,
}

impl Default for RobotStateMsg {
    fn default() -> RobotStateMsg {
        RobotStateMsg {
            controller_time: 0.0,
            connected: false,
            program_running: false,
            joints: [0.0; 6],
            joint_speeds: [0.0; 6],
            tcp_pose: [0.0; 6],
            safety_status_bits: 0,
            robot_status_bits: 0,
            runtime_state: 0,
            protective_stop: false,
            emergency_stop: false,
            motion: MotionState::Idle,
            trajectories_completed: 0,
            reconnects: 0,
            last_fault: None,
            trajectory_id: None,
            program_holds: 0,
        }
    }
}
