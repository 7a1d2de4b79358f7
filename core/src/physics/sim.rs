//! One stone on one terrain patch: shape cast into contact, then forward
//! simulation to rest.
//!
//! Each call builds a fresh rapier world (stone + patch), so a candidate's
//! result depends only on its inputs, never on which thread ran it or what
//! ran before it there; world construction is cheap next to the stepping.

use nalgebra::{Isometry3, Matrix3, Point3, Unit, Vector3};
use parry3d_f64::mass_properties::MassProperties;
use parry3d_f64::query::{self, Ray, ShapeCastOptions};
use parry3d_f64::shape::{Shape, SharedShape};
use rapier3d_f64::prelude::{
    BroadPhaseBvh, CCDSolver, ColliderBuilder, ColliderSet, ImpulseJointSet, IntegrationParameters, IslandManager,
    MultibodyJointSet, NarrowPhase, PhysicsPipeline, RigidBodyBuilder, RigidBodyHandle, RigidBodySet, RigidBodyType,
};

use super::frame::TerrainPatch;
use crate::geom::mesh::TriMesh;
use crate::params::SearchParams;

/// Gravity, m/s^2, along -z.
pub const GRAVITY: f64 = -9.81;

/// A stone ready for simulation: its convex hull in the body frame (origin
/// at the centre of mass) and its mass properties.
#[derive(Clone)]
pub struct StoneBody {
    /// The collider shape: the convex hull, or a compound of convex parts
    /// for a concave stone ([`Self::compound`]).
    pub shape: SharedShape,
    /// The hull's vertices (a compound's: every part's), body frame, m.
    pub vertices: Vec<Point3<f64>>,
    /// Mass (kg) and inertia (kg m^2) about the body origin.
    pub mass_properties: MassProperties,
    /// Largest distance from the body origin to a hull vertex, m.
    pub radius: f64,
}

impl StoneBody {
    /// The convex hull of `mesh`'s vertices with the given mass (kg) and
    /// inertia about the centre of mass (kg m^2). The mesh is in the body
    /// frame, centre of mass at the origin. `None` for a degenerate hull.
    pub fn from_mesh(mesh: &TriMesh, mass: f64, inertia: Matrix3<f64>) -> Option<Self> {
        if mesh.vertices.len() < 4 || mass.is_nan() || mass <= 0.0 {
            return None;
        }
        let shape = SharedShape::convex_hull(&mesh.vertices)?;
        let vertices = shape.as_convex_polyhedron()?.points().to_vec();
        let radius = vertices.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
        let mass_properties = MassProperties::with_inertia_matrix(Point3::origin(), mass, inertia);
        Some(Self { shape, vertices, mass_properties, radius })
    }

    /// `mesh` as a compound of convex parts (`max_parts` asked for;
    /// [`super::compound::convex_parts`], cached per mesh), for a concave
    /// stone; its hull ([`Self::from_mesh`]) when the decomposition gives
    /// fewer than two parts or `max_parts` < 2. `vertices` are then every
    /// part's hull vertices, and `radius` the farthest of them.
    pub fn compound(mesh: &TriMesh, max_parts: u32, mass: f64, inertia: Matrix3<f64>) -> Option<Self> {
        let parts = match super::compound::convex_parts(mesh, max_parts) {
            Some(parts) if mass > 0.0 => parts,
            _ => return Self::from_mesh(mesh, mass, inertia),
        };
        let vertices = super::compound::vertices(&parts);
        let radius = vertices.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
        let mass_properties = MassProperties::with_inertia_matrix(Point3::origin(), mass, inertia);
        Some(Self { shape: super::compound::compound(&parts), vertices, mass_properties, radius })
    }

    /// Whether it is simulated as a compound of convex parts.
    pub fn is_compound(&self) -> bool {
        self.shape.as_compound().is_some()
    }

    /// The lowest world z of the hull at `pose`, m.
    pub fn lowest_z(&self, pose: &Isometry3<f64>) -> f64 {
        self.vertices.iter().map(|p| (pose * p).z).fold(f64::INFINITY, f64::min)
    }

    /// The hull vertices at `pose`, world frame.
    pub fn world_vertices<'a>(&'a self, pose: &'a Isometry3<f64>) -> impl Iterator<Item = Point3<f64>> + 'a {
        self.vertices.iter().map(move |p| pose * p)
    }
}

/// Engine settings for one forward simulation: the search parameters
/// (c_sim_time as the step, c_iters as the most steps, solver iterations,
/// the settle criterion, friction, restitution, damping and rolling
/// resistance) plus engine knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// The search parameters used.
    pub search: SearchParams,
    /// Contact prediction distance, m ([`PREDICTION_DISTANCE`]).
    pub prediction_distance: f64,
    /// Continuous collision detection on the stone ([`USE_CCD`]).
    pub ccd: bool,
    /// PGS iterations within each solver iteration (rapier's
    /// `num_internal_pgs_iterations`; 1, rapier's default). The study in
    /// docs/BENCHMARKS.md found no split of the work cheaper at the same
    /// accuracy.
    pub pgs_iterations: usize,
    /// Velocity solves without the penetration bias after each substep's
    /// position update (rapier's `num_internal_stabilization_iterations`;
    /// 1, rapier's default).
    pub stabilization_iterations: usize,
    /// The contact prediction distance grows with the stone's speed: each
    /// step predicts contacts this many times as far as the stone's
    /// fastest point moved in the step before (its linear speed plus its
    /// angular speed times its radius, times dt), and never less than
    /// `prediction_distance` ([`PREDICTION_SPEED_FACTOR`]; 0 for a fixed
    /// distance).
    pub prediction_speed_factor: f64,
    /// Rolling resistance as a lever arm, m ([`resist_rolling`]; 0: none,
    /// the angular damping alone; `search.rolling_resistance`).
    pub rolling_resistance: f64,
    /// The most times one simulation catches a stone that passed through
    /// the terrain within a step ([`catch_tunnelling`]; 0: never;
    /// `search.tunnel_catches`).
    pub max_catches: u32,
}

