//! The report's figures, drawn with plotters: a learning curve per experiment and the
//! robustness panels, each as SVG and as PNG. Text uses the embedded DejaVu Sans, so output is
//! the same on every machine and needs no system font.

use super::curve::Curve;
use crate::eval::Robustness;
use crate::eval::rate::Figure as Rate;
use crate::eval::stats::MeanCi;
use crate::render::write_rgb_png;
use plotters::coord::Shift;
use plotters::prelude::*;
use pushback_common::task::EvalTask;
use std::path::Path;
use std::sync::Once;

pub(super) type DrawResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

const CURVE_SIZE: (u32, u32) = (800, 500);
const ROBUST_SIZE: (u32, u32) = (1000, 720);
const MEAN: RGBColor = RGBColor(31, 79, 160);
const BASELINE: RGBColor = RGBColor(208, 128, 0);
pub(super) const PALETTE: [RGBColor; 6] = [
    RGBColor(208, 128, 0),
    RGBColor(31, 79, 160),
    RGBColor(42, 157, 58),
    RGBColor(176, 42, 106),
    RGBColor(106, 79, 176),
    RGBColor(68, 68, 68),
];

pub(super) fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font compiled in; a failure here is a build defect.
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| ())
            .expect("embedded DejaVu Sans");
        plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold())
            .map_err(|_| ())
            .expect("embedded DejaVu Sans Bold");
    });
}

/// A tick label in round SI units: 0, 250k, 1M, 1.5M.
pub fn si(v: f64) -> String {
    let a = v.abs();
    let (x, unit) = if a >= 1e6 {
        (v / 1e6, "M")
    } else if a >= 1e3 {
        (v / 1e3, "k")
    } else {
        (v, "")
    };
    let s = format!("{x:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    format!("{s}{unit}")
}

/// A figure that can be drawn on any plotters backend (SVG and bitmap here).
pub(super) trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

struct LearningFigure<'a>(&'a Curve, Option<MeanCi>);

impl Figure for LearningFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        draw_curve(root, self.0, self.1)
    }
}

struct RobustnessFigure<'a>(&'a [(String, Robustness)], usize);

impl Figure for RobustnessFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        draw_robustness(root, self.0, self.1)
    }
}

/// Draw `fig` into an SVG string (returned) and a PNG file of the same size.
pub(super) fn svg_and_png(size: (u32, u32), png: &Path, fig: &impl Figure) -> anyhow::Result<String> {
    register_fonts();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        fig.draw(&root).map_err(|e| anyhow::anyhow!("drawing the SVG: {e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("drawing the SVG: {e}"))?;
    }
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        fig.draw(&root).map_err(|e| anyhow::anyhow!("drawing {}: {e}", png.display()))?;
        root.present().map_err(|e| anyhow::anyhow!("drawing {}: {e}", png.display()))?;
    }
    write_rgb_png(png, size.0 as usize, size.1 as usize, &rgb)?;
    Ok(svg)
}

/// The learning curve of one experiment; the PNG goes to `png`, the SVG is returned.
pub fn learning_curve(c: &Curve, baseline: Option<MeanCi>, png: &Path) -> anyhow::Result<String> {
    svg_and_png(CURVE_SIZE, png, &LearningFigure(c, baseline))
}

fn draw_curve<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, c: &Curve, baseline: Option<MeanCi>) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let xmax = c.points.last().map_or(1.0, |p| p.0).max(1.0);
    let ymax = c.points.iter().map(|p| p.1.high).chain(baseline.map(|b| b.high)).fold(1.0f64, f64::max) * 1.08;
    let (ylabel, what) = if c.metric == "steps_per_fall" {
        ("steps per fall (last 10 updates)", "steps per fall")
    } else {
        ("mean episode length (control steps)", "episode length")
    };
    let task = c.task.map_or_else(|| "UNKNOWN".to_string(), |t| t.name().to_uppercase());
    let title = format!("{} ({task}): {what} while training", c.name);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22).into_font().style(FontStyle::Bold))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(0f64..xmax, 0f64..ymax)?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc(ylabel)
        .x_label_formatter(&|v| si(*v))
        .y_label_formatter(&|v| si(*v))
        .axis_desc_style(("sans-serif", 16))
        .label_style(("sans-serif", 14))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    if let Some(b) = baseline {
        let fill = BASELINE.mix(0.25).filled();
        chart
            .draw_series(std::iter::once(Rectangle::new([(0.0, b.low), (xmax, b.high)], fill)))?
            .label("walking engine alone (95% CI)")
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 22, y + 6)], fill));
        chart.draw_series(std::iter::once(PathElement::new(vec![(0.0, b.mean), (xmax, b.mean)], BASELINE)))?;
    }
    let mut band: Vec<(f64, f64)> = c.points.iter().map(|(x, m)| (*x, m.high)).collect();
    band.extend(c.points.iter().rev().map(|(x, m)| (*x, m.low)));
    let fill = MEAN.mix(0.22).filled();
    chart
        .draw_series(std::iter::once(Polygon::new(band, fill)))?
        .label(format!("95% bootstrap band across {} sessions", c.sessions))
        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 22, y + 6)], fill));
    let line = MEAN.stroke_width(2);
    chart
        .draw_series(LineSeries::new(c.points.iter().map(|(x, m)| (*x, m.mean)), line))?
        .label(format!("mean of {} sessions", c.sessions))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], line));
    legend(&mut chart, SeriesLabelPosition::UpperLeft, 14)
}

