//! Steps per fall as a referee reads it (issue #24): exact Poisson (Garwood) intervals where a
//! cell has few falls, a bootstrap over streams where it has many, a labelled one-sided bound
//! where it has none, and over sessions the pooled rate (all steps ÷ all falls), never a mean of
//! per-session ratios and never a bound averaged with an estimate.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Below this many falls a cell's interval is Garwood's exact one; from it on, a bootstrap over
/// streams (which also carries the streams' extra variance).
pub const GARWOOD_BELOW: u64 = 20;

/// 1 − confidence of every interval and bound here (95 %).
const ALPHA: f64 = 0.05;

/// P(N ≤ k) for N ~ Poisson(mu), summed in log space (no underflow for large mu).
pub fn poisson_cdf(k: u64, mu: f64) -> f64 {
    if mu <= 0.0 {
        return 1.0;
    }
    let (mut log_term, mut terms) = (-mu, Vec::with_capacity(k as usize + 1));
    terms.push(log_term);
    for i in 1..=k {
        log_term += mu.ln() - (i as f64).ln();
        terms.push(log_term);
    }
    let top = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (top.exp() * terms.iter().map(|t| (t - top).exp()).sum::<f64>()).min(1.0)
}

/// The mu at which `poisson_cdf(k, mu)` falls to `p` (it decreases in mu), by bisection.
fn mu_where_cdf_is(k: u64, p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 10.0 + 2.0 * k as f64);
    while poisson_cdf(k, hi) > p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if poisson_cdf(k, mid) > p { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// Garwood's exact two-sided 95 % interval for the mean of a Poisson count `k`.
pub fn garwood(k: u64) -> (f64, f64) {
    let low = if k == 0 { 0.0 } else { mu_where_cdf_is(k - 1, 1.0 - ALPHA / 2.0) };
    (low, mu_where_cdf_is(k, ALPHA / 2.0))
}

/// The one-sided 95 % upper bound on the mean count when none was seen: −ln 0.05 ≈ 3.0 (the
/// rule of three).
pub fn none_seen_upper() -> f64 {
    mu_where_cdf_is(0, ALPHA)
}

/// How an interval was made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Exact Poisson interval of the fall count.
    Garwood,
    /// Percentile bootstrap over the evaluation's streams.
    StreamBootstrap,
}

/// One evaluation's steps per fall.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Figure {
    /// At least one fall: all steps ÷ falls, and a two-sided 95 % interval (`high` `None`:
    /// unbounded above).
    Estimate { steps: u64, falls: u64, value: f64, low: f64, high: Option<f64>, method: Method },
    /// No fall: a one-sided 95 % lower bound on steps per fall.
    Bound { steps: u64, at_least: f64 },
}

impl Figure {
    /// From per-stream (steps, falls): Garwood below [`GARWOOD_BELOW`] falls, else a bootstrap
    /// over the streams (seeded).
    pub fn from_streams(streams: &[(u64, u32)], resamples: usize, seed: u64) -> Figure {
        let steps: u64 = streams.iter().map(|s| s.0).sum();
        let falls: u64 = streams.iter().map(|s| u64::from(s.1)).sum();
        if falls == 0 {
            return Figure::Bound { steps, at_least: steps as f64 / none_seen_upper() };
        }
        let value = steps as f64 / falls as f64;
        if falls < GARWOOD_BELOW || streams.len() < 2 {
            return Figure::from_counts(steps, falls);
        }
        let units: Vec<(u64, u64)> = streams.iter().map(|s| (s.0, u64::from(s.1))).collect();
        let draws = resampled_ratios(&units, resamples, seed);
        let (low, high) = percentiles(&draws);
        Figure::Estimate { steps, falls, value, low, high, method: Method::StreamBootstrap }
    }

