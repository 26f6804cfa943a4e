//! `pushback report`'s work: the paper's Table 1, learning curves and robustness curves.
//!
//! Table 1's columns are policies (`--policy NAME=DIR`: a `pushback experiment` directory whose
//! sessions each hold an `eval.json`, a directory with one `eval.json`, or an eval JSON file),
//! after the baseline's eval report; cells are steps per fall (see `table`). Curves: every
//! experiment directory's sessions' `progress.csv`, steps per fall against timesteps with a 95%
//! bootstrap band across sessions and, for the walking tasks, the baseline's band on the
//! matching evaluation task. Robustness: `pushback eval --push-speeds` outputs, steps per fall
//! against ball speed per task. Writes OUT/table1.{md,csv,json}, OUT/curve-<name>.{svg,png,json}
//! and OUT/robustness.{md,json,svg}.

pub mod capability;
pub mod curve;
pub mod plot;
pub mod table;

use crate::eval::rate::Figure;
use crate::eval::stats::MeanCi;
use crate::eval::{EvalReport, Robustness};
use anyhow::Context;
use curve::build_curve;
use pushback_common::task::{EvalTask, Task};
use std::path::{Path, PathBuf};
use table::{Column, build_table, read_column, read_eval, write_table};

/// What to report.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// Experiment directories whose learning curves to draw.
    pub dirs: Vec<PathBuf>,
    /// Table 1's policy columns, by name. Empty: every curve directory with eval results.
    pub policies: Vec<(String, PathBuf)>,
    /// Evaluations, by column name, that only choose the column's best session (the same
    /// sessions on another seed); the figures stay the `policies`' ones.
    pub select: Vec<(String, PathBuf)>,
    /// Robustness curves: `pushback eval --push-speeds --out` files, by name.
    pub robustness: Vec<(String, PathBuf)>,
    /// Output directory.
    pub out: PathBuf,
    /// The baseline's `pushback eval --out` JSON.
    pub baseline: Option<PathBuf>,
    /// Bootstrap resamples for the bands and the across-session intervals.
    pub resamples: usize,
}

fn dir_name(d: &Path) -> String {
    d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "experiment".into())
}

/// The evaluation task whose baseline band belongs behind a training task's curve (`None`:
/// the task does not walk, so the walking baseline means nothing there).
fn band_task(task: Option<Task>) -> Option<EvalTask> {
    match task? {
        Task::Rau => Some(EvalTask::Uniform),
        Task::Ras | Task::Ranp | Task::Walk => Some(EvalTask::Sagittal),
        _ => None,
    }
}

pub fn write_report(a: &ReportOptions) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let baseline = a.baseline.as_deref().map(read_eval).transpose()?;
    let mut columns: Vec<Column> = Vec::new();
    if let Some(b) = &baseline {
        columns.push(Column { name: "baseline".into(), sessions: vec![("baseline".into(), clone_report(b)?)] });
    }
    if a.policies.is_empty() {
        for d in &a.dirs {
            if let Ok(c) = read_column(&dir_name(d), d) {
                columns.push(c);
            }
        }
    } else {
        // A name given again adds sessions to its column (e.g. one eval JSON per session).
        for (name, path) in &a.policies {
            let c = read_column(name, path)?;
            match columns.iter_mut().find(|x| x.name == *name) {
                Some(x) => x.sessions.extend(c.sessions),
                None => columns.push(c),
            }
        }
    }
    if !columns.is_empty() {
        let mut selection: Vec<Column> = Vec::new();
        for (name, path) in &a.select {
            let c = read_column(name, path)?;
            match selection.iter_mut().find(|x| x.name == *name) {
                Some(x) => x.sessions.extend(c.sessions),
                None => selection.push(c),
            }
        }
        if let Some(s) = selection.iter().find(|s| !columns.iter().any(|c| c.name == s.name)) {
            anyhow::bail!("--select {}: no --policy column of that name", s.name);
        }
        write_table(&a.out, &build_table(&columns, &selection, a.resamples)?)?;
    }
    for d in &a.dirs {
        let curve = build_curve(d, a.resamples)?;
        let band = band_task(curve.task)
            .and_then(|t| baseline.as_ref().and_then(|b| b.results.iter().find(|r| r.task == t)))
            .map(|r| {
                if curve.metric == "steps_per_fall" {
                    match r.figure(a.resamples) {
                        Figure::Estimate { value, low, high, .. } => {
                            MeanCi { mean: value, low, high: high.unwrap_or(value) }
                        }
                        Figure::Bound { at_least, .. } => MeanCi { mean: at_least, low: at_least, high: at_least },
                    }
                } else {
                    r.mean_timesteps.unwrap_or(MeanCi { mean: 0.0, low: 0.0, high: 0.0 })
                }
            });
        let stem = a.out.join(format!("curve-{}", curve.name));
        let svg = plot::learning_curve(&curve, band, &stem.with_extension("png"))?;
        std::fs::write(stem.with_extension("svg"), svg)?;
        std::fs::write(stem.with_extension("json"), serde_json::to_string_pretty(&curve)? + "\n")?;
    }
    if !a.robustness.is_empty() {
        write_robustness(a)?;
    }
    Ok(())
}

