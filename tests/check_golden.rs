//! Golden tests of the graph checker: every file in `tests/graphs/bad/` is one class of mistake
//! (its name says which); checking it must print exactly `NAME.expected`, the short-format
//! diagnostics (`FILE:LINE:COL: error: MESSAGE`). A `NAME.set` file holds `--set` arguments,
//! one per line. Every file in `tests/graphs/ok/` must load, and draw exactly as its
//! `NAME.mmd` (Mermaid) and `NAME.dot` (Graphviz) goldens.
//!
//! `UPDATE_GOLDEN=1 cargo test -p cellflow-tests --test check_golden` rewrites the goldens;
//! review every change by hand (line and column included) before committing it.

use std::fs;
use std::path::{Path, PathBuf};

use cellflow_api::{
    InitContext, ListLen, Operator, OperatorError, OperatorKind, OperatorSpec, ParamSpec, ParamType, ParamValue,
    Params, PortSpec, PortType, PoseConvention, Registry,
};
use cellflow_engine::diagnostic::DiagnosticKind;
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_engine::render;
use cellflow_schemas::type_names;
use cellflow_tests::repo_root;

/// A sink that takes `cellflow/Image` only. No built-in operator has a typed input yet, and
/// the type-mismatch fixture needs one.
struct ImageSink;

impl Operator for ImageSink {
    fn spec() -> OperatorSpec {
        OperatorSpec::new("test/image-sink", OperatorKind::Sink, "takes images only (golden tests)")
            .input(PortSpec::new("image", PortType::Named(type_names::IMAGE), "an image"))
            .input(PortSpec::new("tick", PortType::Named(type_names::TICK), "a tick").optional())
    }

    fn new(_: &Params, _: &InitContext) -> Result<ImageSink, OperatorError> {
        Ok(ImageSink)
    }
}

/// A sink with one parameter of each list type, for the list fixtures (`list_*.yaml`,
/// `pose_quaternion.yaml`), so they do not depend on which built-in operator uses which type.
struct Arm;

impl Operator for Arm {
    fn spec() -> OperatorSpec {
        let joint = std::f64::consts::TAU;
        OperatorSpec::new("test/arm", OperatorKind::Sink, "list parameters (golden tests)")
            .input(PortSpec::new("in", PortType::Any, "anything").optional())
            .param(ParamSpec::with_default(
                "joints",
                ParamType::FloatList { len: ListLen::exactly(6), min: Some(-joint), max: Some(joint) },
                [0.0; 6],
                "joint angles (rad)",
            ))
            .param(ParamSpec::with_default(
                "classes",
                ParamType::StringList { len: ListLen::between(1, 16) },
                ["floor"],
                "class names",
            ))
            .param(ParamSpec::with_default(
                "capsules",
                ParamType::FloatRows { columns: 7, rows: ListLen::any(), min: Some(-5.0), max: Some(5.0) },
                ParamValue::List(vec![]),
                "capsules [ax, ay, az, bx, by, bz, radius] (m)",
            ))
            .param(ParamSpec::with_default(
                "tcp",
                ParamType::Pose(PoseConvention::XyzQuaternion),
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                "tool centre point in the base frame",
            ))
    }

    fn new(_: &Params, _: &InitContext) -> Result<Arm, OperatorError> {
        Ok(Arm)
    }
}

fn registry() -> Registry {
    let mut registry = cellflow_cli::builtin_registry();
    registry.register::<ImageSink>().register::<Arm>();
    registry
}

fn updating() -> bool {
    std::env::var_os("UPDATE_GOLDEN").is_some_and(|v| v == "1")
}

/// Files in `dir` ending in `.ext`, sorted.
fn files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|entry| entry.expect("directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    files.sort();
    files
}

/// The source as the CLI would see it when run from the repository root, so the goldens show
/// `tests/graphs/...` paths, not this machine's.
fn source(path: &Path) -> GraphSource {
    let relative = path.strip_prefix(repo_root()).expect("fixture under the repo").to_path_buf();
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    GraphSource { path: relative, text }
}

fn overrides_for(graph: &Path) -> Vec<Override> {
    let set = graph.with_extension("set");
    let Ok(text) = fs::read_to_string(&set) else { return Vec::new() };
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| Override::parse(l).unwrap_or_else(|e| panic!("{}: {e}", set.display())))
        .collect()
}

/// Compares `actual` with the golden file, or rewrites it under `UPDATE_GOLDEN=1`; returns a
/// description of the mismatch.
fn compare(golden: &Path, actual: &str) -> Option<String> {
    if updating() {
        fs::write(golden, actual).unwrap_or_else(|e| panic!("cannot write {}: {e}", golden.display()));
        return None;
    }
    let expected = fs::read_to_string(golden).unwrap_or_default();
    (expected != actual).then(|| format!("{} differs.\n--- expected\n{expected}--- actual\n{actual}", golden.display()))
}