    /// From totals alone: Garwood's interval (any count), or the bound without a fall.
    pub fn from_counts(steps: u64, falls: u64) -> Figure {
        if falls == 0 {
            return Figure::Bound { steps, at_least: steps as f64 / none_seen_upper() };
        }
        let (mu_low, mu_high) = garwood(falls);
        Figure::Estimate {
            steps,
            falls,
            value: steps as f64 / falls as f64,
            low: steps as f64 / mu_high,
            high: Some(steps as f64 / mu_low),
            method: Method::Garwood,
        }
    }

    pub fn steps(&self) -> u64 {
        match *self {
            Figure::Estimate { steps, .. } | Figure::Bound { steps, .. } => steps,
        }
    }

    pub fn falls(&self) -> u64 {
        match *self {
            Figure::Estimate { falls, .. } => falls,
            Figure::Bound { .. } => 0,
        }
    }

    /// The pessimistic end: the interval's low end, or the bound. Ranking by it, a session
    /// with one fall never outranks one with none over as many steps.
    pub fn floor(&self) -> f64 {
        match *self {
            Figure::Estimate { low, .. } => low,
            Figure::Bound { at_least, .. } => at_least,
        }
    }

    /// "1,491 [1,120, 2,040] (Garwood, 12 falls)", "60,000 [10,768, 2,370,000] …" or "≥ 20,028 (no fall in 60,000 steps;
    /// one-sided 95 % bound)".
    pub fn cell(&self) -> String {
        match *self {
            Figure::Estimate { falls, value, low, high, method, .. } => {
                let how = match method {
                    Method::Garwood => "Garwood",
                    Method::StreamBootstrap => "bootstrap",
                };
                let plural = if falls == 1 { "" } else { "s" };
                format!("{} [{}, {} ({how}, {falls} fall{plural})", grouped(value), grouped(low), upper(high))
            }
            Figure::Bound { steps, at_least } => {
                format!("≥ {} (no fall in {} steps; one-sided 95 % bound)", grouped(at_least), grouped(steps as f64))
            }
        }
    }
}

/// Σ steps ÷ Σ falls of `resamples` bootstrap resamples of `units` (steps, falls), sorted; a
/// resample without a fall is infinite. Seeded.
pub fn resampled_ratios(units: &[(u64, u64)], resamples: usize, seed: u64) -> Vec<f64> {
    let n = units.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            let (mut s, mut f) = (0u64, 0u64);
            for _ in 0..n {
                let k = units[rng.random_range(0..n)];
                s += k.0;
                f += k.1;
            }
            if f == 0 { f64::INFINITY } else { s as f64 / f as f64 }
        })
        .collect();
    draws.sort_by(f64::total_cmp);
    draws
}

/// The 2.5th and 97.5th percentiles of sorted draws (`None` above when infinite).
fn percentiles(sorted: &[f64]) -> (f64, Option<f64>) {
    let at = |q: f64| sorted[((q * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)];
    (at(ALPHA / 2.0), Some(at(1.0 - ALPHA / 2.0)).filter(|h| h.is_finite()))
}

/// How much a column's sessions disagree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Spread {
    /// One session: its own figure's interval is the only one there is.
    One,
    /// Two sessions: too few for an interval; their own figures, side by side.
    Range { sessions: Vec<Figure> },
    /// Three or more: a 95 % percentile bootstrap of the pooled rate over sessions.
    Bootstrap { sessions: usize, low: f64, high: Option<f64> },
}

/// A column's steps per fall over its sessions: pooled counts and how the sessions spread.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pooled {
    /// All sessions' steps and falls, as one count (its interval assumes one common rate).
    pub figure: Figure,
    pub spread: Spread,
}

