//! `docs/graph.schema.json` is what `cellflow schema` prints for the operators of this build,
//! and every graph the repository ships (and every good test graph) is valid against it, read
//! by a JSON Schema validator as an editor would read it. Each such graph also names the schema
//! on its first line, relative to its own folder, for the YAML language server.
//!
//! After adding or changing an operator: `cargo run -p cellflow-cli -- schema > docs/graph.schema.json`.

use std::fs;
use std::path::{Path, PathBuf};

use cellflow_tests::repo_root;

const SCHEMA: &str = "docs/graph.schema.json";

fn committed_schema() -> serde_json::Value {
    let text = fs::read_to_string(repo_root().join(SCHEMA)).expect("docs/graph.schema.json is committed");
    serde_json::from_str(&text).expect("the committed schema is JSON")
}

/// Every graph file that must follow the schema: `graphs/*.yaml` and `tests/graphs/ok/*.yaml`.
fn shipped_graphs() -> Vec<PathBuf> {
    let mut files = Vec::new();
    for dir in ["graphs", "tests/graphs/ok"] {
        let listed = fs::read_dir(repo_root().join(dir)).expect("graph folder");
        files.extend(listed.map(|e| e.expect("entry").path()).filter(|p| p.extension().is_some_and(|e| e == "yaml")));
    }
    files.sort();
    assert!(files.len() >= 5, "too few graphs found: {files:?}");
    files
}

#[test]
fn the_committed_schema_is_what_cellflow_schema_prints() {
    let fresh = cellflow_cli::graph_schema_text(&cellflow_cli::builtin_registry()) + "\n";
    let committed = fs::read_to_string(repo_root().join(SCHEMA)).unwrap_or_default();
    assert!(
        fresh == committed,
        "{SCHEMA} is out of date; regenerate it with `cargo run -p cellflow-cli -- schema > {SCHEMA}`"
    );
}

#[test]
fn every_shipped_graph_is_valid_against_the_schema() {
    let validator = jsonschema::validator_for(&committed_schema()).expect("the schema is a valid JSON Schema");
    let mut failures = Vec::new();
    for path in shipped_graphs() {
        let text = fs::read_to_string(&path).expect("readable graph");
        let graph: serde_json::Value = match serde_saphyr::from_str(&text) {
            Ok(graph) => graph,
            Err(e) => {
                failures.push(format!("{}: not YAML the validator can read: {e}", path.display()));
                continue;
            }
        };
        for error in validator.iter_errors(&graph) {
            failures.push(format!("{}: at `{}`: {error}", path.display(), error.instance_path()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_shipped_graph_names_the_schema_on_its_first_line() {
    let schema = repo_root().join(SCHEMA);
    for path in shipped_graphs() {
        let text = fs::read_to_string(&path).expect("readable graph");
        let first = text.lines().next().unwrap_or_default();
        let named = first.strip_prefix("# yaml-language-server: $schema=").unwrap_or_else(|| {
            panic!("{}: the first line should be `# yaml-language-server: $schema=...`, not `{first}`", path.display())
        });
        let folder = path.parent().unwrap_or(Path::new("."));
        let points_at = folder.join(named).canonicalize().ok();
        assert_eq!(points_at, schema.canonicalize().ok(), "{}: `{named}` is not {SCHEMA}", path.display());
    }
}

/// The schema refuses what `cellflow check` refuses among the things it can see, so that an
/// editor underlines them: an unknown operator, a parameter of the wrong type or out of range,
/// a list of the wrong length, an unknown input port, a queue beyond its bound.
#[test]
fn the_schema_refuses_the_mistakes_it_can_see() {
    let validator = jsonschema::validator_for(&committed_schema()).expect("a valid schema");
    let check = |yaml: &str| -> bool {
        let graph: serde_json::Value = serde_saphyr::from_str(yaml).expect("YAML");
        validator.is_valid(&graph)
    };
    let good = "graph: g\nnodes:\n  cam: { op: camera/replay, params: { path: data, fps: 15 } }\n  \
                print: { op: debug/print, inputs: { in: { from: cam.rgbd, queue: 2, policy: drop-oldest } } }\n";
    assert!(check(good), "the good graph is valid");
    for (what, bad) in [
        ("an unknown operator", good.replace("debug/print", "debug/prnt")),
        ("a number as a string", good.replace("fps: 15", "fps: fast")),
        ("a number out of range", good.replace("fps: 15", "fps: -1")),
        ("an unknown parameter", good.replace("fps: 15", "fsp: 15")),
        ("a missing required parameter", good.replace("path: data, ", "")),
        ("an unknown input", good.replace("in: {", "input: {")),
        ("a queue too deep", good.replace("queue: 2", "queue: 5000")),
        ("an unknown node field", good.replace("op: debug/print,", "op: debug/print, machine: x,")),
        ("a bad input source", good.replace("from: cam.rgbd", "from: cam")),
    ] {
        assert!(!check(&bad), "the schema should refuse {what}:\n{bad}");
    }
}
