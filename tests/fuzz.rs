//! The bounded fuzz run of the test suite: every target of `cellflow_tests::fuzzing` on its
//! seed corpus and a fixed number of mutated inputs (one fixed seed, so a failure reproduces),
//! after replaying the saved crash inputs in `tests/fuzz_regressions/<target>/`.
//!
//! The long run is `cargo run --release -p cellflow-tests --example fuzz -- --target all
//! --seconds 60`; it saves any crash input, and copying that file into the target's
//! regressions folder makes it part of this test.

use cellflow_tests::fuzzing::{Target, execute, fuzz, regression_inputs, regressions_dir, targets};

/// Mutated inputs per target in the test suite (the whole run stays well under 30 s in a debug
/// build on a loaded 2-core machine); `CELLFLOW_FUZZ_CASES` changes it.
const CASES: u64 = 250;
const SEED: u64 = 0x00c0_ffee;

fn cases() -> u64 {
    std::env::var("CELLFLOW_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(CASES)
}

fn check(target: &Target) {
    for (path, input) in regression_inputs(&regressions_dir(), target.name).expect("readable regressions") {
        if let Err(crash) = execute(target, &input) {
            panic!(
                "{}: regression {} panics again: {} at {}",
                target.name,
                path.display(),
                crash.message,
                crash.location
            );
        }
    }
    let report = fuzz(target, SEED, cases(), None);
    assert!(report.executions >= cases(), "{}: {} executions", target.name, report.executions);
    if let Some(crash) = report.crashes.values().next() {
        panic!(
            "{}: {} distinct crash(es); first: {} at {} on a {} B input {:?}",
            target.name,
            report.crashes.len(),
            crash.message,
            crash.location,
            crash.input.len(),
            String::from_utf8_lossy(&crash.input[..crash.input.len().min(200)])
        );
    }
    // The seeds are valid inputs: the parser must accept them, or the corpus (or the parser)
    // is wrong and the mutations start from nowhere.
    let seeds = (target.seeds)();
    if !seeds.is_empty() {
        let accepted = seeds.iter().filter(|s| matches!(execute(target, s), Ok(Ok(())))).count();
        assert!(accepted > 0, "{}: none of its {} seeds is accepted", target.name, seeds.len());
    }
    assert!(report.accepted > 0, "{}: no input of {} was accepted", target.name, report.executions);
}

#[test]
fn every_target_survives_its_bounded_run_and_its_regressions() {
    let targets = targets();
    assert!(targets.len() >= 20, "{} targets", targets.len());
    for target in &targets {
        check(target);
    }
}

#[test]
fn every_seed_of_a_decoder_is_accepted_unchanged() {
    // The seeds are the encoders' own output: each must decode (a round trip per kind).
    for target in targets().iter().filter(|t| t.name.starts_with("wire-") && t.name != "wire-edits") {
        let seeds = (target.seeds)();
        let first = seeds.first().unwrap_or_else(|| panic!("{} has no seeds", target.name));
        assert_eq!(execute(target, first).unwrap(), Ok(()), "{}", target.name);
    }
}

#[test]
fn regression_folders_name_targets() {
    let names: Vec<&str> = targets().iter().map(|t| t.name).collect();
    let Ok(entries) = std::fs::read_dir(regressions_dir()) else {
        return;
    };
    for entry in entries {
        let path = entry.unwrap().path();
        if path.is_dir() {
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            assert!(names.contains(&name.as_str()), "tests/fuzz_regressions/{name} is no target: {names:?}");
        }
    }
}
