//! The capability map's estimator: from success counts on an ascending grid of push strengths,
//! the strength at which a policy recovers half the time, with an interval.
//!
//! The recovery rate should fall as the push grows, but 24 trials per cell are noisy, so the
//! cells are first made monotone (pool-adjacent-violators, weighted by trials: the maximum
//! likelihood non-increasing fit). The estimate is where that fit crosses one half, linearly
//! interpolated between grid points. Its interval inverts the pointwise 95 % Wilson band of
//! the pooled blocks: the low end is where the band's lower edge drops below one half (before
//! it the rate is clearly above a half), the high end where its upper edge does. Off either end
//! of the grid the figure is a bound and says so.

use serde::{Deserialize, Serialize};

/// z for a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval of `k` successes in `n` trials (95 %); `(0, 1)` without trials.
pub fn wilson(k: u32, n: u32) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (f64::from(k), f64::from(n));
    let p = k / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The non-increasing fit of `k/n` over the cells, and each cell's pooled (k, n): cells in one
/// block share their block's counts.
pub fn monotone(cells: &[(u32, u32)]) -> Vec<(u32, u32)> {
    // Blocks of (k, n, cells), merged while a block's rate exceeds its predecessor's.
    let mut blocks: Vec<(u32, u32, usize)> = Vec::new();
    for &(k, n) in cells {
        blocks.push((k, n, 1));
        while let [.., (k1, n1, c1), (k2, n2, c2)] = blocks[..] {
            // Merge while k2/n2 > k1/n1 (in integers); an empty block never forces a merge.
            if n1 == 0 || n2 == 0 || u64::from(k2) * u64::from(n1) <= u64::from(k1) * u64::from(n2) {
                break;
            }
            blocks.pop();
            *blocks.last_mut().expect("two blocks") = (k1 + k2, n1 + n2, c1 + c2);
        }
    }
    blocks.iter().flat_map(|&(k, n, c)| std::iter::repeat_n((k, n), c)).collect()
}

/// Where a non-increasing curve `ys` over ascending `xs` first drops below one half:
/// `Inside(x)` interpolated, `Below` (already below at the first point) or `Above` (never).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Crossing {
    Inside(f64),
    Below,
    Above,
}

pub fn crossing(xs: &[f64], ys: &[f64]) -> Crossing {
    match ys.iter().position(|&y| y < 0.5) {
        None => Crossing::Above,
        Some(0) => Crossing::Below,
        Some(i) => {
            let (x0, x1, y0, y1) = (xs[i - 1], xs[i], ys[i - 1], ys[i]);
            Crossing::Inside(x0 + (x1 - x0) * (y0 - 0.5) / (y0 - y1))
        }
    }
}

/// A 50 %-recovery figure: the estimate and its 95 % interval, in one unit (m/s or N·s).
/// `None` on a side means off the grid: the estimate or an end is a bound there.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Half {
    /// The estimate; `None` when the fit never crosses inside the grid (`bound` says which way).
    pub value: Option<f64>,
    pub low: Option<f64>,
    pub high: Option<f64>,
    /// Without an estimate: "≥ x" (recovered more than half the time up to the grid's top) or
    /// "≤ x" (fell more than half the time already at its bottom).
    pub bound: Option<Bound>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Bound {
    AtLeast(f64),
    AtMost(f64),
}

impl Half {
    /// From (successes, trials) per grid point, ascending in `xs` (trial-less cells skipped).
    pub fn from_cells(xs: &[f64], cells: &[(u32, u32)]) -> Half {
        let (xs, cells): (Vec<f64>, Vec<(u32, u32)>) =
            xs.iter().zip(cells).filter(|(_, c)| c.1 > 0).map(|(x, c)| (*x, *c)).unzip();
        if xs.is_empty() {
            return Half { value: None, low: None, high: None, bound: None };
        }
        let fit = monotone(&cells);
        let rate: Vec<f64> = fit.iter().map(|&(k, n)| f64::from(k) / f64::from(n)).collect();
        let band: Vec<(f64, f64)> = fit.iter().map(|&(k, n)| wilson(k, n)).collect();
        // Pooling with different n can leave the band a hair non-monotone: keep it falling.
        let falling = |ys: Vec<f64>| -> Vec<f64> {
            ys.iter()
                .scan(f64::INFINITY, |m, &y| {
                    *m = m.min(y);
                    Some(*m)
                })
                .collect()
        };
        let lo = falling(band.iter().map(|b| b.0).collect());
        let hi = falling(band.iter().map(|b| b.1).collect());
        let (first, last) = (xs[0], xs[xs.len() - 1]);
        let inside = |c: Crossing| match c {
            Crossing::Inside(x) => Some(x),
            _ => None,
        };
        let value = crossing(&xs, &rate);
        let low = match crossing(&xs, &lo) {
            Crossing::Below => Some(first),
            c => inside(c),
        };
        let high = inside(crossing(&xs, &hi));
        let bound = match value {
            Crossing::Inside(_) => None,
            Crossing::Below => Some(Bound::AtMost(first)),
            Crossing::Above => Some(Bound::AtLeast(last)),
        };
        // An interval end off the top of the grid is unknown (None); off the bottom it is the
        // grid's first point, an honest lower end.
        Half { value: inside(value), low, high, bound }
    }

