//! The Pushback learner: gRPC service, ingest validation, PPO, checkpoints, run logs, monitor,
//! and the `pushback` CLI.

pub mod ppo;
