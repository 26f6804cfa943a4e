//! Generalised advantage estimation (Schulman et al. 2016) over time-major [T, E] arrays.
//!
//! `next_values[t, e]` is V(s_{t+1}) as seen from step t: the value of the next state of the same
//! episode, the value of the truncated episode's last observation when step t hit the time
//! limit, or anything at all when step t terminated (it is multiplied by zero).
//! Truncation therefore bootstraps; termination does not; neither lets advantages flow across
//! the episode boundary.

/// The inputs of [`gae`], all of length `T × E`, time-major.
pub struct GaeInput<'a> {
    pub rewards: &'a [f32],
    pub values: &'a [f32],
    pub next_values: &'a [f32],
    pub terminated: &'a [bool],
    pub truncated: &'a [bool],
    pub num_envs: usize,
}

/// Advantages A_t = δ_t + γλ (1 − done_t) A_{t+1}, with
/// δ_t = r_t + γ (1 − terminated_t) V(s_{t+1}) − V(s_t). Accumulates in f64.
pub fn gae(input: &GaeInput<'_>, gamma: f64, lambda: f64) -> Vec<f32> {
    let n = input.rewards.len();
    let e = input.num_envs;
    assert!(e > 0 && n.is_multiple_of(e), "GAE input length {n} is not a multiple of num_envs {e}");
    for len in [input.values.len(), input.next_values.len(), input.terminated.len(), input.truncated.len()] {
        assert_eq!(len, n, "GAE inputs must all have T × E entries");
    }
    let mut adv = vec![0.0f32; n];
    let mut carry = vec![0.0f64; e];
    for t in (0..n / e).rev() {
        for (env, carry) in carry.iter_mut().enumerate() {
            let i = t * e + env;
            let not_term = if input.terminated[i] { 0.0 } else { 1.0 };
            let not_done = if input.terminated[i] || input.truncated[i] { 0.0 } else { 1.0 };
            let delta = f64::from(input.rewards[i]) + gamma * not_term * f64::from(input.next_values[i])
                - f64::from(input.values[i]);
            *carry = delta + gamma * lambda * not_done * *carry;
            adv[i] = *carry as f32;
        }
    }
    adv
}

