//! The text face of `cellflow run`: a live line per node on stderr (when it is a terminal) with
//! the stage a long node is in (`loop closures 12/45`), messages in and out, rate, drops and the
//! last error, a progress bar for finite sources that report progress, and event lines
//! (operator logs on stdout, each line once prefixed with its node; errors and stops on stderr).

use std::io::Write;

use cellflow_api::LogLevel;
use cellflow_engine::executor::{Event, GraphSnapshot, NodeSnapshot, NodeState, RunReport, StopCause};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::RunObserver;
use super::summary;

pub struct StatusView {
    /// `None` when stderr is not a terminal: then only event lines are written.
    live: Option<LiveBars>,
    previous: GraphSnapshot,
    /// Operator logs below this level are not shown.
    min_level: LogLevel,
}

struct LiveBars {
    multi: MultiProgress,
    bars: Vec<ProgressBar>,
    /// The recorder's line, once it has reported.
    recorder: Option<ProgressBar>,
    /// Whether each bar has switched to the progress-bar style.
    with_progress: Vec<bool>,
}

impl StatusView {
    pub fn new(first: &GraphSnapshot, live: bool, min_level: LogLevel) -> StatusView {
        let live = live.then(|| {
            let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr_with_hz(5));
            let width = first.nodes.iter().map(|n| n.id.len()).max().unwrap_or(4);
            let bars = first
                .nodes
                .iter()
                .map(|node| {
                    let bar = multi.add(ProgressBar::new_spinner());
                    bar.set_style(line_style());
                    bar.set_prefix(format!("{:<width$}", node.id));
                    bar
                })
                .collect::<Vec<_>>();
            let with_progress = vec![false; bars.len()];
            LiveBars { multi, bars, with_progress, recorder: None }
        });
        StatusView { live, previous: first.clone(), min_level }
    }

    /// Writes a line without tearing the live view.
    fn say(&self, to_stdout: bool, line: String) {
        let write = || {
            if to_stdout {
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "{line}");
                let _ = out.flush();
            } else {
                eprintln!("{line}");
            }
        };
        match &self.live {
            Some(live) => live.multi.suspend(write),
            None => write(),
        }
    }
}

fn line_style() -> ProgressStyle {
    ProgressStyle::with_template("{prefix:.bold} {wide_msg}").unwrap_or_else(|_| ProgressStyle::default_spinner())
}

