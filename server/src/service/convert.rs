//! Conversions between `cairn.v1` messages and the planner's domain types.
//! Each destructures its message, so a new proto field breaks the build
//! here instead of being silently ignored.

use crate::geom::HeightMap;
use crate::model::{ArmModel, FilterParams, MarsParams, Params, PlacementNoise, Pose2D, RobotModel, SearchParams};
use cairn_proto::v1 as pb;

/// The robot model as a message, every field set.
pub fn robot_to_pb(r: &RobotModel) -> pb::RobotModel {
    let RobotModel { length, width, wheel_contacts, ground_clearance, max_pitch, max_roll, max_step_height, mass, max_slope, arm, wheel_radius } = r;
    let ArmModel { mount, min_reach, max_reach, min_height, max_height, max_payload } = arm;
    pb::RobotModel {
        length: *length,
        width: *width,
        wheel_contacts: wheel_contacts.iter().map(|w| pb::Vec2 { x: w.x, y: w.y }).collect(),
        ground_clearance: *ground_clearance,
        max_pitch: *max_pitch,
        max_roll: *max_roll,
        max_step_height: *max_step_height,
        mass: *mass,
        max_slope: Some(*max_slope),
        wheel_radius: Some(*wheel_radius),
        arm: Some(pb::ArmModel {
            mount: Some(pb::Vec3 { x: mount[0], y: mount[1], z: mount[2] }),
            min_reach: *min_reach,
            max_reach: *max_reach,
            min_height: *min_height,
            max_height: *max_height,
            max_payload: *max_payload,
        }),
    }
}

/// A height map as a message.
pub fn height_map_to_pb(m: &HeightMap) -> pb::HeightMap {
    let HeightMap { nx, ny, cell, origin_x, origin_y, heights } = m;
    pb::HeightMap { nx: *nx as u32, ny: *ny as u32, cell: *cell, origin_x: *origin_x, origin_y: *origin_y, heights: heights.clone() }
}

/// A grid of values on a site's grid, as a height-map message.
pub fn grid_to_pb(like: &HeightMap, values: Vec<f64>) -> pb::HeightMap {
    pb::HeightMap { nx: like.nx as u32, ny: like.ny as u32, cell: like.cell, origin_x: like.origin_x, origin_y: like.origin_y, heights: values }
}

/// A planar pose from a message (already validated).
pub fn pose2d(p: &pb::Pose2D) -> Pose2D {
    let pb::Pose2D { x, y, yaw } = *p;
    Pose2D { x, y, yaw }
}

/// A planar pose as a message.
pub fn pose2d_to_pb(p: &Pose2D) -> pb::Pose2D {
    pb::Pose2D { x: p.x, y: p.y, yaw: p.yaw }
}

/// The domain parameters as a message with every field set.
pub fn params_to_pb(p: &Params) -> pb::Parameters {
    let Params { search, filter, mars, noise } = p;
    let SearchParams {
        sim_time_step,
        sim_iters,
        max_faces,
        pose_inits,
        mesh_samples,
        point_stride,
        init_offset,
        solver_iterations,
        settle_linear_speed,
        settle_angular_speed,
        settle_steps,
        friction,
        restitution,
        angular_damping,
        linear_damping,
        threads,
    } = search;
    let FilterParams { keep_kinematics, keep_distance, keep_functionality, keep_mars, size_threshold, dyn_samples, dyn_tolerance } = filter;
    let MarsParams { corridor_margin, packing_density, mean_stone_volume, gap_tolerance, rise_tolerance } = mars;
    let PlacementNoise { position_sigma, height_sigma, orientation_sigma } = noise;
    pb::Parameters {
        search: Some(pb::SearchParameters {
            sim_time_step: Some(*sim_time_step),
            sim_iters: Some(*sim_iters),
            max_faces: Some(*max_faces),
            pose_inits: Some(*pose_inits),
            mesh_samples: Some(*mesh_samples),
            point_stride: Some(*point_stride),
            init_offset: Some(*init_offset),
            solver_iterations: Some(*solver_iterations),
            settle_linear_speed: Some(*settle_linear_speed),
            settle_angular_speed: Some(*settle_angular_speed),
            settle_steps: Some(*settle_steps),
            friction: Some(*friction),
            restitution: Some(*restitution),
            angular_damping: Some(*angular_damping),
            linear_damping: Some(*linear_damping),
            threads: Some(*threads),
        }),
        filter: Some(pb::FilterParameters {
            keep_kinematics: Some(*keep_kinematics),
            keep_distance: Some(*keep_distance),
            keep_functionality: Some(*keep_functionality),
            keep_mars: Some(*keep_mars),
            size_threshold: Some(*size_threshold),
            dyn_samples: Some(*dyn_samples),
            dyn_tolerance: Some(*dyn_tolerance),
        }),
        mars: Some(pb::MarsParameters {
            corridor_margin: Some(*corridor_margin),
            packing_density: Some(*packing_density),
            mean_stone_volume: *mean_stone_volume,
            gap_tolerance: Some(*gap_tolerance),
            rise_tolerance: Some(*rise_tolerance),
        }),
        noise: Some(pb::PlacementNoise {
            position_sigma: Some(*position_sigma),
            height_sigma: Some(*height_sigma),
            orientation_sigma: Some(*orientation_sigma),
        }),
    }
}

