//! Cairn's server library: the planner core, the SQLite store and the gRPC
//! service around them.
//!
//! The planner core (`geom`, `model`) holds plain types and functions with
//! no tokio and no SQL.

#![warn(missing_docs)]

pub mod geom;
pub mod model;
pub mod stone;
