//! The script port (TCP 30003): receives URScript text, splits it into complete programs and
//! hands each to [`ProgramShape::recognise`]; a recognised program replaces the running one, an
//! unrecognised one is refused with a controller log line. Nothing is executed.

use std::io::{self, Read};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use crate::ur_sim::Shared;
use crate::ur_sim::program::{ProgramShape, split_programs};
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
            let mut c = lock(&shared.controller);
            match ProgramShape::recognise(program) {
                Ok(shape) => c.start_program(shape),
                Err(e) => c.note(format!("script refused: {e}")),
            }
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
