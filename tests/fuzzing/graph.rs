//! Targets of the graph loader: YAML text through `load_graph` (parse, shape, resolve against
//! the built-in registry, overrides none), as `cellflow check` runs it.

use std::cell::OnceCell;
use std::path::PathBuf;

use arbitrary::Unstructured;
use cellflow_api::Registry;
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
        out.push_str(&format!("  {id}:\n    op: {}\n", if u.ratio(1, 20)? { "robot/no-such-op" } else { spec.name }));
        if !spec.params.is_empty() && u.ratio(3, 4)? {
            out.push_str("    params:\n");
            for p in &spec.params {
                if u.ratio(1, 2)? {
                    out.push_str(&format!("      {}: {}\n", p.name, value(u, 0)?));
                }
            }
            if u.ratio(1, 10)? {
                out.push_str(&format!("      bogus: {}\n", value(u, 0)?));
            }
        }
        if !spec.inputs.is_empty() {
            out.push_str("    inputs:\n");
            for port in &spec.inputs {
                if !u.ratio(4, 5)? {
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
                    ["timer/100ms", "timer/hz/30", "timer/0s", "timer/hz/0", "n9.out", "self"][u.choose_index(6)?]
                        .to_string()
                };
                if u.ratio(1, 6)? {
                    let policy = ["latest", "block", "drop-oldest", "bogus"][u.choose_index(4)?];
                    let queue = u.int_in_range(0..=5)?;
                    let feedback = u.ratio(1, 2)?;
                    out.push_str(&format!(
                        "      {}: {{ from: {source}, policy: {policy}, queue: {queue}, feedback: {feedback} }}\n",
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