/// V(s_{t+1}) for every step of a time-major [T, E] batch: the next step's value of the same
/// env, the value of the truncated episode's last observation (`trunc_values`, one per
/// truncated step, in step order) where step t hit the time limit, and the value of the final
/// observation (`final_values`, one per env) for the last step.
pub fn next_values(
    values: &[f32],
    truncated: &[bool],
    num_envs: usize,
    final_values: &[f32],
    trunc_values: &[f32],
) -> Vec<f32> {
    let n = values.len();
    let mut trunc = trunc_values.iter();
    (0..n)
        .map(|i| {
            if truncated[i] {
                *trunc.next().expect("one truncated observation per truncated step")
            } else if i + num_envs < n {
                values[i + num_envs]
            } else {
                final_values[i % num_envs]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Explicit-sum oracle: A_t = Σ_{l≥0} (γλ)^l δ_{t+l}, summed until the episode ends.
    fn oracle(r: &[f64], v: &[f64], nv: &[f64], term: &[bool], trunc: &[bool], g: f64, l: f64) -> Vec<f64> {
        let n = r.len();
        let delta: Vec<f64> = (0..n).map(|i| r[i] + g * if term[i] { 0.0 } else { nv[i] } - v[i]).collect();
        (0..n)
            .map(|t| {
                let mut sum = 0.0;
                let mut w = 1.0;
                for k in t..n {
                    sum += w * delta[k];
                    if term[k] || trunc[k] {
                        break;
                    }
                    w *= g * l;
                }
                sum
            })
            .collect()
    }

    fn ends() -> impl Strategy<Value = Vec<(bool, bool)>> {
        prop::collection::vec(
            prop_oneof![8 => Just((false, false)), 1 => Just((true, false)), 1 => Just((false, true))],
            1..40,
        )
    }

    proptest! {
        #[test]
        fn matches_explicit_sum(ends in ends(), g in 0.0f64..1.0, l in 0.0f64..1.0, seed in 0u64..1000) {
            let n = ends.len();
            let f = |i: usize, k: u64| ((((i as u64 + 1) * 2654435761) ^ (seed + k)) % 1000) as f32 / 250.0 - 2.0;
            let r: Vec<f32> = (0..n).map(|i| f(i, 1)).collect();
            let v: Vec<f32> = (0..n).map(|i| f(i, 2)).collect();
            let nv: Vec<f32> = (0..n).map(|i| f(i, 3)).collect();
            let term: Vec<bool> = ends.iter().map(|e| e.0).collect();
            let trunc: Vec<bool> = ends.iter().map(|e| e.1).collect();
            let got = gae(&GaeInput { rewards: &r, values: &v, next_values: &nv, terminated: &term, truncated: &trunc, num_envs: 1 }, g, l);
            let d = |x: &[f32]| x.iter().map(|&a| f64::from(a)).collect::<Vec<_>>();
            let want = oracle(&d(&r), &d(&v), &d(&nv), &term, &trunc, g, l);
            for (a, b) in got.iter().zip(&want) {
                prop_assert!((f64::from(*a) - b).abs() < 1e-3 * (1.0 + b.abs()), "{a} vs {b}");
            }
        }

        #[test]
        fn lambda_zero_is_td_residual(ends in ends(), g in 0.0f64..1.0) {
            let n = ends.len();
            let r: Vec<f32> = (0..n).map(|i| (i % 7) as f32 - 3.0).collect();
            let v: Vec<f32> = (0..n).map(|i| (i % 5) as f32 * 0.5).collect();
            let nv: Vec<f32> = (0..n).map(|i| (i % 3) as f32).collect();
            let term: Vec<bool> = ends.iter().map(|e| e.0).collect();
            let trunc: Vec<bool> = ends.iter().map(|e| e.1).collect();
            let got = gae(&GaeInput { rewards: &r, values: &v, next_values: &nv, terminated: &term, truncated: &trunc, num_envs: 1 }, g, 0.0);
            for i in 0..n {
                let td = f64::from(r[i]) + g * if term[i] { 0.0 } else { f64::from(nv[i]) } - f64::from(v[i]);
                prop_assert!((f64::from(got[i]) - td).abs() < 1e-4);
            }
        }

        #[test]
        fn linear_in_rewards(ends in ends(), k in -3.0f32..3.0) {
            let n = ends.len();
            let r: Vec<f32> = (0..n).map(|i| (i % 4) as f32 - 1.5).collect();
            let rk: Vec<f32> = r.iter().map(|x| x * k).collect();
            let zeros = vec![0.0f32; n];
            let term: Vec<bool> = ends.iter().map(|e| e.0).collect();
            let trunc: Vec<bool> = ends.iter().map(|e| e.1).collect();
            let run = |r: &[f32]| gae(&GaeInput { rewards: r, values: &zeros, next_values: &zeros, terminated: &term, truncated: &trunc, num_envs: 1 }, 0.99, 0.95);
            let (a, b) = (run(&r), run(&rk));
            for (x, y) in a.iter().zip(&b) {
                prop_assert!((x * k - y).abs() < 1e-3 * (1.0 + y.abs()));
            }
        }
    }

    #[test]
    fn hand_worked_done_masking() {
        // One env, 3 steps: reward 1 each, V = 0.5 everywhere, γ = 0.9, λ = 1.
        let r = [1.0, 1.0, 1.0];
        let v = [0.5, 0.5, 0.5];
        let nv = [0.5, 0.5, 0.5];
        let input = |term: &'static [bool; 3], trunc: &'static [bool; 3]| (term, trunc);
        // Step 1 terminates: A_1 = 1 − 0.5 = 0.5; A_0 = (1 + 0.45 − 0.5) + 0.9·0.5 = 1.4.
        let (term, trunc) = input(&[false, true, false], &[false, false, false]);
        let a = gae(
            &GaeInput { rewards: &r, values: &v, next_values: &nv, terminated: term, truncated: trunc, num_envs: 1 },
            0.9,
            1.0,
        );
        assert!((a[1] - 0.5).abs() < 1e-6 && (a[0] - 1.4).abs() < 1e-6, "{a:?}");
        // Step 1 truncates instead: it bootstraps, A_1 = 1 + 0.45 − 0.5 = 0.95, still no flow from step 2.
        let (term, trunc) = input(&[false, false, false], &[false, true, false]);
        let a = gae(
            &GaeInput { rewards: &r, values: &v, next_values: &nv, terminated: term, truncated: trunc, num_envs: 1 },
            0.9,
            1.0,
        );
        assert!((a[1] - 0.95).abs() < 1e-6 && (a[0] - (0.95 + 0.9 * 0.95)).abs() < 1e-6, "{a:?}");
        // Two envs interleaved do not mix.
        let r2 = [1.0, 0.0, 1.0, 0.0];
        let z = [0.0; 4];
        let f = [false; 4];
        let a = gae(
            &GaeInput { rewards: &r2, values: &z, next_values: &z, terminated: &f, truncated: &f, num_envs: 2 },
            0.5,
            1.0,
        );
        assert_eq!(a[1], 0.0);
        assert_eq!(a[3], 0.0);
        assert!((a[0] - 1.5).abs() < 1e-6);
    }

    #[test]
    fn next_values_take_the_next_step_the_truncation_or_the_final_observation() {
        // T = 3, E = 2, time-major: rows are steps, columns envs. Env 1 is truncated at t = 1.
        let values = [10.0, 20.0, 11.0, 21.0, 12.0, 22.0];
        let truncated = [false, false, false, true, false, false];
        let next = next_values(&values, &truncated, 2, &[13.0, 23.0], &[99.0]);
        assert_eq!(next, vec![11.0, 21.0, 12.0, 99.0, 13.0, 23.0]);
    }
}
