//! The hand-written f32 forward pass the actor runs: candle's per-op overhead dominates at
//! batch 1, so the actor never links candle.

use super::{LOG_STD, PolicyParams, PolicySnapshot, PolicySpec, fast_tanh};

/// Log-density of `a` under N(mean, exp(log_std)²), summed over dimensions (f32, actor side).
pub fn gaussian_log_prob(a: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    let mut lp = -0.5 * a.len() as f32 * (2.0 * std::f32::consts::PI).ln();
    for ((a, m), s) in a.iter().zip(mean).zip(log_std) {
        let z = (a - m) / s.exp();
        lp -= 0.5 * z * z + s;
    }
    lp
}

/// One dense layer's weights, row-major [fan_out, fan_in].
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    fan_in: usize,
}

impl Dense {
    fn from(params: &PolicyParams, name: &str, fan_in: usize) -> Self {
        Dense {
            w: params.get(&format!("{name}.weight")).to_vec(),
            b: params.get(&format!("{name}.bias")).to_vec(),
            fan_in,
        }
    }

    /// `out[r, j] = act(b[j] + Σ_i w[j, i] x[r, i])` for row-major x [rows, fan_in].
    fn apply(&self, x: &[f32], out: &mut [f32], tanh: bool) {
        let fan_out = self.b.len();
        for (xr, or) in x.chunks_exact(self.fan_in).zip(out.chunks_exact_mut(fan_out)) {
            for ((o, wr), b) in or.iter_mut().zip(self.w.chunks_exact(self.fan_in)).zip(&self.b) {
                let acc = b + dot(xr, wr);
                *o = if tanh { fast_tanh(acc) } else { acc };
            }
        }
    }
}

/// Dot product with 8 independent partial sums, so the compiler can vectorise it.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// The hand-written f32 forward pass the actor runs; same weights, same maths as
/// [`ActorCritic`]. Weights are unpacked once per version and scratch buffers live in the
/// struct, so inference never allocates after the first call.
pub struct InferencePolicy {
    pub snapshot: PolicySnapshot,
    pi: [Dense; 3],
    vf: [Dense; 3],
    log_std: Vec<f32>,
    scratch_a: Vec<f32>,
    scratch_b: Vec<f32>,
    norm: Vec<f32>,
}

impl InferencePolicy {
    pub fn new(snapshot: PolicySnapshot) -> Self {
        let p = &snapshot.params;
        let s = p.spec;
        let head = |h: &str| {
            [
                Dense::from(p, &format!("{h}.fc0"), s.obs_dim),
                Dense::from(p, &format!("{h}.fc1"), s.hidden),
                Dense::from(p, &format!("{h}.out"), s.hidden),
            ]
        };
        let (pi, vf) = (head("pi"), head("vf"));
        let log_std = p.get(LOG_STD).to_vec();
        InferencePolicy { snapshot, pi, vf, log_std, scratch_a: Vec::new(), scratch_b: Vec::new(), norm: Vec::new() }
    }

    pub fn spec(&self) -> PolicySpec {
        self.snapshot.params.spec
    }

    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    /// For a batch of raw observations (rows of obs_dim), writes action means (rows of act_dim)
    /// and values (one per row).
    pub fn forward(&mut self, raw_obs: &[f32], means: &mut [f32], values: &mut [f32]) {
        let s = self.spec();
        let b = raw_obs.len() / s.obs_dim;
        self.norm.resize(raw_obs.len(), 0.0);
        self.snapshot.obs_norm.normalize(raw_obs, &mut self.norm);
        self.scratch_a.resize(b * s.hidden, 0.0);
        self.scratch_b.resize(b * s.hidden, 0.0);
        for (layers, out, width) in [(&self.pi, &mut *means, s.act_dim), (&self.vf, &mut *values, 1)] {
            layers[0].apply(&self.norm, &mut self.scratch_a, true);
            layers[1].apply(&self.scratch_a, &mut self.scratch_b, true);
            layers[2].apply(&self.scratch_b, &mut out[..b * width], false);
        }
    }
}
