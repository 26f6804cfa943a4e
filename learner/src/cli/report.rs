//! `pushback report DIR… --out OUT [--baseline FILE.json]`: the paper's Table 1 and learning
//! curves from experiment directories.
//!
//! Each DIR is a `pushback experiment` output (session-*/progress.csv) and may hold `eval.json`
//! (`pushback eval --policy DIR/session-k --out DIR/eval.json`), its Table 1 column. The baseline
//! column and the curves' horizontal band come from `--baseline` (a `pushback eval --policy
//! baseline --out` file). Writes OUT/table1.{md,csv,json} and OUT/curve-<name>.{svg,png}: mean
//! episode length against timesteps with a 95% bootstrap band across sessions.

use super::eval::EvalReport;
use crate::render::{FONT, write_rgb_png};
use anyhow::{Context, bail};
use clap::Args;
use pushback_common::config::Config;
use pushback_common::eval::{MeanCi, bootstrap_mean_ci};
use pushback_common::task::EvalTask;
use pushback_common::task::Task;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Experiment directories.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// The baseline's `pushback eval --out` JSON.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Bootstrap resamples for the curves' bands.
    #[arg(long, default_value_t = 2000)]
    pub resamples: usize,
}

/// One experiment's curve: per timestep of the first session, the mean episode length across
/// sessions with its CI.
#[derive(Debug, Serialize)]
pub struct Curve {
    pub name: String,
    pub task: String,
    pub sessions: usize,
    pub points: Vec<(f64, MeanCi)>,
}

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

fn read_eval(p: &Path) -> anyhow::Result<EvalReport> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a pushback eval result", p.display()))
}

/// (timesteps, mean episode length) rows of a progress.csv.
fn read_progress(p: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(ts), Some(len)) = (col("timesteps"), col("eplenmean")) else {
        bail!("{}: no timesteps/eplenmean columns", p.display());
    };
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
    Ok(out)
}

/// Linear interpolation of a curve at `t` (clamped to its ends).
fn at(curve: &[(f64, f64)], t: f64) -> f64 {
    match curve.iter().position(|&(x, _)| x >= t) {
        Some(0) => curve[0].1,
        Some(i) => {
            let ((x0, y0), (x1, y1)) = (curve[i - 1], curve[i]);
            if x1 > x0 { y0 + (y1 - y0) * (t - x0) / (x1 - x0) } else { y1 }
        }
        None => curve.last().map_or(0.0, |p| p.1),
    }
}

fn sessions(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("progress.csv").is_file())
        .collect();
    v.sort();
    if v.is_empty() && dir.join("progress.csv").is_file() {
        v.push(dir.to_path_buf());
    }
    Ok(v)
}

pub fn build_curve(dir: &Path, resamples: usize) -> anyhow::Result<Curve> {
    let runs = sessions(dir)?;
    if runs.is_empty() {
        bail!("{}: no session with a progress.csv", dir.display());
    }
    let curves: Vec<Vec<(f64, f64)>> =
        runs.iter().map(|r| read_progress(&r.join("progress.csv"))).collect::<Result<_, _>>()?;
    let grid: Vec<f64> = curves.iter().max_by_key(|c| c.len()).expect("non-empty").iter().map(|p| p.0).collect();
    let mut points = Vec::new();
    for (i, &t) in grid.iter().enumerate() {
        let ys: Vec<f64> = curves.iter().filter(|c| !c.is_empty()).map(|c| at(c, t)).collect();
        if let Some(ci) = bootstrap_mean_ci(&ys, resamples, i as u64) {
            points.push((t, ci));
        }
    }
    let task = std::fs::read_to_string(runs[0].join("config.toml"))
        .ok()
        .and_then(|t| Config::from_toml_layered(&t, Task::Cartpole).ok())
        .map(|c| c.task.name().to_string())
        .unwrap_or_else(|| "unknown".into());
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "experiment".into());
    Ok(Curve { name, task, sessions: runs.len(), points })
}

