//! The fuzzing engine: a seeded generator, mutations of a corpus, and crash capture.
//!
//! There is no coverage feedback on the stable toolchain, so the engine uses the next best
//! signal a target can give cheaply: the *kind* of outcome (`ok`, or the error variant it was
//! refused with). An input that produced a kind not seen before joins the corpus, so inputs that
//! got past a check are mutated further. Every choice comes from one `u64` seed, so a run with
//! the same seed and case count tries the same inputs in the same order.

use std::collections::HashSet;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, Once};

use super::Target;

/// A small, fast, seeded generator (SplitMix64): deterministic across machines.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    pub fn byte(&mut self) -> u8 {
        self.next_u64() as u8
    }

    /// Lengths skewed towards short: most inputs are small, a few are long.
    pub fn length(&mut self, max: usize) -> usize {
        let cap = [8, 64, 512, max][self.below(4)].min(max);
        self.below(cap + 1)
    }
}

/// FNV-1a, 64 bits: the name of a saved input (its content decides it, so a crash found twice is
/// saved once).
pub fn content_hash(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The seed a target's bounded run starts from: fixed, from its name.
pub fn seed_of(name: &str) -> u64 {
    u64::from_str_radix(&content_hash(name.as_bytes()), 16).expect("hex")
}

/// Where a target's saved crash inputs live (committed: each is a regression test).
pub fn regression_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz_regressions").join(target)
}

/// The inputs saved for `target`, sorted by name.
pub fn regression_inputs(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let Ok(entries) = std::fs::read_dir(regression_dir(target)) else { return Vec::new() };
    let mut inputs: Vec<(PathBuf, Vec<u8>)> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.extension().is_none())
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, bytes)
        })
        .collect();
    inputs.sort();
    inputs
}

/// A panic caught while a target ran one input.
#[derive(Clone, Debug)]
pub struct Crash {
    /// The panic message and where it was raised.
    pub message: String,
    pub location: String,
    pub input: Vec<u8>,
}

thread_local! {
    static CATCHING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}
static LAST_PANIC: Mutex<Option<(String, String)>> = Mutex::new(None);
static HOOK: Once = Once::new();

/// Installs (once) a panic hook that records, instead of printing, panics raised while a target
/// runs on this thread; every other panic goes to the hook that was there before.
fn install_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if CATCHING.with(|c| c.get()) {
                let message = info
                    .payload()
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| info.payload().downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a panic without a message".into());
                let location = info.location().map(|l| l.to_string()).unwrap_or_default();
                *LAST_PANIC.lock().unwrap_or_else(|p| p.into_inner()) = Some((message, location));
            } else {
                previous(info);
            }
        }));
    });
}

/// Runs `target` on `input` once: the kind of its outcome, or the panic it raised.
pub fn execute(target: &Target, input: &[u8]) -> Result<String, Crash> {
    install_hook();
    CATCHING.with(|c| c.set(true));
    let result = catch_unwind(AssertUnwindSafe(|| (target.run)(input)));
    CATCHING.with(|c| c.set(false));
    result.map_err(|_| {
        let (message, location) = LAST_PANIC
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
            .unwrap_or_else(|| ("a panic without a message".into(), String::new()));
        Crash { message, location, input: input.to_vec() }
    })
}

/// Shrinks a crashing input while it still panics at the same place (a bounded greedy pass:
/// remove chunks, halving their size).
pub fn minimise(target: &Target, crash: &Crash) -> Crash {
    let mut best = crash.clone();
    let mut chunk = best.input.len().max(1).next_power_of_two();
    let mut budget = 4000;
    while chunk >= 1 && budget > 0 {
        let mut at = 0;
        while at < best.input.len() && budget > 0 {
            let mut candidate = best.input.clone();
            candidate.drain(at..(at + chunk).min(candidate.len()));
            budget -= 1;
            match execute(target, &candidate) {
                Err(c) if c.location == crash.location => best = c,
                _ => at += chunk,
            }
        }
        chunk /= 2;
    }
    best
}

