//! `cellflow schema`: the JSON Schema of graph files for this build's operators, for editors
//! (`# yaml-language-server: $schema=PATH` as a graph file's first line). The repository keeps
//! a copy in `docs/graph.schema.json`; a test fails when it is out of date.

use std::io::{self, Write};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct SchemaArgs {}

pub fn main(_args: SchemaArgs) -> anyhow::Result<ExitCode> {
    let registry = cellflow_cli::builtin_registry();
    let mut stdout = io::stdout().lock();
    writeln!(stdout, "{}", cellflow_cli::graph_schema_text(&registry))?;
    Ok(ExitCode::SUCCESS)
}
