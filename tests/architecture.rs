//! Architecture invariants of `docs/architecture.md`, checked on the manifests, the sources and
//! the registry themselves.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use cellflow_cli::builtin_registry;
use cellflow_tests::repo_root;

/// One crate of the workspace: its folder (relative to the root), name and every `cellflow-*`
/// crate it depends on, by dependency table (`dependencies`, `dev-dependencies`, ...).
struct Member {
    folder: String,
    name: String,
    deps: BTreeMap<String, Vec<String>>,
    /// Every dependency, ours or not, of any table.
    external: Vec<String>,
}

impl Member {
    fn all_deps(&self) -> impl Iterator<Item = (&str, &str)> {
        self.deps.iter().flat_map(|(table, names)| names.iter().map(move |n| (table.as_str(), n.as_str())))
    }

    /// Whether the crate declares an operator anywhere in its `src/`.
    fn has_operators(&self) -> bool {
        rust_files(&repo_root().join(&self.folder).join("src"))
            .iter()
            .any(|f| fs::read_to_string(f).unwrap_or_default().contains("OperatorSpec::new("))
    }
}

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return files;
    };
    for entry in entries {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(rust_files(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            files.push(path);
        }
    }
    files.sort();
    files
}

fn dep_names(table: Option<&toml::Value>) -> Vec<String> {
    let Some(table) = table.and_then(toml::Value::as_table) else {
        return Vec::new();
    };
    table.keys().cloned().collect()
}

fn cellflow_deps(table: Option<&toml::Value>) -> Vec<String> {
    dep_names(table).into_iter().filter(|k| k.starts_with("cellflow-")).collect()
}

