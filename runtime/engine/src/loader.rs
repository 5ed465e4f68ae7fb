//! Graph files in, a checked [`Graph`] out — or every problem in the file at once.
//!
//! A key design decision here is to validate by walking a position-carrying YAML tree
//! ([`yaml_tree`]) instead of deserialising straight into typed structs: serde stops at the
//! first error, and a user fixing a graph wants all of them, each with file, line, column and
//! a hint. The work runs in three passes, each collecting [`Diagnostic`]s rather than stopping:
//!
//! 1. [`document`]: the shape of the file — known keys only, right YAML kinds, node ids,
//!    input sources (`NODE.OUTPUT`, `timer/100ms`), duplicate keys;
//! 2. [`resolve`]: against the [`Registry`] — operators, ports, parameters (typed by
//!    [`param_value`], `--set` overrides applied), wiring, cycles, message types in
//!    topological order;
//! 3. only when nothing was reported, the [`Graph`] is built.

mod deployment;
mod document;
mod input_source;
mod nearest;
mod param_value;
pub mod redact;
mod resolve;
mod yaml_tree;

pub(crate) use input_source::timer_name;

use std::io;
use std::path::{Path, PathBuf};

use cellflow_api::Registry;

use crate::diagnostic::{Diagnostic, DiagnosticKind, Diagnostics};
use crate::model::Graph;
use crate::overrides::Override;
use yaml_tree::Position;

/// A graph file's name and text. The name is shown in diagnostics exactly as given, and its
/// folder is where relative paths in the file are resolved from.
#[derive(Clone, Debug)]
pub struct GraphSource {
    pub path: PathBuf,
    pub text: String,
}

impl GraphSource {
    /// Reads `path` (UTF-8 text).
    pub fn read(path: impl AsRef<Path>) -> io::Result<GraphSource> {
        let path = path.as_ref();
        Ok(GraphSource { path: path.to_path_buf(), text: std::fs::read_to_string(path)? })
    }

    /// The folder relative paths written in the file are resolved against.
    fn base_dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new(""))
    }
}

/// Checks a graph file against `registry`, applies `overrides`, and returns the checked graph,
/// or every problem found (YAML syntax errors stop the check early: there is no tree to walk).
pub fn load_graph(source: &GraphSource, registry: &Registry, overrides: &[Override]) -> Result<Graph, Diagnostics> {
    let mut sink = DiagnosticSink::new(source.path.display().to_string());
    let tree = match yaml_tree::parse(&source.text) {
        Ok(tree) => tree,
        Err(err) => {
            let pos = err.pos.unwrap_or(Position { line: 1, column: 1, len: 0 });
            sink.error(
                DiagnosticKind::YamlSyntax,
                pos,
                format!("invalid YAML: {}", err.message),
                Some("fix the YAML syntax first; the graph is checked once the file parses".into()),
            );
            return Err(sink.finish());
        }
    };
    let doc = document::read(&tree, &mut sink);
    let graph = resolve::resolve(&doc, registry, overrides, source.base_dir(), &mut sink);
    match graph {
        Some(graph) if sink.is_empty() => Ok(graph),
        _ => Err(sink.finish()),
    }
}

/// What to tell someone who asked for operator `name` that `registry` does not have: the
/// nearest names, or all of them when the registry is small.
pub fn operator_hint(registry: &Registry, name: &str) -> String {
    let names: Vec<&str> = registry.names().collect();
    nearest::suggestion(name, names.iter().copied(), "known operators", "`cellflow ops` lists the operators")
}

/// Collects diagnostics for one file while the passes run.
pub(crate) struct DiagnosticSink {
    file: String,
    diagnostics: Vec<Diagnostic>,
}

impl DiagnosticSink {
    fn new(file: String) -> DiagnosticSink {
        DiagnosticSink { file, diagnostics: Vec::new() }
    }

    fn error(&mut self, kind: DiagnosticKind, pos: Position, message: impl Into<String>, hint: Option<String>) {
        self.diagnostics.push(Diagnostic {
            kind,
            file: self.file.clone(),
            line: pos.line.max(1),
            column: pos.column.max(1),
            len: pos.len,
            message: message.into(),
            hint,
            snippet: None,
        });
    }

    /// A problem in the `number`th (1-based) `--set` argument: the line is that number and the
    /// column a column in the argument, which is shown as the snippet.
    fn override_error(
        &mut self,
        number: usize,
        argument: String,
        column: u32,
        len: u32,
        message: impl Into<String>,
        hint: Option<String>,
    ) {
        self.diagnostics.push(Diagnostic {
            kind: DiagnosticKind::BadOverride,
            file: crate::diagnostic::OVERRIDE_FILE.to_string(),
            line: u32::try_from(number).unwrap_or(u32::MAX),
            column,
            len,
            message: message.into(),
            hint,
            snippet: Some(argument),
        });
    }

    fn is_empty(&self) -> bool {
        self.diagnostics.is_empty()
    }

    fn finish(self) -> Diagnostics {
        let mut diagnostics = Diagnostics(self.diagnostics);
        diagnostics.sort();
        diagnostics
    }
}

#[cfg(test)]
mod tests;
