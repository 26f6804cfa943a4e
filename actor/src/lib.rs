//! The Pushback actor: K environments, batched local inference with the one policy network,
//! trajectory batches of `n_steps` per env, weight hot-swap between batches, and a client that
//! survives an unreachable learner (exponential backoff with jitter, then re-registration).

pub mod client;
pub mod connect_args;
pub mod rollout;