    /// Maps every figure through `f` (e.g. speed to impulse).
    pub fn map(&self, f: impl Fn(f64) -> f64) -> Half {
        Half {
            value: self.value.map(&f),
            low: self.low.map(&f),
            high: self.high.map(&f),
            bound: self.bound.map(|b| match b {
                Bound::AtLeast(x) => Bound::AtLeast(f(x)),
                Bound::AtMost(x) => Bound::AtMost(f(x)),
            }),
        }
    }

    /// The figure to rank or average by: the estimate, or its bound.
    pub fn point(&self) -> Option<f64> {
        self.value.or(match self.bound {
            Some(Bound::AtLeast(x) | Bound::AtMost(x)) => Some(x),
            None => None,
        })
    }

    /// "2.41 [2.20, 2.63]", "≥ 6.10", "≤ 0.95 [≤ 0.95, 1.10]".
    pub fn cell(&self, digits: usize) -> String {
        let f = |x: Option<f64>| x.map_or("?".to_string(), |x| format!("{x:.digits$}"));
        match (self.value, self.bound) {
            (Some(v), _) => format!("{v:.digits$} [{}, {}]", f(self.low), f(self.high)),
            (None, Some(Bound::AtLeast(x))) => format!("≥ {x:.digits$} [{}, ?]", f(self.low)),
            (None, Some(Bound::AtMost(x))) => format!("≤ {x:.digits$}"),
            (None, None) => "no trials".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against published Wilson intervals (Newcombe 1998, Table I, method 3: 81/263 gives
    /// 0.2553–0.3662, 15/148 gives 0.0624–0.1605, 0/20 gives 0–0.1611, 1/29 gives
    /// 0.0061–0.1718).
    #[test]
    fn wilson_matches_tabulated_intervals() {
        for (k, n, lo, hi) in
            [(81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)]
        {
            let (l, h) = wilson(k, n);
            assert!((l - lo).abs() < 6e-5 && (h - hi).abs() < 6e-5, "{k}/{n}: [{l}, {h}] vs [{lo}, {hi}]");
        }
        assert_eq!(wilson(3, 0), (0.0, 1.0));
    }

    #[test]
    fn violators_are_pooled_into_a_non_increasing_fit() {
        // 10/20 then 14/20: pooled to 24/40 each; the rest stays.
        let fit = monotone(&[(20, 20), (10, 20), (14, 20), (2, 20), (0, 20)]);
        assert_eq!(fit, vec![(20, 20), (24, 40), (24, 40), (2, 20), (0, 20)]);
        // A rise across several blocks pools them all.
        let fit = monotone(&[(5, 10), (6, 10), (7, 10)]);
        assert_eq!(fit, vec![(18, 30); 3]);
        let rates: Vec<f64> = fit.iter().map(|&(k, n)| f64::from(k) / f64::from(n)).collect();
        assert!(rates.windows(2).all(|w| w[0] >= w[1]));
    }

    #[test]
    fn the_half_point_is_interpolated_and_its_interval_brackets_it() {
        let xs = [20.0, 30.0, 40.0, 50.0, 60.0];
        // 75 % at 30, 25 % at 40: the fit crosses a half at 35.
        let h = Half::from_cells(&xs, &[(24, 24), (18, 24), (6, 24), (0, 24), (0, 24)]);
        assert!((h.value.unwrap() - 35.0).abs() < 1e-9, "{h:?}");
        let (lo, hi) = (h.low.unwrap(), h.high.unwrap());
        assert!(lo < 35.0 && 35.0 < hi && lo >= 20.0 && hi <= 50.0, "{h:?}");
        assert_eq!(h.bound, None);
        // More trials, same rates: a narrower interval.
        let big = Half::from_cells(&xs, &[(96, 96), (72, 96), (24, 96), (0, 96), (0, 96)]);
        assert!(big.high.unwrap() - big.low.unwrap() < hi - lo);
    }

    #[test]
    fn off_the_grid_the_figure_is_a_labelled_bound() {
        let xs = [20.0, 30.0, 40.0];
        let strong = Half::from_cells(&xs, &[(24, 24), (24, 24), (20, 24)]);
        assert_eq!((strong.value, strong.bound), (None, Some(Bound::AtLeast(40.0))));
        assert_eq!(strong.high, None, "the top of the interval is unknown");
        assert!(strong.cell(1).starts_with("≥ 40.0"));
        let weak = Half::from_cells(&xs, &[(3, 24), (0, 24), (0, 24)]);
        assert_eq!((weak.value, weak.bound), (None, Some(Bound::AtMost(20.0))));
        assert!(weak.cell(1).starts_with("≤ 20.0"));
        // Cells without trials (skipped above a stop) are left out, not read as failures.
        let stopped = Half::from_cells(&xs, &[(24, 24), (0, 24), (0, 0)]);
        assert!((stopped.value.unwrap() - 25.0).abs() < 1e-9);
        assert_eq!(Half::from_cells(&xs, &[(0, 0); 3]).point(), None);
    }
}
