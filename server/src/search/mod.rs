//! Valid Pose Search (paper Algorithm 1, II-B) and the whole plan: search,
//! then hierarchical filtering ([`crate::filter`]), on a planner-owned rayon
//! pool with cooperative cancellation.
//!
//! - [`vps`]: terrain sample points, psi_pose_init, the shape cast along
//!   -n_t, forward simulation and the validity checks.
//! - [`plan`]: [`plan::plan`], the entry point the service calls.
//! - [`cancel`]: [`CancelToken`] and [`Cancelled`].
//! - [`seed`]: per-candidate seeds from (request seed, point, init, sample).
//! - [`scenario`]: the seeded benchmark scenario shared by benches, tests
//!   and the lead.
//!
//! No tokio and no SQL here: the service runs [`plan::plan`] on the
//! planner pool from a blocking task and owns the token.

pub mod cancel;
pub mod plan;
pub mod scenario;
pub mod seed;
pub mod vps;

pub use cancel::{CancelToken, Cancelled};
pub use plan::{
    FilterCounts, PhaseTimings, PlanError, PlanInput, PlanOutput, RankedPose, SearchCounts, StoneShapes, ValidPose,
    plan, planner_pool, try_plan,
};
