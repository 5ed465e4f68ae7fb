//! Nothing a graph file says can panic the checker or the runner.
//!
//! Generated from the registry, not from a list: every numeric parameter of every registered
//! operator (`Int`, `Float`, and the numbers inside `FloatList`, `FloatRows` and `Pose`) gets
//! absurd values (0, negative, 1e-300, 1e300, NaN, inf, i64::MAX/MIN, integers beyond i64) and
//! its own declared bounds, in the graph file and through `--set`. Each goes through the
//! checker; where the checker lets it pass, the operator is built (`new`) and dropped. Errors
//! are fine; a panic anywhere fails the test. The same is done to the numbers the engine reads
//! itself: timer periods, queue depths, `spin_us` and the restart policy's fields, and what
//! passes the checker is also run (a timer or a queue) or applied (a restart policy).
//!
//! The other parameters of an operator keep their defaults, or take their values from a
//! shipped graph that uses the operator (so a replay finds its sequence), or a harmless value
//! of their type. Ports never collide with anything: a port parameter takes 0 (the system
//! picks a free port) where its range allows, else the port of a listener this test holds
//! open and never answers, so that no operator reaches a process it does not own.

use std::net::TcpListener;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use cellflow_api::{
    InitContext, ListLen, Operator, OperatorError, OperatorKind, OperatorSpec, ParamSpec, ParamType, ParamValue,
    Params, PortSpec, PortType, PoseConvention, Registry, SourceState,
};
use cellflow_engine::executor::Executor;
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::model::Graph;
use cellflow_engine::overrides::Override;
use cellflow_engine::partition::Partition;
use cellflow_engine::supervisor::{Decision, ExitReason, RestartTracker};
use cellflow_schemas::type_names;
use cellflow_tests::repo_root;

/// Written as YAML, each one a number a careless or hostile graph file might hold.
const ABSURD: &[&str] = &[
    "0",
    "-1",
    "1e-300",
    "-1e-300",
    "1e300",
    "-1e300",
    ".nan",
    ".inf",
    "-.inf",
    "9223372036854775807",
    "-9223372036854775808",
    "123456789012345678901234567890",
    "-123456789012345678901234567890",
];

/// A source whose output takes any type, so that every required input of the operator under
/// test can be wired without knowing what it expects.
struct AnySource;

impl Operator for AnySource {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("sweep/any-source", OperatorKind::Source, "feeds any input (absurd-value sweep)")
            .output(PortSpec::new("out", PortType::Any, "nothing, of any type"))
    }
    fn new(_: &Params, _: &InitContext) -> Result<AnySource, OperatorError> {
        Ok(AnySource)
    }
    fn poll_source(&mut self, _: &mut cellflow_api::Outputs<'_>) -> Result<SourceState, OperatorError> {
        Ok(SourceState::Done)
    }
}

/// A sink of ticks, for the timer sweep.
struct TickSink;

impl Operator for TickSink {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("sweep/tick-sink", OperatorKind::Sink, "takes ticks (absurd-value sweep)")
            .input(PortSpec::new("tick", PortType::Named(type_names::TICK), "ticks"))
    }
    fn new(_: &Params, _: &InitContext) -> Result<TickSink, OperatorError> {
        Ok(TickSink)
    }
}

/// An operator with one required parameter of each list type, so that the sweep's handling of
/// lists is exercised whichever built-in operators use them.
struct Lists;

impl Operator for Lists {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("sweep/lists", OperatorKind::Sink, "list parameters (absurd-value sweep)")
            .input(PortSpec::new("in", PortType::Any, "anything"))
            .param(ParamSpec::required(
                "joints",
                ParamType::FloatList { len: ListLen::exactly(6), min: Some(-6.3), max: Some(6.3) },
                "rad",
            ))
            .param(ParamSpec::required(
                "box",
                ParamType::FloatList { len: ListLen::between(2, 4), min: Some(0.5), max: None },
                "m",
            ))
            .param(ParamSpec::required(
                "capsules",
                ParamType::FloatRows { columns: 7, rows: ListLen { min: 1, max: None }, min: None, max: None },
                "m",
            ))
            .param(ParamSpec::required("tcp", ParamType::Pose(PoseConvention::XyzQuaternion), "m"))
            .param(ParamSpec::required("tool", ParamType::Pose(PoseConvention::XyzRotationVector), "m"))
            .param(ParamSpec::required("classes", ParamType::StringList { len: ListLen::between(1, 3) }, "names"))
    }
    fn new(params: &Params, _: &InitContext) -> Result<Lists, OperatorError> {
        // Read every value the way an operator would, so a checked value that a getter refuses
        // shows up as an error here.
        params.f64_array::<6>("joints")?;
        params.f64_list("box")?;
        params.f64_rows("capsules")?;
        params.f64_array::<7>("tcp")?;
        params.f64_array::<6>("tool")?;
        params.str_list("classes")?;
        Ok(Lists)
    }
}

