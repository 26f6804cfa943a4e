//! Table 1: one row per evaluation task, one column per policy. A column is one or more
//! sessions' `pushback eval` reports; its cell shows the mean over sessions of steps per fall
//! (95% bootstrap interval over sessions) beside the best session's own figure and interval.
//! The best session is the one with the highest geometric mean of steps per fall over the
//! tasks (lower bounds where it never fell), so a column's pick is fixed before looking at any
//! one task.

use crate::eval::stats::{MeanCi, StepsPerFall, bootstrap_mean_ci};
use crate::eval::{EvalReport, TaskResult, steps_per_fall_cell};
use anyhow::{Context, bail};
use pushback_common::task::EvalTask;
use pushback_learner::run_dir::{ExperimentDir, RunDir};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A policy's sessions, each with its eval report.
pub struct Column {
    pub name: String,
    pub sessions: Vec<(String, EvalReport)>,
}

pub fn read_eval(p: &Path) -> anyhow::Result<EvalReport> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a pushback eval result", p.display()))
}

/// `path`: an eval JSON file, a directory holding `eval.json`, or an experiment directory whose
/// `session-*/eval.json` are its sessions.
pub fn read_column(name: &str, path: &Path) -> anyhow::Result<Column> {
    let one = |p: PathBuf| -> anyhow::Result<Column> {
        Ok(Column { name: name.into(), sessions: vec![(name.into(), read_eval(&p)?)] })
    };
    if path.is_file() {
        return one(path.to_path_buf());
    }
    if RunDir::new(path).eval_json().is_file() {
        return one(RunDir::new(path).eval_json());
    }
    let sessions = ExperimentDir::runs_with(path, RunDir::eval_json)?;
    if sessions.is_empty() {
        bail!(
            "{}: no eval.json, neither here nor in its sessions (run pushback eval --out …/eval.json)",
            path.display()
        );
    }
    let sessions = sessions
        .into_iter()
        .map(|s| {
            let label = s.path().file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            read_eval(&s.eval_json()).map(|r| (label, r))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(Column { name: name.into(), sessions })
}

/// A session's figure for a task: steps per fall, or its lower bound when it never fell.
fn figure(r: &TaskResult) -> f64 {
    r.steps_per_fall.value.unwrap_or_else(|| r.steps_per_fall.floor())
}

/// One Table 1 cell.
#[derive(Debug, Serialize)]
pub struct Cell {
    pub sessions: usize,
    /// Mean over sessions of steps per fall, with a 95% bootstrap interval over sessions (one
    /// session: its own figure and interval).
    pub mean: MeanCi,
    /// Some session never fell: the mean is a lower bound.
    pub lower_bound: bool,
    /// The column's best session and its own estimate.
    pub best_session: String,
    pub best: StepsPerFall,
    /// Walking speed, m/s, mean over sessions, and the command.
    pub walking_speed: f64,
    pub commanded_speed: f64,
}

impl Cell {
    /// Walks at least 80 % of the commanded speed.
    pub fn walks(&self) -> bool {
        self.walking_speed >= 0.8 * self.commanded_speed
    }
}

#[derive(Debug, Serialize)]
pub struct Table {
    /// Column names, "baseline" first when given.
    pub columns: Vec<String>,
    /// Rows T_S, T_R, T_L, T_U: one cell per column (`None`: not measured).
    pub rows: Vec<(String, Vec<Option<Cell>>)>,
}

fn best_session(c: &Column) -> usize {
    let score = |r: &EvalReport| {
        let logs: Vec<f64> = r.results.iter().map(|t| figure(t).max(1.0).ln()).collect();
        logs.iter().sum::<f64>() / logs.len().max(1) as f64
    };
    (0..c.sessions.len()).max_by(|&a, &b| score(&c.sessions[a].1).total_cmp(&score(&c.sessions[b].1))).unwrap_or(0)
}

pub fn build_table(columns: &[Column], resamples: usize) -> Table {
    let best: Vec<usize> = columns.iter().map(best_session).collect();
    let rows = EvalTask::ALL
        .iter()
        .map(|task| {
            let cells = columns
                .iter()
                .zip(&best)
                .map(|(c, &b)| {
                    let results: Vec<&TaskResult> =
                        c.sessions.iter().filter_map(|(_, r)| r.results.iter().find(|x| x.task == *task)).collect();
                    let best_r = c.sessions[b].1.results.iter().find(|x| x.task == *task)?;
                    let figures: Vec<f64> = results.iter().map(|r| figure(r)).collect();
                    let mean = if results.len() == 1 {
                        let s = &results[0].steps_per_fall;
                        MeanCi { mean: figures[0], low: s.low, high: s.high.unwrap_or(f64::INFINITY) }
                    } else {
                        bootstrap_mean_ci(&figures, resamples, *task as u64)?
                    };
                    let n = results.len() as f64;
                    Some(Cell {
                        sessions: results.len(),
                        mean,
                        lower_bound: results.iter().any(|r| r.steps_per_fall.value.is_none()),
                        best_session: c.sessions[b].0.clone(),
                        best: best_r.steps_per_fall,
                        walking_speed: results.iter().map(|r| r.walking_speed).sum::<f64>() / n,
                        commanded_speed: best_r.commanded_speed,
                    })
                })
                .collect();
            (task.label().to_string(), cells)
        })
        .collect();
    Table { columns: columns.iter().map(|c| c.name.clone()).collect(), rows }
}

fn interval(m: &MeanCi) -> String {
    if m.high.is_finite() { format!("[{:.0}, {:.0}]", m.low, m.high) } else { format!("[{:.0}, ∞)", m.low) }
}

fn cell_md(c: &Option<Cell>) -> String {
    let Some(c) = c else { return "—".into() };
    let slow = if c.walks() { "" } else { " ⚠ <80% speed" };
    if c.sessions == 1 {
        return format!("{}{slow}", steps_per_fall_cell(&c.best));
    }
    format!(
        "{}{:.0} {} ({} sessions) · best {}: {}{slow}",
        if c.lower_bound { "≥ " } else { "" },
        c.mean.mean,
        interval(&c.mean),
        c.sessions,
        c.best_session,
        steps_per_fall_cell(&c.best)
    )
}

pub fn write_table(out: &Path, t: &Table) -> anyhow::Result<()> {
    let header =
        |title: &str| format!("| {title} | {} |\n|{}\n", t.columns.join(" | "), " --- |".repeat(t.columns.len() + 1));
    let mut md = "Steps per fall (all steps ÷ falls; 95% bootstrap intervals; \"≥\": a lower bound, the \
                  rule of three, where nothing fell). Multi-session columns: the mean over sessions, \
                  then the best session (highest geometric mean over the tasks).\n\n"
        .to_string();
    md += &header("task");
    let mut speed_md = header("walking speed, m/s (of commanded)");
    let mut csv = format!(
        "task,{}\n",
        t.columns
            .iter()
            .flat_map(|c| [format!("{c}_mean"), format!("{c}_low"), format!("{c}_high"), format!("{c}_speed")])
            .collect::<Vec<_>>()
            .join(",")
    );
    for (label, cells) in &t.rows {
        md += &format!("| {label} | {} |\n", cells.iter().map(cell_md).collect::<Vec<_>>().join(" | "));
        let speeds: Vec<String> = cells
            .iter()
            .map(|c| match c {
                Some(c) => {
                    format!("{:.3} ({:.0}%)", c.walking_speed, 100.0 * c.walking_speed / c.commanded_speed.max(1e-9))
                }
                None => "—".into(),
            })
            .collect();
        speed_md += &format!("| {label} | {} |\n", speeds.join(" | "));
        let nums: Vec<String> = cells
            .iter()
            .flat_map(|c| match c {
                Some(c) => [c.mean.mean, c.mean.low, c.mean.high, c.walking_speed].map(|v| format!("{v:.3}")),
                None => [(); 4].map(|_| String::new()),
            })
            .collect();
        csv += &format!("{label},{}\n", nums.join(","));
    }
    md += "\n";
    md += &speed_md;
    std::fs::write(out.join("table1.md"), md)?;
    std::fs::write(out.join("table1.csv"), csv)?;
    std::fs::write(out.join("table1.json"), serde_json::to_string_pretty(t)? + "\n")?;
    Ok(())
}
