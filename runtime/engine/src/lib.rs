//! The cellflow engine: graph files in, running graphs out.
//!
//! - [`model`]: the checked graph ([`model::Graph`]) that everything downstream consumes;
//! - `loader`: YAML graph files → [`model::Graph`], reporting every problem with file, line,
//!   column and hint ([`diagnostic::Diagnostic`]);
//! - `executor`: runs a [`model::Graph`] in-process, a thread per node, bounded channels of
//!   shared buffers between them.
//! - `shm`: edges between OS processes on iceoryx2 shared memory (loaned samples, read in place);
//! - `partition` and `group_process`: a graph's `process:` groups, each group's share of the
//!   graph with shared-memory bridges on the crossing edges, and the life of one group process;
//! - `supervisor`: starts, watches, restarts and stops the group processes;
//! - [`schema`]: a JSON Schema of the graph file format, from a registry, for editors.
//!
//! **Architecture invariant:** only this crate parses graph YAML, and no operator crate
//! depends on it.

pub mod diagnostic;
pub mod executor;
pub mod group_process;
pub mod loader;
pub mod model;
pub mod overrides;
pub mod partition;
pub mod render;
pub mod schema;
pub mod shm;
pub mod stop_signal;
pub mod supervisor;
