//! The Pushback learner, the training server: gRPC services and ingest validation, the learner
//! core, PPO in candle, checkpoints, run logs, TensorBoard and Prometheus metrics, and single-box
//! sessions. It knows nothing of evaluation, reports or plots (`pushback-lab`) or of the CLI
//! (`pushback-cli`).

pub mod admission;
pub mod async_size;
pub mod auth;
pub mod checkpoint;
pub mod core;
pub mod curriculum;
pub mod durable;
pub mod grant;
pub mod health;
pub mod metrics;
pub mod ppo;
pub mod prometheus;
pub mod run_dir;
pub mod run_lock;
pub mod run_policy;
pub mod runlog;
pub mod server;
pub mod service;
pub mod session;
pub mod shared;
pub mod tensorboard;
pub mod trainer;
pub mod watchdog;
pub mod wire;