fn cell(c: &Option<Cell>) -> String {
    match c {
        Some(Cell { mean: Some(m), .. }) => format!("{:.1} [{:.1}, {:.1}]", m.mean, m.low, m.high),
        // Every episode outlived the budget: say so instead of inventing a mean.
        Some(Cell { mean: None, unfinished, steps, .. }) => format!("no fall in {steps} steps ({unfinished} running)"),
        None => "—".into(),
    }
}

pub fn run(a: ReportArgs) -> anyhow::Result<()> {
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
        std::fs::write(stem.with_extension("svg"), svg(&curve, band))?;
        write_png(&stem.with_extension("png"), &curve, band)?;
        std::fs::write(stem.with_extension("json"), serde_json::to_string_pretty(&curve)? + "\n")?;
    }
    println!("wrote {}", a.out.display());
    Ok(())
}

fn write_table(out: &Path, t: &Table) -> anyhow::Result<()> {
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

/// Plot area in pixels: (left, top, width, height) of a 640 × 400 figure.
const PLOT: (f64, f64, f64, f64) = (60.0, 20.0, 560.0, 330.0);

fn scales(c: &Curve, band: Option<MeanCi>) -> (f64, f64) {
    let xmax = c.points.last().map_or(1.0, |p| p.0).max(1.0);
    let ymax = c.points.iter().map(|p| p.1.high).chain(band.map(|b| b.high)).fold(1.0f64, f64::max) * 1.1;
    (xmax, ymax)
}

fn svg(c: &Curve, band: Option<MeanCi>) -> String {
    let (l, t, w, h) = PLOT;
    let (xmax, ymax) = scales(c, band);
    let px = |x: f64| l + w * x / xmax;
    let py = |y: f64| t + h * (1.0 - y / ymax);
    let mut s = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"640\" height=\"400\" viewBox=\"0 0 640 400\">\n<rect width=\"640\" height=\"400\" fill=\"white\"/>\n".to_string();
    if let Some(b) = band {
        s += &format!(
            "<rect x=\"{l}\" y=\"{:.1}\" width=\"{w}\" height=\"{:.1}\" fill=\"#f4c27a\" opacity=\"0.6\"/>\n<line x1=\"{l}\" x2=\"{:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#d08000\"/>\n",
            py(b.high),
            (py(b.low) - py(b.high)).max(1.0),
            l + w,
            py(b.mean),
            py(b.mean)
        );
    }
    let upper: Vec<String> = c.points.iter().map(|(x, m)| format!("{:.1},{:.1}", px(*x), py(m.high))).collect();
    let lower: Vec<String> = c.points.iter().rev().map(|(x, m)| format!("{:.1},{:.1}", px(*x), py(m.low))).collect();
    s += &format!("<polygon points=\"{} {}\" fill=\"#8fb3e8\" opacity=\"0.6\"/>\n", upper.join(" "), lower.join(" "));
    let mean: Vec<String> = c.points.iter().map(|(x, m)| format!("{:.1},{:.1}", px(*x), py(m.mean))).collect();
    s += &format!("<polyline points=\"{}\" fill=\"none\" stroke=\"#1f4fa0\" stroke-width=\"2\"/>\n", mean.join(" "));
    s += &format!("<rect x=\"{l}\" y=\"{t}\" width=\"{w}\" height=\"{h}\" fill=\"none\" stroke=\"black\"/>\n");
    for k in 0..=4 {
        let (xv, yv) = (xmax * k as f64 / 4.0, ymax * k as f64 / 4.0);
        s += &format!(
            "<text x=\"{:.1}\" y=\"{}\" font-size=\"11\" text-anchor=\"middle\">{:.0}</text>\n",
            px(xv),
            t + h + 15.0,
            xv
        );
        s += &format!(
            "<text x=\"{}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"end\">{:.0}</text>\n",
            l - 5.0,
            py(yv) + 4.0,
            yv
        );
    }
    s += &format!(
        "<text x=\"320\" y=\"392\" font-size=\"12\" text-anchor=\"middle\">timesteps — {} ({}, {} sessions; band: 95% bootstrap CI; orange: baseline)</text>\n",
        c.name, c.task, c.sessions
    );
    s += "<text x=\"14\" y=\"185\" font-size=\"12\" transform=\"rotate(-90 14 185)\" text-anchor=\"middle\">mean episode length</text>\n</svg>\n";
    s
}

/// The same figure as an RGB PNG (numbers in a bitmap font; no words).
fn write_png(path: &Path, c: &Curve, band: Option<MeanCi>) -> anyhow::Result<()> {
    let (wd, ht) = (640usize, 400usize);
    let mut px = vec![255u8; wd * ht * 3];
    let mut put = |x: i64, y: i64, rgb: [u8; 3]| {
        if (0..wd as i64).contains(&x) && (0..ht as i64).contains(&y) {
            let i = (y as usize * wd + x as usize) * 3;
            px[i..i + 3].copy_from_slice(&rgb);
        }
    };
    let (l, t, w, h) = PLOT;
    let (xmax, ymax) = scales(c, band);
    let fx = |x: f64| l + w * x / xmax;
    let fy = |y: f64| t + h * (1.0 - y / ymax);
    if let Some(b) = band {
        for y in fy(b.high) as i64..=fy(b.low) as i64 {
            for x in l as i64..(l + w) as i64 {
                put(x, y, [244, 194, 122]);
            }
        }
    }
    // The band across sessions, column by column.
    let lo: Vec<(f64, f64)> = c.points.iter().map(|(x, m)| (*x, m.low)).collect();
    let hi: Vec<(f64, f64)> = c.points.iter().map(|(x, m)| (*x, m.high)).collect();
    for x in l as i64..(l + w) as i64 {
        let tx = (x as f64 - l) / w * xmax;
        if c.points.is_empty() || tx < c.points[0].0 || tx > c.points[c.points.len() - 1].0 {
            continue;
        }
        for y in fy(at(&hi, tx)) as i64..=fy(at(&lo, tx)) as i64 {
            put(x, y, [143, 179, 232]);
        }
    }
    let mut line = |a: (f64, f64), b: (f64, f64), rgb: [u8; 3]| {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as i64).max(1);
        for i in 0..=n {
            let s = i as f64 / n as f64;
            let (x, y) = (a.0 + (b.0 - a.0) * s, a.1 + (b.1 - a.1) * s);
            put(x.round() as i64, y.round() as i64, rgb);
            put(x.round() as i64, y.round() as i64 + 1, rgb);
        }
    };
    for p in c.points.windows(2) {
        line((fx(p[0].0), fy(p[0].1.mean)), (fx(p[1].0), fy(p[1].1.mean)), [31, 79, 160]);
    }
    let k = [0, 0, 0];
    line((l, t), (l + w, t), k);
    line((l, t + h), (l + w, t + h), k);
    line((l, t), (l, t + h), k);
    line((l + w, t), (l + w, t + h), k);
    let mut number = |x0: i64, y0: i64, n: u64| {
        let mut x = x0;
        for ch in n.to_string().bytes() {
            let g = FONT[(ch - b'0') as usize];
            for row in 0..5 {
                for col in 0..3 {
                    if g >> (14 - (row * 3 + col)) & 1 == 1 {
                        put(x + col, y0 + row, k);
                    }
                }
            }
            x += 4;
        }
    };
    for i in 0..=4u64 {
        let (xv, yv) = (xmax * i as f64 / 4.0, ymax * i as f64 / 4.0);
        number(fx(xv) as i64 - 8, (t + h + 6.0) as i64, xv.round() as u64);
        number(8, fy(yv) as i64 - 2, yv.round() as u64);
    }
    write_rgb_png(path, wd, ht, &px)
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
        run(ReportArgs { dirs: vec![exp.clone()], out: out.clone(), baseline: Some(base), resamples: 200 }).unwrap();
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
