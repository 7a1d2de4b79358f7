//! Valid Pose Search (paper Algorithm 1, II-B) on a planner-owned rayon
//! pool with cooperative cancellation.
//!
//! - [`vps`]: terrain sample points, psi_pose_init, the shape cast along
//!   -n_t, forward simulation and the validity checks.
//! - [`candidate`]: what the search produces and the filters refine (the
//!   stone as simulated, valid and ranked poses, the counts).
//! - [`placed`]: the stones already placed, as bodies on the terrain
//!   without them.
//! - [`cancel`]: [`CancelToken`] and [`Cancelled`].
//! - [`scenario`]: the seeded benchmark scenario shared by benches and
//!   tests.
//!
//! The whole plan (search, then the filters of [`crate::filter`]) is
//! [`crate::planner`]'s.

pub mod cancel;
pub mod candidate;
pub mod placed;
pub mod scenario;
pub mod vps;

pub use cancel::{CancelToken, Cancelled};
pub use candidate::{CandidateRecord, CandidateStage, RankedPose, SearchCounts, Stand, StoneShapes, ValidPose};
