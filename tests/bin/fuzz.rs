//! The long fuzzing run: `cargo run --release -p cellflow-tests --bin fuzz -- TARGET... --seconds N`
//! (`all` for every target, `--list` to name them, `--seed S` to repeat a run). Each target runs
//! for N seconds in a child process of this one, so that what a panic hook cannot catch (an
//! abort, a stack overflow, an allocation failure, a hang) still ends with the input that caused
//! it. Every crash input is minimised and saved as `tests/fuzz_regressions/<target>/<hash>`,
//! which `cargo test -p cellflow-tests --test fuzz` replays from then on. The summary gives the
//! executions per target.

use std::io::{BufRead, BufReader};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicI32, AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use cellflow_tests::fuzz::{self, engine};

/// A worker's address space: a parser that asks for more has a bug (and would take the machine).
const MEMORY_LIMIT: u64 = 4 << 30;
/// One input running longer than this is a hang.
const HANG: Duration = Duration::from_secs(20);

struct Options {
    targets: Vec<String>,
    seconds: f64,
    seed: u64,
}

fn usage() -> String {
    let names: Vec<&str> = fuzz::targets().iter().map(|t| t.name).collect();
    format!("usage: fuzz TARGET...|all [--seconds N] [--seed S] | --list\ntargets: {}", names.join(", "))
}

fn parse(args: &[String]) -> Result<Options, String> {
    let mut options = Options {
        targets: Vec::new(),
        seconds: 60.0,
        seed: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(1, |d| d.as_nanos() as u64),
    };
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().cloned().ok_or_else(|| format!("{name} needs a value\n{}", usage()));
        match arg.as_str() {
            "--seconds" => options.seconds = value("--seconds")?.parse().map_err(|e| format!("--seconds: {e}"))?,
            "--seed" => options.seed = value("--seed")?.parse().map_err(|e| format!("--seed: {e}"))?,
            "all" => options.targets.extend(fuzz::targets().iter().map(|t| t.name.to_string())),
            name if fuzz::target(name).is_some() => options.targets.push(name.to_string()),
            other => return Err(format!("unknown target or option `{other}`\n{}", usage())),
        }
    }
    if options.targets.is_empty() {
        return Err(usage());
    }
    if !(options.seconds.is_finite() && options.seconds > 0.0) {
        return Err("--seconds must be a positive number".into());
    }
    Ok(options)
}

// The input a worker is running, for the abort handler and the hang watchdog.
static CURRENT_PTR: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());
static CURRENT_LEN: AtomicUsize = AtomicUsize::new(0);
static ABORT_FD: AtomicI32 = AtomicI32::new(-1);
static EXECUTIONS: AtomicU64 = AtomicU64::new(0);

/// Writes the current input to the abort file: only async-signal-safe calls.
fn write_current_input() {
    let (fd, ptr, len) =
        (ABORT_FD.load(Ordering::SeqCst), CURRENT_PTR.load(Ordering::SeqCst), CURRENT_LEN.load(Ordering::SeqCst));
    if fd >= 0 && !ptr.is_null() {
        // SAFETY: ptr/len describe the worker's input buffer, which is not touched while the
        // target runs; write(2) is async-signal-safe.
        unsafe { libc::write(fd, ptr as *const libc::c_void, len) };
    }
}

extern "C" fn on_abort(_signal: libc::c_int) {
    write_current_input();
    // SAFETY: _exit is async-signal-safe.
    unsafe { libc::_exit(134) };
}

