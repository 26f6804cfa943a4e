//! The Pushback learner: gRPC service, ingest validation, PPO, checkpoints, run logs, monitor,
//! and the `pushback` CLI.

pub mod auth;
pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod core;
pub mod distill;
pub mod evaluation;
pub mod metrics;
pub mod ppo;
pub mod prometheus;
pub mod render;
pub mod report;
pub mod run_policy;
pub mod runlog;
pub mod server;
pub mod service;
pub mod session;
pub mod shared;
pub mod tensorboard;
pub mod trainer;
