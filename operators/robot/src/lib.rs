//! The robot arm side of cellflow: Universal Robots kinematics, the pose format URScript speaks,
//! the safety gate every trajectory passes before it reaches an arm, the RTDE protocol, the
//! driver that runs checked joint paths on a controller, a URScript interpreter and a controller
//! simulator that runs uploaded scripts with it.
//!
//! A key design decision: the algorithms are plain functions over nalgebra values
//! ([`kinematics::ArmModel::inverse`], [`kinematics::rotation_vector::rotation_vector_from_quaternion`]),
//! so they are tested without the runtime or a controller; the operators in [`ops`] are thin
//! wrappers. Only this crate speaks the UR protocols.
//!
//! - [`kinematics`]: UR forward and inverse kinematics, rotation-vector poses;
//! - [`safety`]: the gate, its collision model and the timing of the joint path it accepts;
//! - [`rtde`]: the RTDE protocol (a pure parser) and a blocking client;
//! - [`ur_rtde_sink`]: the control loop behind `robot/ur-rtde`;
//! - [`urscript`]: lexer, parser and interpreter of the URScript subset the simulator runs;
//! - [`ur_sim`]: the controller simulator behind `robot/ur-sim`.
//!
//! The messages this family shares with others (`cellflow/Trajectory`,
//! `cellflow/CheckedTrajectory`, `cellflow/RobotState`) are defined in `cellflow-schemas`.

pub mod cycle_clock;
pub mod kinematics;
pub mod ops;
pub mod rtde;
pub mod safety;
pub mod ur_rtde_sink;
pub mod ur_sim;
pub mod urscript;

#[cfg(test)]
mod test_paths;
#[cfg(test)]
mod test_rng;

use cellflow_api::Registry;

/// Registers this family's operators: `robot/safety`, `robot/ur-rtde`, `robot/ur-sim`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::safety::SafetyOperator>();
    registry.register::<ops::ur_rtde::UrRtdeSink>();
    registry.register::<ops::ur_sim::UrSimOperator>();
}

#[cfg(test)]
mod tests {
    /// `op: robot/NAME` is declared in `operators/robot/src/ops/NAME.rs` (`-` as `_`).
    #[test]
    fn every_operator_lives_in_its_ops_file() {
        let mut registry = cellflow_api::Registry::new();
        super::register(&mut registry);
        assert_eq!(registry.len(), 3);
        for entry in registry.iter() {
            let name = entry.spec.name.strip_prefix("robot/").expect("this family's prefix");
            let expected = format!("operators/robot/src/ops/{}.rs", name.replace('-', "_"));
            assert_eq!(entry.spec.source, expected, "{}", entry.spec.name);
        }
    }
}
