//! The fuzzing harness: a seeded xorshift generator, byte-buffer mutations over a seed corpus,
//! panic capture and the bookkeeping of one run (executions, accepted inputs, crashes).
//!
//! A key design decision: the harness is plain stable Rust, without coverage feedback. The
//! seed corpus (valid encodings written by the project's own encoders and writers) carries the
//! inputs deep into each parser; mutations then break lengths, counts and structure near those
//! valid inputs. A target is a function from bytes to `Ok` (accepted) or `Err` (a typed error,
//! shown as text); anything else — a panic, an arithmetic overflow in a debug build — is a
//! crash, saved with the input that caused it.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Once;
use std::time::{Duration, Instant};

/// xorshift64* (Marsaglia's xorshift with a multiplicative output step): fast, seedable and
/// good enough to pick mutations; the stream depends on the seed only.
#[derive(Clone, Debug)]
pub struct Xorshift64 {
    state: u64,
}

impl Xorshift64 {
    pub fn new(seed: u64) -> Xorshift64 {
        // A zero state would stay zero; mix the seed first (splitmix64 step).
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        Xorshift64 { state: (z ^ (z >> 31)) | 1 }
    }

    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    pub fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
}

/// One fuzz target: a parser or decoder of the project and the inputs it starts from.
pub struct Target {
    pub name: &'static str,
    /// What is fuzzed, for the report.
    pub what: &'static str,
    /// Inputs are never grown beyond this many bytes (a bound on each execution's work).
    pub max_len: usize,
    /// Valid (and a few interesting invalid) inputs that mutation starts from.
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// Runs the code under test on one input: `Ok` when it accepted the input, `Err` with the
    /// typed error's text when it refused it. It must never panic.
    pub run: fn(&[u8]) -> Result<(), String>,
}

/// A panic caught while running a target: its message and where it was raised.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Crash {
    pub message: String,
    pub location: String,
    pub input: Vec<u8>,
}

impl Crash {
    /// A short stable name for the input, for its file in a crash folder.
    pub fn file_name(&self) -> String {
        format!("crash-{:016x}.bin", fnv1a(&self.input))
    }
}

/// What one run of a target did.
#[derive(Clone, Debug, Default)]
pub struct Report {
    pub executions: u64,
    pub accepted: u64,
    pub rejected: u64,
    /// Distinct crashes by location (the first input found for each).
    pub crashes: BTreeMap<String, Crash>,
    /// The slowest execution and its input size.
    pub slowest: Duration,
    pub slowest_len: usize,
    pub elapsed: Duration,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

thread_local! {
    static LAST_PANIC: RefCell<Option<(String, String)>> = const { RefCell::new(None) };
    static CAPTURING: RefCell<bool> = const { RefCell::new(false) };
}

/// Installs (once) a panic hook that records the panic of a capturing thread instead of
/// printing it; other threads' panics are printed as before.
fn install_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if CAPTURING.with(|c| *c.borrow()) {
                let message = if let Some(s) = info.payload().downcast_ref::<&str>() {
                    (*s).to_string()
                } else if let Some(s) = info.payload().downcast_ref::<String>() {
                    s.clone()
                } else {
                    "non-string panic payload".to_string()
                };
                let location = info.location().map_or("unknown".into(), |l| format!("{}:{}", l.file(), l.line()));
                LAST_PANIC.with(|p| *p.borrow_mut() = Some((message, location)));
            } else {
                previous(info);
            }
        }));
    });
}

/// Runs `target` on `input`; a panic becomes a [`Crash`].
pub fn execute(target: &Target, input: &[u8]) -> Result<Result<(), String>, Crash> {
    install_hook();
    // A panic that the code under test catches itself (the MCAP reader guards a dependency's
    // parser so) passes the hook too; only one that reaches here is a crash.
    LAST_PANIC.with(|p| p.borrow_mut().take());
    CAPTURING.with(|c| *c.borrow_mut() = true);
    let outcome = panic::catch_unwind(AssertUnwindSafe(|| (target.run)(input)));
    CAPTURING.with(|c| *c.borrow_mut() = false);
    outcome.map_err(|_| {
        let (message, location) =
            LAST_PANIC.with(|p| p.borrow_mut().take()).unwrap_or_else(|| ("panic".into(), "unknown".into()));
        Crash { message, location, input: input.to_vec() }
    })
}

/// Values that sit on the edges of lengths and counts.
const INTERESTING: [u64; 14] =
    [0, 1, 2, 7, 8, 16, 0x7f, 0x80, 0xff, 0xffff, 0x7fff_ffff, 0xffff_ffff, i64::MAX as u64, u64::MAX];

