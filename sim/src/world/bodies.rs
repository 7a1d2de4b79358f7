//! [`World`]: the terrain and the placed stones as rapier bodies (see the
//! parent module for what the world simulates).


use cairn_core::geom::{HeightMap, TriMesh};
use cairn_core::physics::frame::TerrainPatch;
use cairn_core::physics::sim::resist_rolling;
use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::query::{self, Ray, ShapeCastOptions};
use parry3d_f64::mass_properties::MassProperties;
use parry3d_f64::shape::SharedShape;
use rapier3d_f64::prelude::{
    BroadPhaseBvh, CCDSolver, ColliderBuilder, ColliderHandle, ColliderSet, ImpulseJointSet, IntegrationParameters, IslandManager,
    MultibodyJointSet, NarrowPhase, PhysicsHooks, PhysicsPipeline, RigidBodyBuilder, RigidBodyHandle, RigidBodySet,
};

/// Step, s.
pub const DT: f64 = 0.01;
/// m/s^2.
pub const GRAVITY: f64 = 9.81;
/// Longest settling time after a release, s.
pub const MAX_SETTLE_S: f64 = 4.0;
/// Friction of stone on stone and on the ground.
pub const FRICTION: f64 = 0.8;
/// Resting: every stone under these speeds for [`CALM_STEPS`] steps.
pub const REST_LINEAR: f64 = 0.002;
/// rad/s.
pub const REST_ANGULAR: f64 = 0.05;
/// Steps.
pub const CALM_STEPS: u32 = 10;
/// Rolling resistance of the stones, as a lever arm, m
/// (`cairn_core::physics::sim::resist_rolling`; 0: none, only the angular
/// damping).
pub const ROLLING_RESISTANCE: f64 = 0.001;
/// A release disturbed the stones that moved more than this, m.
pub const DISTURBED: f64 = 0.005;

/// A stone in the world.
#[derive(Debug, Clone)]
pub(crate) struct Placed {
    pub(crate) handle: String,
    pub(crate) body: RigidBodyHandle,
    pub(crate) collider: ColliderHandle,
}

/// The terrain and the placed stones.
pub struct World {
    pub(crate) ground: HeightMap,
    pub(crate) terrain: ColliderHandle,
    pub(crate) bodies: RigidBodySet,
    pub(crate) colliders: ColliderSet,
    pub(crate) islands: IslandManager,
    pub(crate) broad: BroadPhaseBvh,
    pub(crate) narrow: NarrowPhase,
    pub(crate) joints: ImpulseJointSet,
    pub(crate) multibody: MultibodyJointSet,
    pub(crate) ccd: CCDSolver,
    pub(crate) pipeline: PhysicsPipeline,
    pub(crate) params: IntegrationParameters,
    pub(crate) stones: Vec<Placed>,
    pub(crate) lost: Vec<String>,
    /// The stones' rolling resistance, m ([`ROLLING_RESISTANCE`]).
    pub rolling_resistance: f64,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World").field("stones", &self.stones.len()).field("lost", &self.lost).finish()
    }
}

/// How a release went.
#[derive(Debug, Clone)]
pub struct Release {
    /// Where the stone's mesh frame came to rest; `None` when it fell off
    /// the map.
    pub rest: Option<Isometry3<f64>>,
    /// Stones (other than this one) that moved more than [`DISTURBED`].
    pub disturbed: Vec<String>,
    /// Simulated time, s.
    pub settle_s: f64,
}

impl World {
    /// The terrain alone.
    pub fn new(ground: HeightMap) -> Self {
        let patch = TerrainPatch::from_cells(&ground, 0, ground.nx - 1, 0, ground.ny - 1);
        let mut colliders = ColliderSet::new();
        let terrain = colliders.insert(ColliderBuilder::new(patch.shape.clone()).position(patch.pose).friction(FRICTION).build());
        let params = IntegrationParameters {
            dt: DT,
            num_solver_iterations: 8,
            normalized_prediction_distance: 0.002,
            normalized_allowed_linear_error: 0.0002,
            ..IntegrationParameters::default()
        };
        Self {
            ground,
            terrain,
            bodies: RigidBodySet::new(),
            colliders,
            islands: IslandManager::new(),
            broad: BroadPhaseBvh::new(),
            narrow: NarrowPhase::new(),
            joints: ImpulseJointSet::new(),
            multibody: MultibodyJointSet::new(),
            ccd: CCDSolver::new(),
            pipeline: PhysicsPipeline::new(),
            params,
            stones: Vec::new(),
            lost: Vec::new(),
            rolling_resistance: ROLLING_RESISTANCE,
        }
    }

