//! What the Pushback actor and learner both need: the environments, the one policy network, the
//! env/policy spec, the typed config, and the generated wire types with their validation.
//!
//! The environment ([`env`]) and the policy math ([`policy`]) know nothing about gRPC; the
//! generated code lives in [`proto`] and meets the domain types only in [`wire`].

pub mod config;
pub mod connect_args;
pub mod env;
pub mod ids;
pub mod net;
pub mod policy;
pub mod proto;
pub mod robot;
pub mod rollout;
pub mod spec;
pub mod task;
pub mod tensors;
pub mod trajectory;
pub mod walk;
pub mod wire;

/// The crate version, sent at registration so a learner can log which build an actor runs.
pub const BUILD_VERSION: &str = env!("CARGO_PKG_VERSION");
