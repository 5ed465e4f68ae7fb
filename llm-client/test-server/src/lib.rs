//! A real loopback HTTP server for tests of the language-model client and its callers: it
//! listens on `127.0.0.1:0`, speaks enough HTTP/1.1 and the OpenAI chat-completions format,
//! and answers each request from a script (valid replies, malformed JSON, 5 MB bodies,
//! stalls, 429 with `Retry-After`, 500, ...). It records what it received, and how many
//! requests it held at once, so tests can check headers, bodies and the concurrency limit.
//!
//! Bounded by construction: the accept loop ends when the server is dropped or after
//! [`MAX_LIFETIME`], stalls end at their duration or at drop, and every socket has read and
//! write timeouts. Nothing here ever listens beyond the loopback address.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// The longest a server lives, whatever the test does.
pub const MAX_LIFETIME: Duration = Duration::from_secs(120);

/// The longest request accepted (headers and body); images make bodies large.
const MAX_REQUEST_BYTES: usize = 64 * 1024 * 1024;

/// What the server does with one request.
#[derive(Clone, Debug)]
pub enum Scripted {
    /// HTTP `status` with `body` and extra `headers`.
    Reply { status: u16, headers: Vec<(String, String)>, body: Vec<u8> },
    /// Reads the request, then sends nothing for `duration` (or until the server stops), then
    /// closes the connection: a reply that stalls past the client's timeout.
    Stall(Duration),
}

impl Scripted {
    /// 200 with an OpenAI-shaped completion whose message content is `text`.
    pub fn content(text: &str) -> Scripted {
        Scripted::json(200, completion_body(text))
    }
    /// 200 with `value` serialised as JSON content (a model that honoured the schema).
    pub fn content_json(value: &Value) -> Scripted {
        Scripted::content(&value.to_string())
    }
    /// `status` with a JSON body.
    pub fn json(status: u16, body: Value) -> Scripted {
        Scripted::Reply { status, headers: vec![], body: body.to_string().into_bytes() }
    }
    /// `status` with a raw body (not necessarily JSON).
    pub fn raw(status: u16, body: &[u8]) -> Scripted {
        Scripted::Reply { status, headers: vec![], body: body.to_vec() }
    }
    /// 429 with `Retry-After: seconds` and OpenAI's error body.
    pub fn rate_limited(seconds: u32) -> Scripted {
        Scripted::Reply {
            status: 429,
            headers: vec![("Retry-After".into(), seconds.to_string())],
            body:
                json!({"error": {"message": "Rate limit reached", "type": "requests", "code": "rate_limit_exceeded"}})
                    .to_string()
                    .into_bytes(),
        }
    }
    /// 500 with a server error body.
    pub fn server_error() -> Scripted {
        Scripted::json(500, json!({"error": {"message": "The server had an error", "type": "server_error"}}))
    }
    /// 200 with a valid completion of about `bytes` bytes (its content a long string).
    pub fn large(bytes: usize) -> Scripted {
        Scripted::content(&"x".repeat(bytes))
    }
}

/// An OpenAI chat-completions reply body with one choice holding `text`.
pub fn completion_body(text: &str) -> Value {
    json!({
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": 1,
        "model": "scripted-test-model",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text, "refusal": null},
                     "logprobs": null, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
    })
}

/// One request as the server received it.
#[derive(Clone, Debug)]
pub struct ReceivedRequest {
    pub method: String,
    pub path: String,
    /// Header names lower-cased.
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl ReceivedRequest {
    pub fn header(&self, name: &str) -> Option<&str> {
        let name = name.to_ascii_lowercase();
        self.headers.iter().find(|(n, _)| *n == name).map(|(_, v)| v.as_str())
    }
    /// The body as JSON (`Value::Null` if it is not).
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or(Value::Null)
    }
}

type Responder = dyn Fn(&ReceivedRequest, usize) -> Scripted + Send + Sync;

struct Shared {
    responder: Box<Responder>,
    served: AtomicUsize,
    in_flight: AtomicUsize,
    peak_in_flight: AtomicUsize,
    received: Mutex<Vec<ReceivedRequest>>,
    stop: AtomicBool,
}

/// A running scripted server; stops when dropped.
pub struct ScriptedServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    accept: Option<JoinHandle<()>>,
}

impl ScriptedServer {
    /// A server that answers request `n` with `script[n]`; past the end, with a 500 that says
    /// the script ran out (so a test that sends too much fails loudly).
    pub fn start(script: Vec<Scripted>) -> ScriptedServer {
        ScriptedServer::start_with(move |_, n| {
            script.get(n).cloned().unwrap_or_else(|| {
                Scripted::json(500, json!({"error": {"message": format!("the test script has no reply {n}")}}))
            })
        })
    }