/// The child: runs one target until `seconds` have passed; prints `crash`, `progress` and
/// `done` lines for the parent.
fn worker(name: &str, seconds: f64, seed: u64, abort_file: &str, regressions: bool) -> ExitCode {
    let target = fuzz::target(name).expect("the parent names a target");
    let file = std::fs::File::create(abort_file).expect("the abort file");
    ABORT_FD.store(std::os::fd::IntoRawFd::into_raw_fd(file), Ordering::SeqCst);
    // SAFETY: plain libc calls with valid arguments; the handler only does async-signal-safe work.
    unsafe {
        let limit = libc::rlimit { rlim_cur: MEMORY_LIMIT, rlim_max: MEMORY_LIMIT };
        libc::setrlimit(libc::RLIMIT_AS, &limit);
        libc::signal(libc::SIGABRT, on_abort as *const () as libc::sighandler_t);
    }
    std::thread::spawn(|| {
        let mut last = (EXECUTIONS.load(Ordering::SeqCst), Instant::now());
        loop {
            std::thread::sleep(Duration::from_millis(500));
            let now = EXECUTIONS.load(Ordering::SeqCst);
            if now != last.0 {
                last = (now, Instant::now());
            } else if last.1.elapsed() > HANG {
                write_current_input();
                eprintln!("hang: one input ran for more than {HANG:?}");
                // SAFETY: ends the process without running destructors the stuck thread holds.
                unsafe { libc::_exit(3) };
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let mut fuzzer = engine::Fuzzer::new(target, seed, regressions);
    let mut current: Vec<u8> = Vec::new();
    let mut pending = fuzzer.initial_inputs();
    pending.reverse();
    let mut last_progress = Instant::now();
    while Instant::now() < deadline {
        let input = pending.pop().unwrap_or_else(|| fuzzer.next_input());
        current.clear();
        current.extend_from_slice(&input);
        CURRENT_LEN.store(current.len(), Ordering::SeqCst);
        CURRENT_PTR.store(current.as_mut_ptr(), Ordering::SeqCst);
        if let Some(crash) = fuzzer.run_one(input) {
            let saved = engine::save_regression(name, &crash.input).expect("the regression folder is writable");
            println!("crash {} {} at {}", saved.display(), crash.message.replace('\n', " "), crash.location);
        }
        EXECUTIONS.fetch_add(1, Ordering::SeqCst);
        if last_progress.elapsed() > Duration::from_secs(10) {
            println!("progress {}", fuzzer.report.executions);
            last_progress = Instant::now();
        }
    }
    let r = &fuzzer.report;
    println!("done {} {} {}", r.executions, r.outcome_kinds, r.corpus);
    ExitCode::SUCCESS
}

#[derive(Default)]
struct Tally {
    executions: u64,
    crashes: Vec<String>,
    restarts: u32,
    seconds: f64,
}

/// Runs `name` in workers until `seconds` have passed, restarting after an abort or a hang.
fn supervise(name: &str, seconds: f64, seed: u64) -> Tally {
    let exe = std::env::current_exe().expect("this program's path");
    let abort_file = std::env::temp_dir().join(format!("cellflow-fuzz-{}-{name}.abort", std::process::id()));
    let started = Instant::now();
    let mut tally = Tally::default();
    let mut seed = seed;
    loop {
        let left = seconds - started.elapsed().as_secs_f64();
        if left <= 0.05 {
            break;
        }
        let mut child = Command::new(&exe)
            .args([
                "--worker",
                name,
                &left.to_string(),
                &seed.to_string(),
                if tally.restarts == 0 { "replay" } else { "fresh" },
            ])
            .arg(&abort_file)
            .stdout(Stdio::piped())
            .spawn()
            .expect("a worker process");
        let mut done = 0;
        let mut progress = 0;
        for line in BufReader::new(child.stdout.take().expect("piped")).lines() {
            let line = line.unwrap_or_default();
            if let Some(rest) = line.strip_prefix("crash ") {
                println!("  {name}: CRASH {rest}");
                tally.crashes.push(rest.to_string());
            } else if let Some(n) = line.strip_prefix("progress ") {
                progress = n.parse().unwrap_or(progress);
            } else if let Some(rest) = line.strip_prefix("done ") {
                done = rest.split(' ').next().and_then(|n| n.parse().ok()).unwrap_or(0);
            }
        }
        let status = child.wait().expect("the worker ends");
        if status.success() {
            tally.executions += done;
            break;
        }
        // The worker died on one input: it is in the abort file.
        tally.executions += progress;
        tally.restarts += 1;
        let input = std::fs::read(&abort_file).unwrap_or_default();
        let saved = engine::save_regression(name, &input).expect("the regression folder is writable");
        let what = if status.code() == Some(3) { "hang" } else { "abort" };
        println!("  {name}: CRASH ({what}, {status}) {} ({} bytes)", saved.display(), input.len());
        tally.crashes.push(format!("{what}: {}", saved.display()));
        seed = seed.wrapping_add(1);
    }
    let _ = std::fs::remove_file(&abort_file);
    tally.seconds = started.elapsed().as_secs_f64();
    tally
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--worker") {
        let [_, name, seconds, seed, replay, abort_file] = &args[..] else {
            eprintln!("--worker TARGET SECONDS SEED replay|fresh ABORT_FILE");
            return ExitCode::FAILURE;
        };
        let (seconds, seed) = (seconds.parse().expect("seconds"), seed.parse().expect("seed"));
        return worker(name, seconds, seed, abort_file, replay == "replay");
    }
    if args.first().map(String::as_str) == Some("--list") {
        for t in fuzz::targets() {
            println!("{:<20} {}", t.name, t.about);
        }
        return ExitCode::SUCCESS;
    }
    let options = match parse(&args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    println!("seed {}, {} s per target", options.seed, options.seconds);
    let mut rows = Vec::new();
    for name in &options.targets {
        println!("{name} ...");
        let tally = supervise(name, options.seconds, options.seed);
        rows.push((name.clone(), tally));
    }
    println!("\n{:<20} {:>8} {:>12} {:>9} {:>8}", "target", "seconds", "executions", "exec/s", "crashes");
    let mut crashes = 0;
    for (name, t) in &rows {
        println!(
            "{:<20} {:>8.1} {:>12} {:>9.0} {:>8}",
            name,
            t.seconds,
            t.executions,
            t.executions as f64 / t.seconds.max(1e-9),
            t.crashes.len()
        );
        crashes += t.crashes.len();
    }
    if crashes > 0 {
        println!("\n{crashes} crash inputs saved under tests/fuzz_regressions/ (each is now a regression test):");
        for (name, t) in &rows {
            for c in &t.crashes {
                println!("  {name}: {c}");
            }
        }
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}
