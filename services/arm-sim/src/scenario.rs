//! What the simulated human assembles: `--sequence`, or `--user N` of `--table` (default: the
//! shipped table). Defined once for `aip-arm-sim`, `aip sim` and `aip cell`.

use std::path::PathBuf;

use aip_core::LookupTable;
use aip_core::task::Toolbox;
use anyhow::{Result, anyhow};
use clap::Args;

/// The scenario flags.
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct ScenarioArgs {
    /// The human's sequence (labels separated by white space).
    #[arg(long, env = "AIP_SIM_SEQUENCE", conflicts_with = "user")]
    pub sequence: Option<String>,
    /// The human is this user (row, 0-based) of --table. Default: 0.
    #[arg(long, env = "AIP_SIM_USER")]
    pub user: Option<usize>,
    /// Lookup table: the users for --user, and the sequencer's table where one runs (default:
    /// the shipped data/sequences.txt, embedded).
    #[arg(long)]
    pub table: Option<PathBuf>,
}

impl ScenarioArgs {
    /// The table and the sequence, checked against the toolbox's rules (the error names the
    /// first step that cannot be). An empty sequence is an error.
    pub fn load(&self, toolbox: &Toolbox) -> Result<(LookupTable, Vec<String>)> {
        let table = LookupTable::from_path_or_shipped(self.table.as_deref())?;
        let name = self.table.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| aip_core::lookup::SHIPPED_TABLE_NAME.into());
        let labels: Vec<String> = match (&self.sequence, self.user) {
            (Some(s), _) => s.split_whitespace().map(String::from).collect(),
            (None, u) => {
                let u = u.unwrap_or(0);
                table.row(u).ok_or_else(|| anyhow!("--user {u}: {name} has users 0..{}", table.rows().saturating_sub(1)))?
            }
        };
        if labels.is_empty() {
            return Err(anyhow!("scenario: the sequence has no labels (give --sequence \"FP SP ...\" or --user N)"));
        }
        toolbox.check_prefix(&labels).map_err(|e| anyhow!("scenario: {e}"))?;
        Ok((table, labels))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_user_a_sequence_and_bad_scenarios() {
        let tb = Toolbox::default_toolbox();
        let (t, l) = ScenarioArgs::default().load(&tb).unwrap();
        assert_eq!(Some(l), t.row(0));
        let s = ScenarioArgs { user: Some(3), ..Default::default() };
        assert_eq!(Some(s.load(&tb).unwrap().1), t.row(3));
        let s = ScenarioArgs { sequence: Some("FP SP SC".into()), ..Default::default() };
        assert_eq!(s.load(&tb).unwrap().1, vec!["FP", "SP", "SC"]);
        let e = ScenarioArgs { sequence: Some("  ".into()), ..Default::default() }.load(&tb).unwrap_err();
        assert!(e.to_string().contains("no labels"), "{e}");
        let e = ScenarioArgs { sequence: Some("SC".into()), ..Default::default() }.load(&tb).unwrap_err();
        assert!(e.to_string().starts_with("scenario: step 1"), "{e}");
        let e = ScenarioArgs { user: Some(99), ..Default::default() }.load(&tb).unwrap_err();
        assert!(e.to_string().contains("--user 99"), "{e}");
    }
}