fn registry() -> Registry {
    let mut registry = cellflow_cli::builtin_registry();
    registry.register::<AnySource>().register::<TickSink>().register::<Lists>();
    registry
}

/// Text of a caught panic.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic with a non-text payload".into())
}

/// Runs `f`, turning a panic into `Err(text)`.
fn no_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| panic_text(p.as_ref()))
}

/// What the sweep needs around it: a folder for paths, a port nobody else can be on, and the
/// parameters shipped graphs give each operator.
struct Setting {
    dir: tempfile::TempDir,
    /// Held open for the whole test and never accepted from.
    silent: TcpListener,
    shipped: Vec<(String, Params)>,
}

impl Setting {
    fn new(registry: &Registry) -> Setting {
        let silent = TcpListener::bind("127.0.0.1:0").expect("a loopback port");
        Setting { dir: tempfile::tempdir().expect("temp dir"), silent, shipped: shipped_params(registry) }
    }
}

/// Every node of every shipped graph (`graphs/*.yaml`, `tests/graphs/ok/*.yaml`), as
/// `(op, params)`, in file order.
fn shipped_params(registry: &Registry) -> Vec<(String, Params)> {
    let mut nodes = Vec::new();
    for dir in ["graphs", "tests/graphs/ok"] {
        let mut files: Vec<PathBuf> = std::fs::read_dir(repo_root().join(dir))
            .expect("graph folder")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
            .collect();
        files.sort();
        for file in files {
            let source = GraphSource::read(&file).expect("readable graph");
            if let Ok(graph) = load_graph(&source, registry, &[]) {
                nodes.extend(graph.nodes.into_iter().map(|n| (n.op, n.params)));
            }
        }
    }
    nodes
}

/// `v` clamped into an `Int` or `Float` range.
fn clamp(v: f64, min: Option<f64>, max: Option<f64>) -> f64 {
    let v = min.map_or(v, |m| v.max(m));
    max.map_or(v, |m| v.min(m))
}

fn list_len(len: ListLen) -> usize {
    len.min.max(1).min(len.max.unwrap_or(usize::MAX))
}

