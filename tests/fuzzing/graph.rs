//! Targets of the graph loader: YAML text through `load_graph` (parse, shape, resolve against
//! the built-in registry, overrides none), as `cellflow check` runs it.

use std::cell::OnceCell;
use std::path::PathBuf;

use arbitrary::Unstructured;
use cellflow_api::{ParamType, Registry};
use cellflow_engine::loader::{GraphSource, load_graph};

use crate::repo_root;

thread_local! {
    static REGISTRY: OnceCell<Registry> = const { OnceCell::new() };
}

/// The loaded file's name: in `graphs/`, so relative paths in it resolve as in a shipped graph.
fn source_path() -> PathBuf {
    repo_root().join("graphs").join("fuzz-input.yaml")
}

fn load(text: String) -> Result<(), String> {
    let source = GraphSource { path: source_path(), text };
    REGISTRY.with(|r| {
        let registry = r.get_or_init(cellflow_cli::builtin_registry);
        load_graph(&source, registry, &[]).map(|_| ()).map_err(|d| d.to_string())
    })
}

/// Loads `input` (as UTF-8, invalid sequences replaced) as a graph file.
pub fn run_yaml(input: &[u8]) -> Result<(), String> {
    load(String::from_utf8_lossy(input).into_owned())
}

fn yaml_files(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

/// The shipped graphs and the loader's golden test graphs (valid and invalid ones).
pub fn yaml_seeds() -> Vec<Vec<u8>> {
    let root = repo_root();
    let mut files = yaml_files(&root.join("graphs"));
    files.extend(yaml_files(&root.join("tests/graphs/ok")));
    files.extend(yaml_files(&root.join("tests/graphs/bad")));
    let mut seeds: Vec<Vec<u8>> = files.iter().filter_map(|f| std::fs::read(f).ok()).collect();
    // YAML features a graph never needs but a parser must survive.
    seeds.push(b"graph: g\nnodes:\n  a: &x\n    op: debug/print\n  b: *x\n  c: { <<: *x }\n".to_vec());
    seeds.push(b"graph: !!binary aGk=\nnodes: [[[[[[[[[[]]]]]]]]]]\n".to_vec());
    seeds
}

/// One generated value of a parameter: any YAML kind, sized within bounds.
fn value(u: &mut Unstructured<'_>, depth: usize) -> arbitrary::Result<String> {
    let top = if depth >= 2 { 5 } else { 7 };
    Ok(match u.int_in_range(0..=top)? {
        0 => format!("{}", u.arbitrary::<i64>()?),
        1 => {
            let v: f64 = u.arbitrary()?;
            if v.is_finite() { format!("{v:?}") } else { ".nan".into() }
        }
        2 => ["true", "false", "null", "~", "''", ".inf", "-.inf", "0x1f", "1e400"][u.choose_index(9)?].to_string(),
        3 => {
            let s: String = u.arbitrary()?;
            format!("{:?}", s.chars().take(40).collect::<String>())
        }
        4 => ["hammer", "data/ch5/hammer_and_nail.ply", "/nonexistent", "out/x", "latest", "a,b,c"]
            [u.choose_index(6)?]
        .to_string(),
        5 => "[]".into(),
        6 => {
            let n = u.int_in_range(0..=8)?;
            let items: arbitrary::Result<Vec<String>> = (0..n).map(|_| value(u, depth + 1)).collect();
            format!("[{}]", items?.join(", "))
        }
        _ => {
            let n = u.int_in_range(0..=3)?;
            let items: arbitrary::Result<Vec<String>> =
                (0..n).map(|i| Ok(format!("k{i}: {}", value(u, depth + 1)?))).collect();
            format!("{{ {} }}", items?.join(", "))
        }
    })
}

fn number_in(u: &mut Unstructured<'_>, min: Option<f64>, max: Option<f64>) -> arbitrary::Result<String> {
    let (lo, hi) = (min.unwrap_or(-10.0), max.unwrap_or(10.0).max(min.unwrap_or(-10.0)));
    let (lo, hi) = (lo.max(-1e6), hi.min(1e6));
    let fraction = f64::from(u.int_in_range(0..=1000u32)?) / 1000.0;
    Ok(match u.int_in_range(0..=29)? {
        // Just outside the range, or the range's ends.
        0 => format!("{:?}", lo - 1.0),
        1 => format!("{:?}", hi + 1.0),
        2 => format!("{lo:?}"),
        _ => format!("{:?}", lo + (hi - lo).max(0.0) * fraction),
    })
}

/// A value of the parameter's own type (lists of the right kind, numbers mostly in range,
/// choices from the list), so that generated graphs get past the parameter checks.
fn typed_value(u: &mut Unstructured<'_>, ty: &ParamType) -> arbitrary::Result<String> {
    let list = |u: &mut Unstructured<'_>, n: usize, min, max| -> arbitrary::Result<String> {
        let items: arbitrary::Result<Vec<String>> = (0..n).map(|_| number_in(u, min, max)).collect();
        Ok(format!("[{}]", items?.join(", ")))
    };
    Ok(match ty {
        ParamType::Bool => ["true", "false"][u.choose_index(2)?].to_string(),
        ParamType::Int { min, max } => {
            let text = number_in(u, min.map(|v| v as f64), max.map(|v| v as f64))?;
            format!("{}", text.parse::<f64>().unwrap_or(0.0).round() as i64)
        }
        ParamType::Float { min, max } => number_in(u, *min, *max)?,
        ParamType::String => ["fuzz", "cup", "world", ""][u.choose_index(4)?].to_string(),
        ParamType::Path => {
            ["data/ch5/hammer_and_nail.ply", "out/fuzz", "scenes", "/nonexistent/x"][u.choose_index(4)?].to_string()
        }
        ParamType::Choice(choices) if !choices.is_empty() => choices[u.choose_index(choices.len())?].to_string(),
        ParamType::FloatList { min, max, .. } => {
            let n = u.int_in_range(0..=8)?;
            list(u, n, *min, *max)?
        }
        ParamType::StringList { .. } => {
            let n = u.int_in_range(0..=3)?;
            format!("[{}]", ["cup", "hammer", "nail", " "][..n].join(", "))
        }
        ParamType::FloatRows { columns, min, max, .. } => {
            let rows = u.int_in_range(0..=3)?;
            let mut out = Vec::new();
            for _ in 0..rows {
                let n = if u.ratio(9, 10)? { *columns } else { columns + 1 };
                out.push(list(u, n.min(16), *min, *max)?);
            }
            format!("[{}]", out.join(", "))
        }
        ParamType::Pose(_) => {
            let n = [6, 7, 7, 3][u.choose_index(4)?];
            if n == 7 && u.ratio(1, 2)? {
                "[0.1, 0.2, 0.3, 0, 0, 0, 1]".into()
            } else {
                list(u, n, Some(-2.0), Some(2.0))?
            }
        }
        _ => value(u, 0)?,
    })
}

