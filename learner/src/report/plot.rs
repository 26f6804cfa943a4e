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
    s += "<text x=\"14\" y=\"185\" font-size=\"12\" transform=\"rotate(-90 14 185)\" text-anchor=\"middle\">mean episode length</text>\n</svg>\n";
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
