//! Bounded fuzzing of every target (`tests/fuzz/`): each saved regression input, then a fixed
//! number of generated cases from a seed fixed by the target's name, so a run is the same on
//! every machine. A crash fails the test with the input (escaped) and a copy of it under
//! Cargo's temp folder; the long run (`cargo run --release -p cellflow-tests --bin fuzz -- TARGET
//! --seconds N`) is where new inputs are searched for and saved as regression files.

use cellflow_tests::fuzz::{self, engine};

/// Cases per target: about a second each in an optimised build, a few seconds unoptimised.
const CASES: u64 = 3_000;

fn check(name: &str) {
    let target = fuzz::target(name).unwrap_or_else(|| panic!("no fuzz target {name}"));
    for (path, input) in engine::regression_inputs(name) {
        if let Err(crash) = engine::execute(target, &input) {
            panic!("{}: panics again: {} at {}", path.display(), crash.message, crash.location);
        }
    }
    let mut fuzzer = engine::Fuzzer::new(target, engine::seed_of(name), true);
    fuzzer.run_cases(CASES);
    let report = &fuzzer.report;
    eprintln!(
        "{name}: {} executions, {} outcome kinds, corpus {}, {} crashes",
        report.executions,
        report.outcome_kinds,
        report.corpus,
        report.crashes.len()
    );
    if !report.crashes.is_empty() {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz").join(name);
        std::fs::create_dir_all(&dir).expect("a folder for crash inputs");
        let lines: Vec<String> = report
            .crashes
            .iter()
            .map(|c| {
                let path = dir.join(engine::content_hash(&c.input));
                std::fs::write(&path, &c.input).expect("a crash input file");
                format!(
                    "  {} at {}\n    input ({}): {}",
                    c.message,
                    c.location,
                    path.display(),
                    engine::printable(&c.input)
                )
            })
            .collect();
        panic!("{name}: {} crashes:\n{}", report.crashes.len(), lines.join("\n"));
    }
    // A target whose every input ends the same way is not reaching its parser's checks.
    assert!(report.outcome_kinds > 2, "{name}: only {} kinds of outcome", report.outcome_kinds);
}

#[test]
fn every_target_is_tested_here() {
    let names: Vec<&str> = fuzz::targets().iter().map(|t| t.name).collect();
    assert_eq!(
        names,
        ["graph_loader", "messages", "structured_payloads", "rtde_protocol", "ply", "tum", "png"],
        "a new target needs its test below"
    );
}

#[test]
fn graph_loader() {
    check("graph_loader");
}

#[test]
fn messages() {
    check("messages");
}

#[test]
fn structured_payloads() {
    check("structured_payloads");
}

#[test]
fn rtde_protocol() {
    check("rtde_protocol");
}

#[test]
fn ply() {
    check("ply");
}

#[test]
fn tum() {
    check("tum");
}

#[test]
fn png() {
    check("png");
}

/// The engine itself: the same seed tries the same inputs.
#[test]
fn a_seed_decides_every_input() {
    let target = fuzz::target("rtde_protocol").unwrap();
    let inputs = |seed| {
        let mut f = engine::Fuzzer::new(target, seed, false);
        (0..200).map(|_| f.next_input()).collect::<Vec<_>>()
    };
    assert_eq!(inputs(7), inputs(7));
    assert_ne!(inputs(7), inputs(8));
}
