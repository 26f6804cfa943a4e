//! Table 1: one row per evaluation task, one column per policy. A column is one or more
//! sessions' `pushback eval` reports; its cell shows the pooled steps per fall (every session's
//! steps ÷ every session's falls, `eval::rate`) with the sessions' spread, beside the best
//! session's own figure and interval. The best session is the one with the highest geometric
//! mean over the tasks of its pessimistic figure (interval low end, or bound), so a column's
//! pick is fixed before looking at any one task and one fall never outranks none.

use crate::eval::paired::{Paired, sign_test};
use crate::eval::rate::{Figure, Pooled, pool};
use crate::eval::{EvalReport, TaskResult};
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
    // A lone file's session is named after the file (`ras-session-3-eval`), a run's after it.
    let one = |p: PathBuf, label: &Path| -> anyhow::Result<Column> {
        let label = label.file_stem().map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned());
        Ok(Column { name: name.into(), sessions: vec![(label, read_eval(&p)?)] })
    };
    if path.is_file() {
        return one(path.to_path_buf(), path);
    }
    if RunDir::new(path).eval_json().is_file() {
        return one(RunDir::new(path).eval_json(), path);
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

/// A session's figure for a task.
pub(crate) fn figure(r: &TaskResult, resamples: usize) -> Figure {
    r.figure(resamples)
}

/// One Table 1 cell.
#[derive(Debug, Serialize)]
pub struct Cell {
    pub sessions: usize,
    /// All sessions' steps ÷ all their falls, and how the sessions spread.
    pub pooled: Pooled,
    /// The column's best session and its own figure.
    pub best_session: String,
    pub best: Figure,
    /// Walking speed while up and past the start ramp (the overall speed for older reports),
    /// m/s: the best session's, the sessions' pooled (steps-weighted) one, and the command.
    pub best_speed: f64,
    pub walking_speed: f64,
    pub commanded_speed: f64,
    /// The best session against the baseline column, stream by stream (same pushes), when
    /// there is a baseline and their streams pair up.
    pub paired: Option<Paired>,
    /// Every session measured the speed while up; else the overall speed stands in.
    pub speed_while_up: bool,
    /// The best session was chosen on another evaluation (`--select`).
    pub selected_elsewhere: bool,
}

/// Walks at least 80 % of the commanded speed.
fn walks(speed: f64, commanded: f64) -> bool {
    speed >= 0.8 * commanded
}

#[derive(Debug, Serialize)]
pub struct Table {
    /// Column names, "baseline" first when given.
    pub columns: Vec<String>,
    /// Rows T_S, T_R, T_L, T_U: one cell per column (`None`: not measured).
    pub rows: Vec<(String, Vec<Option<Cell>>)>,
}

/// The session with the highest geometric mean over the tasks of its pessimistic figure (the
/// interval's low end, or the bound), so one fall never outranks none.
fn best_session(c: &Column, resamples: usize) -> usize {
    let score = |r: &EvalReport| {
        let logs: Vec<f64> = r.results.iter().map(|t| figure(t, resamples).floor().max(1.0).ln()).collect();
        logs.iter().sum::<f64>() / logs.len().max(1) as f64
    };
    (0..c.sessions.len()).max_by(|&a, &b| score(&c.sessions[a].1).total_cmp(&score(&c.sessions[b].1))).unwrap_or(0)
}

/// Table 1. A column with a `selection` (the same sessions evaluated on another seed, in the
/// same order) has its best session chosen there and reported here, so the pick's luck on one
/// evaluation does not inflate the reported figure (a winner's curse).
pub fn build_table(columns: &[Column], selection: &[Column], resamples: usize) -> anyhow::Result<Table> {
    let mut best = Vec::with_capacity(columns.len());
    for c in columns {
        best.push(match selection.iter().find(|s| s.name == c.name) {
            Some(s) if s.sessions.len() != c.sessions.len() => bail!(
                "--select {}: {} sessions, the column has {} (the same sessions, in the same order)",
                c.name,
                s.sessions.len(),
                c.sessions.len()
            ),
            Some(s) => best_session(s, resamples),
            None => best_session(c, resamples),
        });
    }
    let selected_on = |c: &Column| selection.iter().any(|s| s.name == c.name);
    let baseline = columns.iter().find(|c| c.name == "baseline").and_then(|c| c.sessions.first());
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
                    let paired = baseline
                        .filter(|_| c.name != "baseline")
                        .and_then(|(_, r)| r.results.iter().find(|x| x.task == *task))
                        .and_then(|base| sign_test(&base.detail.streams, &best_r.detail.streams));
                    let figures: Vec<Figure> = results.iter().map(|r| figure(r, resamples)).collect();
                    // Pooled over sessions, each weighted by the steps its speed was measured over.
                    let weight = |r: &TaskResult| {
                        (if r.detail.walking_steps > 0 { r.detail.walking_steps } else { r.detail.steps }) as f64
                    };
                    let steps: f64 = results.iter().map(|r| weight(r)).sum();
                    let speed = results.iter().map(|r| r.speed_for_rule() * weight(r)).sum::<f64>();
                    Some(Cell {
                        sessions: results.len(),
                        pooled: pool(&figures, resamples, *task as u64),
                        best_session: c.sessions[b].0.clone(),
                        best: figure(best_r, resamples),
                        best_speed: best_r.speed_for_rule(),
                        walking_speed: if steps > 0.0 { speed / steps } else { 0.0 },
                        commanded_speed: best_r.commanded_speed,
                        paired,
                        speed_while_up: results.iter().all(|r| r.detail.walking_steps > 0),
                        selected_elsewhere: selected_on(c),
                    })
                })
                .collect();
            (task.label().to_string(), cells)
        })
        .collect();
    Ok(Table { columns: columns.iter().map(|c| c.name.clone()).collect(), rows })
}