impl From<&SearchParams> for SimSettings {
    fn from(p: &SearchParams) -> Self {
        Self {
            search: p.clone(),
            prediction_distance: PREDICTION_DISTANCE,
            ccd: USE_CCD,
            pgs_iterations: 1,
            stabilization_iterations: STABILIZATION_ITERATIONS,
            prediction_speed_factor: PREDICTION_SPEED_FACTOR,
            rolling_resistance: p.rolling_resistance,
            max_catches: p.tunnel_catches,
        }
    }
}

/// Contact prediction distance, m. rapier computes contacts once per step
/// and a tipping stone's far side can move a centimetre within one step of
/// 0.09 s; with rapier's default of 2 mm it more often passes through the
/// one-sided heightfield triangles (a box tipped from a corner falls
/// through flat ground). Cost grows with it (more triangles and speculative
/// contacts): on the benchmark scenario, 2 mm / 4 mm / 1 cm cost about
/// 2.4 / 3.3 / 6.5 ms CPU per candidate with 118 / 120 / 119 valid of 240
/// and the same error against the reference setting (docs/BENCHMARKS.md),
/// so 4 mm: half the cost of 1 cm, and the tipping box still lands.
pub const PREDICTION_DISTANCE: f64 = 0.004;

/// How far ahead of a moving stone contacts are predicted, in units of
/// the distance its fastest point moved in the previous step
/// ([`SimSettings::prediction_speed_factor`]). rapier computes contacts once
/// per step: a stone that moves further than the prediction distance in a
/// step meets triangles it had no contact for, and at dt 0.09 s it can
/// pass through them. On the benchmark scenario, 89 of the 91 "fell
/// through" outcomes of a plan (search and level 5) were the stone's
/// centre dropping below the patch; with a fixed prediction of 2 mm, 4 mm,
/// 1 cm and 2 cm the search rejected 91, 63, 25 and 20 of its 1323
/// candidates so, at about 0.6, 1, 1.9 and 3.4 times the time of 4 mm.
/// Half the step's travel (4 mm at least) rejected 23, but in the
/// accuracy study (`examples/accuracy_study.rs`, 600 initial poses) it
/// cost 1.4 times the fixed 4 mm for the same error against the
/// reference (17.0 against 16.9 mm) and 2 more valid flags unlike the
/// reference's, and the plan gained 14 valid poses of 596. Off (0) by
/// default: the candidates it saves are few for the cost
/// (docs/BENCHMARKS.md, "What fell through").
pub const PREDICTION_SPEED_FACTOR: f64 = 0.0;

/// Velocity solves without the penetration bias per substep
/// ([`SimSettings::stabilization_iterations`]): rapier's default, one. It
/// runs a second velocity solve after each substep's position update,
/// which removes the velocity the penetration bias added. Without it a
/// substep's solve costs about a third less and the accuracy study is a
/// little better (12 solver iterations: 10.90 mm against the reference
/// where the default gives 11.36 mm, 793 against 792 valid flags agreeing
/// of 900, 0.89 times the CPU per candidate), but stones fall through the
/// terrain that do not with it: the unit tests of a box tipped onto flat
/// ground, of a start inside a wall and of a stone that tunnels in one step
/// fail (docs/BENCHMARKS.md, "The stabilization solve"). So it stays.
pub const STABILIZATION_ITERATIONS: usize = 1;

/// Continuous collision detection for the stone: off, since rapier's CCD
/// looks at the velocity at the start of a step and a stone released at
/// rest tips within its first step; it changed no outcome in the probes.
pub const USE_CCD: bool = false;

/// Penetration the solver leaves alone, m (rapier's default is 1 mm at a
/// 1 m length unit, a twentieth of a 2 cm stone; 0.2 mm keeps resting
/// stones well inside the 1 mm the tests ask for).
pub const ALLOWED_PENETRATION: f64 = 0.0002;

/// Check the stop callback every this many steps.
pub const STOP_CHECK_STEPS: u32 = 4;

/// How a forward simulation ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimEnd {
    /// At rest by the settle criterion.
    Settled,
    /// Still moving after the last step.
    Unsettled,
    /// The centre of mass left the patch sideways (rolled or slid off it).
    LeftPatch,
    /// The centre of mass dropped below the patch's lowest point (less two
    /// stone radii): it fell through the terrain.
    FellBelow,
    /// The stop callback fired.
    Stopped,
}

