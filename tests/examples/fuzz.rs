//! The long fuzz run: every target (or one) for a time, with executions and crashes per target.
//!
//! ```text
//! cargo run --release -p cellflow-tests --example fuzz -- --target all --seconds 60
//!     [--seed N] [--crashes DIR] [--list]
//! cargo run --release -p cellflow-tests --example fuzz -- --target NAME --replay FILE
//! ```
//!
//! `--replay` runs one target on one input and prints what it did (to reproduce a crash).
//!
//! Crash inputs are saved to `DIR/<target>/crash-<hash>.bin` (default `target/fuzz-crashes`).
//! To keep one as a regression test, copy it to `tests/fuzz_regressions/<target>/` (give it a
//! name that says what it breaks); `cargo test -p cellflow-tests --test fuzz` replays it.
//! Exits with status 1 when a crash was found.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use cellflow_tests::fuzzing::{execute, fuzz, save_crashes, targets};

struct Args {
    target: String,
    seconds: f64,
    seed: u64,
    crashes: PathBuf,
    list: bool,
    replay: Option<PathBuf>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        target: "all".into(),
        seconds: 60.0,
        seed: 1,
        crashes: cellflow_tests::repo_root().join("target").join("fuzz-crashes"),
        list: false,
        replay: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--target" => args.target = value()?,
            "--seconds" => args.seconds = value()?.parse().map_err(|e| format!("--seconds: {e}"))?,
            "--seed" => args.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--crashes" => args.crashes = PathBuf::from(value()?),
            "--list" => args.list = true,
            "--replay" => args.replay = Some(PathBuf::from(value()?)),
            "-h" | "--help" => {
                return Err("usage: fuzz [--target NAME|all] [--seconds N] [--seed N] [--crashes DIR] [--list]".into());
            }
            other => return Err(format!("unknown argument {other}; see --help")),
        }
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(format!("--seconds {} is not a positive number", args.seconds));
    }
    Ok(args)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(args) => args,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let all = targets();
    if args.list {
        for t in &all {
            println!("{:<18} {}", t.name, t.what);
        }
        return ExitCode::SUCCESS;
    }
    let chosen: Vec<_> = all.iter().filter(|t| args.target == "all" || t.name == args.target).collect();
    if let Some(file) = &args.replay {
        let [target] = chosen[..] else {
            eprintln!("--replay needs one --target");
            return ExitCode::from(2);
        };
        let input = match std::fs::read(file) {
            Ok(input) => input,
            Err(e) => {
                eprintln!("{}: {e}", file.display());
                return ExitCode::from(2);
            }
        };
        let started = std::time::Instant::now();
        let outcome = execute(target, &input);
        let took = started.elapsed().as_secs_f64() * 1e3;
        return match outcome {
            Ok(Ok(())) => {
                println!("{}: accepted in {took:.1} ms", target.name);
                ExitCode::SUCCESS
            }
            Ok(Err(e)) => {
                println!("{}: refused in {took:.1} ms: {e}", target.name);
                ExitCode::SUCCESS
            }
            Err(crash) => {
                println!("{}: PANIC at {}: {}", target.name, crash.location, crash.message);
                ExitCode::from(1)
            }
        };
    }
    if chosen.is_empty() {
        let names: Vec<&str> = all.iter().map(|t| t.name).collect();
        eprintln!("no target {}; targets: all, {}", args.target, names.join(", "));
        return ExitCode::from(2);
    }
    println!("| target | executions | exec/s | accepted | rejected | crashes | slowest exec |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let mut crashed = false;
    let mut saved = Vec::new();
    for target in chosen {
        let report = fuzz(target, args.seed, u64::MAX, Some(Duration::from_secs_f64(args.seconds)));
        let secs = report.elapsed.as_secs_f64();
        println!(
            "| {} | {} | {:.0} | {} | {} | {} | {:.1} ms ({} B) |",
            target.name,
            report.executions,
            report.executions as f64 / secs.max(1e-9),
            report.accepted,
            report.rejected,
            report.crashes.len(),
            report.slowest.as_secs_f64() * 1e3,
            report.slowest_len
        );
        for crash in report.crashes.values() {
            eprintln!("  {}: panic at {}: {}", target.name, crash.location, crash.message);
        }
        match save_crashes(&report, target.name, &args.crashes) {
            Ok(files) => saved.extend(files.into_iter().map(|f| (target.name, f))),
            Err(e) => eprintln!("  {}: cannot save crash inputs under {}: {e}", target.name, args.crashes.display()),
        }
        crashed |= !report.crashes.is_empty();
    }
    if !saved.is_empty() {
        eprintln!("\ncrash inputs saved; to keep one as a regression test:");
        for (target, file) in &saved {
            eprintln!("  cp {} tests/fuzz_regressions/{target}/", file.display());
        }
        eprintln!("then fix the panic; `cargo test -p cellflow-tests --test fuzz` replays every saved input");
    }
    if crashed { ExitCode::from(1) } else { ExitCode::SUCCESS }
}
