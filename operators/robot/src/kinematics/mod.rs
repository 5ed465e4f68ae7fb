//! Universal Robots arm geometry: forward and analytic inverse kinematics with joint limits
//! ([`ur_arm`]), and the rotation-vector pose format URScript speaks ([`rotation_vector`]).

pub mod rotation_vector;
pub mod ur_arm;

pub use ur_arm::{ArmModel, DhParameters, IkSolution, Joints, UR5, UR5E, UR10E, wrap_to_pi};
