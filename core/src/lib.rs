//! Cairn's planner core: plain types and functions, no tokio, no tonic, no
//! prost and no SQL (the crate's manifest keeps it so).
//!
//! - [`geom`]: height maps, triangle meshes, polylines, mesh files.
//! - [`model`]: the robot, planar poses, the paper's constants.
//! - [`mars`]: MARS, corridors, target selection t*.
//! - [`nav`]: navigability and paths.
//! - [`stone`]: scans to shape distributions, the virtual scanner,
//!   morphology.
//! - [`physics`]: one candidate's rapier world.
//! - [`search`]: Valid Pose Search (paper Algorithm 1).
//! - [`filter`]: hierarchical filtering, levels 1-5 (paper II-C).
//! - [`planner`]: the deposition plan: the gap, the search corridor, the
//!   bounds on the work, the stone after stone loop.
//! - [`params`]: the parameter schema, written once.
//! - [`rng`]: seeds derived from a request seed and indices.

#![warn(missing_docs)]

pub mod filter;
pub mod fuzz;
pub mod geom;
pub mod mars;
pub mod model;
pub mod nav;
pub mod params;
pub mod physics;
pub mod planner;
pub mod rng;
pub mod search;
pub mod stone;