/// The legend box both figures use: translucent white over the plot, a grey border.
fn legend<'a, DB, CT>(chart: &mut ChartContext<'a, DB, CT>, at: SeriesLabelPosition, font: u32) -> DrawResult
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(at)
        .label_font(("sans-serif", font))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}

/// Steps per fall against ball speed, one log-scale panel per evaluation task, a line per
/// policy with its 95 % intervals as bars; hollow markers are lower bounds (nothing fell). The
/// PNG goes to `png`.
pub fn robustness(curves: &[(String, Robustness)], resamples: usize, png: &Path) -> anyhow::Result<String> {
    svg_and_png(ROBUST_SIZE, png, &RobustnessFigure(curves, resamples))
}

/// A robustness point: ball speed, steps per fall (or its bound), the interval's ends (the top
/// `None` when unbounded), and whether it is a bound.
struct Point {
    speed: f64,
    value: f64,
    low: f64,
    high: Option<f64>,
    bound: bool,
}

/// One policy's points on one task, by speed.
fn robustness_points(r: &Robustness, task: EvalTask, resamples: usize) -> Vec<Point> {
    let mut pts: Vec<Point> = r
        .reports
        .iter()
        .filter_map(|rep| {
            let x = rep.results.iter().find(|t| t.task == task)?;
            Some(match x.figure(resamples) {
                Rate::Estimate { value, low, high, .. } => {
                    Point { speed: rep.push_speed, value: value.max(1.0), low: low.max(1.0), high, bound: false }
                }
                Rate::Bound { at_least, .. } => {
                    let v = at_least.max(1.0);
                    Point { speed: rep.push_speed, value: v, low: v, high: None, bound: true }
                }
            })
        })
        .collect();
    pts.sort_by(|a, b| a.speed.total_cmp(&b.speed));
    pts
}

fn draw_robustness<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    curves: &[(String, Robustness)],
    resamples: usize,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(
        "Steps per fall against ball speed (bars: 95 % intervals; hollow: lower bound, nothing fell)",
        ("sans-serif", 22).into_font().style(FontStyle::Bold),
    )?;
    let speeds: Vec<f64> = curves.iter().flat_map(|c| c.1.reports.iter().map(|r| r.push_speed)).collect();
    let (xmin, xmax) = speeds.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let (xmin, xmax) = if xmax > xmin { (xmin, xmax) } else { (xmin - 1.0, xmin + 1.0) };
    let pad = (xmax - xmin) * 0.04;
    // A panel per task that was measured (robustness runs are often one task).
    let tasks: Vec<EvalTask> = EvalTask::ALL
        .into_iter()
        .filter(|t| curves.iter().any(|(_, r)| !robustness_points(r, *t, resamples).is_empty()))
        .collect();
    let grid = match tasks.len() {
        0 | 1 => (1, 1),
        2 => (1, 2),
        _ => (2, 2),
    };
    for (panel, &task) in root.split_evenly(grid).iter().zip(&tasks) {
        let pts: Vec<_> = curves.iter().map(|(_, r)| robustness_points(r, task, resamples)).collect();
        let ymax = pts.iter().flatten().map(|p| p.high.unwrap_or(p.value)).fold(10.0f64, f64::max);
        let ymax = 10f64.powf(ymax.log10().ceil()).max(ymax * 1.5);
        // The decade below the lowest point, so the lines use the panel's height.
        let ymin = pts.iter().flatten().map(|p| p.low).fold(ymax, f64::min);
        let ymin = 10f64.powf(ymin.max(1.0).log10().floor()).min(ymax / 10.0);
        let mut chart = ChartBuilder::on(panel)
            .caption(task.label(), ("sans-serif", 17))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(62)
            .build_cartesian_2d((xmin - pad)..(xmax + pad), (ymin..ymax).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("ball speed (m/s)")
            .y_desc("steps per fall (log)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| si(*v))
            .axis_desc_style(("sans-serif", 14))
            .label_style(("sans-serif", 12))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for (j, (name, line)) in curves.iter().map(|c| &c.0).zip(&pts).enumerate() {
            let color = PALETTE[j % PALETTE.len()];
            let stroke = color.stroke_width(2);
            chart
                .draw_series(LineSeries::new(line.iter().map(|p| (p.speed, p.value)), stroke))?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], stroke));
            // A small offset per policy keeps the bars of one speed apart.
            let dx = (j as f64 - (curves.len() as f64 - 1.0) / 2.0) * (xmax - xmin).max(1.0) * 0.008;
            let bar = color.mix(0.6).stroke_width(2);
            chart.draw_series(
                line.iter().filter(|p| !p.bound).map(|p| {
                    PathElement::new(vec![(p.speed + dx, p.low), (p.speed + dx, p.high.unwrap_or(ymax))], bar)
                }),
            )?;
            chart.draw_series(line.iter().map(|p| {
                let style = if p.bound { WHITE.filled() } else { color.filled() };
                Circle::new((p.speed, p.value), 4, style)
            }))?;
            chart.draw_series(line.iter().map(|p| Circle::new((p.speed, p.value), 4, stroke)))?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerLeft, 12)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_round_si_units() {
        assert_eq!(si(0.0), "0");
        assert_eq!(si(250_000.0), "250k");
        assert_eq!(si(1_000_000.0), "1M");
        assert_eq!(si(1_500_000.0), "1.5M");
        assert_eq!(si(40_960.0), "40.96k");
        assert_eq!(si(817.0), "817");
    }
}
