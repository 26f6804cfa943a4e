//! The Pushback learner: gRPC service, ingest validation, PPO, checkpoints, run logs, monitor,
//! and the `pushback` CLI.

pub mod auth;
pub mod checkpoint;
pub mod cli;
pub mod core;
pub mod ppo;
pub mod render;
pub mod runlog;
pub mod server;
pub mod service;
pub mod shared;
pub mod trainer;