fn manifest(path: &Path) -> toml::Value {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    toml::Value::Table(toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
}

/// Every member of the workspace, from the root manifest's `members`.
fn members() -> Vec<Member> {
    let root = repo_root();
    let workspace = manifest(&root.join("Cargo.toml"));
    let folders = workspace["workspace"]["members"].as_array().expect("workspace members");
    folders
        .iter()
        .map(|folder| {
            let folder = folder.as_str().unwrap().to_string();
            let manifest = manifest(&root.join(&folder).join("Cargo.toml"));
            let name = manifest["package"]["name"].as_str().unwrap().to_string();
            let (mut deps, mut external) = (BTreeMap::new(), Vec::new());
            for table in ["dependencies", "dev-dependencies", "build-dependencies"] {
                deps.insert(table.to_string(), cellflow_deps(manifest.get(table)));
                external.extend(dep_names(manifest.get(table)));
            }
            if let Some(targets) = manifest.get("target").and_then(toml::Value::as_table) {
                for (target, tables) in targets {
                    for table in ["dependencies", "dev-dependencies", "build-dependencies"] {
                        deps.insert(format!("target.{target}.{table}"), cellflow_deps(tables.get(table)));
                        external.extend(dep_names(tables.get(table)));
                    }
                }
            }
            Member { folder, name, deps, external }
        })
        .collect()
}

/// The ground floor: crates every family may use.
const GROUND_FLOOR: [&str; 2] = ["cellflow-schemas", "cellflow-api"];
/// The crate that lets tests of one family use another family's code (the one scene
/// ray-caster); only as a dev-dependency.
const TEST_SUPPORT: &str = "cellflow-test-support";

/// **Invariant:** operator families are leaves. A family (a crate under `operators/` that
/// declares operators) depends only on `schemas`, `runtime/api` and shared library crates that
/// declare no operators — never on another family, the engine or the CLI — so that a family can
/// be built, tested, swapped and reused alone. Tests may use the test-support crate.
#[test]
fn operator_families_depend_only_on_the_ground_floor_and_shared_libraries() {
    let members = members();
    let by_name: BTreeMap<&str, &Member> = members.iter().map(|m| (m.name.as_str(), m)).collect();
    let families: Vec<&Member> =
        members.iter().filter(|m| m.folder.starts_with("operators/") && m.has_operators()).collect();
    assert!(families.len() >= 6, "expected the operator families, found {}", families.len());
    for family in &families {
        for (table, dep) in family.all_deps() {
            if GROUND_FLOOR.contains(&dep) || (dep == TEST_SUPPORT && table.ends_with("dev-dependencies")) {
                continue;
            }
            let target = by_name.get(dep).unwrap_or_else(|| panic!("{} depends on unknown {dep}", family.name));
            assert!(
                !matches!(dep, "cellflow-engine" | "cellflow-cli" | "cellflow-tests"),
                "{} ({table}) depends on {dep}: families never use the runtime",
                family.name
            );
            assert!(
                !target.has_operators(),
                "{} ({table}) depends on {dep}, which declares operators: families are leaves; move the shared \
                 code into a library crate without operators or the message types into schemas",
                family.name
            );
        }
    }
}

/// **Invariant:** shared library crates hold no operators, so depending on one never pulls a
/// family in.
#[test]
fn shared_libraries_declare_no_operators_and_use_no_family() {
    let members = members();
    let families: Vec<&str> = members
        .iter()
        .filter(|m| m.folder.starts_with("operators/") && m.has_operators())
        .map(|m| m.name.as_str())
        .collect();
    let runtime =
        ["cellflow-engine", "cellflow-cli", "cellflow-tests", TEST_SUPPORT, "cellflow-api", "cellflow-schemas"];
    for member in members.iter().filter(|m| !families.contains(&m.name.as_str()) && !runtime.contains(&m.name.as_str()))
    {
        assert!(!member.has_operators(), "{} declares an operator but is not an operator family", member.name);
        for (table, dep) in member.all_deps() {
            assert!(
                !families.contains(&dep) && !matches!(dep, "cellflow-engine" | "cellflow-cli"),
                "shared library {} ({table}) depends on {dep}",
                member.name
            );
        }
    }
}

/// **Invariant:** the operator contract stays tiny: `runtime/api` depends on nothing of ours but
/// `schemas`.
#[test]
fn api_depends_only_on_schemas() {
    let members = members();
    let api = members.iter().find(|m| m.name == "cellflow-api").unwrap();
    let ours: Vec<_> = api.all_deps().filter(|(table, _)| *table == "dependencies").map(|(_, d)| d).collect();
    assert_eq!(ours, vec!["cellflow-schemas"]);
}

/// The file an operator must live in: `op: robot/ur-rtde` → `operators/robot/src/ops/ur_rtde.rs`.
fn expected_source(name: &str) -> String {
    let (family, op) = name.split_once('/').unwrap_or_else(|| panic!("`{name}` is not family/name"));
    format!("operators/{family}/src/ops/{}.rs", op.replace('-', "_"))
}

/// **Invariant:** a reader goes from any `op:` in a graph file to its file in one step: every
/// registered operator is declared in `operators/<family>/src/ops/<name>.rs`.
#[test]
fn every_registered_operator_lives_at_its_path() {
    let registry = builtin_registry();
    let mut wrong = Vec::new();
    for entry in registry.iter() {
        let expected = expected_source(entry.spec.name);
        let source = entry.spec.source.replace('\\', "/");
        if source != expected {
            wrong.push(format!("{} is declared in {source}, expected {expected}", entry.spec.name));
        }
        assert!(repo_root().join(&expected).is_file() || !wrong.is_empty(), "{expected} is not a file");
    }
    assert!(wrong.is_empty(), "operators outside their files:\n  {}", wrong.join("\n  "));
}

/// **Invariant:** an `ops/` folder holds operators only: each file in it (but `mod.rs`) is the
/// file of a registered operator.
#[test]
fn every_ops_file_is_a_registered_operator() {
    let registry = builtin_registry();
    let registered: Vec<String> = registry.iter().map(|e| expected_source(e.spec.name)).collect();
    let root = repo_root();
    let mut stray = Vec::new();
    for family in fs::read_dir(root.join("operators")).unwrap() {
        let ops = family.unwrap().path().join("src/ops");
        for file in rust_files(&ops) {
            let relative = file.strip_prefix(&root).unwrap().to_string_lossy().replace('\\', "/");
            if !relative.ends_with("/mod.rs") && !registered.contains(&relative) {
                stray.push(relative);
            }
        }
    }
    assert!(stray.is_empty(), "files in ops/ that are no registered operator: {stray:?}");
}

/// **Invariant:** only `llm-client` speaks HTTP to model servers: no other crate of the workspace
/// names an HTTP client crate (its loopback test server is a test-support crate beside it).
#[test]
fn only_the_llm_client_speaks_http() {
    const HTTP_CLIENTS: [&str; 6] = ["ureq", "reqwest", "hyper", "isahc", "attohttpc", "async-openai"];
    let members = members();
    for member in &members {
        if member.name == "cellflow-llm-client" {
            continue;
        }
        for client in HTTP_CLIENTS {
            assert!(
                !member.external.iter().any(|d| d == client),
                "{} depends on {client}; go through cellflow-llm-client",
                member.name
            );
        }
    }
    let client = members.iter().find(|m| m.name == "cellflow-llm-client").expect("the client crate");
    assert!(client.external.iter().any(|d| d == "ureq"), "the client crate is where HTTP lives");
}