/// Values that sit on the edges parsers get wrong.
const INTERESTING: [u64; 12] =
    [0, 1, 0x7f, 0x80, 0xff, 0x7fff, 0x8000, 0xffff, 0x7fff_ffff, 0xffff_ffff, 0x7fff_ffff_ffff_ffff, u64::MAX];

/// One mutation of `input`, with `corpus` for splices and the target's dictionary for tokens.
fn mutate_once(rng: &mut Rng, input: &mut Vec<u8>, corpus: &[Vec<u8>], dictionary: &[&str], max_len: usize) {
    let len = input.len();
    match rng.below(11) {
        // Flip a bit.
        0 if len > 0 => {
            let at = rng.below(len);
            input[at] ^= 1 << rng.below(8);
        }
        // Replace a byte.
        1 if len > 0 => {
            let at = rng.below(len);
            input[at] = rng.byte();
        }
        // An interesting number, 1 to 8 bytes, either byte order.
        2 if len > 0 => {
            let width = [1, 2, 4, 8][rng.below(4)];
            let value = INTERESTING[rng.below(INTERESTING.len())];
            let bytes = if rng.below(2) == 0 { value.to_le_bytes() } else { value.to_be_bytes() };
            let bytes = if rng.below(2) == 0 { &bytes[..width] } else { &bytes[8 - width..] };
            let at = rng.below(len);
            for (i, b) in bytes.iter().enumerate() {
                if let Some(slot) = input.get_mut(at + i) {
                    *slot = *b;
                }
            }
        }
        // Insert random bytes.
        3 => {
            let at = rng.below(len + 1);
            let n = 1 + rng.below(16);
            let bytes: Vec<u8> = (0..n).map(|_| rng.byte()).collect();
            input.splice(at..at, bytes);
        }
        // Delete a range.
        4 if len > 0 => {
            let at = rng.below(len);
            let n = 1 + rng.below((len - at).min(64));
            input.drain(at..at + n);
        }
        // Duplicate a range in place (repeated structure: nesting, lists).
        5 if len > 0 => {
            let at = rng.below(len);
            let n = 1 + rng.below((len - at).min(64));
            let copy = input[at..at + n].to_vec();
            let to = rng.below(input.len() + 1);
            input.splice(to..to, copy);
        }
        // Splice in a piece of another corpus entry.
        6 if !corpus.is_empty() => {
            let other = &corpus[rng.below(corpus.len())];
            if !other.is_empty() {
                let from = rng.below(other.len());
                let n = 1 + rng.below((other.len() - from).min(256));
                let at = rng.below(len + 1);
                input.splice(at..at, other[from..from + n].iter().copied());
            }
        }
        // Insert or overwrite with a dictionary token.
        7 | 8 if !dictionary.is_empty() => {
            let token = dictionary[rng.below(dictionary.len())].as_bytes();
            let at = rng.below(len + 1);
            if rng.below(2) == 0 || at + token.len() > len {
                input.splice(at..at, token.iter().copied());
            } else {
                input[at..at + token.len()].copy_from_slice(token);
            }
        }
        // Truncate.
        9 if len > 0 => input.truncate(rng.below(len)),
        // Swap two bytes.
        _ if len > 1 => {
            let (a, b) = (rng.below(len), rng.below(len));
            input.swap(a, b);
        }
        _ => input.push(rng.byte()),
    }
    input.truncate(max_len);
}

/// The most bytes an input may have: parsers are fed small documents, and a long input only
/// slows the search down.
pub const MAX_INPUT: usize = 16 * 1024;

/// What a run found.
#[derive(Debug, Default)]
pub struct RunReport {
    pub executions: u64,
    /// Distinct crashes (by panic location), minimised.
    pub crashes: Vec<Crash>,
    /// Outcome kinds seen (`ok`, error variants).
    pub outcome_kinds: usize,
    pub corpus: usize,
}

