//! Fuzz targets for every parser that reads bytes from outside: graph files, messages, RTDE
//! packets, PLY, TUM and PNG files. Each target takes arbitrary bytes, turns them into its input
//! (raw, or through `arbitrary` into a structured document that is then written out, so that
//! mutations of the bytes become mutations of a document), and runs the parser and what a
//! consumer does with its result. A panic is the bug: bad input must be an error.
//!
//! Two ways to run them, sharing the engine ([`engine`]):
//! - `cargo test -p cellflow-tests --test fuzz`: a bounded number of cases per target from a
//!   fixed seed, after every saved regression input (`tests/fuzz_regressions/<target>/<hash>`);
//! - `cargo run --release -p cellflow-tests --bin fuzz -- TARGET|all --seconds N`: a long run in
//!   a child process (so an abort, a stack overflow or a hang is caught too), reporting
//!   executions per target and saving each crash input as a regression file.

pub mod engine;
mod graph_loader;
mod messages;
mod ply;
mod png;
mod rtde;
mod structured_payloads;
mod tum;

/// One fuzz target.
pub struct Target {
    pub name: &'static str,
    /// What it feeds and what it checks besides "no panic".
    pub about: &'static str,
    /// Valid inputs to start mutating from.
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// Tokens worth inserting (keywords, field names).
    pub dictionary: &'static [&'static str],
    /// Runs one input; returns the kind of outcome (`ok` or the error it was refused with).
    /// Panics on a bug.
    pub run: fn(&[u8]) -> String,
}

/// Every target, in the order the long run takes them.
pub fn targets() -> Vec<&'static Target> {
    vec![
        &graph_loader::TARGET,
        &messages::TARGET,
        &structured_payloads::TARGET,
        &rtde::TARGET,
        &ply::TARGET,
        &tum::TARGET,
        &png::TARGET,
    ]
}

pub fn target(name: &str) -> Option<&'static Target> {
    targets().into_iter().find(|t| t.name == name)
}