/// Byte mutations near the corpus: each input is a corpus entry (or random bytes) changed by a
/// few random edits, kept within `max_len`.
pub struct Mutator {
    rng: Xorshift64,
    corpus: Vec<Vec<u8>>,
    max_len: usize,
}

impl Mutator {
    pub fn new(seed: u64, corpus: Vec<Vec<u8>>, max_len: usize) -> Mutator {
        Mutator { rng: Xorshift64::new(seed), corpus, max_len }
    }

    /// The next input to try.
    pub fn next_input(&mut self) -> Vec<u8> {
        let rng = &mut self.rng;
        let mut data = if self.corpus.is_empty() || rng.chance(16) {
            let len = rng.below(self.max_len.min(256) + 1);
            (0..len).map(|_| rng.next_u64() as u8).collect()
        } else {
            self.corpus[rng.below(self.corpus.len())].clone()
        };
        // Each seed also runs unchanged now and then.
        if rng.chance(32) {
            data.truncate(self.max_len);
            return data;
        }
        let edits = 1 + rng.below(8);
        for _ in 0..edits {
            self.mutate(&mut data);
        }
        data.truncate(self.max_len);
        data
    }

    fn mutate(&mut self, data: &mut Vec<u8>) {
        let rng = &mut self.rng;
        let len = data.len();
        match rng.below(11) {
            // Flip one bit.
            0 if len > 0 => {
                let at = rng.below(len);
                data[at] ^= 1 << rng.below(8);
            }
            // A random byte.
            1 if len > 0 => {
                let at = rng.below(len);
                data[at] = rng.next_u64() as u8;
            }
            // An interesting little- or big-endian integer of 1, 2, 4 or 8 bytes.
            2 if len > 0 => {
                let width = [1usize, 2, 4, 8][rng.below(4)].min(len);
                let at = rng.below(len - width + 1);
                let mut value = INTERESTING[rng.below(INTERESTING.len())];
                if rng.chance(4) {
                    value = value.wrapping_add(len as u64).wrapping_sub(rng.below(3) as u64);
                }
                let bytes = if rng.chance(2) { value.to_le_bytes() } else { value.to_be_bytes() };
                let bytes = if bytes[0] == 0 && bytes[7] != 0 { &bytes[8 - width..] } else { &bytes[..width] };
                data[at..at + width].copy_from_slice(bytes);
            }
            // Add or subtract a small number from a byte (a length off by a few).
            3 if len > 0 => {
                let at = rng.below(len);
                let delta = (rng.below(33) as i16 - 16) as u8;
                data[at] = data[at].wrapping_add(delta);
            }
            // Delete a range.
            4 if len > 0 => {
                let at = rng.below(len);
                let n = 1 + rng.below((len - at).min(64));
                data.drain(at..at + n);
            }
            // Insert random bytes.
            5 => {
                let at = rng.below(len + 1);
                let n = 1 + rng.below(16);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                data.splice(at..at, bytes);
            }
            // Duplicate a range in place (repeated records, nested structure).
            6 if len > 0 => {
                let at = rng.below(len);
                let n = 1 + rng.below((len - at).min(128));
                let copy = data[at..at + n].to_vec();
                let to = rng.below(data.len() + 1);
                data.splice(to..to, copy);
            }
            // Truncate.
            7 if len > 0 => {
                data.truncate(rng.below(len));
            }
            // Splice with another corpus entry.
            8 if !self.corpus.is_empty() => {
                let other = &self.corpus[rng.below(self.corpus.len())];
                if !other.is_empty() {
                    let from = rng.below(other.len());
                    let n = 1 + rng.below((other.len() - from).min(256));
                    let at = rng.below(len + 1);
                    let end = (at + rng.below(n + 1)).min(len);
                    data.splice(at..end, other[from..from + n].iter().copied());
                }
            }
            // Swap two lines of text (reorders YAML keys, script statements, PLY header lines).
            9 => {
                let lines: Vec<&[u8]> = data.split(|&b| b == b'\n').collect();
                if lines.len() > 2 {
                    let (a, b) = (rng.below(lines.len()), rng.below(lines.len()));
                    let mut lines: Vec<Vec<u8>> = lines.iter().map(|l| l.to_vec()).collect();
                    lines.swap(a, b);
                    *data = lines.join(&b'\n');
                }
            }
            // An ASCII digit string or a structural character, for text formats.
            _ => {
                let at = rng.below(len + 1);
                let tokens: [&[u8]; 12] =
                    [b"-1", b"0", b"4294967296", b"1e308", b"nan", b"[", b"]", b":", b"\n", b" ", b"\"", b"&a *a"];
                let token = tokens[rng.below(tokens.len())];
                let end = if rng.chance(2) { at } else { (at + token.len()).min(len) };
                data.splice(at..end, token.iter().copied());
            }
        }
    }
}

