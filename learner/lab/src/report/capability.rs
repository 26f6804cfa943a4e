//! The capability map's outputs: a Markdown table (50 %-recovery impulse per direction and
//! policy, with the trial counts behind it) and one polar figure with a closed line per policy.
//!
//! The figure is a top view with the walking direction up: a point at angle α from up,
//! counter-clockwise, is the push toward α (α = 0 pushes forward, +90° pushes the robot to its
//! left), its radius the impulse the policy recovers from half the time. A radial bar is the
//! 95 % interval; a hollow marker is a bound (the grid ended first).

use super::plot::{DrawResult, Figure, PALETTE, svg_and_png};
use crate::eval::capability::CapabilityMap;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

const SIZE: (u32, u32) = (900, 940);

/// Where a push toward α comes from, in words.
fn side(alpha: f64) -> &'static str {
    match alpha.round() as i64 {
        0 => " (from behind)",
        90 => " (from the right)",
        -90 => " (from the left)",
        180 | -180 => " (from the front)",
        _ => "",
    }
}

/// The Markdown table: a row per direction, a column per policy.
pub fn table_md(maps: &[(String, CapabilityMap)]) -> String {
    let mut md = String::from(
        "50 %-recovery impulse (N·s) per push direction, 95 % interval (pooled-adjacent-violators fit of \
         the recovery rate, pointwise Wilson band inverted); \"≥\": recovered more than half the time up \
         to the grid's strongest push, a bound; \"?\": the interval's end lies past the grid. α is the \
         ball's direction of travel relative to the walking direction, counter-clockwise.\n\n| α |",
    );
    for (name, _) in maps {
        let _ = write!(md, " {name} |");
    }
    md.push_str("\n| --- |");
    md.push_str(&" --- |".repeat(maps.len()));
    md.push('\n');
    let rows = maps.iter().map(|m| m.1.directions.len()).max().unwrap_or(0);
    for i in 0..rows {
        let alpha = maps.iter().find_map(|m| m.1.directions.get(i)).map_or(0.0, |d| d.alpha_deg);
        let _ = write!(md, "| {alpha:.1}°{} |", side(alpha));
        for (_, m) in maps {
            let cell = m.directions.get(i).map_or("".into(), |d| d.half_impulse.cell(2));
            let _ = write!(md, " {cell} |");
        }
        md.push('\n');
    }
    md.push_str("| mean over directions |");
    for (_, m) in maps {
        let cell = match m.mean_half_impulse() {
            Some((x, false)) => format!("{x:.2}"),
            Some((x, true)) => format!("{x:.2} (with bounds)"),
            None => "".into(),
        };
        let _ = write!(md, " {cell} |");
    }
    md.push_str("\n\nTrials behind each map (landed pushes; the rest fell before the push or were missed):\n\n");
    md.push_str("| policy | trials per cell | cells run | landed | recovered | fell before | missed | settle, hold (s) | seed |\n");
    md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for (name, m) in maps {
        let cells: Vec<_> = m.directions.iter().flat_map(|d| &d.cells).collect();
        let sum = |f: fn(&crate::eval::capability::Cell) -> u32| cells.iter().map(|c| u64::from(f(c))).sum::<u64>();
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} | {}, {} | {} |",
            m.trials,
            cells.len(),
            sum(|c| c.trials),
            sum(|c| c.recovered),
            sum(|c| c.fell_before),
            sum(|c| c.missed),
            m.settle_s,
            m.hold_s,
            m.seed
        );
    }
    md
}

struct Polar<'a>(&'a [(String, CapabilityMap)]);

impl Figure for Polar<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        draw_polar(root, self.0)
    }
}

/// The polar figure; the PNG goes to `png`, the SVG is returned.
pub fn polar(maps: &[(String, CapabilityMap)], png: &Path) -> anyhow::Result<String> {
    svg_and_png(SIZE, png, &Polar(maps))
}

/// (x, y) of a push toward `alpha_deg` with radius `r`: up is forward, counter-clockwise.
fn xy(alpha_deg: f64, r: f64) -> (f64, f64) {
    let a = alpha_deg.to_radians();
    (-r * a.sin(), r * a.cos())
}

fn draw_polar<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, maps: &[(String, CapabilityMap)]) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let halves = maps.iter().flat_map(|m| m.1.directions.iter().map(|d| d.half_impulse));
    let rmax = halves.flat_map(|h| [h.point(), h.high]).flatten().fold(0.5f64, f64::max);
    // Rings every 0.5 or 1 N·s, the outermost just past every point.
    let step = if rmax > 4.0 { 1.0 } else { 0.5 };
    let rings = (rmax / step).ceil();
    let r = rings * step * 1.08;
    let mut chart = ChartBuilder::on(root)
        .caption(
            "Impulse recovered from half the time, by push direction (N·s; up: walking direction)",
            ("sans-serif", 20).into_font().style(FontStyle::Bold),
        )
        .margin(20)
        .build_cartesian_2d(-r..r, -r..r)?;
    let grey = BLACK.mix(0.25);
    for k in 1..=rings as usize {
        let rr = k as f64 * step;
        chart.draw_series(std::iter::once(PathElement::new(
            (0..=120).map(|i| xy(3.0 * i as f64, rr)).collect::<Vec<_>>(),
            grey,
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("{rr} N·s"),
            xy(-8.0, rr),
            ("sans-serif", 13).into_font().color(&BLACK.mix(0.6)),
        )))?;
    }
    for (alpha, label) in [(0.0, "pushed forward"), (90.0, "to its left"), (180.0, "backward"), (-90.0, "to its right")]
    {
        let edge = rings * step;
        chart.draw_series(std::iter::once(PathElement::new(vec![(0.0, 0.0), xy(alpha, edge)], grey)))?;
        let (x, y) = xy(alpha, edge * 1.04);
        let style = ("sans-serif", 15).into_font().color(&BLACK.mix(0.8)).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
        chart.draw_series(std::iter::once(Text::new(label, (x, y), style)))?;
    }
    for (j, (name, m)) in maps.iter().enumerate() {
        let color = PALETTE[j % PALETTE.len()];
        let stroke = color.stroke_width(2);
        let pts: Vec<(f64, f64, bool)> = m
            .directions
            .iter()
            .filter_map(|d| Some((d.alpha_deg, d.half_impulse.point()?, d.half_impulse.value.is_none())))
            .collect();
        let mut line: Vec<(f64, f64)> = pts.iter().map(|p| xy(p.0, p.1)).collect();
        if let Some(&first) = line.first() {
            line.push(first);
        }
        chart
            .draw_series(std::iter::once(PathElement::new(line, stroke)))?
            .label(format!(
                "{name} (mean {})",
                m.mean_half_impulse()
                    .map_or("?".into(), |(x, b)| format!("{x:.2} N·s{}", if b { ", with bounds" } else { "" }))
            ))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], stroke));
        for d in &m.directions {
            let h = &d.half_impulse;
            if let Some(lo) = h.low {
                let hi = h.high.unwrap_or(rings * step);
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![xy(d.alpha_deg, lo), xy(d.alpha_deg, hi)],
                    color.mix(0.55).stroke_width(3),
                )))?;
            }
        }
        chart.draw_series(pts.iter().map(|p| {
            let style = if p.2 { WHITE.filled() } else { color.filled() };
            Circle::new(xy(p.0, p.1), 4, style)
        }))?;
        chart.draw_series(pts.iter().map(|p| Circle::new(xy(p.0, p.1), 4, stroke)))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}