#[test]
fn every_bad_graph_gives_its_expected_diagnostics() {
    let dir = repo_root().join("tests/graphs/bad");
    let graphs = files(&dir, "yaml");
    assert!(graphs.len() >= 18, "the fixtures are missing: {}", dir.display());
    let registry = registry();
    let mut failures = Vec::new();
    for path in &graphs {
        let result = load_graph(&source(path), &registry, &overrides_for(path));
        let Err(diagnostics) = result else {
            failures.push(format!("{} loaded without problems", path.display()));
            continue;
        };
        for d in diagnostics.iter() {
            if d.hint.as_deref().is_none_or(str::is_empty) {
                failures.push(format!("{} has no hint", d.render_short()));
            }
        }
        failures.extend(compare(&path.with_extension("expected"), &diagnostics.render_short()));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Each class of problem the issue lists has a fixture that produces it.
#[test]
fn every_problem_class_has_a_fixture() {
    let dir = repo_root().join("tests/graphs/bad");
    let registry = registry();
    let mut seen = Vec::new();
    for path in files(&dir, "yaml") {
        if let Err(diagnostics) = load_graph(&source(&path), &registry, &overrides_for(&path)) {
            seen.extend(diagnostics.iter().map(|d| d.kind));
        }
    }
    let classes = [
        DiagnosticKind::YamlSyntax,
        DiagnosticKind::UnknownField,
        DiagnosticKind::UnsupportedField,
        DiagnosticKind::MissingField,
        DiagnosticKind::InvalidValue,
        DiagnosticKind::UnknownOperator,
        DiagnosticKind::UnknownInput,
        DiagnosticKind::UnknownOutput,
        DiagnosticKind::TypeMismatch,
        DiagnosticKind::UnknownParam,
        DiagnosticKind::ParamType,
        DiagnosticKind::ParamRange,
        DiagnosticKind::MissingInput,
        DiagnosticKind::MissingParam,
        DiagnosticKind::DuplicateKey,
        DiagnosticKind::UnknownSourceNode,
        DiagnosticKind::Cycle,
        DiagnosticKind::BadOverride,
    ];
    let missing: Vec<_> = classes.iter().filter(|c| !seen.contains(c)).collect();
    assert!(missing.is_empty(), "no fixture produces {missing:?}");
}

/// The multi-problem fixture reports every problem, not just the first.
#[test]
fn one_file_with_many_problems_reports_them_all() {
    let path = repo_root().join("tests/graphs/bad/multiple_problems.yaml");
    let diagnostics = load_graph(&source(&path), &registry(), &[]).expect_err("problems");
    let kinds: Vec<DiagnosticKind> = diagnostics.iter().map(|d| d.kind).collect();
    assert_eq!(
        kinds,
        [
            DiagnosticKind::MissingParam,
            DiagnosticKind::ParamType,
            DiagnosticKind::UnknownParam,
            DiagnosticKind::UnsupportedField,
            DiagnosticKind::UnknownOperator,
            DiagnosticKind::ParamRange,
            DiagnosticKind::UnknownOutput,
            DiagnosticKind::UnknownSourceNode,
            DiagnosticKind::DuplicateKey,
        ]
    );
}

/// A planned trajectory wired straight to the arm is refused, and the hint names the operator
/// that produces what the arm takes: the safety gate.
#[test]
fn a_trajectory_wired_past_the_gate_is_refused_naming_robot_safety() {
    let path = repo_root().join("tests/graphs/bad/unchecked_trajectory.yaml");
    let diagnostics = load_graph(&source(&path), &registry(), &[]).expect_err("the bypass is refused");
    let mismatch: Vec<_> = diagnostics.iter().filter(|d| d.kind == DiagnosticKind::TypeMismatch).collect();
    assert_eq!(mismatch.len(), 1, "{}", diagnostics.render_short());
    let d = mismatch[0];
    assert!(d.message.contains("input `trajectory` of node `arm`"), "{}", d.message);
    assert!(d.message.contains("cellflow/CheckedTrajectory"), "{}", d.message);
    let hint = d.hint.as_deref().unwrap_or_default();
    assert_eq!(
        hint,
        "put `robot/safety` (output `accepted`) in between: it takes cellflow/Trajectory and produces cellflow/CheckedTrajectory"
    );
}

/// The gate is the only source of what an arm driver takes.
#[test]
fn only_robot_safety_produces_checked_trajectories() {
    let registry = cellflow_cli::builtin_registry();
    let producers: Vec<&str> = registry
        .iter()
        .filter(|e| e.spec.outputs.iter().any(|p| p.ty == PortType::Named(type_names::CHECKED_TRAJECTORY)))
        .map(|e| e.spec.name)
        .collect();
    assert_eq!(producers, ["robot/safety"]);
    let arm = registry.get("robot/ur-rtde").expect("the arm driver is registered");
    let inputs: Vec<&PortType> = arm.spec.inputs.iter().map(|p| &p.ty).collect();
    assert_eq!(inputs, [&PortType::Named(type_names::CHECKED_TRAJECTORY)]);
}

#[test]
fn every_good_graph_loads_and_draws_as_its_goldens() {
    let dir = repo_root().join("tests/graphs/ok");
    let graphs = files(&dir, "yaml");
    assert!(!graphs.is_empty(), "no fixtures in {}", dir.display());
    let registry = registry();
    let mut failures = Vec::new();
    for path in &graphs {
        match load_graph(&source(path), &registry, &[]) {
            Ok(graph) => {
                failures.extend(compare(&path.with_extension("mmd"), &render::mermaid(&graph)));
                failures.extend(compare(&path.with_extension("dot"), &render::dot(&graph)));
            }
            Err(diagnostics) => failures.push(diagnostics.render_short()),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
