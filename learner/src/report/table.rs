//! Table 1: one row per evaluation task, one column per policy, cells from `pushback eval`
//! reports.

use crate::evaluation::EvalReport;
use anyhow::Context;
use pushback_common::eval::MeanCi;
use serde::Serialize;
use std::path::Path;

/// One Table 1 cell.
#[derive(Debug, Serialize)]
pub struct Cell {
    /// Mean timesteps per ended episode with its CI (`None`: no episode ended).
    pub mean: Option<MeanCi>,
    pub episodes: usize,
    /// Episodes still running when the budget ended.
    pub unfinished: usize,
    pub steps: u64,
}

#[derive(Debug, Serialize)]
pub struct Table {
    /// Column names: "baseline" then each experiment with an eval.json.
    pub columns: Vec<String>,
    /// Rows T_S, T_R, T_L, T_U: one cell per column (`None`: not measured).
    pub rows: Vec<(String, Vec<Option<Cell>>)>,
}

pub fn read_eval(p: &Path) -> anyhow::Result<EvalReport> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a pushback eval result", p.display()))
}

fn cell(c: &Option<Cell>) -> String {
    match c {
        Some(Cell { mean: Some(m), .. }) => format!("{:.1} [{:.1}, {:.1}]", m.mean, m.low, m.high),
        // Every episode outlived the budget: say so instead of inventing a mean.
        Some(Cell { mean: None, unfinished, steps, .. }) => format!("no fall in {steps} steps ({unfinished} running)"),
        None => "—".into(),
    }
}

pub fn write_table(out: &Path, t: &Table) -> anyhow::Result<()> {
    let mut md = format!("| task | {} |\n|{}\n", t.columns.join(" | "), " --- |".repeat(t.columns.len() + 1));
    let mut csv = format!(
        "task,{}\n",
        t.columns
            .iter()
            .flat_map(|c| [format!("{c}_mean"), format!("{c}_low"), format!("{c}_high")])
            .collect::<Vec<_>>()
            .join(",")
    );
    for (label, cells) in &t.rows {
        md += &format!("| {label} | {} |\n", cells.iter().map(cell).collect::<Vec<_>>().join(" | "));
        let nums: Vec<String> = cells
            .iter()
            .flat_map(|c| match c.as_ref().and_then(|c| c.mean) {
                Some(m) => [m.mean, m.low, m.high].map(|v| format!("{v:.3}")),
                None => [(); 3].map(|_| String::new()),
            })
            .collect();
        csv += &format!("{label},{}\n", nums.join(","));
    }
    std::fs::write(out.join("table1.md"), md)?;
    std::fs::write(out.join("table1.csv"), csv)?;
    std::fs::write(out.join("table1.json"), serde_json::to_string_pretty(t)? + "\n")?;
    Ok(())
}