/// Pools per-session (steps, falls).
pub fn pool(sessions: &[Figure], resamples: usize, seed: u64) -> Pooled {
    let steps: u64 = sessions.iter().map(Figure::steps).sum();
    let falls: u64 = sessions.iter().map(Figure::falls).sum();
    let figure = Figure::from_counts(steps, falls);
    let spread = match sessions.len() {
        0 | 1 => Spread::One,
        2 => Spread::Range { sessions: sessions.to_vec() },
        n => {
            let units: Vec<(u64, u64)> = sessions.iter().map(|f| (f.steps(), f.falls())).collect();
            let draws = resampled_ratios(&units, resamples, seed);
            let (low, high) = percentiles(&draws);
            Spread::Bootstrap { sessions: n, low, high }
        }
    };
    Pooled { figure, spread }
}

impl Pooled {
    /// The pooled figure, then the sessions' spread.
    pub fn cell(&self) -> String {
        let head = match self.figure {
            Figure::Estimate { value, falls, .. } => {
                format!("{} (pooled, {falls} fall{})", grouped(value), if falls == 1 { "" } else { "s" })
            }
            Figure::Bound { .. } => self.figure.cell(),
        };
        if let (Figure::Bound { .. }, Spread::Bootstrap { sessions, .. }) = (&self.figure, &self.spread) {
            return format!("{head}; none of {sessions} sessions fell");
        }
        match &self.spread {
            Spread::One => self.figure.cell(),
            Spread::Range { sessions } => {
                let each: Vec<String> = sessions.iter().map(session_short).collect();
                format!("{head}; sessions: {}", each.join(" / "))
            }
            Spread::Bootstrap { sessions, low, high } => {
                format!("{head}; {sessions} sessions, bootstrap [{}, {}", grouped(*low), upper(*high))
            }
        }
    }
}

/// A session's figure in a few characters: "1,241" or "≥ 20,028".
fn session_short(f: &Figure) -> String {
    match *f {
        Figure::Estimate { value, .. } => grouped(value),
        Figure::Bound { at_least, .. } => format!("≥ {}", grouped(at_least)),
    }
}

/// An interval's closing end: "2,370]" or "∞)".
fn upper(high: Option<f64>) -> String {
    high.map_or_else(|| "∞)".to_string(), |h| format!("{}]", grouped(h)))
}

