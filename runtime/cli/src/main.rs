//! `cellflow`: the only place that prints for humans.

mod bench;
mod bench_shm;
mod bench_stats;
mod check;
mod graph;
mod info;
mod ops;
mod record;
mod replay;
mod run;
mod schema;
mod supervise;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cellflow", version, about = "Data-flow engine for human-centric manufacturing cells")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List operators, or show one with its ports, types and parameters.
    Ops(ops::OpsArgs),
    /// Check a graph file without running it.
    Check(check::CheckArgs),
    /// Draw a graph file as Mermaid or Graphviz dot.
    Graph(graph::GraphArgs),
    /// Print the JSON Schema of graph files (operators, ports, parameters), for editors.
    Schema(schema::SchemaArgs),
    /// Run a graph file (`--record OUT.mcap` records it).
    Run(run::RunArgs),
    /// Replay a recording's native channels into a graph (by default the one it was recorded from).
    Replay(replay::ReplayArgs),
    /// Show what an MCAP recording holds: channels, counts, rates, time span.
    Info(info::InfoArgs),
    /// Measure message-passing latency and throughput.
    Bench(bench::BenchArgs),
    /// The sender process of `bench --cross-process` (started by it).
    #[command(hide = true)]
    BenchShmSender(bench_shm::SenderArgs),
    /// `run` for a graph with `process:` groups, with a chosen shared-memory prefix (for tests).
    #[command(hide = true)]
    Supervise(supervise::SuperviseArgs),
    /// One `process:` group of a supervised graph (started by `cellflow run`).
    #[command(hide = true)]
    ProcessGroup(supervise::GroupArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Ops(args) => ops::main(args),
        Command::Check(args) => check::main(args),
        Command::Graph(args) => graph::main(args),
        Command::Schema(args) => schema::main(args),
        Command::Run(args) => run::main(args),
        Command::Replay(args) => replay::main(args),
        Command::Info(args) => info::main(args),
        Command::Bench(args) => bench::main(args),
        Command::BenchShmSender(args) => bench_shm::sender_main(args),
        Command::ProcessGroup(args) => supervise::group_main(args),
        Command::Supervise(args) => supervise::supervise_main(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