    /// The true terrain under the stones.
    pub fn ground(&self) -> &HeightMap {
        &self.ground
    }

    /// Stones on the map.
    pub fn stone_count(&self) -> usize {
        self.stones.len()
    }

    /// Handles of stones that fell off the map.
    pub fn lost(&self) -> &[String] {
        &self.lost
    }

    /// Pose of a placed stone's mesh frame.
    pub fn pose(&self, handle: &str) -> Option<Isometry3<f64>> {
        self.stones.iter().find(|s| s.handle == handle).map(|s| *self.bodies[s.body].position())
    }

    /// The pose at which a stone held at `held` first touches the terrain or
    /// a stone when lowered straight down: the gripper lowers until contact,
    /// then opens. Starts 3 cm above `held` so the true shape (not the
    /// estimate the plan was made for) never starts inside something.
    pub fn lower_to_contact(&self, shape: &SharedShape, held: &Isometry3<f64>) -> Isometry3<f64> {
        let lift = 0.03;
        let mut start = *held;
        start.translation.vector.z += lift;
        let down = -Vector3::z();
        let options =
            ShapeCastOptions { max_time_of_impact: 0.5, target_distance: 0.0005, stop_at_penetration: true, compute_impact_geometry_on_penetration: false };
        let mut toi = options.max_time_of_impact;
        for (h, c) in self.colliders.iter() {
            let hit = query::cast_shapes(c.position(), &Vector3::zeros(), c.shape(), &start, &down, &**shape, options);
            if let Ok(Some(hit)) = hit {
                toi = toi.min(hit.time_of_impact);
            } else if h == self.terrain {
                // Off the terrain: fall from where it is held.
                toi = toi.min(lift);
            }
        }
        let mut pose = start;
        pose.translation.vector.z -= toi;
        pose
    }

    /// The collision shape of a true stone: see [`shape`].
    /// Cached by the mesh's content, so the lowering and the release of one
    /// stone decompose it once.
    pub fn shape(mesh: &TriMesh) -> Option<SharedShape> {
        crate::world::shape::cached(mesh)
    }

    /// Handles of the stones on the map.
    pub fn handles(&self) -> Vec<String> {
        self.stones.iter().map(|s| s.handle.clone()).collect()
    }

    fn insert(&mut self, handle: &str, mesh: &TriMesh, density: f64, pose: &Isometry3<f64>) -> bool {
        let Some(shape) = Self::shape(mesh) else { return false };
        self.insert_shape(handle, shape, mesh, density, pose)
    }

    fn insert_shape(&mut self, handle: &str, shape: SharedShape, mesh: &TriMesh, density: f64, pose: &Isometry3<f64>) -> bool {
        // The mesh's own mass properties: the decomposition's parts may
        // overlap, and the hull is larger than the stone.
        let m = mesh.mass_properties(density);
        let props = MassProperties::with_inertia_matrix(m.center_of_mass, m.mass, m.inertia);
        let body = self.bodies.insert(RigidBodyBuilder::dynamic().pose(*pose).angular_damping(0.5).linear_damping(0.05).build());
        let collider = self.colliders.insert_with_parent(
            ColliderBuilder::new(shape).mass_properties(props).friction(FRICTION).build(),
            body,
            &mut self.bodies,
        );
        self.stones.push(Placed { handle: handle.to_string(), body, collider });
        true
    }

    /// Puts a stone back where it was seen at rest (restoring a saved
    /// world), and lets the world settle.
    pub fn insert_at_rest(&mut self, handle: &str, mesh: &TriMesh, density: f64, pose: &Isometry3<f64>) {
        if self.insert(handle, mesh, density, pose) {
            self.settle();
        }
    }

    /// Releases a stone (its mesh in its own frame) at `pose` and steps the
    /// world until every stone rests, or [`MAX_SETTLE_S`].
    pub fn release(&mut self, handle: &str, mesh: &TriMesh, density: f64, pose: &Isometry3<f64>) -> Release {
        let shape = Self::shape(mesh);
        self.release_shape(handle, shape, mesh, density, pose)
    }

    /// [`World::release`] with the stone colliding as its convex hull: for
    /// a stone dropped alone on flat ground (the quarry), where the hull
    /// rests exactly as the mesh does (a body on a plane stands on its
    /// hull) and a decomposition would only cost time.
    pub fn release_as_hull(&mut self, handle: &str, mesh: &TriMesh, density: f64, pose: &Isometry3<f64>) -> Release {
        let shape = SharedShape::convex_hull(&mesh.vertices);
        self.release_shape(handle, shape, mesh, density, pose)
    }