/// Result of [`simulate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimResult {
    /// The final pose of the body frame.
    pub pose: Isometry3<f64>,
    /// Why it ended.
    pub end: SimEnd,
    /// Steps taken.
    pub steps: u32,
    /// The farthest any hull vertex of a loose neighbour moved from where
    /// it started, m (0 without loose neighbours).
    pub moved: f64,
}

/// A stone already on the site, simulated beside the one being placed
/// ([`simulate_among`]).
#[derive(Clone, Copy)]
pub struct Neighbour<'a> {
    /// Its body.
    pub body: &'a StoneBody,
    /// Where it rests, body frame.
    pub pose: Isometry3<f64>,
    /// Loose: it can be pushed, tipped or sunk by the stone's load
    /// ([`simulate_among`]'s second phase). Else fixed: a stone at the
    /// patch's edge, whose support lies partly off the patch.
    pub loose: bool,
}

/// Move the stone from `start` along `dir` until it touches the patch, up to
/// `max_distance` m. Returns the contact pose, or `None` when it never
/// touches (the terrain is not below it along `dir`). A stone already
/// touching or penetrating at `start` stays there.
pub fn cast_to_contact(
    stone: &StoneBody,
    start: &Isometry3<f64>,
    dir: &Unit<Vector3<f64>>,
    max_distance: f64,
    patch: &TerrainPatch,
) -> Option<Isometry3<f64>> {
    cast_among(stone, start, dir, max_distance, patch, &[])
}

/// [`cast_to_contact`] against the patch and the `neighbours`: the stone
/// stops at the first of them it touches. `None` when it touches none.
pub fn cast_among(
    stone: &StoneBody,
    start: &Isometry3<f64>,
    dir: &Unit<Vector3<f64>>,
    max_distance: f64,
    patch: &TerrainPatch,
    neighbours: &[Neighbour],
) -> Option<Isometry3<f64>> {
    let mut pose = *start;
    pose.translation.vector += dir.into_inner() * first_hit(stone, start, dir, max_distance, patch, neighbours, true)?;
    Some(pose)
}

/// The least [`time_to_contact`] against the patch and the `neighbours`.
fn first_hit(
    stone: &StoneBody,
    start: &Isometry3<f64>,
    dir: &Unit<Vector3<f64>>,
    max_distance: f64,
    patch: &TerrainPatch,
    neighbours: &[Neighbour],
    stop_at_penetration: bool,
) -> Option<f64> {
    let mut first = time_to_contact(stone, start, dir, max_distance, &patch.pose, &*patch.shape, stop_at_penetration);
    for n in neighbours {
        if let Some(t) = time_to_contact(stone, start, dir, first.unwrap_or(max_distance), &n.pose, &*n.body.shape, stop_at_penetration) {
            first = Some(first.map_or(t, |f| f.min(t)));
        }
    }
    first
}

/// How far the stone moves from `start` along `dir` until it touches
/// `shape` at `at`, up to `max_distance` m. With `stop_at_penetration`, 0
/// when it already touches or penetrates it; without, contacts it is
/// already in and does not move deeper into are ignored.
fn time_to_contact(
    stone: &StoneBody,
    start: &Isometry3<f64>,
    dir: &Unit<Vector3<f64>>,
    max_distance: f64,
    at: &Isometry3<f64>,
    shape: &dyn Shape,
    stop_at_penetration: bool,
) -> Option<f64> {
    let options = ShapeCastOptions {
        max_time_of_impact: max_distance,
        target_distance: 0.0,
        stop_at_penetration,
        compute_impact_geometry_on_penetration: false,
    };
    let hit = query::cast_shapes(at, &Vector3::zeros(), shape, start, &dir.into_inner(), &*stone.shape, options).ok()??;
    Some(hit.time_of_impact)
}

/// A stone that passed through the terrain in one step, caught where it
/// first touched it. rapier computes contacts once per step, for shapes
/// within the prediction distance, and a stone released at rest against a
/// steep face (a stone's flank) falls 8 cm in its first 0.09 s step: the
/// ground under it was further than the prediction distance, so it had no
/// contact there, and the stone passes through the one-sided heightfield
/// and falls on. rapier's CCD looks at the velocity at the start of the
/// step (0 at a release) and changed nothing.
///
/// So after each step: when the centre of mass ended under the surface at
/// its (x, y) (a vertical ray from above, the patch's triangles) and was
/// above it before, the stone is swept from `before` along the step's
/// motion against the patch and the `neighbours`, ignoring what it already
/// touched there (the face it rested against). Where the sweep first hits,
/// at the `before` orientation, is the caught pose; the caller stops the
/// stone there (an inelastic impact, as restitution 0 is) and lets it go
/// on. `None`: it did not tunnel, or the sweep found nothing to stop it
/// (then it falls through as before and is rejected). A stone caught
/// `max_catches` times is left to fall.
pub fn catch_tunnelling(
    stone: &StoneBody,
    before: &Isometry3<f64>,
    after: &Isometry3<f64>,
    patch: &TerrainPatch,
    neighbours: &[Neighbour],
) -> Option<Isometry3<f64>> {
    let (b, a) = (before.translation.vector, after.translation.vector);
    let below = |p: &Vector3<f64>| surface_z(patch, p.x, p.y).is_some_and(|z| p.z < z);
    if !below(&a) || below(&b) {
        return None;
    }
    let motion = a - b;
    let dir = Unit::try_new(motion, 1e-9)?;
    let mut caught = *before;
    caught.translation.vector += dir.into_inner() * first_hit(stone, before, &dir, motion.norm(), patch, neighbours, false)?;
    Some(caught)
}

