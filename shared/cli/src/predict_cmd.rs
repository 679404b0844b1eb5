//! `aip predict`.

use std::path::PathBuf;

use aip_core::lookup::{Init, LookupTable};
use anyhow::Result;
use clap::Args;

#[derive(Args)]
pub struct PredictArgs {
    /// Lookup table: one demonstrated sequence per line, labels separated by white space.
    #[arg(long)]
    table: PathBuf,
    /// The confirmed actions so far, separated by white space (empty for none).
    #[arg(long, default_value = "", allow_hyphen_values = true)]
    history: String,
    /// What to predict before any action is confirmed.
    #[arg(long, default_value_t = Init::MostFrequent)]
    init: Init,
    /// Only these labels are valid (white-space separated); any other label in the table is an error.
    #[arg(long)]
    alphabet: Option<String>,
    /// Print JSON: {"next","sequence","row","distance","confidence"}.
    #[arg(long)]
    json: bool,
}

pub fn run(a: PredictArgs) -> Result<()> {
    let alphabet: Option<Vec<String>> = a.alphabet.map(|s| s.split_whitespace().map(String::from).collect());
    let table = LookupTable::from_path(&a.table, alphabet.as_deref())?;
    let history: Vec<&str> = a.history.split_whitespace().collect();
    let p = table.predict(&history, a.init).map_err(|e| anyhow::anyhow!("--history: {e}"))?;
    if a.json {
        println!("{}", serde_json::to_string(&p)?);
        return Ok(());
    }
    match &p.next {
        Some(n) => println!("next: {n}"),
        None => println!("next: none ({})", p.reason.as_deref().unwrap_or("")),
    }
    if let (Some(row), Some(d)) = (p.row, p.distance) {
        println!("row: {row} (distance {d} over {} steps)", history.len());
        println!("sequence: {}", p.sequence.join(" "));
    }
    if let Some(c) = p.confidence {
        println!("confidence: {c:.3}");
    }
    Ok(())
}
