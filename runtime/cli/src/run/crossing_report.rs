//! The counters of the edges that cross processes in a supervised run, from the processes that
//! send on them to the supervisor that prints them.
//!
//! Only the sending process knows how an edge's messages went out (`sent`, `dropped`, and of
//! the sent how many were built in loaned shared memory or copied into it: `NodeSnapshot.outlets`
//! of its run report). So every life of a group process writes those counters, when it ends,
//! to a file of its own (`<process>-<pid>.json`) in the run's report folder, and the supervisor
//! sums them per edge over every life once the run is over. A life that was killed (SIGKILL,
//! a crash outside a node) writes nothing: the supervisor says how many lives reported.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};

use cellflow_engine::executor::RunReport;
use cellflow_engine::partition::Partition;
use serde::{Deserialize, Serialize};

/// What one life of one group process leaves behind.
#[derive(Debug, Serialize, Deserialize)]
pub struct GroupReport {
    pub process: String,
    /// One entry per edge this process sends on to another process.
    pub edges: Vec<EdgeCounts>,
}

/// How one edge's messages went out, as its sending process counted them.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EdgeCounts {
    /// `FROM.OUTPUT-TO.INPUT`.
    pub edge: String,
    /// Messages handed to the transport (the dropped included).
    pub sent: u64,
    /// Messages no consumer received (sent while none was connected, or cut off by a stop).
    pub dropped: u64,
    /// Messages built in loaned shared memory: they crossed without a copy.
    pub loaned: u64,
    /// Messages copied into shared memory from process memory.
    pub copied: u64,
}

impl EdgeCounts {
    fn add(&mut self, other: &EdgeCounts) {
        self.sent += other.sent;
        self.dropped += other.dropped;
        self.loaned += other.loaned;
        self.copied += other.copied;
    }
}

/// One crossing edge of the run with its counters summed over every life of its sender.
#[derive(Debug, Serialize)]
pub struct CrossingEdge {
    pub edge: String,
    pub from_process: String,
    pub to_process: String,
    /// Lives of the sending process that wrote a report (0: the counters are unknown).
    pub lives_reported: usize,
    pub sent: u64,
    pub dropped: u64,
    pub loaned: u64,
    pub copied: u64,
}

impl GroupReport {
    /// The crossing-edge counters of a group process's run report.
    pub fn of(process: &str, report: &RunReport) -> GroupReport {
        let edges = report
            .nodes
            .iter()
            .flat_map(|node| &node.outlets)
            .map(|outlet| EdgeCounts {
                edge: outlet.edge.clone(),
                sent: outlet.counts.sent,
                dropped: outlet.counts.dropped,
                loaned: outlet.counts.loaned,
                copied: outlet.counts.copied,
            })
            .collect();
        GroupReport { process: process.to_string(), edges }
    }

    /// Writes this report into the run's report folder `dir`, as a file of this process's own
    /// (written aside and renamed, so that the supervisor never reads half a report).
    pub fn write(&self, dir: &Path) -> io::Result<PathBuf> {
        let path = dir.join(format!("{}-{}.json", self.process, std::process::id()));
        let part = path.with_extension("part");
        std::fs::write(&part, serde_json::to_vec(self)?)?;
        std::fs::rename(&part, &path)?;
        Ok(path)
    }
}

/// Every crossing edge of `partition`, in its order, with the counters the group processes left
/// in `dir`.
pub fn collect(dir: &Path, partition: &Partition) -> Vec<CrossingEdge> {
    let mut sums = sum_reports(dir);
    partition
        .crossings
        .iter()
        .map(|crossing| {
            let (lives_reported, counts) = sums.remove(&crossing.edge).unwrap_or_default();
            CrossingEdge {
                edge: crossing.edge.clone(),
                from_process: crossing.from_process.clone(),
                to_process: crossing.to_process.clone(),
                lives_reported,
                sent: counts.sent,
                dropped: counts.dropped,
                loaned: counts.loaned,
                copied: counts.copied,
            }
        })
        .collect()
}

/// Per edge: how many reports in `dir` name it, and their counters summed. A report that cannot
/// be read is skipped with a warning on stderr: the run is over, and the rest of the summary is
/// still worth printing.
fn sum_reports(dir: &Path) -> BTreeMap<String, (usize, EdgeCounts)> {
    let mut sums: BTreeMap<String, (usize, EdgeCounts)> = BTreeMap::new();
    let entries = std::fs::read_dir(dir).into_iter().flatten().filter_map(Result::ok);
    for path in entries.map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "json")) {
        let report = std::fs::read(&path)
            .map_err(|e| e.to_string())
            .and_then(|bytes| serde_json::from_slice::<GroupReport>(&bytes).map_err(|e| e.to_string()));
        match report {
            Ok(report) => {
                for counts in &report.edges {
                    let (lives, sum) = sums.entry(counts.edge.clone()).or_default();
                    *lives += 1;
                    sum.add(counts);
                }
            }
            Err(why) => eprintln!("warning: cannot read the report {}: {why}", path.display()),
        }
    }
    sums
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(edge: &str, sent: u64, loaned: u64) -> EdgeCounts {
        EdgeCounts { edge: edge.into(), sent, dropped: 1, loaned, copied: sent - loaned }
    }

    #[test]
    fn reports_of_every_life_are_summed_per_edge_and_unreadable_ones_skipped() {
        let dir = std::env::temp_dir().join(format!("cellflow-crossing-report-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("folder");
        let lives = [
            GroupReport { process: "camera".into(), edges: vec![counts("a.out-b.in", 5, 5)] },
            GroupReport { process: "camera".into(), edges: vec![counts("a.out-b.in", 3, 2)] },
        ];
        // Two lives of one process: one file each (the pid tells them apart in a real run).
        for (n, life) in lives.iter().enumerate() {
            let path = life.write(&dir).expect("written");
            std::fs::rename(&path, dir.join(format!("camera-life{n}.json"))).expect("renamed");
        }
        std::fs::write(dir.join("torn.json"), b"{\"process\": ").expect("a half-written report");
        let sums = sum_reports(&dir);
        std::fs::remove_dir_all(&dir).expect("removed");
        let (lives, sum) = &sums["a.out-b.in"];
        assert_eq!(*lives, 2);
        assert_eq!((sum.sent, sum.dropped, sum.loaned, sum.copied), (8, 2, 7, 1));
    }
}