/// The patch's surface height at (x, y): a vertical ray from above onto
/// its triangles; `None` off the patch.
fn surface_z(patch: &TerrainPatch, x: f64, y: f64) -> Option<f64> {
    if !patch.covers(x, y) {
        return None;
    }
    let top = patch.pose.translation.vector.z + 1e3;
    let ray = Ray::new(Point3::new(x, y, top), -Vector3::z());
    let hit = patch.shape.cast_ray(&patch.pose, &ray, f64::MAX, true)?;
    Some(top - hit)
}

/// How deep the stone at `pose` sits inside the patch's surface, m (0 when
/// it does not): the largest depth of a hull vertex under the heightfield's
/// own triangles, measured square to the triangle above it (a vertical
/// ray at each vertex finds the triangle; its depth below that triangle
/// times the triangle normal's vertical component is the distance to its
/// plane). Exact where the bilinear height map is not, and fair on steep
/// triangles: against a cliff (a wall's edge, a stone's flank) a hull
/// vertex a fraction of a millimetre into the face is centimetres below
/// it vertically. parry 0.25 has no contact query between a heightfield
/// and a convex shape.
pub fn penetration_depth(stone: &StoneBody, pose: &Isometry3<f64>, patch: &TerrainPatch) -> f64 {
    let top = pose.translation.vector.z + stone.radius + 1.0;
    let down = -Vector3::z();
    stone
        .world_vertices(pose)
        .filter(|v| patch.covers(v.x, v.y))
        .filter_map(|v| {
            let ray = Ray::new(Point3::new(v.x, v.y, top), down);
            let hit = patch.shape.cast_ray_and_get_normal(&patch.pose, &ray, f64::MAX, true)?;
            Some(((top - hit.time_of_impact) - v.z) * hit.normal.z.abs())
        })
        .fold(0.0, f64::max)
}

/// Step the stone from rest at `start` on the patch until it settles, leaves
/// the patch, `should_stop` returns true (checked every
/// [`STOP_CHECK_STEPS`] steps) or `sp.sim_iters` pass.
///
/// Settled: linear speed under `settle_linear_speed` and angular speed under
/// `settle_angular_speed` for `settle_steps` consecutive steps, or rapier put
/// the body to sleep.
pub fn simulate(
    stone: &StoneBody,
    start: &Isometry3<f64>,
    patch: &TerrainPatch,
    settings: &SimSettings,
    should_stop: &dyn Fn() -> bool,
) -> SimResult {
    simulate_among(stone, start, patch, &[], settings, should_stop)
}

/// [`simulate`] among `neighbours`, the stones already on the site near
/// it, in two phases:
/// 1. the stone settles with every neighbour fixed, so that it rests on,
///    leans on or rolls off their shapes (a loose stack solved at the
///    search's 0.09 s step never comes to rest: a stone on a loose 6 x 6
///    cm plate rocked at 0.5 rad/s for all 300 steps, where on the same
///    plate fixed it rested in 9);
/// 2. when it settled touching a loose neighbour, the loose ones become
///    dynamic and everything runs on for at most [`LOAD_STEPS`] steps, or
///    until all are calm: does its load push, tip or sink them?
///
/// The result is the stone's rest of phase 1, and how far the loose
/// neighbours moved in phase 2 (0 without phase 2).
pub fn simulate_among(
    stone: &StoneBody,
    start: &Isometry3<f64>,
    patch: &TerrainPatch,
    neighbours: &[Neighbour],
    settings: &SimSettings,
    should_stop: &dyn Fn() -> bool,
) -> SimResult {
    let sp = &settings.search;
    let mut e = Engine::new(patch, settings);
    let handle = e.add(stone, start, RigidBodyBuilder::dynamic().ccd_enabled(settings.ccd));
    let loose: Vec<(RigidBodyHandle, &Neighbour)> =
        neighbours.iter().map(|n| (e.add(n.body, &n.pose, RigidBodyBuilder::fixed()), n)).filter(|(_, n)| n.loose).collect();

    let floor = patch.min_z - 2.0 * stone.radius;
    let mut calm = 0u32;
    let mut steps = 0u32;
    let mut catches = 0u32;
    let end = loop {
        if steps >= sp.sim_iters {
            break SimEnd::Unsettled;
        }
        if steps.is_multiple_of(STOP_CHECK_STEPS) && should_stop() {
            break SimEnd::Stopped;
        }
        if settings.prediction_speed_factor > 0.0 {
            let b = &e.bodies[handle];
            let travel = (b.linvel().norm() + b.angvel().norm() * stone.radius) * sp.sim_time_step;
            e.params.normalized_prediction_distance = settings.prediction_distance.max(settings.prediction_speed_factor * travel);
        }
        let before = *e.bodies[handle].position();
        e.step();
        steps += 1;
        if catches < settings.max_catches {
            let after = *e.bodies[handle].position();
            if let Some(caught) = catch_tunnelling(stone, &before, &after, patch, neighbours) {
                let b = &mut e.bodies[handle];
                b.set_position(caught, true);
                b.set_linvel(Vector3::zeros(), true);
                b.set_angvel(Vector3::zeros(), true);
                catches += 1;
                calm = 0;
            }
        }
        let b = &e.bodies[handle];
        let p = b.translation();
        if p.z < floor {
            break SimEnd::FellBelow;
        }
        if !patch.covers(p.x, p.y) {
            break SimEnd::LeftPatch;
        }
        if b.is_sleeping() {
            break SimEnd::Settled;
        }
        if e.calm(handle) {
            calm += 1;
            if calm >= sp.settle_steps.max(1) {
                break SimEnd::Settled;
            }
        } else {
            calm = 0;
        }
    };
    let rest = *e.bodies[handle].position();
    let mut moved = 0.0;
    if end == SimEnd::Settled && e.touches(handle, loose.iter().map(|(h, _)| *h)) {
        for (h, _) in &loose {
            e.bodies[*h].set_body_type(RigidBodyType::Dynamic, true);
        }
        e.bodies[handle].wake_up(true);
        let mut calm = 0u32;
        for _ in 0..LOAD_STEPS {
            e.step();
            steps += 1;
            if e.calm(handle) && loose.iter().all(|(h, _)| e.calm(*h)) {
                calm += 1;
                if calm >= sp.settle_steps.max(1) {
                    break;
                }
            } else {
                calm = 0;
            }
        }
        moved = loose.iter().map(|(h, n)| displacement(n.body, &n.pose, e.bodies[*h].position())).fold(0.0, f64::max);
    }
    SimResult { pose: rest, end, steps, moved }
}

