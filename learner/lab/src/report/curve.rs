//! Learning curves: each session's `progress.csv`, resampled on one timestep grid, with the
//! mean across sessions and its 95% bootstrap band.

use crate::eval::stats::{MeanCi, bootstrap_mean_ci};
use anyhow::{Context, bail};
use pushback_common::task::Task;
use pushback_learner::metrics::column;
use pushback_learner::run_dir::{ExperimentDir, RunDir};
use serde::Serialize;
use std::path::Path;

/// One experiment's curve: per timestep of the longest session, the metric's mean across
/// sessions with its CI.
#[derive(Debug, Serialize)]
pub struct Curve {
    pub name: String,
    /// The sessions' training task (`None`: the first session saved no readable config).
    pub task: Option<Task>,
    pub sessions: usize,
    /// The metrics schema key plotted (`steps_per_fall`, or `episode_length_mean` for runs
    /// logged before steps per fall existed).
    pub metric: String,
    pub points: Vec<(f64, MeanCi)>,
}

/// The metric a learning curve plots, preferred first.
const METRICS: [&str; 2] = ["steps_per_fall", "episode_length_mean"];

/// (timesteps, metric) rows of a progress.csv, and the metric's key.
fn read_progress(p: &Path, metric: Option<&str>) -> anyhow::Result<(Vec<(f64, f64)>, &'static str)> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let ts_name = column("timesteps").csv;
    let found =
        METRICS.iter().copied().filter(|m| metric.is_none_or(|want| want == *m)).find(|m| col(column(m).csv).is_some());
    let (Some(ts), Some(key)) = (col(ts_name), found) else {
        bail!("{}: no {ts_name} column or none of {METRICS:?}", p.display());
    };
    let len = col(column(key).csv).expect("found above");
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |k: usize| f.get(k).and_then(|v| v.parse::<f64>().ok());
        match (parse(ts), parse(len)) {
            (Some(t), Some(l)) if l.is_finite() => out.push((t, l)),
            (Some(_), Some(_)) => {}
            _ => bail!("{}: row {} is malformed", p.display(), i + 2),
        }
    }
    Ok((out, key))
}

/// Linear interpolation of a curve at `t` (clamped to its ends).
pub fn at(curve: &[(f64, f64)], t: f64) -> f64 {
    match curve.iter().position(|&(x, _)| x >= t) {
        Some(0) => curve[0].1,
        Some(i) => {
            let ((x0, y0), (x1, y1)) = (curve[i - 1], curve[i]);
            if x1 > x0 { y0 + (y1 - y0) * (t - x0) / (x1 - x0) } else { y1 }
        }
        None => curve.last().map_or(0.0, |p| p.1),
    }
}

/// The runs of an experiment directory (or the directory itself) that logged training.
pub fn sessions(dir: &Path) -> anyhow::Result<Vec<RunDir>> {
    ExperimentDir::runs_with(dir, RunDir::progress)
}

pub fn build_curve(dir: &Path, resamples: usize) -> anyhow::Result<Curve> {
    let runs = sessions(dir)?;
    if runs.is_empty() {
        bail!("{}: no session with a progress.csv", dir.display());
    }
    // Every session plots the metric the first one has, so old and new logs never mix.
    let (first, metric) = read_progress(&runs[0].progress(), None)?;
    let mut curves = vec![first];
    for r in &runs[1..] {
        curves.push(read_progress(&r.progress(), Some(metric))?.0);
    }
    let grid: Vec<f64> = curves.iter().max_by_key(|c| c.len()).expect("non-empty").iter().map(|p| p.0).collect();
    let mut points = Vec::new();
    for (i, &t) in grid.iter().enumerate() {
        let ys: Vec<f64> = curves.iter().filter(|c| !c.is_empty()).map(|c| at(c, t)).collect();
        if let Some(ci) = bootstrap_mean_ci(&ys, resamples, i as u64) {
            points.push((t, ci));
        }
    }
    let task = runs[0].saved_config().ok().flatten().map(|c| c.task);
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "experiment".into());
    Ok(Curve { name, task, sessions: runs.len(), metric: metric.into(), points })
}
