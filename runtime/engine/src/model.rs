//! The checked graph: what the loader produces after validation and what the executor, the
//! graph renderers, the partition and the supervisor consume. It imports nothing else of the
//! engine: every other module may depend on it. Every name in it has been resolved
//! against the registry, every parameter is typed and in range, every edge type-checks.

use std::time::Duration;

use cellflow_api::{Params, QueuePolicy};

/// How far the numbers a graph file gives the engine itself may go. The loader refuses anything
/// outside with a diagnostic, so that no queue, timer or back-off the engine builds from a file
/// can overflow a `Duration`, an `Instant` or an allocation.
pub mod bounds {
    use std::time::Duration;

    /// The deepest input queue (`queue:`): 1024 messages. A crossing edge reserves address space
    /// for every slot, so depth is not free even when the queue stays empty.
    pub const MAX_QUEUE_DEPTH: usize = 1024;
    /// The longest a receiver across processes polls before it sleeps (`spin_us:`): one second.
    pub const MAX_SPIN_US: u64 = 1_000_000;
    /// The shortest timer period (`timer/10us`, `timer/hz/100000`); shorter ones would only spin.
    pub const MIN_TIMER_PERIOD: Duration = Duration::from_micros(10);
    /// The longest timer period (`timer/86400s`): one day.
    pub const MAX_TIMER_PERIOD: Duration = Duration::from_secs(86_400);
    /// The most restarts `restart: { max_restarts }` allows within one window.
    pub const MAX_RESTARTS: u32 = 10_000;
    /// `restart: { window_s }` from one millisecond to one day.
    pub const MIN_RESTART_WINDOW: Duration = Duration::from_millis(1);
    pub const MAX_RESTART_WINDOW: Duration = Duration::from_secs(86_400);
    /// The longest back-off before a restart (`backoff_ms`, `max_backoff_ms`): one hour.
    pub const MAX_BACKOFF: Duration = Duration::from_secs(3_600);
}

/// A graph that passed validation.
#[derive(Clone, Debug)]
pub struct Graph {
    /// The `graph:` name from the file.
    pub name: String,
    /// Nodes in a topological order (every node after the nodes it reads from).
    pub nodes: Vec<Node>,
    /// The `record:` block: which outputs go to an MCAP file, and how.
    pub record: Option<RecordSpec>,
}

impl Graph {
    pub fn node(&self, id: &str) -> Option<&Node> {
        self.nodes.iter().find(|n| n.id == id)
    }

    pub fn node_index(&self, id: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.id == id)
    }

    /// True when some node names a `process:`: the graph runs under the supervisor.
    pub fn is_multi_process(&self) -> bool {
        self.nodes.iter().any(|n| n.deploy.process.is_some())
    }
}

/// What the engine does when a node's operator returns an error or panics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ErrorPolicy {
    /// Report the error, drop that message, keep the node running (a panic still stops the node).
    #[default]
    Continue,
    /// Report the error and stop this node; downstream nodes see their input close.
    StopNode,
    /// Report the error and stop the whole graph (exit code 1).
    StopGraph,
}

impl ErrorPolicy {
    pub const NAMES: [&'static str; 3] = ["continue", "stop-node", "stop-graph"];

    pub fn parse(s: &str) -> Option<ErrorPolicy> {
        match s {
            "continue" => Some(ErrorPolicy::Continue),
            "stop-node" => Some(ErrorPolicy::StopNode),
            "stop-graph" => Some(ErrorPolicy::StopGraph),
            _ => None,
        }
    }
}

#[derive(Clone, Debug)]
pub struct Node {
    pub id: String,
    /// Registered operator name, e.g. `camera/replay`.
    pub op: String,
    /// Every declared parameter, defaults filled in, overrides (`--set`) applied, paths resolved.
    pub params: Params,
    /// Inputs in the order the operator sees them as [`cellflow_api::Input::index`].
    pub inputs: Vec<NodeInput>,
    /// Output port names with the message type each carries (`SameAs` resolved).
    pub outputs: Vec<NodeOutput>,
    pub on_error: ErrorPolicy,
    /// Which OS process runs the node and what happens when that process dies.
    pub deploy: Deployment,
}

/// Where a node runs: nodes with the same `process` name share one OS process,
/// started and watched by the supervisor; edges between processes go through shared memory.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Deployment {
    /// The `process:` group; `None` runs the node in the supervisor's default group
    /// ([`Deployment::DEFAULT_PROCESS`]), or in-process when no node of the graph names one.
    pub process: Option<String>,
    /// The `restart:` policy of the node's process (every node of a group agrees on it).
    pub restart: RestartPolicy,
}

