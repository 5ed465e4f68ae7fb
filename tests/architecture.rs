//! Architecture invariants of `docs/architecture.md`, checked on the manifests themselves.

use std::fs;

use cellflow_tests::repo_root;

fn dependencies_of(manifest: &str) -> Vec<String> {
    // Dependency names are the keys of the [dependencies] tables; a line-level scan is enough
    // for our manifests, which keep one dependency per line.
    let mut in_deps = false;
    let mut deps = Vec::new();
    for line in manifest.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_deps = line.ends_with("dependencies]");
            continue;
        }
        if in_deps && let Some((name, _)) = line.split_once('=') {
            deps.push(name.trim().trim_end_matches(".workspace").to_string());
        }
    }
    deps
}

/// **Invariant:** operator crates depend on `schemas` and `runtime/api`, never on `runtime/engine`
/// (nor on the CLI), so an operator can be built, tested and reused without the runtime.
#[test]
fn operator_crates_do_not_depend_on_the_engine() {
    let operators = repo_root().join("operators");
    let mut checked = 0;
    for entry in fs::read_dir(&operators).expect("operators/ exists") {
        let manifest = entry.unwrap().path().join("Cargo.toml");
        let Ok(text) = fs::read_to_string(&manifest) else {
            continue;
        };
        let deps = dependencies_of(&text);
        for forbidden in ["cellflow-engine", "cellflow-cli"] {
            assert!(
                !deps.iter().any(|d| d == forbidden),
                "{} depends on {forbidden}; operator crates may only use cellflow-api and cellflow-schemas",
                manifest.display()
            );
        }
        checked += 1;
    }
    assert!(checked >= 3, "expected at least 3 operator crates, found {checked}");
}

/// **Invariant:** the operator contract stays tiny: `runtime/api` depends on nothing of ours but
/// `schemas`.
#[test]
fn api_depends_only_on_schemas() {
    let text = fs::read_to_string(repo_root().join("runtime/api/Cargo.toml")).unwrap();
    let ours: Vec<_> = dependencies_of(&text).into_iter().filter(|d| d.starts_with("cellflow-")).collect();
    assert_eq!(ours, vec!["cellflow-schemas".to_string()]);
}

/// **Invariant:** only `llm-client` speaks HTTP to model servers: no other manifest in the
/// workspace names an HTTP client crate.
#[test]
fn only_the_llm_client_speaks_http() {
    const HTTP_CLIENTS: [&str; 6] = ["ureq", "reqwest", "hyper", "isahc", "attohttpc", "async-openai"];
    let root = repo_root();
    let mut manifests = vec![root.join("schemas/Cargo.toml"), root.join("formats/Cargo.toml")];
    for folder in ["runtime", "operators"] {
        for entry in fs::read_dir(root.join(folder)).unwrap() {
            manifests.push(entry.unwrap().path().join("Cargo.toml"));
        }
    }
    let mut checked = 0;
    for manifest in manifests {
        let Ok(text) = fs::read_to_string(&manifest) else { continue };
        let deps = dependencies_of(&text);
        for client in HTTP_CLIENTS {
            assert!(
                !deps.iter().any(|d| d == client),
                "{} depends on {client}; go through cellflow-llm-client",
                manifest.display()
            );
        }
        checked += 1;
    }
    assert!(checked >= 8, "checked {checked} manifests");
    let client = fs::read_to_string(root.join("llm-client/Cargo.toml")).unwrap();
    assert!(dependencies_of(&client).iter().any(|d| d == "ureq"), "the client crate is where HTTP lives");
}
