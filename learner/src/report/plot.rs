//! The learning-curve figure as SVG and as PNG.

use super::curve::{Curve, at};
use crate::render::{FONT, write_rgb_png};
use pushback_common::eval::MeanCi;
use std::path::Path;

/// Plot area in pixels: (left, top, width, height) of a 640 × 400 figure.
const PLOT: (f64, f64, f64, f64) = (60.0, 20.0, 560.0, 330.0);

fn scales(c: &Curve, band: Option<MeanCi>) -> (f64, f64) {
    let xmax = c.points.last().map_or(1.0, |p| p.0).max(1.0);
    let ymax = c.points.iter().map(|p| p.1.high).chain(band.map(|b| b.high)).fold(1.0f64, f64::max) * 1.1;
    (xmax, ymax)
}

pub fn svg(c: &Curve, band: Option<MeanCi>) -> String {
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
    let ylabel = if c.metric == "steps_per_fall" { "steps per fall (last 10 updates)" } else { "mean episode length" };
    s += &format!(
        "<text x=\"14\" y=\"185\" font-size=\"12\" transform=\"rotate(-90 14 185)\" text-anchor=\"middle\">{ylabel}</text>\n</svg>\n"
    );
    s
}

/// The same figure as an RGB PNG (numbers in a bitmap font; no words).
pub fn write_png(path: &Path, c: &Curve, band: Option<MeanCi>) -> anyhow::Result<()> {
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

/// Steps per fall against ball speed, one panel per evaluation task (log scale), a line per
/// policy; hollow markers are lower bounds (no fall).
pub fn robustness_svg(curves: &[(String, crate::evaluation::Robustness)]) -> String {
    use pushback_common::task::EvalTask;
    const COLORS: [&str; 6] = ["#d08000", "#1f4fa0", "#2a9d3a", "#b02a6a", "#6a4fb0", "#444444"];
    let (pw, ph) = (300.0, 180.0);
    let mut s = String::from(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"720\" height=\"500\" viewBox=\"0 0 720 500\">\n<rect width=\"720\" height=\"500\" fill=\"white\"/>\n",
    );
    let speeds: Vec<f64> = curves.iter().flat_map(|c| c.1.reports.iter().map(|r| r.push_speed)).collect();
    let (xmin, xmax) = speeds.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let (xmin, xmax) = if xmax > xmin { (xmin, xmax) } else { (xmin - 1.0, xmin + 1.0) };
    for (i, task) in EvalTask::ALL.iter().enumerate() {
        let (ox, oy) = (60.0 + (i % 2) as f64 * 350.0, 30.0 + (i / 2) as f64 * 230.0);
        let pts: Vec<Vec<(f64, f64, bool)>> = curves
            .iter()
            .map(|(_, c)| {
                c.reports
                    .iter()
                    .filter_map(|r| {
                        let x = r.results.iter().find(|t| t.task == *task)?;
                        let spf = &x.steps_per_fall;
                        Some((r.push_speed, spf.value.unwrap_or_else(|| spf.floor()).max(1.0), spf.value.is_none()))
                    })
                    .collect()
            })
            .collect();
        let ymax = pts.iter().flatten().map(|p| p.1).fold(10.0f64, f64::max).log10().ceil();
        let px = |x: f64| ox + pw * (x - xmin) / (xmax - xmin);
        let py = |y: f64| oy + ph * (1.0 - y.log10() / ymax);
        s += &format!("<rect x=\"{ox}\" y=\"{oy}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"black\"/>\n");
        s += &format!(
            "<text x=\"{:.0}\" y=\"{:.0}\" font-size=\"13\" text-anchor=\"middle\">{}</text>\n",
            ox + pw / 2.0,
            oy - 8.0,
            task.label()
        );
        for e in 0..=(ymax as i32) {
            s += &format!(
                "<text x=\"{:.0}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"end\">1e{e}</text>\n",
                ox - 4.0,
                py(10f64.powi(e)) + 3.0
            );
        }
        for k in 0..=4 {
            let v = xmin + (xmax - xmin) * k as f64 / 4.0;
            s += &format!(
                "<text x=\"{:.1}\" y=\"{:.0}\" font-size=\"10\" text-anchor=\"middle\">{v:.0}</text>\n",
                px(v),
                oy + ph + 13.0
            );
        }
        for (j, line) in pts.iter().enumerate() {
            let color = COLORS[j % COLORS.len()];
            let path: Vec<String> = line.iter().map(|p| format!("{:.1},{:.1}", px(p.0), py(p.1))).collect();
            s += &format!(
                "<polyline points=\"{}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"2\"/>\n",
                path.join(" ")
            );
            for p in line {
                let fill = if p.2 { "white" } else { color };
                s += &format!(
                    "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3.5\" fill=\"{fill}\" stroke=\"{color}\"/>\n",
                    px(p.0),
                    py(p.1)
                );
            }
        }
    }
    for (j, (name, _)) in curves.iter().enumerate() {
        s += &format!(
            "<text x=\"{}\" y=\"492\" font-size=\"12\" fill=\"{}\">{name}</text>\n",
            60 + j * 110,
            COLORS[j % COLORS.len()]
        );
    }
    s += "<text x=\"360\" y=\"476\" font-size=\"12\" text-anchor=\"middle\">ball speed, m/s — steps per fall (log; hollow: lower bound, no fall)</text>\n</svg>\n";
    s
}
