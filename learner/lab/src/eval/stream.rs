//! Evaluation streams: a task's budget is cut into a fixed number of *streams*; each stream is
//! one env with its own derived seed and its share of the budget, and runs episodes back to back
//! until its share is spent. Streams can run on any worker in any order; results are merged in
//! stream order, so results do not depend on the worker count. An episode still running when its
//! stream's budget ends is reported as unfinished, never counted as a fall.

use pushback_common::env::{Env, EpisodeEnd};
use pushback_common::ids::Seed;
use serde::{Deserialize, Serialize};

/// What one stream (or a merge of streams) saw.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Episodes {
    /// Lengths (control steps) of the episodes that ended, in order.
    pub lengths: Vec<u32>,
    pub terminated: u32,
    pub truncated: u32,
    pub non_finite: u32,
    /// Steps of episodes cut off by the budget (one per stream at most).
    pub unfinished: Vec<u32>,
    /// Control steps run.
    pub steps: u64,
    /// Pushes delivered.
    pub hits: u64,
    /// Impulse those pushes delivered, N·s.
    #[serde(default)]
    pub impulse: f64,
    /// Forward distance walked, m.
    #[serde(default)]
    pub travelled: f64,
    /// (steps, falls) of each stream, in stream order: the units the steps-per-fall interval
    /// resamples.
    #[serde(default)]
    pub streams: Vec<(u64, u32)>,
}

impl Episodes {
    pub fn merge(&mut self, o: &Episodes) {
        self.lengths.extend_from_slice(&o.lengths);
        self.terminated += o.terminated;
        self.truncated += o.truncated;
        self.non_finite += o.non_finite;
        self.unfinished.extend_from_slice(&o.unfinished);
        self.steps += o.steps;
        self.hits += o.hits;
        self.impulse += o.impulse;
        self.travelled += o.travelled;
        self.streams.extend_from_slice(&o.streams);
    }
}

/// Runs `env` with `act` choosing actions until `budget` control steps are spent.
pub fn run_stream(env: &mut dyn Env, seed: Seed, budget: u64, act: &mut dyn FnMut(&[f32], &mut [f32])) -> Episodes {
    let (obs_dim, act_dim) = (env.spec().obs_dim(), env.spec().act_dim());
    let (mut obs, mut action) = (vec![0.0f32; obs_dim], vec![0.0f32; act_dim]);
    let mut out = Episodes::default();
    let mut episode = 0u64;
    env.reset(seed.derive(episode));
    let mut len = 0u32;
    let mut hits_before = 0usize;
    for _ in 0..budget {
        env.observe(&mut obs);
        act(&obs, &mut action);
        let step = env.step(&action);
        len += 1;
        out.steps += 1;
        if let Some(end) = step.end {
            match end {
                EpisodeEnd::Terminated => out.terminated += 1,
                EpisodeEnd::Truncated => out.truncated += 1,
                EpisodeEnd::NonFinite => out.non_finite += 1,
            }
            out.hits += env.hits().saturating_sub(hits_before) as u64;
            out.impulse += f64::from(env.push_impulse_total());
            out.travelled += f64::from(env.travelled());
            out.lengths.push(len);
            len = 0;
            episode += 1;
            env.reset(seed.derive(episode));
            hits_before = 0;
        }
    }
    if len > 0 {
        out.unfinished.push(len);
        out.hits += env.hits().saturating_sub(hits_before) as u64;
        out.impulse += f64::from(env.push_impulse_total());
        out.travelled += f64::from(env.travelled());
    }
    out.streams.push((out.steps, out.terminated));
    out
}