/// Structured target: a graph file written from `arbitrary` choices over the registry — real
/// operators, their real port and parameter names (and some wrong ones), wired to earlier
/// nodes' outputs, timers or nothing, with parameter values of every YAML kind.
pub fn run_generated(input: &[u8]) -> Result<(), String> {
    let mut u = Unstructured::new(input);
    let text = REGISTRY.with(|r| {
        let registry = r.get_or_init(cellflow_cli::builtin_registry);
        let specs: Vec<_> = registry.iter().map(|e| &e.spec).collect();
        write_graph(&mut u, &specs)
    });
    load(text.unwrap_or_default())
}

fn write_graph(u: &mut Unstructured<'_>, specs: &[&cellflow_api::OperatorSpec]) -> arbitrary::Result<String> {
    let mut out = String::from("graph: fuzz\nnodes:\n");
    let count = u.int_in_range(1..=6)?;
    let mut nodes: Vec<(String, &cellflow_api::OperatorSpec)> = Vec::new();
    for n in 0..count {
        let spec = specs[u.choose_index(specs.len())?];
        let id = format!("n{n}");
        out.push_str(&format!("  {id}:\n    op: {}\n", if u.ratio(1, 50)? { "robot/no-such-op" } else { spec.name }));
        if !spec.params.is_empty() && u.ratio(3, 4)? {
            out.push_str("    params:\n");
            for p in &spec.params {
                // A parameter without a default is required: usually given.
                let give = if p.default.is_none() { u.ratio(9, 10)? } else { u.ratio(1, 2)? };
                if give {
                    let v = if u.ratio(19, 20)? { typed_value(u, &p.ty)? } else { value(u, 0)? };
                    out.push_str(&format!("      {}: {v}\n", p.name));
                }
            }
            if u.ratio(1, 10)? {
                out.push_str(&format!("      bogus: {}\n", value(u, 0)?));
            }
        }
        if !spec.inputs.is_empty() {
            out.push_str("    inputs:\n");
            for port in &spec.inputs {
                if !port.required && u.ratio(1, 3)? {
                    continue;
                }
                let source = if !nodes.is_empty() && u.ratio(3, 4)? {
                    let (from, from_spec) = &nodes[u.choose_index(nodes.len())?];
                    let output = if from_spec.outputs.is_empty() {
                        "out".to_string()
                    } else {
                        from_spec.outputs[u.choose_index(from_spec.outputs.len())?].name.to_string()
                    };
                    format!("{from}.{output}")
                } else {
                    let sources =
                        ["timer/100ms", "timer/hz/30", "timer/1s", "timer/0s", "timer/hz/0", "n9.out", "self"];
                    let wrong = u.ratio(1, 10)?;
                    sources[if wrong { 3 + u.choose_index(4)? } else { u.choose_index(3)? }].to_string()
                };
                if u.ratio(1, 6)? {
                    let policy = ["latest", "block", "drop-oldest", "latest", "bogus"][u.choose_index(5)?];
                    let queue = u.int_in_range(0..=5)?;
                    out.push_str(&format!(
                        "      {}: {{ from: {source}, policy: {policy}, queue: {queue} }}\n",
                        port.name
                    ));
                } else {
                    out.push_str(&format!("      {}: {source}\n", port.name));
                }
            }
        }
        nodes.push((id, spec));
    }
    Ok(out)
}
