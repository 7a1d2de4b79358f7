//! The planner parameters, written down once.
//!
//! [`crate::param_schema!`] is the one table of every parameter: its group, name,
//! type, default, bounds, unit and documentation. Everything else is made
//! from it:
//!
//! - here, the domain structs ([`SearchParams`], [`FilterParams`],
//!   [`MarsParams`], [`PlacementNoise`], [`Params`]) with their defaults,
//!   and [`schema`], the table as data;
//! - in the server, the merge of a request's `cairn.v1.Parameters` over a
//!   site's, the resolved set as a message, and the validation of every
//!   field against its [`Bounds`].
//!
//! Adding a parameter is one row in [`crate::param_schema!`] (and its field in
//! `proto/cairn/v1/params.proto`, the wire format; the server destructures
//! every message, so a field missing on either side breaks the build).

/// The accepted values of a parameter. Integer bounds are checked on the
/// integer converted to `f64`, which is exact for `u32`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bounds {
    /// Finite, `> 0` and `<= max`.
    Positive(f64),
    /// Finite and in `[min, max]`.
    Range(f64, f64),
    /// An integer in `[min, max]`.
    Count(u32, u32),
}

impl Bounds {
    /// `Ok` when `v` is allowed; otherwise what is wrong with it, e.g.
    /// "must be in [1, 64], got 0".
    pub fn check(self, v: f64) -> Result<(), String> {
        match self {
            Bounds::Positive(hi) => {
                if !v.is_finite() {
                    return Err(format!("must be a finite number, got {v}"));
                }
                if v <= 0.0 || v > hi {
                    return Err(format!("must be > 0 and <= {hi}, got {v}"));
                }
            }
            Bounds::Range(lo, hi) => {
                if !v.is_finite() {
                    return Err(format!("must be a finite number, got {v}"));
                }
                if v < lo || v > hi {
                    return Err(format!("must be in [{lo}, {hi}], got {v}"));
                }
            }
            Bounds::Count(lo, hi) => {
                if v < lo as f64 || v > hi as f64 {
                    return Err(format!("must be in [{lo}, {hi}], got {v}"));
                }
            }
        }
        Ok(())
    }
}

/// How a parameter's domain type maps onto its optional wire field.
pub trait ParamValue: Copy {
    /// The value a message carries (`optional double`, `optional uint32`).
    type Wire: Copy;
    /// This value with `over` laid on top: the override where set.
    fn merged(self, over: Option<Self::Wire>) -> Self;
    /// The value as its optional wire field.
    fn wire(self) -> Option<Self::Wire>;
    /// A wire value as a number, for the bounds check.
    fn number(w: Self::Wire) -> f64;
    /// A number as a wire value (`None` for a non-integer or negative
    /// number where an integer is wanted): overrides written as text, such
    /// as `search.sim_iters=42`.
    fn wire_from_number(v: f64) -> Option<Self::Wire>;
}

impl ParamValue for f64 {
    type Wire = f64;
    fn merged(self, over: Option<f64>) -> Self {
        over.unwrap_or(self)
    }
    fn wire(self) -> Option<f64> {
        Some(self)
    }
    fn number(w: f64) -> f64 {
        w
    }
    fn wire_from_number(v: f64) -> Option<f64> {
        Some(v)
    }
}

impl ParamValue for u32 {
    type Wire = u32;
    fn merged(self, over: Option<u32>) -> Self {
        over.unwrap_or(self)
    }
    fn wire(self) -> Option<u32> {
        Some(self)
    }
    fn number(w: u32) -> f64 {
        w as f64
    }
    fn wire_from_number(v: f64) -> Option<u32> {
        (v.fract() == 0.0 && (0.0..=u32::MAX as f64).contains(&v)).then_some(v as u32)
    }
}

/// A parameter whose default is "unset" (decided at plan time).
impl ParamValue for Option<f64> {
    type Wire = f64;
    fn merged(self, over: Option<f64>) -> Self {
        over.or(self)
    }
    fn wire(self) -> Option<f64> {
        self
    }
    fn number(w: f64) -> f64 {
        w
    }
    fn wire_from_number(v: f64) -> Option<f64> {
        Some(v)
    }
}

