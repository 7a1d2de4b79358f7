//! The `cairn.v1` gRPC API: messages, the `Planner` service's client and
//! server, and the file descriptor set for reflection.
//!
//! The sources are in `proto/cairn/v1/*.proto`; `build.rs` compiles them
//! with protox, so no system `protoc` is needed. With the `domain`
//! feature, [`domain`] converts the planner core's types to messages.

#![warn(missing_docs)]

/// The `cairn.v1` package.
#[allow(missing_docs, clippy::all)]
pub mod v1 {
    tonic::include_proto!("cairn.v1");
}

#[cfg(feature = "domain")]
pub mod domain;

/// The encoded `FileDescriptorSet` of `cairn.v1`, for gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/cairn_v1_descriptor.bin"));

pub use v1::*;