fn cell_md(c: &Option<Cell>) -> String {
    let Some(c) = c else { return "—".into() };
    // Each flag follows the figure whose speed it qualifies.
    let flag = |speed: f64| if walks(speed, c.commanded_speed) { "" } else { " ⚠ <80% speed" };
    let paired = c.paired.map_or(String::new(), |p| format!(" · paired vs baseline {}", p.cell()));
    if c.sessions == 1 {
        return format!("{}{}{paired}", c.best.cell(), flag(c.best_speed));
    }
    format!(
        "{}{} · best{} {}: {}{}{paired}",
        c.pooled.cell(),
        flag(c.walking_speed),
        if c.selected_elsewhere { " (selected on --select)" } else { "" },
        c.best_session,
        c.best.cell(),
        flag(c.best_speed)
    )
}

pub fn write_table(out: &Path, t: &Table) -> anyhow::Result<()> {
    let header =
        |title: &str| format!("| {title} | {} |\n|{}\n", t.columns.join(" | "), " --- |".repeat(t.columns.len() + 1));
    let mut md = "Steps per fall (all steps ÷ falls). Intervals are two-sided 95 %: exact Poisson \
                  (Garwood) below 20 falls, a bootstrap over the evaluation's streams above. \"≥\": no \
                  fall, a one-sided 95 % lower bound (steps ÷ 3.0). Multi-session columns pool every \
                  session's steps and falls (never a mean of per-session ratios), then show the \
                  sessions' spread (two: each session's figure; three or more: a bootstrap over \
                  sessions) and the best session (highest geometric mean over the tasks of its \
                  interval's low end or bound). ⚠ follows the figure whose walking speed while up is \
                  below 80 % of the command. \"paired vs baseline W–T–L\": the best session against the \
                  baseline stream by stream (every evaluation gives both the same pushes; stream k has the \
                  same seed in both): streams where its fall rate was lower, equal and higher, with the \
                  exact two-sided sign test's p.\n\n"
        .to_string();
    md += &header("task");
    let mut speed_md =
        header("walking speed while up, m/s (of commanded; * overall speed: reports before it was measured)");
    let mut csv = format!(
        "task,{}\n",
        t.columns
            .iter()
            .flat_map(|c| [format!("{c}_steps"), format!("{c}_falls"), format!("{c}_pooled"), format!("{c}_speed")])
            .collect::<Vec<_>>()
            .join(",")
    );
    for (label, cells) in &t.rows {
        md += &format!("| {label} | {} |\n", cells.iter().map(cell_md).collect::<Vec<_>>().join(" | "));
        let speeds: Vec<String> = cells
            .iter()
            .map(|c| match c {
                Some(c) => {
                    let star = if c.speed_while_up { "" } else { "*" };
                    let share = 100.0 * c.walking_speed / c.commanded_speed.max(1e-9);
                    format!("{:.3}{star} ({share:.0}%)", c.walking_speed)
                }
                None => "—".into(),
            })
            .collect();
        speed_md += &format!("| {label} | {} |\n", speeds.join(" | "));
        let nums: Vec<String> = cells
            .iter()
            .flat_map(|c| match c {
                Some(c) => {
                    let f = &c.pooled.figure;
                    // The pooled column is empty where nothing fell: a bound is not a rate.
                    let rate = if f.falls() > 0 {
                        format!("{:.3}", f.steps() as f64 / f.falls() as f64)
                    } else {
                        String::new()
                    };
                    [f.steps().to_string(), f.falls().to_string(), rate, format!("{:.3}", c.walking_speed)]
                }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-task (T_S) eval report of `steps` and `falls` over one stream.
    fn report(steps: u64, falls: u32) -> EvalReport {
        let json = format!(
            r#"{{"policy":"p","push_speed":53.0,"seed":1,"steps_per_task":{steps},"streams":1,"results":[{{"task":"sagittal","label":"T_S","mean_timesteps":null,"steps_per_fall":{{"steps":{steps},"falls":{falls},"value":null,"low":0,"high":null,"lower_bound":null}},"episodes":0,"impulse_per_hit":2.5,"walking_speed":0.25,"commanded_speed":0.25,"lengths":[],"terminated":{falls},"truncated":0,"non_finite":0,"unfinished":[],"steps":{steps},"hits":1,"streams":[[{steps},{falls}]]}}]}}"#
        );
        serde_json::from_str(&json).unwrap()
    }

    fn column(name: &str, sessions: &[(u64, u32)]) -> Column {
        Column {
            name: name.into(),
            sessions: sessions.iter().enumerate().map(|(k, &(s, f))| (format!("session-{k}"), report(s, f))).collect(),
        }
    }

    #[test]
    fn one_fall_never_outranks_none_and_a_selection_seed_picks_the_best_session() {
        let own = build_table(&[column("p", &[(60_000, 1), (60_000, 0)])], &[], 200).unwrap();
        let cell = own.rows[0].1[0].as_ref().unwrap();
        assert_eq!(cell.best_session, "session-1", "the session without a fall is the best");
        assert!(!cell.selected_elsewhere);
        // Chosen on another evaluation where session 0 did better, reported here.
        let select = [column("p", &[(60_000, 0), (60_000, 5)])];
        let t = build_table(&[column("p", &[(60_000, 1), (60_000, 0)])], &select, 200).unwrap();
        let cell = t.rows[0].1[0].as_ref().unwrap();
        assert_eq!(cell.best_session, "session-0");
        assert!(cell.selected_elsewhere && cell_md(&t.rows[0].1[0]).contains("selected on --select"));
        assert_eq!(cell.best, Figure::from_counts(60_000, 1), "the figure is the reported evaluation's");
        let wrong = [column("p", &[(60_000, 0)])];
        let e = build_table(&[column("p", &[(60_000, 1), (60_000, 0)])], &wrong, 200).unwrap_err();
        assert!(e.to_string().contains("1 sessions, the column has 2"), "{e}");
    }
}
