//! Where a minibatch's time goes at each thread count: every job a plan can hold, timed alone
//! on the calling thread (`pushback bench ppo --jobs`). With two threads a minibatch lasts at
//! least the longer of its two halves, so their ratio to the whole loss bounds what a second
//! thread can give.

use super::shard::{ShardJob, run_shard};
use super::{CandleResult, Ppo, TrainingSet, loss::Half};
use std::time::Instant;

/// Median microseconds of one minibatch's jobs and of the Adam step of each head's variables.
#[derive(Clone, Copy, Debug, Default)]
pub struct JobTimes {
    /// The whole loss's job (one thread).
    pub whole: f64,
    /// The policy half's job (two threads: the calling thread's).
    pub policy: f64,
    /// The value half's job (two threads: the worker's).
    pub value: f64,
    /// The Adam step of the actor's variables, then of the critic's.
    pub step_policy: f64,
    pub step_value: f64,
}

impl Ppo {
    /// Times each job of `r`'s first `rows` rows `reps` times, interleaved, and the Adam step
    /// of each head's gradients (at step size 0, so the weights stay as they are).
    pub fn job_times(&mut self, r: &TrainingSet, rows: usize, reps: usize) -> CandleResult<JobTimes> {
        let rows = rows.clamp(1, r.len());
        let mut obs = vec![0.0f32; r.observations.len()];
        self.obs_norm.normalize(&r.observations, &mut obs);
        let data = super::update_data(&self.net, &self.vars, &self.dev, self.spec, self.coefs(), &obs, r);
        let chunk: Vec<u32> = (0..rows as u32).collect();
        let adv_norm = Some(super::mean_std(&r.advantages, &chunk));
        let job = |half| ShardJob { rows: chunk.clone(), share: 1.0, adv_norm, half };
        let jobs = [job(None), job(Some(Half::Policy)), job(Some(Half::Value))];
        let mut samples: Vec<Vec<f64>> = (0..5).map(|_| Vec::with_capacity(reps)).collect();
        let mut adam = self.adam.clone();
        for _ in 0..reps.max(1) {
            let mut halves = Vec::new();
            for (j, s) in jobs.iter().zip(&mut samples) {
                let t = Instant::now();
                let out = run_shard(&data, j)?;
                s.push(t.elapsed().as_secs_f64() * 1e6);
                halves.push(out);
            }
            let k = adam.begin_step(0.0, 1.0);
            for (out, s) in halves[1..].iter().zip(&mut samples[3..]) {
                let owned: Vec<usize> = (0..out.grads.len()).filter(|&i| !out.grads[i].is_empty()).collect();
                let mut moments = adam.take(&owned);
                let t = Instant::now();
                for (mo, &i) in moments.iter_mut().zip(&owned) {
                    super::adam::step_var(&self.vars[i].1, &out.grads[i], &mut mo.m, &mut mo.v, &k)?;
                }
                s.push(t.elapsed().as_secs_f64() * 1e6);
                adam.put(moments);
            }
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        Ok(JobTimes {
            whole: median(&mut samples[0]),
            policy: median(&mut samples[1]),
            value: median(&mut samples[2]),
            step_policy: median(&mut samples[3]),
            step_value: median(&mut samples[4]),
        })
    }
}
