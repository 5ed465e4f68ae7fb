//! Tool-use manipulation of thesis chapter 5 (§5.2.3–§5.2.4): from affordance-labelled point
//! clouds to the key geometric elements, the pre-contact pose and the task-aware trajectory.
//!
//! A key design decision: every algorithm is a plain function or type over nalgebra values
//! ([`geometry::ObjectElements::extract`], [`trajectory::straight`], ...), usable and testable
//! without the runtime; the operators in [`ops`] are thin wrappers that map ports and parameters
//! to calls. Positions are metres, angles radians unless a name says `_deg`, quaternions are unit.
//!
//! - [`geometry`]: key geometric elements (eqs. 5.26–5.35), per object or for a labelled cloud of
//!   a tool and a part, and their `cellflow/GeometricElements` wire form;
//! - [`contact`]: pre-contact poses (Fig. 5.4);
//! - [`trajectory`]: Algorithms 1 and 2, approach and retreat, the grasp offset;
//! - [`task`]: one motion end to end (contact, approach, movement, retreat);
//! - [`evaluation`]: a seeded sensor-like evaluation set of the four thesis tasks, scored per
//!   stage (grasp, contact, operate).
//!
//! The messages this family shares with others (`cellflow/GeometricElements`,
//! `cellflow/Trajectory`) are defined in `cellflow-schemas`.

pub mod contact;
pub mod evaluation;
pub mod geometry;
pub mod ops;
pub mod task;
pub mod trajectory;

use cellflow_api::Registry;

/// Registers this family's operators: `manipulation/geometry`, `manipulation/contact-pose`,
/// `manipulation/trajectory`.
pub fn register(registry: &mut Registry) {
    registry.register::<ops::geometry::GeometryOperator>();
    registry.register::<ops::contact_pose::ContactPoseOperator>();
    registry.register::<ops::trajectory::TrajectoryOperator>();
}

#[cfg(test)]
mod tests {
    /// `op: manipulation/NAME` is declared in `operators/manipulation/src/ops/NAME.rs` (`-` as `_`).
    #[test]
    fn every_operator_lives_in_its_ops_file() {
        let mut registry = cellflow_api::Registry::new();
        super::register(&mut registry);
        assert_eq!(registry.len(), 3);
        for entry in registry.iter() {
            let name = entry.spec.name.strip_prefix("manipulation/").expect("this family's prefix");
            let expected = format!("operators/manipulation/src/ops/{}.rs", name.replace('-', "_"));
            assert_eq!(entry.spec.source, expected, "{}", entry.spec.name);
        }
    }
}
