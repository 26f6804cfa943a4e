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
    /// Forward distance walked, m, and control steps spent, after each episode's start ramp
    /// (`Env::walking`): the walking speed that does not count each fall's restart.
    #[serde(default)]
    pub walked: f64,
    #[serde(default)]
    pub walking_steps: u64,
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
        self.walked += o.walked;
        self.walking_steps += o.walking_steps;
    }
}

/// One stream in progress: its episode counter and the episode running, so a stream can be
/// advanced in slices (`eval --until-falls` stops between rounds) and still be the same
/// sequence of episodes as one run through.
pub struct Stream {
    seed: Seed,
    episode: u64,
    len: u32,
    started: bool,
    out: Episodes,
}

impl Stream {
    pub fn new(seed: Seed) -> Stream {
        Stream { seed, episode: 0, len: 0, started: false, out: Episodes::default() }
    }

    /// Control steps run so far, and falls.
    pub fn steps(&self) -> u64 {
        self.out.steps
    }

    pub fn falls(&self) -> u32 {
        self.out.terminated
    }

    /// Runs `budget` more control steps of `env` (the same env every call) with `act` choosing.
    pub fn advance(&mut self, env: &mut dyn Env, budget: u64, act: &mut dyn FnMut(&[f32], &mut [f32])) {
        let (obs_dim, act_dim) = (env.spec().obs_dim(), env.spec().act_dim());
        let (mut obs, mut action) = (vec![0.0f32; obs_dim], vec![0.0f32; act_dim]);
        if !self.started {
            env.reset(self.seed.derive(self.episode));
            self.started = true;
        }
        let out = &mut self.out;
        for _ in 0..budget {
            env.observe(&mut obs);
            act(&obs, &mut action);
            let step = env.step(&action);
            self.len += 1;
            out.steps += 1;
            if let Some(end) = step.end {
                match end {
                    EpisodeEnd::Terminated => out.terminated += 1,
                    EpisodeEnd::Truncated => out.truncated += 1,
                    EpisodeEnd::NonFinite => out.non_finite += 1,
                }
                add_episode(out, env);
                out.lengths.push(self.len);
                self.len = 0;
                self.episode += 1;
                env.reset(self.seed.derive(self.episode));
            }
        }
    }

    /// What the stream saw; an episode still running is reported as unfinished.
    pub fn finish(mut self, env: &dyn Env) -> Episodes {
        if self.len > 0 {
            self.out.unfinished.push(self.len);
            add_episode(&mut self.out, env);
        }
        self.out.streams.push((self.out.steps, self.out.terminated));
        self.out
    }
}

/// Adds the episode's pushes, impulse and distances (the env has not been reset yet).
fn add_episode(out: &mut Episodes, env: &dyn Env) {
    out.hits += env.hits() as u64;
    out.impulse += f64::from(env.push_impulse_total());
    out.travelled += f64::from(env.travelled());
    let (distance, steps) = env.walking();
    out.walked += f64::from(distance);
    out.walking_steps += u64::from(steps);
}

/// Runs `env` with `act` choosing actions until `budget` control steps are spent.
pub fn run_stream(env: &mut dyn Env, seed: Seed, budget: u64, act: &mut dyn FnMut(&[f32], &mut [f32])) -> Episodes {
    let mut s = Stream::new(seed);
    s.advance(env, budget, act);
    s.finish(env)
}