    fn release_shape(&mut self, handle: &str, shape: Option<SharedShape>, mesh: &TriMesh, density: f64, pose: &Isometry3<f64>) -> Release {
        let before = self.positions();
        if !shape.is_some_and(|s| self.insert_shape(handle, s, mesh, density, pose)) {
            return Release { rest: None, disturbed: Vec::new(), settle_s: 0.0 };
        }
        let settle_s = self.settle();
        Release { rest: self.pose(handle), disturbed: self.moved_since(&before, DISTURBED), settle_s }
    }

    /// Where every stone on the map is now (its mesh frame's origin).
    pub(crate) fn positions(&self) -> Vec<(String, Vector3<f64>)> {
        self.stones.iter().map(|s| (s.handle.clone(), *self.bodies[s.body].translation())).collect()
    }

    /// Handles of the stones of `before` ([`World::positions`]) that have
    /// since moved more than `threshold`, m, or left the map.
    pub(crate) fn moved_since(&self, before: &[(String, Vector3<f64>)], threshold: f64) -> Vec<String> {
        before
            .iter()
            .filter(|(h, p)| self.pose(h).is_none_or(|q| (q.translation.vector - p).norm() > threshold))
            .map(|(h, _)| h.clone())
            .collect()
    }

    /// Steps until rest; returns the simulated time. Stones off the map are
    /// removed.
    pub(crate) fn settle(&mut self) -> f64 {
        let mut calm = 0;
        let mut steps = 0u32;
        let max_steps = (MAX_SETTLE_S / DT) as u32;
        while steps < max_steps {
            self.step(&());
            steps += 1;
            self.drop_lost();
            let resting = self.stones.iter().all(|s| {
                let b = &self.bodies[s.body];
                b.is_sleeping() || (b.linvel().norm() < REST_LINEAR && b.angvel().norm() < REST_ANGULAR)
            });
            calm = if resting { calm + 1 } else { 0 };
            if calm >= CALM_STEPS {
                break;
            }
        }
        steps as f64 * DT
    }

    /// One step of [`DT`] under gravity, with `hooks` (the rover's wheels).
    pub(crate) fn step(&mut self, hooks: &dyn PhysicsHooks) {
        let gravity = Vector3::new(0.0, 0.0, -GRAVITY);
        self.pipeline.step(
            &gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad,
            &mut self.narrow,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.joints,
            &mut self.multibody,
            &mut self.ccd,
            hooks,
            &(),
        );
        resist_rolling(&mut self.bodies, &self.narrow, self.stones.iter().map(|p| p.body), self.rolling_resistance);
    }

    /// Takes out the stones that left the map (over its edge or below its
    /// lowest cell).
    pub(crate) fn drop_lost(&mut self) {
        let (x0, y0, x1, y1) = self.ground.bounds();
        let floor = self.ground.heights.iter().copied().fold(f64::INFINITY, f64::min) - 0.05;
        let off: Vec<usize> = (0..self.stones.len())
            .filter(|&i| {
                let p = self.bodies[self.stones[i].body].translation();
                p.x < x0 || p.x > x1 || p.y < y0 || p.y > y1 || p.z < floor
            })
            .collect();
        for i in off.into_iter().rev() {
            let s = self.stones.remove(i);
            self.bodies.remove(s.body, &mut self.islands, &mut self.colliders, &mut self.joints, &mut self.multibody, true);
            self.lost.push(s.handle);
        }
    }

