//! Stones: from a full mesh or a partial scan to the shape distribution
//! psi_obj_shape the planner simulates (paper II, III-B, IV-B).
//!
//! A scan is the visible top of a stone lying on a known ground plane.
//! [`from_scan`] extrudes it to a crude closed point set ([`extrude`]),
//! estimates normals and reconstructs a closed seed mesh from the
//! oriented points ([`reconstruct`]: an implicit surface, not the Poisson
//! crate, which is far too slow; see there), then draws `mesh_samples` Monte Carlo samples by
//! perturbing the points with the sensor-noise model and the extrusion's
//! expansion with its uncertainty, reconstructing and simplifying each to
//! at most `max_faces` faces. Where the surface is not closed, the
//! convex hull of the same points stands in, and the model says so. Mass
//! properties come from the seed mesh, the collision shape from its
//! concavity, the morphology from its top view.
//!
//! Frames: the reconstruction runs in a ground frame (ground z = 0, z up);
//! the results are in the body frame: the input's axes with the origin at
//! the seed mesh's centre of mass, whose position in the input coordinates
//! is `props.center_of_mass`.
//!
//! Plain types and functions: no tokio, no SQL. Deterministic for a seed.

pub mod cloud;
pub mod compare;
mod error;
pub mod extrude;
pub mod geom2d;
pub mod model;
pub mod morphology;
pub mod pipeline;
pub mod real;
pub mod reconstruct;
pub mod scanner;

pub use error::{StoneError, limits};
pub use model::{CollisionKind, Scan, StoneModel};
pub use morphology::{Morphology, morphology};
pub use pipeline::{EXPANSION_LOCAL_SIGMA, EXPANSION_SIGMA, SEED_MAX_FACES, from_mesh, from_scan};

#[cfg(test)]
mod tests;
