//! Generated `pushback.v1` messages and services (see `proto/pushback/v1/pushback.proto`).
#![allow(missing_docs, clippy::all, clippy::pedantic)]

tonic::include_proto!("pushback.v1");

/// Encoded `FileDescriptorSet` of `pushback.v1`, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("pushback_v1_descriptor");

/// Largest gRPC message either side encodes or decodes, in bytes.
///
/// Raised deliberately from tonic's 4 MiB default: a batch of 2048 steps × 16 envs × 39 floats of
/// observations plus the other columns is about 6 MiB, and weights of a 256-unit net are well
/// under 1 MiB. 64 MiB bounds what one malformed or hostile message can make the learner allocate.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;