/// The most steps of [`simulate_among`]'s second phase (2.7 s at the
/// search's step): long enough for a loaded stone to tip or slide a
/// centimetre, short enough that the rocking of a loose stack at that step
/// (millimetres a second) stays under the move tolerance.
pub const LOAD_STEPS: u32 = 30;

/// How far the farthest hull vertex of `body` moved from `from` to `to`, m.
pub fn displacement(body: &StoneBody, from: &Isometry3<f64>, to: &Isometry3<f64>) -> f64 {
    body.vertices.iter().map(|v| (to * v - from * v).norm()).fold(0.0, f64::max)
}

/// Let the `stones` (body, pose), all awake, settle together on `patch`
/// until every one is calm for `settle_steps` steps (or asleep), or
/// `sim_iters` steps pass. Their poses at the end, in order.
pub fn settle_together(stones: &[(&StoneBody, Isometry3<f64>)], patch: &TerrainPatch, settings: &SimSettings) -> Vec<Isometry3<f64>> {
    let sp = &settings.search;
    let mut e = Engine::new(patch, settings);
    let handles: Vec<_> = stones.iter().map(|(b, p)| e.add(b, p, RigidBodyBuilder::dynamic())).collect();
    let mut calm = 0u32;
    for _ in 0..sp.sim_iters {
        e.step();
        if handles.iter().all(|h| e.calm(*h)) {
            calm += 1;
            if calm >= sp.settle_steps.max(1) {
                break;
            }
        } else {
            calm = 0;
        }
    }
    handles.iter().map(|h| *e.bodies[*h].position()).collect()
}

/// Rolling resistance, applied after a rapier step: rapier has none, so a
/// stone on a facet edge or a rounded side rolls on with only the angular
/// damping (which acts in the air as much as on the ground) to stop it.
/// A body resting on its contacts with a total normal impulse J in the step
/// just solved receives an angular impulse of at most `lever` x J against
/// its rotation about the axes square to the impulse-weighted contact
/// normal (spin about the normal is rapier's twist friction); the rotation
/// is stopped outright when that is less than its angular momentum about
/// those axes, never reversed. `lever` is the rolling-resistance lever
/// arm, m (the torque b N of a rolling wheel or ball on a deformable
/// ground). Only the `stones` are resisted (the sim world's wheels are
/// bodies too). Each body is resisted relative to the world frame, not to a
/// moving body it rests on. Asleep and non-dynamic bodies are left alone.
pub fn resist_rolling(bodies: &mut RigidBodySet, narrow: &NarrowPhase, stones: impl IntoIterator<Item = RigidBodyHandle>, lever: f64) {
    if lever <= 0.0 {
        return;
    }
    for h in stones {
        if bodies.get(h).is_none_or(|b| !b.is_dynamic() || b.is_sleeping()) {
            continue;
        }
        let (mut impulse, mut normal) = (0.0, Vector3::zeros());
        for c in bodies[h].colliders() {
            for pair in narrow.contact_pairs_with(*c) {
                // The manifold normal points from collider 1 to collider 2,
                // and the normal impulse pushes collider 1 back along it.
                let side = if pair.collider1 == *c { -1.0 } else { 1.0 };
                for m in &pair.manifolds {
                    let j: f64 = m.points.iter().map(|p| p.data.impulse.max(0.0)).sum();
                    impulse += j;
                    normal += m.data.normal * (side * j);
                }
            }
        }
        let Some(n) = Unit::try_new(normal, 1e-12) else { continue };
        let b = &mut bodies[h];
        let w = *b.angvel();
        let rolling = w - n.into_inner() * w.dot(&n);
        let momentum = (b.mass_properties().effective_angular_inertia() * rolling).norm();
        let budget = lever * impulse;
        let keep = if momentum <= budget { 0.0 } else { 1.0 - budget / momentum };
        b.set_angvel(w - rolling * (1.0 - keep), false);
    }
}