    /// The true surface on the terrain's grid: the terrain, raised to the
    /// top of any stone over a cell's centre.
    pub fn surface(&self) -> HeightMap {
        let mut m = self.ground.clone();
        for s in &self.stones {
            let c = &self.colliders[s.collider];
            let aabb = c.compute_aabb();
            let ix0 = ((aabb.mins.x - m.origin_x) / m.cell).ceil().max(0.0) as usize;
            let iy0 = ((aabb.mins.y - m.origin_y) / m.cell).ceil().max(0.0) as usize;
            let ix1 = (((aabb.maxs.x - m.origin_x) / m.cell).floor().max(-1.0) as i64).min(m.nx as i64 - 1);
            let iy1 = (((aabb.maxs.y - m.origin_y) / m.cell).floor().max(-1.0) as i64).min(m.ny as i64 - 1);
            let top = aabb.maxs.z + 0.01;
            for iy in iy0 as i64..=iy1 {
                for ix in ix0 as i64..=ix1 {
                    let (x, y) = m.cell_center(ix as usize, iy as usize);
                    let ray = Ray::new(Point3::new(x, y, top), -Vector3::z());
                    if let Some(t) = c.shape().cast_ray(c.position(), &ray, 1.0, true) {
                        let i = m.index(ix as usize, iy as usize);
                        m.heights[i] = m.heights[i].max(top - t);
                    }
                }
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_dropped_on_flat_ground_rests_and_shows_in_the_surface() {
        let mut w = World::new(HeightMap::flat(40, 40, 0.01, 0.0));
        let mesh = TriMesh::cuboid(0.02, 0.015, 0.01);
        let shape = SharedShape::convex_hull(&mesh.vertices).unwrap();
        let held = Isometry3::translation(0.2, 0.2, 0.05);
        let pose = w.lower_to_contact(&shape, &held);
        assert!((pose.translation.vector.z - 0.0105).abs() < 1e-3, "{pose:?}");
        let r = w.release("a", &mesh, 2300.0, &pose);
        let rest = r.rest.unwrap();
        assert!((rest.translation.vector - pose.translation.vector).norm() < 2e-3, "{rest:?}");
        let s = w.surface();
        let (ix, iy) = s.cell_of(0.2, 0.2).unwrap();
        assert!((s.at(ix, iy) - 0.02).abs() < 1e-3, "{}", s.at(ix, iy));
        let (fx, fy) = s.cell_of(0.3, 0.3).unwrap();
        assert_eq!(s.at(fx, fy), 0.0);
    }

    #[test]
    fn a_stone_dropped_on_another_disturbs_it_or_rests_on_it() {
        let mut w = World::new(HeightMap::flat(40, 40, 0.01, 0.0));
        let mesh = TriMesh::cuboid(0.02, 0.015, 0.01);
        let shape = SharedShape::convex_hull(&mesh.vertices).unwrap();
        let p = w.lower_to_contact(&shape, &Isometry3::translation(0.2, 0.2, 0.05));
        w.release("a", &mesh, 2300.0, &p);
        // Lowered onto the first: it comes to rest on top of it.
        let q = w.lower_to_contact(&shape, &Isometry3::translation(0.205, 0.2, 0.1));
        assert!((q.translation.vector.z - 0.0305).abs() < 2e-3, "{q:?}");
        let r = w.release("b", &mesh, 2300.0, &q);
        assert!(r.rest.unwrap().translation.vector.z > 0.025);
        assert_eq!(w.stone_count(), 2);
    }

    #[test]
    fn a_stone_off_the_map_is_lost() {
        let mut w = World::new(HeightMap::flat(10, 10, 0.01, 0.0));
        let mesh = TriMesh::cuboid(0.01, 0.01, 0.01);
        let r = w.release("x", &mesh, 2300.0, &Isometry3::translation(0.5, 0.5, 0.05));
        assert!(r.rest.is_none());
        assert_eq!(w.lost(), ["x".to_string()]);
        assert_eq!(w.stone_count(), 0);
    }

    /// A small box lowered into the notch of a U rests on the notch's
    /// floor, lower than it could on the U's hull (the notch's top).
    #[test]
    fn a_box_lowered_into_a_us_notch_rests_lower_than_on_its_hull() {
        let a = 0.02;
        let u = crate::world::shape::tests::u_mesh(a, 0.04);
        let bx = TriMesh::cuboid(0.006, 0.006, 0.005);
        let held = Isometry3::translation(1.5 * a + 0.1, 0.12, 0.1);
        let mut w = World::new(HeightMap::flat(40, 40, 0.01, 0.0));
        w.insert_at_rest("u", &u, 2300.0, &Isometry3::translation(0.1, 0.1, 0.0));
        let pose = w.lower_to_contact(&World::shape(&bx).unwrap(), &held);
        let r = w.release("box", &bx, 2300.0, &pose);
        let rest = r.rest.unwrap().translation.vector.z;
        // The notch's floor is at a, its top (the hull) at 2a; the box's
        // centre rests 5 mm above either. The decomposition's parts reach
        // a few voxels (2.5 mm) into the notch: it is up to 7 mm shallower.
        let floor = a + 0.005;
        assert!(pose.translation.vector.z > floor - 1e-3 && pose.translation.vector.z < floor + 0.007, "{pose:?}");
        assert!(rest > floor - 1e-3 && rest < floor + 0.007, "{rest}");
        // The oracle: on the hull the same box stops at the top.
        let hull = SharedShape::convex_hull(&u.vertices).unwrap();
        let mut h = World::new(HeightMap::flat(40, 40, 0.01, 0.0));
        h.colliders.insert(ColliderBuilder::new(hull).position(Isometry3::translation(0.1, 0.1, 0.0)).build());
        let on_hull = h.lower_to_contact(&World::shape(&bx).unwrap(), &held);
        assert!((on_hull.translation.vector.z - (2.0 * a + 0.005)).abs() < 1e-3, "{on_hull:?}");
        assert!(rest < on_hull.translation.vector.z - 0.01);
    }
}