fn progress_style() -> ProgressStyle {
    ProgressStyle::with_template("{prefix:.bold} [{bar:24.cyan/blue}] {pos}/{len} {wide_msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

/// `running  loop closures 12/45  in 120  out 120  15.0/s  drops 0  err 1  last: ...`
fn node_line(node: &NodeSnapshot, rate: f64) -> String {
    let stage = match (&node.stage, node.state) {
        (Some(stage), NodeState::Running) => format!("{stage}  "),
        _ => String::new(),
    };
    let mut line = format!(
        "{:<9} {stage}in {:>7}  out {:>7}  {:>9.1}/s  drops {:>5}  err {}",
        node.state.name(),
        node.messages_in,
        node.messages_out,
        rate,
        node.dropped(),
        node.errors
    );
    if let Some(error) = &node.last_error {
        line.push_str(&format!("  last: {error}"));
    }
    line
}

/// An operator's log text as lines, each prefixed once with its node (and the level, from warnings up).
fn log_lines(node: &str, level: LogLevel, text: &str) -> String {
    let tag = match level {
        LogLevel::Debug | LogLevel::Info => "",
        LogLevel::Warn => "warning: ",
        LogLevel::Error => "error: ",
    };
    let lines: Vec<String> = text.lines().map(|line| format!("{node}: {tag}{line}")).collect();
    if lines.is_empty() { format!("{node}: {tag}") } else { lines.join("\n") }
}

impl RunObserver for StatusView {
    fn event(&mut self, event: &Event) {
        match event {
            Event::Log { node, level, text } if *level >= self.min_level => {
                self.say(true, log_lines(node, *level, text))
            }
            Event::Log { .. } => {}
            Event::NodeError(error) => self.say(false, format!("error: {error}")),
            Event::StopRequested { cause: StopCause::Request } => self
                .say(false, "stopping: sources end, queues drain (press Ctrl-C again to abandon them now)".to_string()),
            Event::StopRequested { cause: StopCause::NodeError { node } } => {
                self.say(false, format!("stopping: node `{node}` failed and its policy is stop-graph"))
            }
            Event::GracePeriodOver { unfinished } => {
                self.say(false, format!("grace period over: abandoning the queues of {}", unfinished.join(", ")))
            }
            // Shown by the live view and the summary.
            Event::Progress { .. } | Event::StageProgress { .. } | Event::NodeStopped { .. } => {}
        }
    }

    fn refresh(&mut self, snapshot: &GraphSnapshot) {
        let rates = snapshot.rates_since(&self.previous);
        if let Some(live) = &mut self.live {
            for (i, (node, rate)) in snapshot.nodes.iter().zip(rates).enumerate() {
                let Some(bar) = live.bars.get(i) else { continue };
                if let Some(progress) = node.progress {
                    if let Some(total) = progress.total {
                        if !live.with_progress[i] {
                            bar.set_style(progress_style());
                            live.with_progress[i] = true;
                        }
                        bar.set_length(total);
                    }
                    bar.set_position(progress.done);
                }
                bar.set_message(node_line(node, rate));
            }
        }
        self.previous = snapshot.clone();
    }

    fn recording(&mut self, stats: &cellflow_recording::RecorderStats, closed: bool) {
        if closed {
            eprintln!("{}", crate::record::summary_line(stats));
            return;
        }
        if let Some(live) = &mut self.live {
            let bar = live.recorder.get_or_insert_with(|| {
                let bar = live.multi.add(ProgressBar::new_spinner());
                bar.set_style(line_style());
                bar.set_prefix("record");
                bar
            });
            let rate = stats.bytes as f64 / 1e6 / stats.elapsed.as_secs_f64().max(1e-3);
            bar.set_message(format!(
                "{}  {} msgs  {:.1} MB  {rate:.1} MB/s  drops {}",
                stats.path.display(),
                stats.written(),
                stats.bytes as f64 / 1e6,
                stats.dropped()
            ));
        }
    }

    fn finish(&mut self, report: &RunReport) {
        if let Some(live) = self.live.take() {
            for bar in live.bars.iter().chain(&live.recorder) {
                bar.finish_and_clear();
            }
            let _ = live.multi.clear();
        }
        eprint!("{}", summary::table(report));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellflow_api::OperatorKind;
    use cellflow_engine::executor::StageProgress;

    fn snapshot(state: NodeState, stage: Option<StageProgress>) -> NodeSnapshot {
        NodeSnapshot {
            id: "fragments".into(),
            op: "recon/fragments".into(),
            kind: OperatorKind::Transform,
            state,
            messages_in: 100,
            messages_out: 0,
            inputs: Vec::new(),
            outlets: Vec::new(),
            errors: 0,
            last_error: None,
            progress: None,
            stage,
            wall_s: 1.0,
            busy_s: 1.0,
        }
    }

    #[test]
    fn a_running_node_shows_its_stage_and_an_ended_one_does_not() {
        let stage = StageProgress { stage: "loop closures".into(), done: 12, total: Some(45) };
        let line = node_line(&snapshot(NodeState::Running, Some(stage.clone())), 0.0);
        assert!(line.starts_with("running   loop closures 12/45  in     100"), "{line}");
        let line = node_line(&snapshot(NodeState::Finished, Some(stage)), 0.0);
        assert!(line.starts_with("finished  in     100"), "{line}");
        let unknown = StageProgress { stage: "integration".into(), done: 7, total: None };
        assert!(node_line(&snapshot(NodeState::Running, Some(unknown)), 0.0).contains("integration 7  in"));
    }

    #[test]
    fn every_log_line_carries_its_node_once() {
        assert_eq!(log_lines("tsdf", LogLevel::Info, "1 mesh\n2 files"), "tsdf: 1 mesh\ntsdf: 2 files");
        assert_eq!(log_lines("arm", LogLevel::Warn, "stale"), "arm: warning: stale");
    }
}