/// The search state of one target.
pub struct Fuzzer<'t> {
    target: &'t Target,
    rng: Rng,
    corpus: Vec<Vec<u8>>,
    seen: HashSet<String>,
    crash_locations: HashSet<String>,
    pub report: RunReport,
}

impl<'t> Fuzzer<'t> {
    /// Starts from the target's seeds and, with `regressions`, its saved regression inputs (a
    /// seed that crashes is reported as the first crash). A long run restarted after an abort
    /// leaves the saved inputs out: the one that aborted it is among them.
    pub fn new(target: &'t Target, seed: u64, regressions: bool) -> Fuzzer<'t> {
        let mut corpus = (target.seeds)();
        if regressions {
            corpus.extend(regression_inputs(target.name).into_iter().map(|(_, b)| b));
        }
        Fuzzer {
            target,
            rng: Rng::new(seed),
            corpus,
            seen: HashSet::new(),
            crash_locations: HashSet::new(),
            report: RunReport::default(),
        }
    }

    /// The next input to try: a mutation of a corpus entry (mostly), or fresh random bytes.
    pub fn next_input(&mut self) -> Vec<u8> {
        if self.corpus.is_empty() || self.rng.below(16) == 0 {
            let n = self.rng.length(4096);
            return (0..n).map(|_| self.rng.byte()).collect();
        }
        let mut input = self.corpus[self.rng.below(self.corpus.len())].clone();
        let rounds = 1 + self.rng.below(4) + if self.rng.below(4) == 0 { self.rng.below(16) } else { 0 };
        for _ in 0..rounds {
            mutate_once(&mut self.rng, &mut input, &self.corpus, self.target.dictionary, MAX_INPUT);
        }
        input
    }

    /// Runs one input; a crash not seen before (by location) is minimised and kept.
    pub fn run_one(&mut self, input: Vec<u8>) -> Option<&Crash> {
        self.report.executions += 1;
        match execute(self.target, &input) {
            Ok(kind) => {
                if self.seen.insert(kind) {
                    self.report.outcome_kinds = self.seen.len();
                    if self.corpus.len() < 4096 {
                        self.corpus.push(input);
                        self.report.corpus = self.corpus.len();
                    }
                }
                None
            }
            Err(crash) => {
                if !self.crash_locations.insert(crash.location.clone()) {
                    return None;
                }
                let small = minimise(self.target, &crash);
                self.report.crashes.push(small);
                self.report.crashes.last()
            }
        }
    }

    /// The inputs a run starts with: the seeds and the saved regression inputs.
    pub fn initial_inputs(&self) -> Vec<Vec<u8>> {
        self.corpus.clone()
    }

    /// The seeds and saved inputs first, then mutations, `cases` executions in all.
    pub fn run_cases(&mut self, cases: u64) {
        for input in self.initial_inputs() {
            self.run_one(input);
        }
        while self.report.executions < cases {
            let input = self.next_input();
            self.run_one(input);
        }
        self.report.corpus = self.corpus.len();
    }
}

/// Saves `input` as a regression test of `target`; returns its path.
pub fn save_regression(target: &str, input: &[u8]) -> std::io::Result<PathBuf> {
    let dir = regression_dir(target);
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(content_hash(input));
    std::fs::write(&path, input)?;
    Ok(path)
}

/// The outcome kind of an error: its variant name (the `Debug` text up to the first brace or
/// parenthesis), so that `Malformed { line: 3, .. }` and `Malformed { line: 4, .. }` are one kind.
pub fn kind_of(error: &dyn std::fmt::Debug) -> String {
    let text = format!("{error:?}");
    let end = text.find([' ', '(', '{']).unwrap_or(text.len());
    text[..end].to_string()
}

/// An input as text for a message: printable ASCII as is, other bytes escaped.
pub fn printable(bytes: &[u8]) -> String {
    bytes.escape_ascii().to_string()
}