impl Deployment {
    /// The group of nodes that name no process, when some others do.
    pub const DEFAULT_PROCESS: &'static str = "main";

    pub fn process_name(&self) -> &str {
        self.process.as_deref().unwrap_or(Deployment::DEFAULT_PROCESS)
    }
}

#[derive(Clone, Debug)]
pub struct NodeInput {
    /// The input port name.
    pub name: String,
    pub source: InputSource,
    /// Resolved message type name of what arrives (for `timer/...`, `cellflow/Tick`).
    pub type_name: String,
    /// Queue depth (1 to [`bounds::MAX_QUEUE_DEPTH`]) and what a full queue does.
    pub queue: usize,
    pub policy: QueuePolicy,
    /// A feedback edge (`policy: latest` in the graph file): queue 1, drop-oldest, so it holds
    /// only the newest message and never blocks its producer; it is the one kind of edge a cycle
    /// may run through, because it never waits.
    pub feedback: bool,
    /// Only for an input fed across processes: how long its receiver polls the shared-memory
    /// queue before it sleeps on the wake-up event (zero: it sleeps at once, the default). Polling
    /// spends a core to skip the wake-up of an idle CPU (see docs/benchmarks.md).
    pub spin: Duration,
}

#[derive(Clone, Debug, PartialEq)]
pub enum InputSource {
    /// Output `output` of node `node`.
    Node { node: String, output: String },
    /// A timer: `timer/100ms`, `timer/hz/30`.
    Timer(Duration),
}

#[derive(Clone, Debug)]
pub struct NodeOutput {
    pub name: String,
    pub type_name: String,
}

/// Exponential back-off: the first restart waits `initial`, each further one twice as long as
/// the one before, never longer than `max`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
}

impl Default for Backoff {
    fn default() -> Backoff {
        Backoff { initial: Duration::from_millis(100), max: Duration::from_secs(5) }
    }
}

impl Backoff {
    /// The delay before restart number `attempt` (0 for the first restart).
    pub fn delay(&self, attempt: u32) -> Duration {
        let factor = 1u32.checked_shl(attempt.min(31)).unwrap_or(u32::MAX);
        self.initial.saturating_mul(factor).min(self.max)
    }
}

/// What happens when a supervised process ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RestartPolicy {
    /// Never start it again.
    #[default]
    Never,
    /// Start it again after a failure (a non-zero exit or a signal), at most `max_restarts`
    /// times within any `window`; a clean exit (status 0) is final.
    OnFailure { max_restarts: u32, window: Duration, backoff: Backoff },
    /// Start it again whenever it ends, however it ends, until the graph stops.
    Always { backoff: Backoff },
}

impl RestartPolicy {
    pub const NAMES: [&'static str; 3] = ["never", "on-failure", "always"];

    /// `on-failure` with its defaults: 5 restarts per minute, back-off from 100 ms to 5 s.
    pub fn on_failure() -> RestartPolicy {
        RestartPolicy::OnFailure { max_restarts: 5, window: Duration::from_secs(60), backoff: Backoff::default() }
    }

    pub fn always() -> RestartPolicy {
        RestartPolicy::Always { backoff: Backoff::default() }
    }

    /// `never`, `on-failure` (with defaults) or `always`.
    pub fn parse(name: &str) -> Option<RestartPolicy> {
        match name {
            "never" => Some(RestartPolicy::Never),
            "on-failure" => Some(RestartPolicy::on_failure()),
            "always" => Some(RestartPolicy::always()),
            _ => None,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            RestartPolicy::Never => "never",
            RestartPolicy::OnFailure { .. } => "on-failure",
            RestartPolicy::Always { .. } => "always",
        }
    }
}

/// A checked `record:` block (or `cellflow run --record`): the file and the outputs to record.
/// The engine only names what to record; the CLI runs the recorder (`cellflow-recording`).
#[derive(Clone, Debug, PartialEq)]
pub struct RecordSpec {
    /// Resolved like any path in the file (relative to the graph file's folder).
    pub path: std::path::PathBuf,
    /// In graph order, each output once.
    pub ports: Vec<RecordedOutput>,
    /// One of [`record_choices::COMPRESSIONS`].
    pub compression: String,
    /// One of [`record_choices::POLICIES`]: what a full recorder queue does.
    pub policy: String,
    /// Messages the recorder queue holds (1 to [`bounds::MAX_QUEUE_DEPTH`]).
    pub queue: usize,
    /// One of [`record_choices::IMAGES`]: how images are written for viewers.
    pub images: String,
}

/// One recorded output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordedOutput {
    pub node: String,
    pub output: String,
    pub type_name: String,
    /// One of [`record_choices::ENCODINGS`].
    pub encoding: String,
}