/// A figure rounded to a whole number with thousands separators ("2,370,000").
pub fn grouped(x: f64) -> String {
    if !x.is_finite() {
        return "∞".into();
    }
    let digits = format!("{:.0}", x.abs());
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    if x < 0.0 { format!("-{out}") } else { out }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Garwood's 95 % limits for a Poisson count, as tabulated (e.g. Ulm 1990, or any table of
    /// exact Poisson confidence limits), to three decimals.
    #[test]
    fn garwood_limits_match_the_tables() {
        let table = [
            (0, 0.0, 3.689),
            (1, 0.0253, 5.572),
            (2, 0.242, 7.225),
            (5, 1.623, 11.668),
            (10, 4.795, 18.390),
            (19, 11.439, 29.671),
        ];
        for (k, low, high) in table {
            let (l, h) = garwood(k);
            assert!((l - low).abs() < 1e-3, "k {k}: low {l} against {low}");
            assert!((h - high).abs() < 2e-3, "k {k}: high {h} against {high}");
        }
        assert!((none_seen_upper() - 0.05f64.ln().abs()).abs() < 1e-9);
    }

    /// The example: one fall in 60,000 steps is about [10,800, 2.4M], not [20,000, ∞).
    #[test]
    fn one_fall_in_sixty_thousand_steps_has_a_wide_exact_interval() {
        let Figure::Estimate { value, low, high, method, .. } =
            Figure::from_streams(&[(30_000, 1), (30_000, 0)], 500, 1)
        else {
            panic!("a fall was seen")
        };
        assert_eq!((value, method), (60_000.0, Method::Garwood));
        assert!((10_700.0..10_900.0).contains(&low), "{low}");
        assert!((2.3e6..2.4e6).contains(&high.unwrap()), "{high:?}");
    }

    #[test]
    fn a_session_with_one_fall_never_outranks_one_with_none() {
        for steps in [1_000u64, 20_000, 60_000, 1_000_000] {
            let none = Figure::from_counts(steps, 0);
            let one = Figure::from_counts(steps, 1);
            assert!(none.floor() > one.floor(), "{steps}: {none:?} vs {one:?}");
            // Even with the bootstrap path: many streams, one fall.
            let streams: Vec<(u64, u32)> = (0..20).map(|i| (steps / 20, u32::from(i == 3))).collect();
            assert!(none.floor() > Figure::from_streams(&streams, 500, 2).floor());
        }
    }

    /// The campaign's π_U on T_R: a lucky session's ratio dominated the mean of ratios; the
    /// pooled rate is all steps ÷ all falls.
    #[test]
    fn pooling_divides_the_sums_and_never_averages_a_bound_with_an_estimate() {
        let sessions =
            [Figure::from_counts(60_000, 2), Figure::from_counts(60_000, 200), Figure::from_counts(60_000, 40)];
        let mean_of_ratios = (30_000.0 + 300.0 + 1_500.0) / 3.0;
        let p = pool(&sessions, 1000, 1);
        let Figure::Estimate { value, falls, .. } = p.figure else { panic!("falls were seen") };
        assert_eq!(falls, 242);
        assert!((value - 180_000.0 / 242.0).abs() < 1e-9);
        assert!(value < mean_of_ratios / 10.0, "pooled {value} against the mean of ratios {mean_of_ratios}");
        let Spread::Bootstrap { sessions: 3, low, high } = p.spread else { panic!("{:?}", p.spread) };
        assert!(low <= value && high.is_none_or(|h| value <= h));
        // A no-fall session and a one-fall session: 1 fall in 120,000 steps, not the mean of
        // a bound (20,000) and an estimate (60,000).
        let two = pool(&[Figure::from_counts(60_000, 0), Figure::from_counts(60_000, 1)], 1000, 1);
        assert_eq!(two.figure, Figure::from_counts(120_000, 1));
        assert!(matches!(two.spread, Spread::Range { .. }));
        assert!(two.cell().contains("120,000") && two.cell().contains("≥ 20,028"), "{}", two.cell());
        let nothing = pool(&[Figure::from_counts(60_000, 0), Figure::from_counts(60_000, 0)], 100, 1);
        assert!(nothing.cell().starts_with("≥ 40,057") && nothing.cell().contains("one-sided"), "{}", nothing.cell());
        let none_of_four = pool(&[Figure::from_counts(60_000, 0); 4], 100, 1);
        assert!(none_of_four.cell().ends_with("none of 4 sessions fell"), "{}", none_of_four.cell());
    }

    #[test]
    fn many_falls_use_the_stream_bootstrap_and_cells_say_how() {
        let streams: Vec<(u64, u32)> = (0..16).map(|i| (1000, 2 + (i % 3))).collect();
        let f = Figure::from_streams(&streams, 500, 3);
        let Figure::Estimate { method, low, high, value, .. } = f else { panic!() };
        assert_eq!(method, Method::StreamBootstrap);
        assert!(low <= value && value <= high.unwrap());
        assert!(f.cell().contains("bootstrap"), "{}", f.cell());
        assert_eq!(grouped(2_370_000.4), "2,370,000");
        assert_eq!(grouped(999.6), "1,000");
        assert_eq!(grouped(12.0), "12");
    }

    #[test]
    fn the_poisson_cdf_is_right_where_terms_underflow() {
        assert!((poisson_cdf(0, 1.0) - (-1.0f64).exp()).abs() < 1e-15);
        assert!((poisson_cdf(2, 3.0) - (-3.0f64).exp() * (1.0 + 3.0 + 4.5)).abs() < 1e-12);
        // mu = 1000: exp(−1000) underflows, the sum does not.
        let c = poisson_cdf(1000, 1000.0);
        assert!((0.50..0.52).contains(&c), "{c}");
    }
}
