//! The sequencer: the lookup table of demonstrated sequences (eq. 1) as a service. It keeps the
//! confirmed history of the cell's assembly from `task/action`, publishes `sequence/prediction`
//! after every confirmed action (and once at start, the `K = 0` initialisation), and answers
//! `sequence/predict` for any history. It holds no robot state, so it can run on another
//! machine.

use std::future::Future;
use std::path::PathBuf;

use aip_core::lookup::{Init, LookupTable};
use aip_msgs::{PredictReply, Prediction, topics};
use aip_node::{Node, NodeArgs, TypedPublisher};
use anyhow::Result;
use clap::Parser;

/// `aip-sequencer` options.
#[derive(Parser, Debug, Clone)]
#[command(name = "aip-sequencer", version, about = "aip sequence prediction service (lookup table, eq. 1)")]
pub struct Config {
    /// Lookup table (default: the shipped data/sequences.txt, embedded).
    #[arg(long, env = "AIP_TABLE")]
    pub table: Option<PathBuf>,
    /// Prediction before the first confirmed action.
    #[arg(long, default_value_t = Init::MostFrequent)]
    pub init: Init,
    /// Zenoh and cell options.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// The confirmed history, from `task/action` messages.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct History {
    labels: Vec<String>,
}

impl History {
    /// Applies a confirmed action: the next step appends; an earlier step corrects the history
    /// from that step on (a mismatch that was resolved later); a step beyond the next is a gap
    /// and is refused.
    pub fn apply(&mut self, step: usize, label: &str) -> Result<(), String> {
        if step > self.labels.len() {
            return Err(format!("step {step} confirmed but only {} steps are known: a gap", self.labels.len()));
        }
        self.labels.truncate(step);
        self.labels.push(label.to_string());
        Ok(())
    }

    /// The labels so far.
    pub fn labels(&self) -> &[String] {
        &self.labels
    }
}

/// The wire form of an eq. (1) result.
pub fn to_wire(p: &aip_core::Prediction, history_len: usize, stamp: f64) -> Prediction {
    Prediction {
        stamp,
        history_len: history_len as u32,
        next: p.next.clone(),
        sequence: p.sequence.clone(),
        row: p.row.map(|r| r as u64),
        distance: p.distance.map(|d| d as u64),
        confidence: p.confidence,
    }
}

/// Loads the table of `cfg`.
pub fn load_table(cfg: &Config) -> Result<LookupTable> {
    Ok(LookupTable::from_path_or_shipped(cfg.table.as_deref())?)
}

async fn publish(table: &LookupTable, init: Init, history: &History, stamp: f64, out: &TypedPublisher<Prediction>) -> Result<()> {
    match table.predict(history.labels(), init) {
        Ok(p) => {
            tracing::info!(k = history.labels().len(), next = ?p.next, row = ?p.row, distance = ?p.distance, "prediction");
            out.put(&to_wire(&p, history.labels().len(), stamp)).await
        }
        Err(e) => {
            tracing::warn!(error = %e, "history does not fit the table; no prediction published");
            Ok(())
        }
    }
}

/// Runs the sequencer on an open node until `shutdown` resolves.
pub async fn run(node: &Node, table: LookupTable, init: Init, shutdown: impl Future<Output = ()>) -> Result<()> {
    let actions = node.subscriber(topics::TASK_ACTION).await?;
    let out = node.publisher(topics::SEQUENCE_PREDICTION).await?;
    let queryable = node.queryable(topics::SEQUENCE_PREDICT).await?;
    tracing::info!(table = table.source(), rows = table.rows(), distinct = table.distinct(), steps = table.sequence_len(), %init, "sequencer ready");
    node.ready().await?;
    let mut history = History::default();
    publish(&table, init, &history, 0.0, &out).await?;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            a = actions.recv() => {
                let Some(a) = a else { break };
                match history.apply(a.step as usize, &a.label) {
                    Ok(()) => publish(&table, init, &history, a.stamp, &out).await?,
                    Err(e) => tracing::warn!(error = %e, "ignored task/action"),
                }
            }
            q = queryable.recv() => {
                let Some(q) = q else { break };
                let reply = match &q.body {
                    Ok(req) => match table.predict(&req.history, init) {
                        Ok(p) => PredictReply::Ok(to_wire(&p, req.history.len(), 0.0)),
                        Err(e) => PredictReply::Error { message: e.to_string() },
                    },
                    Err(e) => PredictReply::Error { message: format!("bad request: {e}") },
                };
                if let Err(e) = q.reply(&reply).await {
                    tracing::warn!(error = %e, "could not reply");
                }
            }
        }
    }
    tracing::info!(rejected = node.rejected.get(), "sequencer stopped");
    Ok(())
}

/// The binary: parse the options, open the node, run until SIGINT / SIGTERM, close cleanly.
pub fn main_entry() -> std::process::ExitCode {
    let cfg = Config::parse();
    aip_node::serve("sequencer", &cfg.node, async |node| {
        let table = load_table(&cfg)?;
        run(node, table, cfg.init, aip_node::shutdown_signal()).await
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_appends_corrects_and_refuses_gaps() {
        let mut h = History::default();
        h.apply(0, "FP").unwrap();
        h.apply(1, "SP").unwrap();
        assert_eq!(h.labels(), ["FP", "SP"]);
        // step 1 re-confirmed as SC (a mismatch resolved): the history is corrected
        h.apply(1, "SC").unwrap();
        assert_eq!(h.labels(), ["FP", "SC"]);
        assert!(h.apply(5, "SC").unwrap_err().contains("gap"));
        assert_eq!(h.labels(), ["FP", "SC"]);
    }

    #[test]
    fn the_embedded_table_loads() {
        let cfg = Config::parse_from(["aip-sequencer"]);
        let t = load_table(&cfg).unwrap();
        assert_eq!((t.rows(), t.sequence_len()), (26, 17));
    }
}