/// A rapier world of one terrain patch and stone bodies, stepped with the
/// search's settings.
struct Engine<'a> {
    settings: &'a SimSettings,
    params: IntegrationParameters,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad: BroadPhaseBvh,
    narrow: NarrowPhase,
    joints: ImpulseJointSet,
    multibody: MultibodyJointSet,
    ccd: CCDSolver,
    /// Every body added, in order (all are stones).
    stones: Vec<RigidBodyHandle>,
}

impl<'a> Engine<'a> {
    fn new(patch: &TerrainPatch, settings: &'a SimSettings) -> Self {
        let sp = &settings.search;
        let mut colliders = ColliderSet::new();
        colliders.insert(ColliderBuilder::new(patch.shape.clone()).position(patch.pose).friction(sp.friction).restitution(sp.restitution).build());
        let params = IntegrationParameters {
            dt: sp.sim_time_step,
            num_solver_iterations: sp.solver_iterations.max(1) as usize,
            normalized_prediction_distance: settings.prediction_distance,
            normalized_allowed_linear_error: ALLOWED_PENETRATION,
            num_internal_pgs_iterations: settings.pgs_iterations.max(1),
            num_internal_stabilization_iterations: settings.stabilization_iterations,
            ..IntegrationParameters::default()
        };
        Self {
            settings,
            params,
            bodies: RigidBodySet::new(),
            colliders,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad: BroadPhaseBvh::new(),
            narrow: NarrowPhase::new(),
            joints: ImpulseJointSet::new(),
            multibody: MultibodyJointSet::new(),
            ccd: CCDSolver::new(),
            stones: Vec::new(),
        }
    }

    /// Add `stone` at `pose` as the body `builder` makes (dynamic, fixed),
    /// with the search's damping and contact model.
    fn add(&mut self, stone: &StoneBody, pose: &Isometry3<f64>, builder: RigidBodyBuilder) -> RigidBodyHandle {
        let sp = &self.settings.search;
        let handle = self.bodies.insert(builder.pose(*pose).angular_damping(sp.angular_damping).linear_damping(sp.linear_damping).build());
        self.stones.push(handle);
        let collider =
            ColliderBuilder::new(stone.shape.clone()).mass_properties(stone.mass_properties).friction(sp.friction).restitution(sp.restitution).build();
        self.colliders.insert_with_parent(collider, handle, &mut self.bodies);
        handle
    }

    fn step(&mut self) {
        self.pipeline.step(
            &Vector3::new(0.0, 0.0, GRAVITY),
            &self.params,
            &mut self.islands,
            &mut self.broad,
            &mut self.narrow,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.joints,
            &mut self.multibody,
            &mut self.ccd,
            &(),
            &(),
        );
        resist_rolling(&mut self.bodies, &self.narrow, self.stones.iter().copied(), self.settings.rolling_resistance);
    }

    /// True when `h`'s colliders have an active contact with a collider of
    /// one of `others`.
    fn touches(&self, h: RigidBodyHandle, others: impl Iterator<Item = RigidBodyHandle>) -> bool {
        let others: Vec<RigidBodyHandle> = others.collect();
        self.bodies[h].colliders().iter().any(|c| {
            self.narrow.contact_pairs_with(*c).filter(|p| p.has_any_active_contact).any(|p| {
                let other = if p.collider1 == *c { p.collider2 } else { p.collider1 };
                self.colliders[other].parent().is_some_and(|b| others.contains(&b))
            })
        })
    }

