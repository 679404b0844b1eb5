//! What the simulated human assembles: `--sequence`, or `--user N` of `--table` (default: the
//! shipped table). Defined once for `aip-arm-sim`, `aip sim` and `aip cell`.

use std::path::PathBuf;

use aip_core::LookupTable;
use aip_core::task::Toolbox;
use anyhow::{Result, anyhow};
use clap::Args;

use crate::world::WorldConfig;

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

/// How the simulated human paces the work: flags of `aip-arm-sim`, `aip sim` and `aip cell`.
/// Unset, the world's defaults (`WorldConfig::default`: 15-30 s of work, 10 s of patience).
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct HumanArgs {
    /// How long the human works between a part in hand and the next reach (cell s): `S` (always
    /// S) or `MIN..MAX` (uniform). Default 15..30. A work shorter than a pre-grasp (10-11 s)
    /// leaves the robot no time to anticipate.
    #[arg(long, env = "AIP_SIM_WORK_TIME", value_parser = parse_work_time)]
    pub work_time: Option<(f64, f64)>,
    /// After waiting this long with the hand out while the robot does nothing for them (no
    /// command running, no part in its hand; cell s), the human lowers the hand and reaches
    /// again for the same part (`sim/event` `asked_again`); `inf`: never. Default 10.
    #[arg(long, env = "AIP_SIM_PATIENCE", value_parser = parse_patience)]
    pub patience: Option<f64>,
}

impl HumanArgs {
    /// `cfg` with the flags that were given.
    pub fn apply(&self, mut cfg: WorldConfig) -> WorldConfig {
        if let Some(w) = self.work_time {
            cfg.work_time = w;
        }
        if let Some(p) = self.patience {
            cfg.patience = p;
        }
        cfg
    }
}

/// `--work-time`: `S` or `MIN..MAX`, finite seconds, at least 0, the minimum not above the
/// maximum.
pub fn parse_work_time(text: &str) -> Result<(f64, f64), String> {
    let seconds = |t: &str| -> Result<f64, String> {
        match t.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
            _ => Err(format!("{:?} is not a number of seconds (finite, at least 0)", t.trim())),
        }
    };
    let (lo, hi) = match text.split_once("..") {
        Some((a, b)) => (seconds(a)?, seconds(b)?),
        None => {
            let v = seconds(text)?;
            (v, v)
        }
    };
    if lo > hi {
        return Err(format!("{text:?}: the minimum {lo} s is above the maximum {hi} s"));
    }
    Ok((lo, hi))
}

/// `--patience`: seconds above 0, or `inf` (never asks again).
pub fn parse_patience(text: &str) -> Result<f64, String> {
    match text.trim() {
        "inf" => Ok(f64::INFINITY),
        t => match t.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
            _ => Err(format!("{t:?} is not a number of seconds above 0 (or `inf`: never ask again)")),
        },
    }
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

    #[test]
    fn the_human_s_pace_from_the_flags_and_bad_values_named() {
        assert_eq!(parse_work_time("2"), Ok((2.0, 2.0)));
        assert_eq!(parse_work_time("5..12.5"), Ok((5.0, 12.5)));
        assert_eq!(parse_work_time(" 0 .. 3 "), Ok((0.0, 3.0)));
        for bad in ["", "x", "-1", "2..", "..4", "inf", "nan", "1..inf"] {
            let e = parse_work_time(bad).unwrap_err();
            assert!(e.contains("not a number of seconds"), "{bad:?}: {e}");
        }
        let e = parse_work_time("30..15").unwrap_err();
        assert!(e.contains("minimum 30 s is above the maximum 15 s"), "{e}");
        assert_eq!(parse_patience("4.5"), Ok(4.5));
        assert_eq!(parse_patience("inf"), Ok(f64::INFINITY));
        for bad in ["0", "-2", "soon", "NaN"] {
            let e = parse_patience(bad).unwrap_err();
            assert!(e.contains("above 0"), "{bad:?}: {e}");
        }
        // unset flags keep the world's defaults; set ones replace them
        let d = WorldConfig::default();
        assert_eq!(HumanArgs::default().apply(d.clone()), d);
        let c = HumanArgs { work_time: Some((2.0, 3.0)), patience: Some(f64::INFINITY) }.apply(d.clone());
        assert_eq!((c.work_time, c.patience, c.seed), ((2.0, 3.0), f64::INFINITY, d.seed));
    }
}