/// One row of the schema, as data.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpec {
    /// `search`, `filter`, `mars` or `noise`.
    pub group: &'static str,
    /// The field, e.g. `sim_time_step`.
    pub name: &'static str,
    /// SI unit, `1` for a plain number, `share` for a fraction.
    pub unit: &'static str,
    /// The default (`None`: unset by default).
    pub default: Option<f64>,
    /// The accepted values.
    pub bounds: Bounds,
    /// What it is and why its default.
    pub doc: &'static str,
}

impl ParamSpec {
    /// The path of the field in `cairn.v1.Parameters`, e.g.
    /// `search.sim_time_step`.
    pub fn path(&self) -> String {
        format!("{}.{}", self.group, self.name)
    }
}

/// The parameter schema: calls `$callback!` with every group and every
/// parameter, one row each:
///
/// ```text
/// /// doc
/// group: DomainStruct, WireMessage {
///     /// doc
///     name: type = default, Bounds(..), "unit";
/// }
/// ```
///
/// The bounds are [`Bounds`] variants. Used by this module to define the
/// domain structs, and by the server to convert and validate messages.
#[macro_export]
macro_rules! param_schema {
    ($callback:ident) => {
        $callback! {
            /// Valid Pose Search parameters (paper Algorithm 1, IV-A). The
            /// defaults are the paper's fast setting (0.09 s, 300
            /// iterations, 250 faces), three pose inits and one mesh
            /// sample (IV-A); 16 solver iterations, which settle a stone
            /// in about 8 steps at dt = 0.09 s.
            search: SearchParams, SearchParameters {
                /// c_sim_time: the physics time step.
                sim_time_step: f64 = 0.09, Positive(1.0), "s";
                /// c_iters: the most physics steps per candidate.
                sim_iters: u32 = 300, Count(1, 100_000), "steps";
                /// c_max_faces: faces per stone mesh after simplification.
                max_faces: u32 = 250, Count(8, 100_000), "faces";
                /// c_pose_inits: initial poses per terrain sample point.
                pose_inits: u32 = 3, Count(1, 64), "1";
                /// c_mesh_samples: mesh samples per initial pose.
                mesh_samples: u32 = 1, Count(1, $crate::stone::limits::MAX_MESH_SAMPLES as u32), "1";
                /// Spacing of the terrain sample points.
                point_stride: f64 = 0.01, Positive(10.0), "m";
                /// Offset of the initial pose along the surface normal.
                init_offset: f64 = 0.02, Range(0.0, 1.0), "m";
                /// Solver iterations per step.
                solver_iterations: u32 = 16, Count(1, 256), "1";
                /// Settled below this linear speed ...
                settle_linear_speed: f64 = 0.005, Positive(10.0), "m/s";
                /// ... and this angular speed ...
                settle_angular_speed: f64 = 0.05, Positive(100.0), "rad/s";
                /// ... for this many consecutive steps (2: 0.18 s at the
                /// default step; 3 cost 11 % more steps at the same error
                /// against the reference, docs/BENCHMARKS.md).
                settle_steps: u32 = 2, Count(1, 10_000), "steps";
                /// Coulomb friction coefficient.
                friction: f64 = 0.8, Range(0.0, 10.0), "1";
                /// Restitution.
                restitution: f64 = 0.0, Range(0.0, 1.0), "1";
                /// Angular damping (free rotation, in the air as on the
                /// ground; rapier has no rolling resistance, so before
                /// `rolling_resistance` it stood in for it).
                angular_damping: f64 = 2.0, Range(0.0, 100.0), "1/s";
                /// Linear damping.
                linear_damping: f64 = 0.1, Range(0.0, 100.0), "1/s";
                /// Threads of the planner pool for one request; 0 means all.
                threads: u32 = 0, Count(0, 1024), "threads";
                /// Placed stones as bodies: when > 0, the stones the
                /// site's placement reports saw come to rest are simulated
                /// as bodies that can move, on the scan without them
                /// ([`crate::search::placed`]), and a candidate or level-5
                /// sample that moves a placed stone's hull further than
                /// this is rejected; 0: they are part of the frozen map,
                /// as in the paper.
                placed_move_tolerance: f64 = 0.0, Range(0.0, 0.1), "m";
                /// Rolling resistance as a lever arm: a stone on its
                /// contacts is resisted by at most this times the normal
                /// force, as a torque against rolling
                /// ([`crate::physics::sim::resist_rolling`]); 0: none.
                rolling_resistance: f64 = 0.001, Range(0.0, 0.05), "m";
                /// The most times one simulation catches a stone that
                /// passed through the terrain within a step, swept back
                /// onto the first surface it crossed and stopped there
                /// ([`crate::physics::sim::catch_tunnelling`]); 0: never,
                /// it falls through and is rejected. Off by default:
                /// measured in docs/BENCHMARKS.md, not yet in the
                /// experiments.
                tunnel_catches: u32 = 0, Count(0, 64), "catches";
                /// A stone registered as concave
                /// (`COLLISION_KIND_CONVEX_DECOMPOSITION`: its hull adds
                /// more than 15 % to its volume) is simulated as a compound
                /// of the convex parts of a VHACD decomposition asked for
                /// this many parts (parry gives up to twice as many;
                /// [`crate::physics::compound`]), computed once per mesh
                /// sample and kept; 0 or 1: as its convex hull, like every
                /// convex stone. Off (0) by default: in the demo's loop it
                /// doubled the plan time without fewer failed depositions,
                /// since the reconstruction makes most stones concave
                /// (docs/BENCHMARKS.md, "Concave stones as convex parts").
                compound_parts: u32 = 0, Count(0, 64), "parts";
            }
            /// Hierarchical filtering parameters (paper II-C). Each keep
            /// share is the fraction of the previous level's poses a level
            /// keeps. c_size_thres = 100 g, half the arm's 200 g payload
            /// (IV-A).
            filter: FilterParams, FilterParameters {
                /// Share kept by level 1 (kinematics).
                keep_kinematics: f64 = 1.0, Positive(1.0), "share";
                /// Share kept by level 2 (distance to target).
                keep_distance: f64 = 0.5, Positive(1.0), "share";
                /// Share kept by level 3 (stone functionality).
                keep_functionality: f64 = 0.5, Positive(1.0), "share";
                /// Share kept by level 4 (MARS proximity).
                keep_mars: f64 = 0.5, Positive(1.0), "share";
                /// c_size_thres: stones heavier than this go to the sides.
                size_threshold: f64 = 0.1, Positive(1.0e4), "kg";
                /// c_dyn_samples: release-noise samples per pose at level 5.
                dyn_samples: u32 = 8, Count(1, 1024), "1";
                /// A level-5 sample stays valid if it settles within this
                /// distance of the intended pose (and under u, in the
                /// corridor).
                dyn_tolerance: f64 = 0.01, Positive(10.0), "m";
                /// A stone whose best pose has a level-5 success
                /// probability below this does not end the plan: the next
                /// candidate stone is searched too, and the plan takes the
                /// best pose of all the stones searched (success first,
                /// then score). 0: the first stone with any pose, as the
                /// paper.
                accept_success: f64 = 0.0, Range(0.0, 1.0), "share";
                /// Level 5's fine pass: its best poses, in its order, are
                /// simulated again with physics steps of
                /// `refine_time_step`, the nominal release and the same
                /// noise samples, until this many have a valid sample (or
                /// twice as many were tried); the
                /// plan ranks those alone, with the fine rest pose as the
                /// predicted one. 0 (the default): off, as the paper (one
                /// step size); docs/ALGORITHMS.md says why it is off.
                refine_poses: u32 = 0, Count(0, 64), "poses";
                /// The fine pass's physics step: 0.01 s, the simulated
                /// world's. At the search's 0.09 s a third of the valid
                /// candidates of the benchmark scenario came to rest more
                /// than 2 cm from where the world put them
                /// (docs/BENCHMARKS.md, "Where the plans fail").
                refine_time_step: f64 = 0.01, Range(0.002, 1.0), "s";
                /// The most of the gap within the arm's reach (its volume,
                /// from the poses the robot can drive to) a placement may
                /// cut off: a ranked pose whose stone at rest would leave
                /// more of it out of reach of every pose the robot could
                /// still drive to is dropped ([`crate::planner::access`]).
                /// 1: off, as the paper.
                max_reach_loss: f64 = 0.1, Range(0.0, 1.0), "share";
                /// The most a valid pose's stone may drop between the
                /// release (where the gripper opens) and its rest, its
                /// centre of mass's fall: a pose whose stone falls further
                /// tumbles or slides into place, which the search's coarse
                /// physics step predicts worst (docs/ALGORITHMS.md,
                /// "Gentle releases"), and is dropped before level 1.
                /// 1 m: off, as the paper.
                max_settle_drop: f64 = 1.0, Range(0.0, 1.0), "m";
            }
            /// MARS and target selection parameters. Packing density 0.6:
            /// random packings of irregular convex grains fill about
            /// 0.55-0.65 of space.
            mars: MarsParams, MarsParameters {
                /// Added to the robot's half-width for the corridor.
                corridor_margin: f64 = 0.02, Range(0.0, 100.0), "m";
                /// Share of a ramp's volume stones fill (the stone lower
                /// bound).
                packing_density: f64 = 0.6, Positive(1.0), "share";
                /// Mean stone volume for the lower bound; unset: from the
                /// site's stones, or the paper's mean stone.
                mean_stone_volume: Option<f64> = None, Positive(1.0), "m^3";
                /// Gap below this counts as none.
                gap_tolerance: f64 = 0.002, Range(0.0, 10.0), "m";
                /// A valid pose's highest point may rise this far above u.
                rise_tolerance: f64 = 0.001, Range(0.0, 0.1), "m";
                /// How far the scanned map's heights may be off: every
                /// navigation check on it (the drive to the target, level
                /// 1's stand poses and the drives to them) keeps the body
                /// this much further above the mapped terrain and climbs
                /// steps this much lower than the robot model allows; the
                /// pose the robot stands at needs only the model's limits.
                nav_height_margin: f64 = 0.0, Range(0.0, 0.05), "m";
                /// How far the robot's body keeps from anything it could
                /// not pass over, on every side, on filter level 1's stand
                /// poses and the drives to them (not on the drive to the
                /// target): stones beside the way in may shift a little
                /// before the robot backs out.
                stand_footprint_margin: f64 = 0.0, Range(0.0, 0.05), "m";
            }
            /// The robot's errors, sampled at level 5 where they arise:
            /// the gripper's at the release, and the robot's at its stand
            /// pose (which moves the release with the arm).
            noise: PlacementNoise, PlacementNoise {
                /// Gripper: horizontal release position sigma.
                position_sigma: f64 = 0.003, Range(0.0, 1.0), "m";
                /// Gripper: release height sigma (above or below the
                /// release pose; the arm stops early at contact).
                height_sigma: f64 = 0.002, Range(0.0, 1.0), "m";
                /// Gripper: release orientation sigma (per axis).
                orientation_sigma: f64 = 0.05, Range(0.0, ::std::f64::consts::PI), "rad";
                /// Robot: stand pose position sigma per axis (localisation
                /// after the drive).
                stand_position_sigma: f64 = 0.003, Range(0.0, 1.0), "m";
                /// Robot: stand pose heading sigma.
                stand_yaw_sigma: f64 = 0.01, Range(0.0, ::std::f64::consts::PI), "rad";
                /// Learn the gripper's sigmas from the record: once the
                /// site has at least this many placement reports with an
                /// observed pose, level 5 uses the noise estimated from
                /// them ([`crate::filter::learn`]) instead of the fixed
                /// `position_sigma` and `orientation_sigma`; 0: always the
                /// fixed sigmas.
                learn_min_reports: u32 = 0, Count(0, 100000), "reports";
            }
        }
    };
}

