//! The script port (TCP 30003): receives URScript text, splits it into complete programs and
//! starts each one on the controller, which compiles and interprets it (a program replaces the
//! one running; a script that does not compile is refused with a log line).

use std::io::{self, Read};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use crate::ur_sim::Shared;
use crate::ur_sim::rtde_server::lock;

/// Longest script accepted on one connection (ur_rtde's control script is about 40 KB).
const MAX_SCRIPT_BYTES: usize = 1 << 20;

pub(crate) fn serve(shared: Arc<Shared>, mut stream: TcpStream) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    let mut pending: Vec<u8> = Vec::new();
    let mut buf = [0u8; 16384];
    while !shared.stop.load(Ordering::Acquire) {
        match stream.read(&mut buf) {
            Ok(0) => return,
            Ok(n) => pending.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => continue,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(_) => return,
        }
        let text = String::from_utf8_lossy(&pending).into_owned();
        let (programs, rest) = split_programs(&text);
        for program in &programs {
            lock(&shared.controller).start_script(program);
        }
        if !programs.is_empty() {
            shared.changed.notify_all();
        }
        pending = rest.as_bytes().to_vec();
        if pending.len() > MAX_SCRIPT_BYTES {
            lock(&shared.controller).note(format!("script over {MAX_SCRIPT_BYTES} bytes without an end; dropped"));
            return;
        }
    }
}

/// Splits a script stream into complete top-level programs: a program starts at a `def` or `sec`
/// line in column 0 and ends at the next `end` line in column 0. Returns the programs found and
/// the unconsumed rest (an incomplete program, kept for more bytes).
pub fn split_programs(text: &str) -> (Vec<String>, &str) {
    let mut programs = Vec::new();
    let mut start: Option<usize> = None;
    let mut offset = 0;
    let mut consumed = 0;
    for line in text.split_inclusive('\n') {
        let at = offset;
        offset += line.len();
        if !line.ends_with('\n') {
            break; // an unfinished line: wait for the rest
        }
        let l = line.trim_end();
        match start {
            None if l.starts_with("def ") || l.starts_with("sec ") => start = Some(at),
            None => consumed = offset, // a stray top-level line (a one-line command): ignored
            Some(s) if l == "end" => {
                programs.push(text[s..offset].to_string());
                start = None;
                consumed = offset;
            }
            Some(_) => {}
        }
    }
    (programs, &text[consumed..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn programs_are_split_at_top_level_end() {
        let text = "stopl(1)\ndef a():\n  if x:\n  end\nend\ndef b():\n  sync()\n";
        let (programs, rest) = split_programs(text);
        assert_eq!(programs, vec!["def a():\n  if x:\n  end\nend\n".to_string()]);
        assert_eq!(rest, "def b():\n  sync()\n");
    }
}
