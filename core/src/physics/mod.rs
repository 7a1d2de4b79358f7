//! Rigid-body physics for the planner: one small rapier world per candidate,
//! holding a stone (its convex hull, or convex parts where it is concave)
//! and the heightfield patch of the structure near it.
//!
//! - [`frame`] is the one module where Cairn's world frame (z up, height
//!   maps row-major over x then y) meets parry's heightfield frame (y up,
//!   rows along local z, columns along local x). Nothing else converts.
//! - [`compound`] decomposes a concave stone into convex parts (VHACD),
//!   once per mesh.
//! - [`sim`] builds the stone, shape-casts it into contact, and steps it to
//!   rest with an early exit once it has settled.
//!
//! Everything is `f64` (rapier3d-f64 0.31, parry3d-f64 0.25, nalgebra
//! 0.34): at the 2-3 cm stone scale, f32 GJK queries and shape casts were
//! measurably wrong (see the issue text in the final report).

pub mod compound;
pub mod frame;
pub mod sim;