/// Defines the domain structs, their defaults and [`schema`] from the
/// table.
macro_rules! define_params {
    ($(
        $(#[doc = $gdoc:literal])*
        $group:ident : $domain:ident, $wire:ident {
            $(
                $(#[doc = $doc:literal])*
                $name:ident : $ty:ty = $default:expr, $kind:ident($($b:expr),*), $unit:literal;
            )*
        }
    )*) => {
        $(
            $(#[doc = $gdoc])*
            #[derive(Debug, Clone, PartialEq)]
            pub struct $domain {
                $(
                    $(#[doc = $doc])*
                    #[doc = concat!("\n\nUnit: ", $unit, "; default ", stringify!($default), "; bounds ", stringify!($kind($($b),*)), ".")]
                    pub $name: $ty,
                )*
            }

            impl Default for $domain {
                fn default() -> Self {
                    Self { $($name: $default),* }
                }
            }
        )*

        /// Every planner parameter, resolved.
        #[derive(Debug, Clone, PartialEq, Default)]
        pub struct Params {
            $(
                #[doc = concat!("The `", stringify!($group), "` group.")]
                pub $group: $domain,
            )*
        }

        /// The schema as data, in table order.
        pub fn schema() -> Vec<ParamSpec> {
            vec![$($(
                ParamSpec {
                    group: stringify!($group),
                    name: stringify!($name),
                    unit: $unit,
                    default: <$ty as ParamValue>::wire($default).map(<$ty as ParamValue>::number),
                    bounds: Bounds::$kind($($b),*),
                    doc: concat!($($doc, "\n"),*).trim_ascii(),
                },
            )*)*]
        }
    };
}

param_schema!(define_params);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_default_is_within_its_bounds_and_documented() {
        let s = schema();
        assert_eq!(s.len(), 45);
        for p in &s {
            if let Some(d) = p.default {
                assert_eq!(p.bounds.check(d), Ok(()), "{}", p.path());
            }
            assert!(!p.doc.is_empty() && !p.unit.is_empty(), "{}", p.path());
        }
        // Paths are unique.
        let mut paths: Vec<String> = s.iter().map(ParamSpec::path).collect();
        paths.sort();
        paths.dedup();
        assert_eq!(paths.len(), s.len());
        // The table and the structs agree (spot checks of each group).
        let d = Params::default();
        let get = |path: &str| s.iter().find(|p| p.path() == path).unwrap().default;
        assert_eq!(get("search.sim_time_step"), Some(d.search.sim_time_step));
        assert_eq!(get("filter.dyn_samples"), Some(d.filter.dyn_samples as f64));
        assert_eq!(get("mars.mean_stone_volume"), None);
        assert_eq!(get("noise.orientation_sigma"), Some(d.noise.orientation_sigma));
    }

    #[test]
    fn bounds_say_what_is_wrong() {
        assert_eq!(Bounds::Positive(1.0).check(0.0), Err("must be > 0 and <= 1, got 0".into()));
        assert_eq!(Bounds::Positive(1.0).check(f64::NAN), Err("must be a finite number, got NaN".into()));
        assert_eq!(Bounds::Range(0.0, 1.0).check(1.5), Err("must be in [0, 1], got 1.5".into()));
        assert_eq!(Bounds::Count(1, 64).check(0.0), Err("must be in [1, 64], got 0".into()));
        assert_eq!(Bounds::Count(1, 64).check(64.0), Ok(()));
        assert_eq!(Bounds::Range(0.0, 1.0).check(0.0), Ok(()));
    }

    #[test]
    fn unset_by_default_merges_as_an_option() {
        assert_eq!(None::<f64>.merged(Some(2.0)), Some(2.0));
        assert_eq!(Some(1.0).merged(None), Some(1.0));
        assert_eq!(3u32.merged(None), 3);
        assert_eq!(3.0f64.merged(Some(4.0)), 4.0);
        assert_eq!(u32::wire_from_number(42.0), Some(42));
        assert_eq!(u32::wire_from_number(4.5), None);
        assert_eq!(u32::wire_from_number(-1.0), None);
    }
}
