//! `pushback report`'s work: the paper's Table 1 and learning curves from experiment
//! directories.
//!
//! Each directory is a `pushback experiment` output (session-*/progress.csv) and may hold
//! `eval.json` (`pushback eval --policy DIR/session-k --out DIR/eval.json`), its Table 1 column.
//! The baseline column and the curves' horizontal band come from a baseline eval report. Writes
//! OUT/table1.{md,csv,json} and OUT/curve-<name>.{svg,png,json}: mean episode length against
//! timesteps with a 95% bootstrap band across sessions.

pub mod curve;
pub mod plot;
pub mod table;

use anyhow::Context;
use curve::build_curve;
use pushback_common::task::EvalTask;
use std::path::PathBuf;
use table::{Cell, Table, read_eval, write_table};

/// What to report.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// Experiment directories.
    pub dirs: Vec<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// The baseline's `pushback eval --out` JSON.
    pub baseline: Option<PathBuf>,
    /// Bootstrap resamples for the curves' bands.
    pub resamples: usize,
}

pub fn write_report(a: &ReportOptions) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let baseline = a.baseline.as_deref().map(read_eval).transpose()?;
    let mut columns = vec!["baseline".to_string()];
    let mut evals = vec![baseline.as_ref()];
    let mut owned = Vec::new();
    for d in &a.dirs {
        let p = d.join("eval.json");
        if p.is_file() {
            owned.push((d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(), read_eval(&p)?));
        }
    }
    for (name, e) in &owned {
        columns.push(name.clone());
        evals.push(Some(e));
    }
    let rows = EvalTask::ALL
        .iter()
        .map(|t| {
            let cells = evals
                .iter()
                .map(|e| e.and_then(|e| e.results.iter().find(|r| r.task == *t)))
                .map(|r| {
                    r.map(|r| Cell {
                        mean: r.mean_timesteps,
                        episodes: r.episodes,
                        unfinished: r.detail.unfinished.len(),
                        steps: r.detail.steps,
                    })
                })
                .collect();
            (t.label().to_string(), cells)
        })
        .collect();
    let table = Table { columns, rows };
    write_table(&a.out, &table)?;
    for d in &a.dirs {
        let curve = build_curve(d, a.resamples)?;
        // The baseline band of the evaluation task matching the experiment's pushes.
        let eval_task = if curve.task == "rau" { EvalTask::Uniform } else { EvalTask::Sagittal };
        let band = baseline
            .as_ref()
            .and_then(|b| b.results.iter().find(|r| r.task == eval_task))
            .and_then(|r| r.mean_timesteps);
        let stem = a.out.join(format!("curve-{}", curve.name));
        std::fs::write(stem.with_extension("svg"), plot::svg(&curve, band))?;
        plot::write_png(&stem.with_extension("png"), &curve, band)?;
        std::fs::write(stem.with_extension("json"), serde_json::to_string_pretty(&curve)? + "\n")?;
    }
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
        let result = |mean: f64| {
            format!(
                "{{\"task\":\"sagittal\",\"label\":\"T_S\",\"mean_timesteps\":{{\"mean\":{mean},\"low\":{},\"high\":{}}},\"episodes\":3,\"lengths\":[1,2,3],\"terminated\":3,\"truncated\":0,\"non_finite\":0,\"unfinished\":[],\"steps\":6,\"hits\":1}}",
                mean - 10.0,
                mean + 10.0
            )
        };
        let eval = |mean: f64| {
            format!("{{\"policy\":\"p\",\"seed\":1,\"steps_per_task\":6,\"streams\":1,\"results\":[{}]}}", result(mean))
        };
        std::fs::write(exp.join("eval.json"), eval(500.0)).unwrap();
        let base = root.join("baseline.json");
        std::fs::write(&base, eval(300.0)).unwrap();
        let out = root.join("report");
        write_report(&ReportOptions {
            dirs: vec![exp.clone()],
            out: out.clone(),
            baseline: Some(base),
            resamples: 200,
        })
        .unwrap();
        let md = std::fs::read_to_string(out.join("table1.md")).unwrap();
        assert!(md.contains("| T_S | 300.0 [290.0, 310.0] | 500.0 [490.0, 510.0] |"), "{md}");
        assert!(md.contains("| T_R | — | — |"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).unwrap()).unwrap();
        assert_eq!(json["columns"][1], "ras-exp");
        let csv = std::fs::read_to_string(out.join("table1.csv")).unwrap();
        assert_eq!(csv.lines().count(), 5);
        assert!(csv.lines().nth(1).unwrap().starts_with("T_S,300.000,290.000,310.000,500.000"));
        let svg = std::fs::read_to_string(out.join("curve-ras-exp.svg")).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("<polyline") && svg.trim_end().ends_with("</svg>"));
        let dec =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(out.join("curve-ras-exp.png")).unwrap()));
        let reader = dec.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (640, 400));
        let curve: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("curve-ras-exp.json")).unwrap()).unwrap();
        assert_eq!(curve["sessions"], 3);
        assert_eq!(curve["task"], "ras");
        // Session means 100+20i, +5, +10: the mean is the middle one.
        assert!((curve["points"][0][1]["mean"].as_f64().unwrap() - 125.0).abs() < 1e-9);
        let _ = std::fs::remove_dir_all(&root);
    }
}
