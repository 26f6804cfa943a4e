//! ZMP preview control of the cart-table (linear inverted pendulum) model (Kajita et al. 2003).
//!
//! Per axis the state is (CoM position, velocity, acceleration), the input the CoM jerk, and the
//! output the ZMP p = c − (z_c / g) c̈. The controller minimises Σ q (p − p_ref)² + r u² over an
//! infinite horizon, which gives u_k = −K x_k + Σ_{j=1..N} f_j p_ref(k+j): a state feedback plus a
//! weighted sum of the next N reference ZMPs. The gains come from the discrete Riccati equation,
//! iterated to convergence once at construction (a 3×3 problem: microseconds).

/// One axis of the cart-table model with its preview gains.
#[derive(Clone, Debug)]
pub struct Preview {
    a: [[f64; 3]; 3],
    b: [f64; 3],
    c: [f64; 3],
    k: [f64; 3],
    /// f_1..f_N.
    f: Vec<f64>,
}

fn mat_vec(m: &[[f64; 3]; 3], v: &[f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Preview {
    /// `dt` the control period (s), `com_height` z_c (m), `horizon` N samples, `r` the jerk weight
    /// relative to a unit ZMP-error weight.
    pub fn new(dt: f64, com_height: f64, horizon: usize, r: f64) -> Preview {
        let g = 9.81;
        let a = [[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]];
        let b = [dt * dt * dt / 6.0, dt * dt / 2.0, dt];
        let c = [1.0, 0.0, -com_height / g];
        let q = 1.0;
        // P ← AᵀPA + q CᵀC − AᵀPB (r + BᵀPB)⁻¹ BᵀPA
        let mut p = [[0.0f64; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                p[i][j] = q * c[i] * c[j];
            }
        }
        for _ in 0..100_000 {
            let pa = mul3(&p, &a);
            let atpa = mul3(&transpose3(&a), &pa);
            let pb = mat_vec(&p, &b);
            let btpb = dot(&b, &pb);
            let btpa: [f64; 3] = [0, 1, 2].map(|j| (0..3).map(|i| b[i] * pa[i][j]).sum());
            let mut next = [[0.0f64; 3]; 3];
            let mut change = 0.0f64;
            for i in 0..3 {
                for j in 0..3 {
                    next[i][j] = atpa[i][j] + q * c[i] * c[j] - btpa[i] * btpa[j] / (r + btpb);
                    change = change.max((next[i][j] - p[i][j]).abs());
                }
            }
            p = next;
            if change < 1e-14 * (1.0 + p[0][0].abs()) {
                break;
            }
        }
        let pb = mat_vec(&p, &b);
        let denom = r + dot(&b, &pb);
        let pa = mul3(&p, &a);
        let k: [f64; 3] = [0, 1, 2].map(|j| (0..3).map(|i| b[i] * pa[i][j]).sum::<f64>() / denom);
        // A_c = A − B K; f_j = (r + BᵀPB)⁻¹ Bᵀ (A_cᵀ)^{j−1} Cᵀ q.
        let mut ac = a;
        for i in 0..3 {
            for j in 0..3 {
                ac[i][j] -= b[i] * k[j];
            }
        }
        let act = transpose3(&ac);
        let mut x = c.map(|v| v * q);
        let mut f = Vec::with_capacity(horizon);
        for _ in 0..horizon {
            f.push(dot(&b, &x) / denom);
            x = mat_vec(&act, &x);
        }
        Preview { a, b, c, k, f }
    }

    pub fn horizon(&self) -> usize {
        self.f.len()
    }

    /// Advances `state` one period given the next `horizon` reference ZMPs (`refs[0]` is the
    /// next sample); returns the ZMP of the new state.
    pub fn step(&self, state: &mut [f64; 3], refs: impl Iterator<Item = f64>) -> f64 {
        let (mut preview, mut used, mut last) = (0.0, 0.0, state[0]);
        for (f, r) in self.f.iter().zip(refs) {
            preview += f * r;
            used += f;
            last = r;
        }
        // The reference past the horizon holds its last value: the gains there sum to k₀ − Σf
        // (1.5e-4 of k₀ at the defaults). Dropping them left the CoM settling that fraction of
        // its distance from the odometry's origin short of the ZMP: 3 cm after 200 m of
        // walking, where the robot fell (docs/experiments/long-walk).
        preview += (self.k[0] - used) * last;
        let u = -dot(&self.k, state) + preview;
        let ax = mat_vec(&self.a, state);
        *state = [0, 1, 2].map(|i| ax[i] + self.b[i] * u);
        dot(&self.c, state)
    }

    /// The ZMP of `state`.
    pub fn zmp(&self, state: &[f64; 3]) -> f64 {
        dot(&self.c, state)
    }
}

fn mul3(x: &[[f64; 3]; 3], y: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| x[i][k] * y[k][j]).sum();
        }
    }
    m
}

fn transpose3(x: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = x[j][i];
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A step in the reference ZMP is tracked: the model's ZMP settles on it, anticipating the
    /// change (the CoM starts moving before the step), and the preview gains decay.
    #[test]
    fn tracks_a_zmp_step_with_anticipation() {
        let p = Preview::new(0.02, 0.26, 80, 1e-6);
        let peak = p.f.iter().fold(0.0f64, |m, f| m.max(f.abs()));
        assert!(p.f[79].abs() < 0.01 * peak, "preview gains decay: f_80 {} of peak {peak}", p.f[79]);
        let reference = |k: usize| if k >= 100 { 0.05 } else { 0.0 };
        let mut x = [0.0; 3];
        let mut moved_before = false;
        let mut zmps = Vec::new();
        for k in 0..300 {
            let z = p.step(&mut x, (1..=80).map(|j| reference(k + j)));
            zmps.push(z);
            if k < 100 && x[0] > 0.001 {
                moved_before = true;
            }
        }
        assert!(moved_before, "the CoM should move before the ZMP step");
        assert!((x[0] - 0.05).abs() < 1e-3 && x[1].abs() < 1e-3, "settled at {x:?}");
        let err: f64 = zmps[150..].iter().map(|z| (z - 0.05).abs()).fold(0.0, f64::max);
        assert!(err < 2e-3, "ZMP error after the step {err}");
    }

    /// The controller does not care where the odometry's origin is: the same ZMP step taken
    /// 500 m out moves the CoM the same way, and a held reference is reached exactly. (With the
    /// horizon's truncated gains alone the CoM settled 1.5e-4 of its distance from the origin
    /// short: 7.5 cm at 500 m.)
    #[test]
    fn tracking_is_the_same_far_from_the_origin() {
        let p = Preview::new(0.02, 0.26, 80, 1e-6);
        let run = |origin: f64| {
            let reference = |k: usize| origin + if k >= 100 { 0.05 } else { 0.0 };
            let mut x = [origin, 0.0, 0.0];
            (0..600).map(|k| p.step(&mut x, (1..=80).map(|j| reference(k + j))) - origin).collect::<Vec<_>>()
        };
        let (near, far) = (run(0.0), run(500.0));
        let gap = near.iter().zip(&far).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(gap < 1e-9, "the ZMP 500 m out differs by up to {gap} m");
        assert!((far[599] - 0.05).abs() < 1e-6, "settled {} m off the held reference", far[599] - 0.05);
    }
}
