//! Generated `pushback.v1` messages and services (see `proto/pushback/v1/pushback.proto`).
#![allow(missing_docs, clippy::all, clippy::pedantic)]

tonic::include_proto!("pushback.v1");

/// Encoded `FileDescriptorSet` of `pushback.v1`, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("pushback_v1_descriptor");