fn clone_report(r: &EvalReport) -> anyhow::Result<EvalReport> {
    Ok(serde_json::from_value(serde_json::to_value(r)?)?)
}

/// Steps per fall against ball speed: a Markdown table per task and one SVG with a panel per
/// task, a line per policy.
fn write_robustness(a: &ReportOptions) -> anyhow::Result<()> {
    let mut curves: Vec<(String, Robustness)> = Vec::new();
    for (name, path) in &a.robustness {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        // A `--push-speeds` result, or one speed's `eval --out` report: a name given again
        // adds its speeds to the curve.
        let r: Robustness = match serde_json::from_str::<Robustness>(&text) {
            Ok(r) => r,
            Err(_) => {
                let one: EvalReport = serde_json::from_str(&text)
                    .with_context(|| format!("{} is not a pushback eval (--push-speeds) result", path.display()))?;
                Robustness { policy: one.policy.clone(), reports: vec![one] }
            }
        };
        match curves.iter_mut().find(|c| c.0 == *name) {
            Some(c) => c.1.reports.extend(r.reports),
            None => curves.push((name.clone(), r)),
        }
    }
    for (_, c) in &mut curves {
        c.reports.sort_by(|a, b| a.push_speed.total_cmp(&b.push_speed));
    }
    let mut md = String::from(
        "Steps per fall against ball speed (two-sided 95 %: Garwood below 20 falls, a bootstrap over \
         streams above; \"≥\": no fall, a one-sided 95 % lower bound).\n",
    );
    for task in EvalTask::ALL {
        // Robustness runs often cover one task; print only the tasks that were measured.
        if !curves.iter().any(|(_, c)| c.reports.iter().any(|r| r.results.iter().any(|x| x.task == task))) {
            continue;
        }
        md += &format!(
            "\n{}\n\n| speed (m/s) | {} |\n|{}\n",
            task.label(),
            curves.iter().map(|c| c.0.as_str()).collect::<Vec<_>>().join(" | "),
            " --- |".repeat(curves.len() + 1)
        );
        let mut speeds: Vec<f64> = curves.iter().flat_map(|c| c.1.reports.iter().map(|r| r.push_speed)).collect();
        speeds.sort_by(f64::total_cmp);
        speeds.dedup();
        for v in speeds {
            let cells: Vec<String> = curves
                .iter()
                .map(|(_, c)| {
                    c.reports
                        .iter()
                        .find(|r| r.push_speed == v)
                        .and_then(|r| r.results.iter().find(|x| x.task == task))
                        .map_or("—".into(), |x| table::figure(x, a.resamples).cell())
                })
                .collect();
            md += &format!("| {v} | {} |\n", cells.join(" | "));
        }
    }
    std::fs::write(a.out.join("robustness.md"), md)?;
    let json: Vec<_> = curves.iter().map(|(n, r)| serde_json::json!({"name": n, "robustness": r})).collect();
    std::fs::write(a.out.join("robustness.json"), serde_json::to_string_pretty(&json)? + "\n")?;
    let svg = plot::robustness(&curves, a.resamples, &a.out.join("robustness.png"))?;
    std::fs::write(a.out.join("robustness.svg"), svg)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic experiment (3 sessions) and eval files: the report writes a parseable table
    /// and valid SVG/PNG curves.
    #[test]
    fn report_renders_from_a_synthetic_experiment() {
        let root = std::env::temp_dir().join(format!("pushback-report-{}", std::process::id()));
        let exp = root.join("ras-exp");
        for k in 0..3 {
            let s = exp.join(format!("session-{k}"));
            std::fs::create_dir_all(&s).unwrap();
            let mut csv = "iteration,timesteps,policy_version,eplenmean,eprewmean\n".to_string();
            for i in 1..=10 {
                csv += &format!("{i},{},{i},{},0\n", i * 4096, 100.0 + 20.0 * i as f64 + 5.0 * k as f64);
            }
            std::fs::write(s.join("progress.csv"), csv).unwrap();
            std::fs::write(s.join("config.toml"), "task = \"ras\"\n").unwrap();
        }
        let result = |spf: f64| {
            format!(
                "{{\"task\":\"sagittal\",\"label\":\"T_S\",\"mean_timesteps\":{{\"mean\":{spf},\"low\":1,\"high\":2}},\"steps_per_fall\":{{\"steps\":6000,\"falls\":3,\"value\":{spf},\"low\":{},\"high\":{},\"lower_bound\":null}},\"episodes\":3,\"impulse_per_hit\":2.5,\"walking_speed\":0.22,\"commanded_speed\":0.25,\"lengths\":[1,2,3],\"terminated\":{},\"truncated\":0,\"non_finite\":0,\"unfinished\":[],\"steps\":6000,\"hits\":1}}",
                spf - 10.0,
                spf + 10.0,
                (6000.0 / spf) as u32
            )
        };
        let eval = |spf: f64| {
            format!(
                "{{\"policy\":\"p\",\"push_speed\":53.0,\"seed\":1,\"steps_per_task\":6000,\"streams\":1,\"results\":[{}]}}",
                result(spf)
            )
        };
        std::fs::write(exp.join("eval.json"), eval(500.0)).unwrap();
        let base = root.join("baseline.json");
        std::fs::write(&base, eval(300.0)).unwrap();
        let out = root.join("report");
        // Single-speed evaluations given under one name make one robustness curve.
        let at60 = root.join("p-60.json");
        std::fs::write(&at60, eval(400.0).replace("\"push_speed\":53.0", "\"push_speed\":60.0")).unwrap();
        write_report(&ReportOptions {
            dirs: vec![exp.clone()],
            policies: vec![],
            select: vec![],
            robustness: vec![("p".into(), at60), ("p".into(), exp.join("eval.json"))],
            out: out.clone(),
            baseline: Some(base),
            resamples: 200,
        })
        .unwrap();
        let md = std::fs::read_to_string(out.join("table1.md")).unwrap();
        // The cells come from the counts (6,000 steps; 20 and 12 falls), with exact intervals.
        assert!(
            md.contains("| T_S | 300 [194, 491] (Garwood, 20 falls) | 500 [286, 968] (Garwood, 12 falls) |"),
            "{md}"
        );
        assert!(md.contains("| T_R | — | — |"));
        let robust = std::fs::read_to_string(out.join("robustness.md")).unwrap();
        let rows: Vec<&str> = robust.lines().filter(|l| l.starts_with("| 53 |") || l.starts_with("| 60 |")).collect();
        assert_eq!(rows.len(), 2, "{robust}");
        assert!(rows[0].starts_with("| 53 | 500 [286, 968]"), "{robust}");
        assert!(std::fs::read_to_string(out.join("robustness.svg")).unwrap().contains("bars: 95 % intervals"));
        assert!(md.contains("0.220* (88%)"), "{md}");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).unwrap()).unwrap();
        assert_eq!(json["columns"][1], "ras-exp");
        let csv = std::fs::read_to_string(out.join("table1.csv")).unwrap();
        assert_eq!(csv.lines().count(), 5);
        assert_eq!(csv.lines().nth(1).unwrap(), "T_S,6000,20,300.000,0.220,6000,12,500.000,0.220", "{csv}");
        let svg = std::fs::read_to_string(out.join("curve-ras-exp.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<polyline") && svg.trim_end().ends_with("</svg>"));
        // A figure a reader can take in: title, labelled axes, legend.
        for want in [
            "ras-exp (RAS)",
            "environment steps",
            "mean episode length",
            "mean of 3 sessions",
            "band across 3 sessions",
        ] {
            assert!(svg.contains(want), "the curve's SVG lacks {want:?}");
        }
        let dec =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(out.join("curve-ras-exp.png")).unwrap()));
        let reader = dec.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (800, 500));
        let curve: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("curve-ras-exp.json")).unwrap()).unwrap();
        assert_eq!(curve["sessions"], 3);
        assert_eq!(curve["task"], "ras");
        assert_eq!(curve["metric"], "episode_length_mean");
        // Session means 100+20i, +5, +10: the mean is the middle one.
        assert!((curve["points"][0][1]["mean"].as_f64().unwrap() - 125.0).abs() < 1e-9);
        let _ = std::fs::remove_dir_all(&root);
    }
}
