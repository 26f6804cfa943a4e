//! The Pushback actor: K environments, batched local inference with the one policy network,
//! trajectory batches of `n_steps` per env, weight hot-swap between batches, and a client that
//! survives an unreachable learner (exponential backoff with jitter, then re-registration).

//! The rollout loop itself (`pushback_common::rollout`) and the connection flags
//! (`pushback_common::connect_args`) live in the common crate: the learner's benchmarks and
//! probes use them without linking this crate.

pub mod client;