    /// A server whose replies are computed from each request and its index.
    pub fn start_with(
        responder: impl Fn(&ReceivedRequest, usize) -> Scripted + Send + Sync + 'static,
    ) -> ScriptedServer {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind a loopback port");
        listener.set_nonblocking(true).expect("non-blocking listener");
        let addr = listener.local_addr().expect("local address");
        let shared = Arc::new(Shared {
            responder: Box::new(responder),
            served: AtomicUsize::new(0),
            in_flight: AtomicUsize::new(0),
            peak_in_flight: AtomicUsize::new(0),
            received: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
        });
        let accept_shared = shared.clone();
        let accept = std::thread::spawn(move || accept_loop(listener, accept_shared));
        ScriptedServer { addr, shared, accept: Some(accept) }
    }

    /// The base URL clients use: `http://127.0.0.1:PORT/v1`.
    pub fn url(&self) -> String {
        format!("http://{}/v1", self.addr)
    }

    /// Every request received so far, in arrival order.
    pub fn requests(&self) -> Vec<ReceivedRequest> {
        self.shared.received.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The most requests the server was holding at one moment.
    pub fn peak_in_flight(&self) -> usize {
        self.shared.peak_in_flight.load(Ordering::SeqCst)
    }
}

impl Drop for ScriptedServer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(accept) = self.accept.take() {
            let _ = accept.join();
        }
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    let started = Instant::now();
    let mut workers: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) && started.elapsed() < MAX_LIFETIME {
        match listener.accept() {
            Ok((stream, _)) => {
                let shared = shared.clone();
                workers.push(std::thread::spawn(move || serve_connection(stream, &shared)));
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(2)),
            Err(_) => break,
        }
    }
    shared.stop.store(true, Ordering::SeqCst);
    for worker in workers {
        let _ = worker.join();
    }
}

fn read_request(stream: &TcpStream) -> Option<ReceivedRequest> {
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    reader.read_line(&mut line).ok()?;
    let mut words = line.split_whitespace();
    let (method, path) = (words.next()?.to_string(), words.next()?.to_string());
    let mut headers = Vec::new();
    loop {
        let mut header = String::new();
        reader.read_line(&mut header).ok()?;
        let header = header.trim_end();
        if header.is_empty() {
            break;
        }
        let (name, value) = header.split_once(':')?;
        headers.push((name.trim().to_ascii_lowercase(), value.trim().to_string()));
    }
    let length: usize =
        headers.iter().find(|(n, _)| n == "content-length").and_then(|(_, v)| v.parse().ok()).unwrap_or(0);
    if length > MAX_REQUEST_BYTES {
        return None;
    }
    let mut body = vec![0; length];
    reader.read_exact(&mut body).ok()?;
    Some(ReceivedRequest { method, path, headers, body })
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        401 => "Unauthorized",
        404 => "Not Found",
        429 => "Too Many Requests",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        _ => "Status",
    }
}

fn serve_connection(mut stream: TcpStream, shared: &Shared) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(Duration::from_secs(10)));
    let _ = stream.set_write_timeout(Some(Duration::from_secs(10)));
    let Some(request) = read_request(&stream) else { return };
    let n = shared.served.fetch_add(1, Ordering::SeqCst);
    let now = shared.in_flight.fetch_add(1, Ordering::SeqCst) + 1;
    shared.peak_in_flight.fetch_max(now, Ordering::SeqCst);
    shared.received.lock().unwrap_or_else(|p| p.into_inner()).push(request.clone());
    match (shared.responder)(&request, n) {
        Scripted::Reply { status, headers, body } => {
            let mut head = format!(
                "HTTP/1.1 {status} {}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n",
                reason(status),
                body.len()
            );
            for (name, value) in headers {
                head.push_str(&format!("{name}: {value}\r\n"));
            }
            head.push_str("\r\n");
            // A client that refuses a large body hangs up mid-write: not the server's error.
            let _ =
                stream.write_all(head.as_bytes()).and_then(|()| stream.write_all(&body)).and_then(|()| stream.flush());
        }
        Scripted::Stall(duration) => {
            let until = Instant::now() + duration;
            while Instant::now() < until && !shared.stop.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    shared.in_flight.fetch_sub(1, Ordering::SeqCst);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn post(url: &str, body: &str) -> String {
        let addr = url.trim_start_matches("http://").trim_end_matches("/v1");
        let mut stream = TcpStream::connect(addr).unwrap();
        write!(stream, "POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n\r\n{body}", body.len())
            .unwrap();
        let mut reply = String::new();
        stream.read_to_string(&mut reply).unwrap();
        reply
    }

    #[test]
    fn serves_the_script_in_order_then_says_it_ran_out() {
        let server = ScriptedServer::start(vec![Scripted::content("one"), Scripted::rate_limited(3)]);
        let first = post(&server.url(), "{\"a\":1}");
        assert!(first.starts_with("HTTP/1.1 200") && first.contains("\"one\""), "{first}");
        let second = post(&server.url(), "{}");
        assert!(second.starts_with("HTTP/1.1 429") && second.contains("Retry-After: 3"), "{second}");
        assert!(post(&server.url(), "{}").contains("no reply 2"));
        let requests = server.requests();
        assert_eq!(requests.len(), 3);
        assert_eq!(requests[0].json()["a"], 1);
        assert_eq!(requests[0].path, "/v1/chat/completions");
        assert_eq!(requests[0].header("HOST"), Some("x"));
    }
}