/// Runs `target` on every seed, then on mutated inputs until `cases` inputs ran in all or
/// `deadline` passed, whichever comes first (`None`: only `cases` counts).
pub fn fuzz(target: &Target, seed: u64, cases: u64, deadline: Option<Duration>) -> Report {
    let started = Instant::now();
    let seeds = (target.seeds)();
    let mut report = Report::default();
    let record = |report: &mut Report, input: &[u8]| {
        let t0 = Instant::now();
        match execute(target, input) {
            Ok(Ok(())) => report.accepted += 1,
            Ok(Err(_)) => report.rejected += 1,
            Err(crash) => {
                report.crashes.entry(crash.location.clone()).or_insert(crash);
            }
        }
        let took = t0.elapsed();
        if took > report.slowest {
            report.slowest = took;
            report.slowest_len = input.len();
        }
        report.executions += 1;
    };
    for input in &seeds {
        record(&mut report, input);
    }
    let mut mutator = Mutator::new(seed ^ fnv1a(target.name.as_bytes()), seeds, target.max_len);
    while report.executions < cases && deadline.is_none_or(|d| started.elapsed() < d) {
        let input = mutator.next_input();
        record(&mut report, &input);
    }
    report.elapsed = started.elapsed();
    report
}

/// Saves each crash's input under `folder/<target>/`; returns the files written.
pub fn save_crashes(report: &Report, target: &str, folder: &Path) -> std::io::Result<Vec<PathBuf>> {
    let dir = folder.join(target);
    let mut written = Vec::new();
    for crash in report.crashes.values() {
        std::fs::create_dir_all(&dir)?;
        let path = dir.join(crash.file_name());
        std::fs::write(&path, &crash.input)?;
        written.push(path);
    }
    Ok(written)
}

/// The regression inputs saved for `target` (files in `folder/<target>/`, sorted by name).
pub fn regression_inputs(folder: &Path, target: &str) -> std::io::Result<Vec<(PathBuf, Vec<u8>)>> {
    let dir = folder.join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Ok(Vec::new());
    };
    let mut files = Vec::new();
    for entry in entries {
        let path = entry?.path();
        if path.is_file() && path.file_name().is_some_and(|n| !n.to_string_lossy().starts_with('.')) {
            let bytes = std::fs::read(&path)?;
            files.push((path, bytes));
        }
    }
    files.sort();
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_is_deterministic_and_spreads() {
        let (mut a, mut b) = (Xorshift64::new(7), Xorshift64::new(7));
        let xs: Vec<u64> = (0..100).map(|_| a.next_u64()).collect();
        assert_eq!(xs, (0..100).map(|_| b.next_u64()).collect::<Vec<_>>());
        let mut counts = [0usize; 8];
        let mut r = Xorshift64::new(0);
        for _ in 0..8000 {
            counts[r.below(8)] += 1;
        }
        assert!(counts.iter().all(|&c| (800..1200).contains(&c)), "{counts:?}");
    }

    #[test]
    fn a_panic_is_a_crash_with_its_input_and_location() {
        let target = Target {
            name: "panics-on-x",
            what: "a target that panics on inputs holding an x",
            max_len: 64,
            seeds: || vec![b"abc".to_vec(), b"xyz".to_vec()],
            run: |bytes| if bytes.contains(&b'x') { panic!("found an x") } else { Ok(()) },
        };
        let crash = execute(&target, b"xyz").unwrap_err();
        assert_eq!((crash.message.as_str(), crash.input.as_slice()), ("found an x", &b"xyz"[..]));
        assert!(crash.location.contains("harness.rs"), "{}", crash.location);
        assert_eq!(execute(&target, b"abc").unwrap(), Ok(()));
        let report = fuzz(&target, 3, 50, None);
        assert_eq!(report.executions, 50);
        assert_eq!(report.crashes.len(), 1, "one location, one crash");
        assert!(report.accepted > 0);
    }

    #[test]
    fn mutations_stay_within_the_bound_and_change_the_input() {
        let mut m = Mutator::new(1, vec![vec![b'a'; 100]], 120);
        let inputs: Vec<Vec<u8>> = (0..500).map(|_| m.next_input()).collect();
        assert!(inputs.iter().all(|i| i.len() <= 120));
        assert!(inputs.iter().filter(|i| **i != vec![b'a'; 100]).count() > 400);
    }
}