/// A site's stored parameters, resolved over Cairn's defaults.
pub fn site_params(site: &pb::Site) -> Params {
    apply_overrides(&Params::default(), site.parameters.as_ref().unwrap_or(&pb::Parameters::default()))
}

/// Domain parameters: each field from `over` where set, else from `base`.
pub fn apply_overrides(base: &Params, over: &pb::Parameters) -> Params {
    let pb::Parameters { search, filter, mars, noise } = over;
    let mut p = base.clone();
    if let Some(s) = search {
        let pb::SearchParameters {
            sim_time_step,
            sim_iters,
            max_faces,
            pose_inits,
            mesh_samples,
            point_stride,
            init_offset,
            solver_iterations,
            settle_linear_speed,
            settle_angular_speed,
            settle_steps,
            friction,
            restitution,
            angular_damping,
            linear_damping,
            threads,
        } = s;
        let t = &mut p.search;
        t.sim_time_step = sim_time_step.unwrap_or(t.sim_time_step);
        t.sim_iters = sim_iters.unwrap_or(t.sim_iters);
        t.max_faces = max_faces.unwrap_or(t.max_faces);
        t.pose_inits = pose_inits.unwrap_or(t.pose_inits);
        t.mesh_samples = mesh_samples.unwrap_or(t.mesh_samples);
        t.point_stride = point_stride.unwrap_or(t.point_stride);
        t.init_offset = init_offset.unwrap_or(t.init_offset);
        t.solver_iterations = solver_iterations.unwrap_or(t.solver_iterations);
        t.settle_linear_speed = settle_linear_speed.unwrap_or(t.settle_linear_speed);
        t.settle_angular_speed = settle_angular_speed.unwrap_or(t.settle_angular_speed);
        t.settle_steps = settle_steps.unwrap_or(t.settle_steps);
        t.friction = friction.unwrap_or(t.friction);
        t.restitution = restitution.unwrap_or(t.restitution);
        t.angular_damping = angular_damping.unwrap_or(t.angular_damping);
        t.linear_damping = linear_damping.unwrap_or(t.linear_damping);
        t.threads = threads.unwrap_or(t.threads);
    }
    if let Some(f) = filter {
        let pb::FilterParameters { keep_kinematics, keep_distance, keep_functionality, keep_mars, size_threshold, dyn_samples, dyn_tolerance } = f;
        let t = &mut p.filter;
        t.keep_kinematics = keep_kinematics.unwrap_or(t.keep_kinematics);
        t.keep_distance = keep_distance.unwrap_or(t.keep_distance);
        t.keep_functionality = keep_functionality.unwrap_or(t.keep_functionality);
        t.keep_mars = keep_mars.unwrap_or(t.keep_mars);
        t.size_threshold = size_threshold.unwrap_or(t.size_threshold);
        t.dyn_samples = dyn_samples.unwrap_or(t.dyn_samples);
        t.dyn_tolerance = dyn_tolerance.unwrap_or(t.dyn_tolerance);
    }
    if let Some(m) = mars {
        let pb::MarsParameters { corridor_margin, packing_density, mean_stone_volume, gap_tolerance, rise_tolerance } = m;
        let t = &mut p.mars;
        t.corridor_margin = corridor_margin.unwrap_or(t.corridor_margin);
        t.packing_density = packing_density.unwrap_or(t.packing_density);
        t.mean_stone_volume = mean_stone_volume.or(t.mean_stone_volume);
        t.gap_tolerance = gap_tolerance.unwrap_or(t.gap_tolerance);
        t.rise_tolerance = rise_tolerance.unwrap_or(t.rise_tolerance);
    }
    if let Some(n) = noise {
        let pb::PlacementNoise { position_sigma, height_sigma, orientation_sigma } = n;
        let t = &mut p.noise;
        t.position_sigma = position_sigma.unwrap_or(t.position_sigma);
        t.height_sigma = height_sigma.unwrap_or(t.height_sigma);
        t.orientation_sigma = orientation_sigma.unwrap_or(t.orientation_sigma);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolved_parameters_round_trip() {
        let d = Params::default();
        assert_eq!(apply_overrides(&Params::default(), &params_to_pb(&d)), d);
        let mut changed = d.clone();
        changed.search.sim_iters = 42;
        changed.mars.mean_stone_volume = Some(1e-5);
        assert_eq!(apply_overrides(&Params::default(), &params_to_pb(&changed)), changed);
    }

    #[test]
    fn unset_override_fields_keep_the_base() {
        let over = pb::Parameters {
            search: Some(pb::SearchParameters { pose_inits: Some(5), ..Default::default() }),
            ..Default::default()
        };
        let p = apply_overrides(&Params::default(), &over);
        assert_eq!(p.search.pose_inits, 5);
        assert_eq!(p.search.sim_iters, SearchParams::default().sim_iters);
        assert_eq!(p.filter, FilterParams::default());
    }
}