/// A value of `param` that does no harm, for the parameters not under test.
fn harmless(op: &OperatorSpec, param: &ParamSpec, setting: &Setting) -> Option<ParamValue> {
    if param.name.ends_with("_port")
        && let ParamType::Int { min, max } = param.ty
    {
        let port = if min.is_none_or(|m| m <= 0) && max.is_none_or(|m| m >= 0) {
            0
        } else {
            i64::from(setting.silent.local_addr().expect("listener address").port())
        };
        return Some(ParamValue::Int(port));
    }
    let shipped = setting.shipped.iter().find(|(name, _)| name == op.name).and_then(|(_, p)| p.get(param.name));
    if let Some(value) = shipped {
        return Some(match (&param.ty, value) {
            // An empty path is an optional file left out: it stays out.
            (ParamType::Path, ParamValue::String(path)) if !path.is_empty() => {
                ParamValue::String(safe_path(path, param, setting))
            }
            _ => value.clone(),
        });
    }
    if param.default.is_some() {
        return None;
    }
    Some(match &param.ty {
        ParamType::Bool => ParamValue::Bool(false),
        ParamType::Int { min, max } => ParamValue::Int(clamp(1.0, min.map(|m| m as f64), max.map(|m| m as f64)) as i64),
        ParamType::Float { min, max } => ParamValue::Float(clamp(1.0, *min, *max)),
        ParamType::String => ParamValue::String("sweep".into()),
        ParamType::Path => ParamValue::String(safe_path("", param, setting)),
        ParamType::Choice(choices) => ParamValue::String(choices.first().copied().unwrap_or_default().into()),
        ParamType::FloatList { len, min, max } => ParamValue::from(vec![clamp(0.0, *min, *max); list_len(*len)]),
        ParamType::StringList { len } => ParamValue::List(vec![ParamValue::from("sweep"); list_len(*len)]),
        ParamType::FloatRows { columns, rows, min, max } => {
            ParamValue::from(vec![vec![clamp(0.0, *min, *max); *columns]; list_len(*rows)])
        }
        ParamType::StringRows { rows, columns } => {
            ParamValue::List(vec![
                ParamValue::List(vec![ParamValue::from("sweep"); list_len(*columns)]);
                list_len(*rows)
            ])
        }
        ParamType::Pose(PoseConvention::XyzQuaternion) => ParamValue::from([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        ParamType::Pose(PoseConvention::XyzRotationVector) => ParamValue::from([0.0; 6]),
    })
}

/// A path an operator may read but never write outside the sweep's folder: an existing file
/// or folder of the repository (a shipped graph's data, an example the parameter's doc names),
/// or else a path inside the temp folder.
fn safe_path(written: &str, param: &ParamSpec, setting: &Setting) -> String {
    let root = repo_root();
    let in_repo = |p: &Path| p.exists() && p.canonicalize().is_ok_and(|c| c.starts_with(&root));
    if !written.is_empty() && in_repo(Path::new(written)) && !Path::new(written).starts_with(root.join("out")) {
        return written.to_string();
    }
    let named = param
        .doc
        .split(|c: char| c.is_whitespace() || "()`,;".contains(c))
        .filter(|word| word.contains('/'))
        .map(|word| root.join(word))
        .find(|p| p.is_file());
    match named {
        Some(example) if written.is_empty() => example.display().to_string(),
        _ => setting.dir.path().join(param.name).display().to_string(),
    }
}

/// `value` as YAML (JSON is YAML's flow style; every base value is finite).
fn yaml(value: &ParamValue) -> String {
    serde_json::to_string(value).expect("a parameter value serialises")
}

/// The test values of one numeric parameter, as YAML for the whole parameter.
fn cases(ty: &ParamType) -> Vec<String> {
    let (min, max) = match ty {
        ParamType::Int { min, max } => (min.map(|v| v.to_string()), max.map(|v| v.to_string())),
        ParamType::Float { min, max }
        | ParamType::FloatList { min, max, .. }
        | ParamType::FloatRows { min, max, .. } => {
            (min.map(|v| ParamValue::Float(v).to_string()), max.map(|v| ParamValue::Float(v).to_string()))
        }
        ParamType::Pose(_) => (None, None),
        _ => return Vec::new(),
    };
    let numbers: Vec<String> = ABSURD.iter().map(|s| s.to_string()).chain(min).chain(max).collect();
    let repeat = |n: usize, v: &str| vec![v; n].join(", ");
    numbers
        .iter()
        .flat_map(|v| match ty {
            ParamType::FloatList { len, .. } => vec![format!("[{}]", repeat(list_len(*len), v))],
            // The position with a unit rotation, then the rotation itself.
            ParamType::Pose(PoseConvention::XyzQuaternion) => {
                vec![format!("[{}, 0, 0, 0, 1]", repeat(3, v)), format!("[0, 0, 0, {}]", repeat(4, v))]
            }
            ParamType::Pose(PoseConvention::XyzRotationVector) => {
                vec![format!("[{}, 0, 0, 0]", repeat(3, v)), format!("[0, 0, 0, {}]", repeat(3, v))]
            }
            ParamType::FloatRows { columns, rows, .. } => {
                vec![format!("[{}]", vec![format!("[{}]", repeat(*columns, v)); list_len(*rows)].join(", "))]
            }
            _ => vec![v.clone()],
        })
        .collect()
}

/// A graph with the operator under test as node `node`, every required input fed by an
/// any-typed source, and `params` written as given (YAML texts).
fn graph_text(op: &OperatorSpec, params: &[(&str, String)]) -> String {
    let params: Vec<String> = params.iter().map(|(name, value)| format!("{name}: {value}")).collect();
    let inputs: Vec<String> =
        op.inputs.iter().filter(|p| p.required).map(|p| format!("{}: feed.out", p.name)).collect();
    // An operator whose outputs the graph names (`io/mcap-replay`) gets one.
    let outputs = if op.variadic_outputs { "    outputs: { out: cellflow/Tick }\n" } else { "" };
    format!(
        "graph: sweep\nnodes:\n  feed: {{ op: sweep/any-source }}\n  node:\n    op: {}\n    params: {{ {} }}\n    inputs: {{ {} }}\n{outputs}",
        op.name,
        params.join(", "),
        inputs.join(", ")
    )
}

fn source(setting: &Setting, text: String) -> GraphSource {
    GraphSource { path: setting.dir.path().join("sweep.yaml"), text }
}

/// Builds node `node` of `graph` and drops it; `Ok(true)` when it was built, `Ok(false)` when
/// its constructor returned an error, `Err` when anything panicked.
fn build_and_drop(graph: &Graph, registry: &Registry) -> Result<bool, String> {
    let node = graph.node("node").expect("the node under test");
    let entry = registry.get(&node.op).expect("registered");
    let ctx =
        InitContext { node_id: node.id.clone(), input_names: node.inputs.iter().map(|i| i.name.clone()).collect() };
    let built = no_panic(|| entry.build(&node.params, &ctx)).map_err(|p| format!("panicked in `new`: {p}"))?;
    let ok = built.is_ok();
    no_panic(move || drop(built)).map_err(|p| format!("panicked when dropped: {p}"))?;
    Ok(ok)
}

#[test]
fn absurd_parameter_values_never_panic_the_checker_or_a_constructor() {
    let registry = registry();
    let setting = Setting::new(&registry);
    let mut failures = Vec::new();
    let (mut checked, mut passed, mut built) = (0usize, 0usize, 0usize);
    let mut untried = Vec::new();
    for entry in registry.iter() {
        let op = &entry.spec;
        let base: Vec<(&str, String)> =
            op.params.iter().filter_map(|p| harmless(op, p, &setting).map(|v| (p.name, yaml(&v)))).collect();
        for param in &op.params {
            let values = cases(&param.ty);
            let mut reached_new = false;
            for value in &values {
                let case = format!("{}.{} = {value}", op.name, param.name);
                let mut params: Vec<(&str, String)> = base.iter().filter(|(n, _)| *n != param.name).cloned().collect();
                params.push((param.name, value.clone()));
                checked += 1;
                let in_file = source(&setting, graph_text(op, &params));
                let loaded = match no_panic(|| load_graph(&in_file, &registry, &[])) {
                    Ok(loaded) => loaded,
                    Err(p) => {
                        failures.push(format!("{case}: the checker panicked: {p}"));
                        continue;
                    }
                };
                // The same value through `--set`, onto the graph without it.
                let without: Vec<(&str, String)> = base.iter().filter(|(n, _)| *n != param.name).cloned().collect();
                let set = Override { node: "node".into(), param: param.name.into(), value: value.clone() };
                let plain = source(&setting, graph_text(op, &without));
                match no_panic(|| load_graph(&plain, &registry, std::slice::from_ref(&set))) {
                    Ok(by_set) if by_set.is_ok() != loaded.is_ok() => failures.push(format!(
                        "{case}: the file and `--set` disagree ({} vs {})",
                        loaded.is_ok(),
                        by_set.is_ok()
                    )),
                    Ok(_) => {}
                    Err(p) => failures.push(format!("{case}: the checker panicked on `--set`: {p}")),
                }
                let Ok(graph) = loaded else { continue };
                passed += 1;
                reached_new = true;
                match build_and_drop(&graph, &registry) {
                    Ok(true) => built += 1,
                    Ok(false) => {}
                    Err(p) => failures.push(format!("{case}: {p}")),
                }
            }
            if !values.is_empty() && !reached_new {
                untried.push(format!("{}.{}", op.name, param.name));
            }
        }
    }
    eprintln!(
        "absurd-value sweep: {checked} values checked, {passed} passed the checker and reached `new`, \
         {built} of those built"
    );
    assert!(failures.is_empty(), "{} panics:\n{}", failures.len(), failures.join("\n"));
    // Each parameter's own bounds are among its values, so every numeric parameter reaches `new`.
    assert!(untried.is_empty(), "no value of these parameters passed the checker: {untried:?}");
    assert!(built > 0, "the sweep built no operator at all");
}

/// A graph with one `sweep/tick-sink` whose input is `input` (a source text or a mapping), and
/// optionally a `process:` and `restart:`.
fn engine_graph(input: &str, restart: Option<&str>) -> String {
    let deploy = restart.map(|r| format!("    process: worker\n    restart: {r}\n")).unwrap_or_default();
    format!("graph: sweep\nnodes:\n  node:\n    op: sweep/tick-sink\n    inputs: {{ tick: {input} }}\n{deploy}")
}

/// Starts `graph` in-process, stops it and waits: the timers and queues it makes must hold.
fn run_briefly(graph: &Graph, registry: &Registry) -> Result<(), String> {
    no_panic(|| {
        let running = Executor::new(graph, registry).start().map_err(|e| e.to_string())?;
        running.request_stop();
        running.wait();
        Ok::<(), String>(())
    })?
    .map_err(|e| format!("did not start: {e}"))
}

#[test]
fn absurd_timers_queues_and_restart_policies_never_panic() {
    let registry = registry();
    let setting = Setting::new(&registry);
    let mut failures = Vec::new();
    let mut ran = 0usize;
    let numbers: Vec<&str> = ABSURD
        .iter()
        .copied()
        .chain(["NaN", "inf", "-inf", "18446744073709551615", "18446744073709551616", "1", "0.5", "1e5", "1e-5"])
        .collect();
    let mut inputs = Vec::new();
    for n in &numbers {
        for form in ["timer/{}s", "timer/{}ms", "timer/{}us", "timer/hz/{}"] {
            inputs.push(form.replace("{}", n));
        }
        inputs.push(format!("{{ from: timer/1s, queue: {n} }}"));
        inputs.push(format!("{{ from: timer/1s, spin_us: {n} }}"));
    }
    for input in &inputs {
        let text = engine_graph(input, None);
        match no_panic(|| load_graph(&source(&setting, text.clone()), &registry, &[])) {
            Err(p) => failures.push(format!("`{input}`: the checker panicked: {p}")),
            Ok(Err(_)) => {}
            Ok(Ok(graph)) => match run_briefly(&graph, &registry) {
                Ok(()) => ran += 1,
                Err(p) => failures.push(format!("`{input}`: {p}")),
            },
        }
    }
    let mut applied = 0usize;
    for n in &numbers {
        for field in ["max_restarts", "window_s", "backoff_ms", "max_backoff_ms"] {
            for policy in ["on-failure", "always"] {
                let restart = format!("{{ policy: {policy}, {field}: {n} }}");
                let text = engine_graph("timer/1s", Some(&restart));
                let case = format!("restart `{restart}`");
                let graph = match no_panic(|| load_graph(&source(&setting, text.clone()), &registry, &[])) {
                    Err(p) => {
                        failures.push(format!("{case}: the checker panicked: {p}"));
                        continue;
                    }
                    Ok(Err(_)) => continue,
                    Ok(Ok(graph)) => graph,
                };
                // What the supervisor does with the policy: decide after an exit, and schedule.
                let applied_ok = no_panic(|| {
                    let partition = Partition::of(&graph);
                    let mut tracker = RestartTracker::new(partition.groups[0].restart);
                    let now = Instant::now();
                    for _ in 0..40 {
                        if let Decision::RestartAfter(delay) =
                            tracker.on_exit(&ExitReason::Exited { code: 1 }, Duration::ZERO, now)
                        {
                            let _ = now + delay;
                        }
                    }
                });
                match applied_ok {
                    Ok(()) => applied += 1,
                    Err(p) => failures.push(format!("{case}: applying it panicked: {p}")),
                }
            }
        }
    }
    eprintln!("engine sweep: {} inputs checked, {ran} ran; {applied} restart policies applied", inputs.len());
    assert!(failures.is_empty(), "{} panics:\n{}", failures.len(), failures.join("\n"));
    assert!(ran > 0 && applied > 0, "the sweep ran nothing");
}