    /// Asleep, or under both settle speeds.
    fn calm(&self, h: RigidBodyHandle) -> bool {
        let b = &self.bodies[h];
        let sp = &self.settings.search;
        b.is_sleeping() || (b.linvel().norm() < sp.settle_linear_speed && b.angvel().norm() < sp.settle_angular_speed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::heightmap::HeightMap;
    use nalgebra::UnitQuaternion;

    fn box_stone() -> StoneBody {
        let mesh = TriMesh::cuboid(0.015, 0.01, 0.008);
        let mp = mesh.mass_properties(2300.0);
        StoneBody::from_mesh(&mesh, mp.mass, mp.inertia).unwrap()
    }

    #[test]
    fn cast_touches_flat_ground() {
        let h = HeightMap::flat(30, 30, 0.005, 0.0);
        let patch = TerrainPatch::around(&h, 0.07, 0.07, 0.05).unwrap();
        let stone = box_stone();
        let start = Isometry3::translation(0.07, 0.07, 0.1);
        let pose = cast_to_contact(&stone, &start, &-Vector3::z_axis(), 1.0, &patch).unwrap();
        assert!(stone.lowest_z(&pose).abs() < 1e-6, "{}", stone.lowest_z(&pose));
        assert!(penetration_depth(&stone, &pose, &patch) < 1e-6);
        let sunk = Isometry3::translation(0.07, 0.07, 0.008 - 0.003);
        assert!((penetration_depth(&stone, &sunk, &patch) - 0.003).abs() < 1e-6);
        // Cast away from the ground: no contact.
        assert!(cast_to_contact(&stone, &start, &Vector3::z_axis(), 1.0, &patch).is_none());
    }

    /// Against a steep face the depth is measured square to the face: a
    /// box pushed 0.5 mm into a 10 cm cliff (one 5 mm cell wide) is 0.5 mm
    /// deep, not the ~10 mm a vertical ray at its corner reads; on the
    /// flat ground beside it depth stays the vertical depth.
    #[test]
    fn penetration_into_a_steep_face_is_measured_square_to_it() {
        let mut h = HeightMap::flat(30, 30, 0.005, 0.0);
        for iy in 0..30 {
            for ix in 15..30 {
                let k = h.index(ix, iy);
                h.heights[k] = 0.1;
            }
        }
        let patch = TerrainPatch::around(&h, 0.07, 0.07, 0.06).unwrap();
        let stone = box_stone();
        // The cliff's face runs from x = 0.070 (floor) to 0.075 (top):
        // slope 20. The box on the floor, its +x face 0.5 mm into it.
        let (face_x, slope, into): (f64, f64, f64) = (0.07, 0.1 / 0.005, 0.0005);
        let lift = 0.004;
        let x = face_x + (lift / slope) + into - 0.015;
        let pose = Isometry3::translation(x, 0.07, lift + 0.008);
        let vertical = (lift + into * slope) - lift;
        let square = into * slope / (1.0 + slope * slope).sqrt();
        let d = penetration_depth(&stone, &pose, &patch);
        assert!((d - square).abs() < 1e-5, "depth {d} m, square {square} m, vertical {vertical} m");
        assert!(vertical > 9e-3);
        let sunk = Isometry3::translation(0.04, 0.07, 0.008 - 0.002);
        assert!((penetration_depth(&stone, &sunk, &patch) - 0.002).abs() < 1e-6);
    }

    #[test]
    fn tilted_box_falls_flat_and_rests() {
        let h = HeightMap::flat(30, 30, 0.005, 0.0);
        let patch = TerrainPatch::around(&h, 0.07, 0.07, 0.06).unwrap();
        let stone = box_stone();
        let rot = UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1);
        let start = Isometry3::from_parts(nalgebra::Translation3::new(0.07, 0.07, 0.1), rot);
        let pose = cast_to_contact(&stone, &start, &-Vector3::z_axis(), 1.0, &patch).unwrap();
        // A box tipped onto a corner is the worst case for tunnelling at
        // dt = 0.09 s: with 1 cm of contact prediction it lands flat ...
        let mut settings = SimSettings::from(&SearchParams::default());
        settings.prediction_distance = 0.01;
        let r = simulate(&stone, &pose, &patch, &settings, &|| false);
        assert_eq!(r.end, SimEnd::Settled);
        // Resting on its largest face: COM at the smallest half extent.
        assert!((r.pose.translation.vector.z - 0.008).abs() < 1e-3, "{:?} after {} steps", r.pose, r.steps);
        assert!(stone.lowest_z(&r.pose).abs() < 1e-3);
        assert!(penetration_depth(&stone, &r.pose, &patch) < 1e-3);
        // ... and with the default 4 mm the corner goes through the ground
        // within one 0.09 s step (1.6 cm deep after the first), and what
        // the solver makes of that is chaotic. Without rolling resistance
        // it comes to rest, flat or sunk; with it (the default) the
        // tunnelled box is thrown off the patch. Either way it never
        // rests half inside unnoticed: the penetration the search's
        // fall-through check reads is exactly how deep the lowest vertex
        // lies under the flat ground, and more than the search tolerates.
        let mut d = SimSettings::from(&SearchParams::default());
        d.rolling_resistance = 0.0;
        let r = simulate(&stone, &pose, &patch, &d, &|| false);
        assert_eq!(r.end, SimEnd::Settled, "{:?} after {} steps", r.pose, r.steps);
        assert_flat_or_clearly_sunk(&stone, &r.pose, &patch);
        let r = simulate(&stone, &pose, &patch, &SimSettings::from(&SearchParams::default()), &|| false);
        match r.end {
            SimEnd::Settled => assert_flat_or_clearly_sunk(&stone, &r.pose, &patch),
            end => assert!(matches!(end, SimEnd::LeftPatch | SimEnd::FellBelow), "{end:?} at {:?}", r.pose),
        }
    }

    /// The box of [`tilted_box_falls_flat_and_rests`] rests on its largest
    /// face on the flat ground, or under it by more than the search
    /// tolerates, measured as the lowest vertex's depth.
    fn assert_flat_or_clearly_sunk(stone: &StoneBody, pose: &Isometry3<f64>, patch: &TerrainPatch) {
        let depth = penetration_depth(stone, pose, patch);
        let below_ground = -stone.lowest_z(pose);
        let flat = (pose.translation.vector.z - 0.008).abs() < 1e-3 && below_ground.abs() < 1e-3;
        if !flat {
            assert!((depth - below_ground).abs() < 1e-4, "penetration {depth} m, lowest vertex {below_ground} m under the ground");
            assert!(depth > 5e-3, "neither flat nor clearly sunk: {pose:?} depth {depth}");
        }
    }

    /// A box released 3 cm above flat ground falls 8 cm in its first 0.09 s
    /// step, with no contact predicted (4 mm): it passes through the
    /// heightfield and falls on. Caught ([`catch_tunnelling`]), it rests on
    /// the ground, flat, as a box dropped there does at fine steps.
    #[test]
    fn a_stone_that_tunnels_in_one_step_is_caught_on_the_ground() {
        let h = HeightMap::flat(30, 30, 0.005, 0.0);
        let patch = TerrainPatch::around(&h, 0.07, 0.07, 0.06).unwrap();
        let stone = box_stone();
        let start = Isometry3::translation(0.07, 0.07, 0.008 + 0.03);
        let mut settings = SimSettings::from(&SearchParams::default());
        settings.max_catches = 0;
        let r = simulate(&stone, &start, &patch, &settings, &|| false);
        assert_eq!(r.end, SimEnd::FellBelow, "without the catch: {:?} after {} steps", r.pose, r.steps);
        settings.max_catches = 8;
        let r = simulate(&stone, &start, &patch, &settings, &|| false);
        assert_eq!(r.end, SimEnd::Settled, "{:?} after {} steps", r.pose, r.steps);
        assert!(stone.lowest_z(&r.pose).abs() < 1e-3, "lowest vertex at {} m", stone.lowest_z(&r.pose));
        assert!((r.pose.translation.vector.z - 0.008).abs() < 1e-3, "{:?}", r.pose);
        assert!(penetration_depth(&stone, &r.pose, &patch) < 1e-3);
        // The oracle: the same drop at 5 ms steps, where nothing tunnels.
        let mut fine = SearchParams::default();
        (fine.sim_time_step, fine.sim_iters, fine.settle_steps) = (0.005, 5400, 36);
        let mut fine = SimSettings::from(&fine);
        fine.max_catches = 0;
        let f = simulate(&stone, &start, &patch, &fine, &|| false);
        assert_eq!(f.end, SimEnd::Settled);
        let d = (f.pose.translation.vector - r.pose.translation.vector).norm();
        assert!(d < 2e-3, "caught rest {:?}, fine steps' {:?}", r.pose.translation, f.pose.translation);
        // A stone that did not tunnel is never touched.
        let above = Isometry3::translation(0.07, 0.07, 0.02);
        let moved = Isometry3::translation(0.07, 0.07, 0.015);
        assert!(catch_tunnelling(&stone, &above, &moved, &patch, &[]).is_none());
    }

    /// Rolling resistance against the analytic case: a ball rolling
    /// without slip on flat ground, resisted by a torque b m g about its
    /// contact point, decelerates by b g / (1.4 r) more (its angular
    /// momentum about the contact point is 1.4 m r^2 w). Without rolling
    /// resistance and without damping it still slows, at a0, on the
    /// heightfield's triangles (rapier's contacts at their edges): measured
    /// here, so that with resistance it must stop after v0^2 / (2 (a0 +
    /// b g / (1.4 r))).
    #[test]
    fn rolling_resistance_stops_a_rolling_ball_where_the_torque_says() {
        let (r, v0) = (0.02, 0.2);
        let h = HeightMap::flat(100, 100, 0.005, 0.0);
        let patch = TerrainPatch::around(&h, 0.25, 0.25, 0.24).unwrap();
        let mass_properties = MassProperties::from_ball(2300.0, r);
        let vertices = vec![Point3::new(r, 0.0, 0.0), Point3::new(-r, 0.0, 0.0), Point3::new(0.0, 0.0, -r), Point3::new(0.0, 0.0, r)];
        let ball = StoneBody { shape: SharedShape::ball(r), vertices, mass_properties, radius: r };
        let dt = 0.005;
        // How far it rolls and when it stops (under 1 mm/s), in 3 s.
        let run = |lever: f64| {
            let mut p = SearchParams::default();
            (p.sim_time_step, p.angular_damping, p.linear_damping, p.rolling_resistance) = (dt, 0.0, 0.0, lever);
            let settings = SimSettings::from(&p);
            let mut e = Engine::new(&patch, &settings);
            let start = Isometry3::translation(0.05, 0.25, r);
            let h = e.add(&ball, &start, RigidBodyBuilder::dynamic().linvel(Vector3::new(v0, 0.0, 0.0)).angvel(Vector3::new(0.0, v0 / r, 0.0)));
            let mut stopped = None;
            for k in 1..=600 {
                e.step();
                if stopped.is_none() && e.bodies[h].linvel().norm() < 1e-3 {
                    stopped = Some(k as f64 * dt);
                }
            }
            (e.bodies[h].translation().x - 0.05, stopped.expect("the ball stops"))
        };
        let (free, _) = run(0.0);
        let a0 = v0 * v0 / (2.0 * free);
        assert!(a0 < 0.2, "without resistance it slows at {a0} m/s^2");
        for lever in [0.0005, 0.001, 0.002] {
            let a = a0 + lever * -GRAVITY / (1.4 * r);
            let (d, t) = run(lever);
            let d_want = v0 * v0 / (2.0 * a);
            assert!((d - d_want).abs() < 0.1 * d_want, "lever {lever}: stopped after {d} m ({t} s), the torque says {d_want} m");
        }
    }
}
