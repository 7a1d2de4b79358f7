//! MARS (Minimal Additive Ramp Structure), restricted MARS on a corridor,
//! the MARS gap and the choice of the target t* (paper I-A; DESIGN.md
//! "MARS, restricted MARS, the MARS gap, the target t*").
//!
//! Definitions. With slope bound `s` (rise over run) and a region C of the
//! grid, the MARS of h on C is the smallest u with u >= h on C whose slope
//! nowhere exceeds s: `u(x) = max over y in C of [h(y) - s d_C(x, y)]`. On
//! the grid `d_C` is the shortest path over the 16-neighbour stencil inside
//! C ([`stencil`]), so the discrete u satisfies, exactly:
//! - `u >= h`, and `u = h` outside C;
//! - `|u(a) - u(b)| <= s L(a, b)` for every stencil edge inside C;
//! - minimality: lowering u at any cell breaks one of the two;
//! - monotonicity: `h1 <= h2` gives `u1 <= u2`.
//!
//! Against the continuous MARS with Euclidean distances, the stencil's
//! distance is at most `1 + STENCIL_MAX_RELATIVE_ERROR` (2.749 %) too long,
//! so `u_stencil <= u_exact` and, on a convex region whose stencil paths
//! stay inside it, `u_exact - u_stencil <= s * 0.02749 * |x - y*|`, with y*
//! the cell that decides `u_exact(x)`.
//!
//! Plain functions: no tokio, no SQL.

pub mod corridor;
pub mod dijkstra;
pub mod oracle;
pub mod stencil;
pub mod target;

pub use corridor::Corridor;
pub use dijkstra::mars;
pub use oracle::{brute_force_euclidean, brute_force_geodesic, stencil_distances};
pub use stencil::STENCIL_MAX_RELATIVE_ERROR;
pub use target::{RestrictedMars, TargetSelection, restricted_mars, select_target, select_target_exhaustive, stone_lower_bound};

#[cfg(test)]
mod tests;