impl RecordedOutput {
    /// `node.output`, as inputs and topics write it.
    pub fn port(&self) -> String {
        format!("{}.{}", self.node, self.output)
    }
}

/// The words a `record:` block takes (the recorder parses the same ones).
pub mod record_choices {
    pub const COMPRESSIONS: [&str; 3] = ["zstd", "lz4", "none"];
    pub const ENCODINGS: [&str; 3] = ["both", "native", "foxglove"];
    pub const POLICIES: [&str; 2] = ["drop", "block"];
    pub const IMAGES: [&str; 2] = ["raw", "png"];
    pub const DEFAULT_QUEUE: usize = 64;
}

/// `pattern` against `text`: `*` matches any run of characters (dots included), `?` one.
pub fn glob_match(pattern: &str, text: &str) -> bool {
    let (p, t): (Vec<char>, Vec<char>) = (pattern.chars().collect(), text.chars().collect());
    // Iterative matching with one backtrack point: linear in practice, no recursion.
    let (mut i, mut j, mut star, mut mark) = (0, 0, None, 0);
    while j < t.len() {
        if i < p.len() && (p[i] == '?' || p[i] == t[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some(i);
            mark = j;
            i += 1;
        } else if let Some(s) = star {
            i = s + 1;
            mark += 1;
            j = mark;
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

impl Graph {
    /// The outputs `patterns` name (`node.output`, globs, or `all`), in graph order, each with
    /// the encoding of the last of `encodings` (pattern, encoding) that matches it, else
    /// `default_encoding`. A pattern that matches nothing is an error naming it.
    pub fn select_outputs(
        &self,
        patterns: &[String],
        default_encoding: &str,
        encodings: &[(String, String)],
    ) -> Result<Vec<RecordedOutput>, String> {
        let all = patterns.iter().any(|p| p == "all");
        let mut unmatched: Vec<&String> = patterns.iter().filter(|p| *p != "all").collect();
        let mut out = Vec::new();
        for node in &self.nodes {
            for output in &node.outputs {
                let port = format!("{}.{}", node.id, output.name);
                let hit = patterns.iter().filter(|p| *p != "all" && glob_match(p, &port)).collect::<Vec<_>>();
                unmatched.retain(|p| !hit.contains(p));
                if all || !hit.is_empty() {
                    let encoding = encodings
                        .iter()
                        .rev()
                        .find(|(p, _)| glob_match(p, &port))
                        .map_or(default_encoding, |(_, e)| e.as_str());
                    out.push(RecordedOutput {
                        node: node.id.clone(),
                        output: output.name.clone(),
                        type_name: output.type_name.clone(),
                        encoding: encoding.to_string(),
                    });
                }
            }
        }
        if let Some(first) = unmatched.first() {
            let outputs: Vec<String> = self
                .nodes
                .iter()
                .flat_map(|n| n.outputs.iter().map(move |o| format!("`{}.{}`", n.id, o.name)))
                .collect();
            return Err(format!("`{first}` matches no output of this graph (outputs: {})", outputs.join(", ")));
        }
        Ok(out)
    }
}

/// A `&'static str` for a name read from a file (port names and types are static in specs). Each
/// distinct name is kept once for the life of the process, however often graphs are loaded.
pub fn intern(name: &str) -> &'static str {
    use std::collections::HashSet;
    use std::sync::{Mutex, OnceLock};
    static NAMES: OnceLock<Mutex<HashSet<&'static str>>> = OnceLock::new();
    let mut names = NAMES.get_or_init(Default::default).lock().unwrap_or_else(|e| e.into_inner());
    if let Some(known) = names.get(name) {
        return known;
    }
    let leaked: &'static str = Box::leak(name.to_string().into_boxed_str());
    names.insert(leaked);
    leaked
}

#[cfg(test)]
mod record_tests {
    use super::glob_match;

    #[test]
    fn globs_match_whole_names() {
        assert!(glob_match("camera.rgbd", "camera.rgbd"));
        assert!(glob_match("camera.*", "camera.rgbd"));
        assert!(glob_match("*.rgbd", "camera.rgbd"));
        assert!(glob_match("*", "a.b"));
        assert!(glob_match("c?mera.*", "camera.x"));
        assert!(!glob_match("camera", "camera.rgbd"));
        assert!(!glob_match("*.pose", "camera.rgbd"));
        assert!(glob_match("a*b*c", "aXbYbZc"));
    }
}
