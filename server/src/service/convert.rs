//! The planner core's answers as `cairn.v1` messages. Each destructures
//! its domain value, so a new field on either side is seen here. (The
//! plain geometry conversions are `cairn_proto::domain`'s; the parameters
//! are `super::params`'.)

use cairn_core::search::placed::LeftInMap;
use super::params;
use cairn_core::filter::learn::{self, Deviation};
use cairn_core::geom::HeightMap;
use cairn_core::nav::NavResult;
use cairn_core::params::{Params, PlacementNoise};
use cairn_core::planner::{AttemptOutcome, Deposition, FilterCounts, Gap, PhaseTimings, SiteState, StoneAttempt};
use cairn_core::search::{CandidateRecord, CandidateStage, RankedPose, SearchCounts, ValidPose};
use cairn_core::stone::{CollisionKind, Morphology, StoneModel};
use cairn_proto::domain::pose_to_pb;
use cairn_proto::v1 as pb;

/// A grid of values on a site's grid, as a height-map message.
pub fn grid_to_pb(like: &HeightMap, values: Vec<f64>) -> pb::HeightMap {
    pb::HeightMap { nx: like.nx as u32, ny: like.ny as u32, cell: like.cell, origin_x: like.origin_x, origin_y: like.origin_y, heights: values }
}

/// A stone message from a reconstructed stone model (meshes in the body
/// frame, origin at the centre of mass); id, time and `placed` are the
/// store's.
pub fn stone_to_pb(site_id: &str, name: &str, density: f64, source: pb::StoneSource, m: &StoneModel) -> pb::Stone {
    let StoneModel { seed_mesh, samples, props, extents, collision, concavity: _, hull_fallback, notes, morphology } = m;
    let Morphology {
        elongation,
        riley_sphericity,
        wadell_roundness,
        true_sphericity,
        zingg_intermediate_long,
        zingg_short_intermediate,
        inscribed_diameter,
        circumscribed_diameter,
        corner_radius,
    } = *morphology;
    pb::Stone {
        id: String::new(),
        site_id: site_id.to_string(),
        name: name.to_string(),
        source: source as i32,
        density,
        volume: props.volume,
        mass: props.mass,
        center_of_mass: Some(props.center_of_mass.coords.into()),
        extents: Some((*extents).into()),
        inertia: props.inertia.transpose().iter().copied().collect(),
        mesh: Some(seed_mesh.into()),
        samples: samples.iter().map(pb::Mesh::from).collect(),
        morphology: Some(pb::Morphology {
            elongation,
            riley_sphericity,
            wadell_roundness,
            true_sphericity,
            zingg_intermediate_long,
            zingg_short_intermediate,
            inscribed_diameter,
            circumscribed_diameter,
            corner_radius,
        }),
        collision: match collision {
            CollisionKind::ConvexHull => pb::CollisionKind::ConvexHull,
            CollisionKind::ConvexDecomposition => pb::CollisionKind::ConvexDecomposition,
        } as i32,
        hull_fallback: *hull_fallback,
        notes: notes.clone(),
        created_at_unix_ms: 0,
        created_by: String::new(),
        placed: false,
    }
}

/// The MARS gap of a site state as a message.
pub fn gap_to_pb(st: &SiteState, g: &Gap) -> pb::MarsGap {
    let Gap { selection: s, mean_stone_volume, stone_lower_bound, empty, elapsed_ms } = g;
    pb::MarsGap {
        site_id: st.site_id.clone(),
        structure_version: st.version,
        target: Some(pb::Vec2 { x: s.target.0, y: s.target.1 }),
        target_cell: s.target_cell as u32,
        corridor: Some(pb::Corridor {
            centerline: s.corridor.centerline.iter().map(|&(x, y)| pb::Vec2 { x, y }).collect(),
            half_width: s.corridor.half_width,
            cells: s.corridor.cells.clone(),
        }),
        mars: Some(grid_to_pb(&st.map, s.u.clone())),
        gap: Some(grid_to_pb(&st.map, s.gap.clone())),
        gap_volume: s.gap_volume,
        stone_lower_bound: *stone_lower_bound,
        mean_stone_volume: *mean_stone_volume,
        packing_density: st.params.mars.packing_density,
        slope: st.robot.max_slope,
        empty: *empty,
        targets_evaluated: s.evaluated as u32,
        targets_pruned: s.pruned as u32,
        elapsed_ms: *elapsed_ms,
        parameters: params::to_pb(&st.params).mars,
    }
}

/// A navigability answer as a message.
pub fn navigability_to_pb(st: &SiteState, r: &NavResult, elapsed_ms: f64) -> pb::Navigability {
    let NavResult { reachable, path, length, reason, highest_step, blocked_at, navigable_poses, checked_poses: _, lattice_poses, headings, expanded: _ } = r;
    pb::Navigability {
        site_id: st.site_id.clone(),
        structure_version: st.version,
        reachable: *reachable,
        path: Some(pb::Path { poses: path.iter().map(pb::Pose2D::from).collect(), length: *length }),
        reason: reason.clone(),
        highest_step: *highest_step,
        blocked_at: Some(pb::Vec2 { x: blocked_at.0, y: blocked_at.1 }),
        navigable_poses: *navigable_poses as u32,
        lattice_poses: *lattice_poses as u32,
        elapsed_ms,
        headings: *headings as u32,
    }
}

fn ranked_pose_to_pb(p: &RankedPose) -> pb::RankedPose {
    let RankedPose { rank, pose, score, success_probability, valid_samples, samples, mean_error, mean_rotation_error, drive_path } = p;
    let ValidPose {
        index: _,
        sample_point,
        point_index: _,
        init_index,
        mesh_sample,
        position,
        rotation,
        mars_clearance,
        distance_to_target,
        distance_to_centerline,
        release_position,
        release_rotation,
        stand,
    } = pose;
    pb::RankedPose {
        rank: *rank,
        rest_pose: Some(pose_to_pb(position, rotation)),
        score: *score,
        success_probability: *success_probability,
        mean_error: Some((*mean_error).into()),
        mars_clearance: *mars_clearance,
        distance_to_target: *distance_to_target,
        distance_to_centerline: *distance_to_centerline,
        stand_pose: stand.as_ref().map(|s| pb::Pose2D::from(&s.pose)),
        sample_point: Some(pb::Vec2 { x: sample_point.0, y: sample_point.1 }),
        init_index: *init_index,
        mesh_sample: *mesh_sample,
        mean_rotation_error: *mean_rotation_error,
        release_pose: Some(pose_to_pb(release_position, release_rotation)),
        drive_length: stand.map_or(0.0, |s| s.drive_length),
        drive_path: Some(pb::Path { poses: drive_path.iter().map(pb::Pose2D::from).collect(), length: stand.map_or(0.0, |s| s.drive_length) }),
        valid_samples: *valid_samples,
        samples: *samples,
    }
}

fn search_counts_to_pb(c: &SearchCounts) -> pb::SearchCounts {
    let SearchCounts {
        sample_points,
        candidates,
        settled,
        valid,
        rejected_above_mars,
        rejected_outside_corridor,
        rejected_off_map,
        rejected_unsettled,
        rejected_fell_through,
        rejected_no_contact,
        rejected_left_patch,
        rejected_moved_stone,
        physics_steps,
    } = *c;
    pb::SearchCounts {
        sample_points,
        candidates,
        settled,
        valid,
        rejected_above_mars,
        rejected_outside_corridor,
        rejected_off_map,
        rejected_unsettled,
        rejected_fell_through,
        rejected_no_contact,
        rejected_left_patch,
        rejected_moved_stone,
        physics_steps,
    }
}

fn filter_counts_to_pb(c: &FilterCounts) -> pb::FilterCounts {
    let FilterCounts { settle_drop, settle_drop_waived, input, after_kinematics, after_distance, after_functionality, after_mars, after_dynamics, dyn_simulations, dyn_in_the_way, dyn_moved_stone, fine_tried, after_fine, fine_simulations, dyn_raced_out, kinematics, reachable_poses, cut_off_reach } = *c;
    pb::FilterCounts {
        input,
        after_kinematics,
        after_distance,
        after_functionality,
        after_mars,
        after_dynamics,
        dyn_simulations,
        dyn_in_the_way,
        dyn_moved_stone,
        fine_tried,
        after_fine,
        fine_simulations,
        kinematics_no_approach: kinematics.approach,
        kinematics_unreachable: kinematics.unreached,
        kinematics_drive_over_stone: kinematics.over_stone,
        kinematics_out_of_reach: kinematics.arm,
        kinematics_cut: kinematics.cut,
        kinematics_reachable_poses: reachable_poses,
        cut_off_reach,
        dyn_raced_out,
        settle_drop,
        settle_drop_waived,
    }
}

fn timings_to_pb(t: &PhaseTimings) -> pb::PhaseTimings {
    let PhaseTimings { mars_ms, placed_ms, reach_ms, search_ms, kinematics_ms, distance_ms, functionality_ms, mars_filter_ms, dynamics_ms, fine_ms, access_ms, total_ms } = *t;
    pb::PhaseTimings { mars_ms, placed_ms, reach_ms, search_ms, kinematics_ms, distance_ms, functionality_ms, mars_filter_ms, dynamics_ms, fine_ms, access_ms, total_ms }
}

fn attempt_to_pb(a: &StoneAttempt) -> pb::StoneAttempt {
    let StoneAttempt { stone_id, outcome } = a;
    let (search, filter, outcome) = match outcome {
        AttemptOutcome::OverPayload { mass, payload } => {
            (None, None, format!("{:.0} g is over the arm's {:.0} g payload", mass * 1e3, payload * 1e3))
        }
        AttemptOutcome::Searched { search, filter, found } => (
            Some(search_counts_to_pb(search)),
            Some(filter_counts_to_pb(filter)),
            if *found { String::new() } else { "no valid deposition pose".into() },
        ),
    };
    pb::StoneAttempt { stone_id: stone_id.clone(), search, filter, outcome }
}

fn vec3_to_pb(v: &nalgebra::Vector3<f64>) -> pb::Vec3 {
    pb::Vec3 { x: v.x, y: v.y, z: v.z }
}

fn candidate_to_pb(c: &CandidateRecord) -> pb::Candidate {
    use pb::CandidateStage as S;
    let (stage, rank) = match c.stage {
        CandidateStage::NoContact => (S::NoContact, 0),
        CandidateStage::OffMap => (S::OffMap, 0),
        CandidateStage::FellThrough => (S::FellThrough, 0),
        CandidateStage::LeftPatch => (S::LeftPatch, 0),
        CandidateStage::Unsettled => (S::Unsettled, 0),
        CandidateStage::OutsideCorridor => (S::OutsideCorridor, 0),
        CandidateStage::AboveMars => (S::AboveMars, 0),
        CandidateStage::MovedStone => (S::MovedStone, 0),
        CandidateStage::CutOffReach => (S::CutOffReach, 0),
        CandidateStage::SettleDrop => (S::SettleDrop, 0),
        CandidateStage::Filtered(1) => (S::Filter1, 0),
        CandidateStage::Filtered(2) => (S::Filter2, 0),
        CandidateStage::Filtered(3) => (S::Filter3, 0),
        CandidateStage::Filtered(4) => (S::Filter4, 0),
        CandidateStage::Filtered(_) => (S::Filter5, 0),
        CandidateStage::Ranked(r) => (S::Ranked, r),
    };
    pb::Candidate {
        sample_point: Some(vec3_to_pb(&c.sample_point)),
        init_index: c.init_index,
        mesh_sample: c.mesh_sample,
        stage: stage as i32,
        rank,
        physics_steps: c.steps,
        rest_position: c.rest_position.as_ref().map(vec3_to_pb),
    }
}

/// EstimatePlacementNoise's answer from a site's `reports` and their
/// `deviations`, the site's fixed noise `noise`.
pub fn noise_estimate_to_pb(site_id: &str, reports: u32, deviations: &[Deviation], noise: &PlacementNoise) -> pb::PlacementNoiseEstimate {
    let base = pb::PlacementNoiseEstimate {
        site_id: site_id.into(),
        reports,
        observed: deviations.len() as u32,
        learn_min_reports: noise.learn_min_reports,
        used_by_plans: learn::plans_learn(noise, deviations.len()),
        ..Default::default()
    };
    match learn::estimate(deviations) {
        None => base,
        Some(e) => pb::PlacementNoiseEstimate {
            outliers: Some(e.outliers as u32),
            yaw_outliers: Some(e.yaw_outliers as u32),
            bias: Some(pb::Vec2 { x: e.bias.0, y: e.bias.1 }),
            horizontal_sigma: Some(e.horizontal_sigma),
            yaw_bias: Some(e.yaw_bias),
            yaw_sigma: Some(e.yaw_sigma),
            learned: params::to_pb(&Params { noise: learn::learned_noise(noise, &e), ..Params::default() }).noise,
            ..base
        },
    }
}

/// How many of the site's placed stones the plan left in the map for one
/// of `why`.
fn placed_left(d: &Deposition, why: &[LeftInMap]) -> u32 {
    d.placed.as_ref().map_or(0, |w| w.left_in_map.iter().filter(|(_, w)| why.contains(w)).count() as u32)
}

/// A deposition plan as a message (id and time are the store's), with its
/// candidates when `include_candidates`.
pub fn plan_to_pb(st: &SiteState, d: &Deposition, seed: u64, include_candidates: bool) -> pb::DepositionPlan {
    let Deposition { stone_id, plan, attempts, gap, timings, threads, robot_pose, placed } = d;
    let sel = &gap.selection;
    pb::DepositionPlan {
        id: String::new(),
        site_id: st.site_id.clone(),
        structure_version: st.version,
        stone_id: stone_id.clone().unwrap_or_default(),
        poses: plan.as_ref().map(|o| o.poses.iter().map(ranked_pose_to_pb).collect()).unwrap_or_default(),
        search: plan.as_ref().map(|o| search_counts_to_pb(&o.search)),
        filter: plan.as_ref().map(|o| filter_counts_to_pb(&o.filter)),
        timings: Some(timings_to_pb(timings)),
        seed,
        parameters: Some(params::to_pb(&st.params)),
        attempts: attempts.iter().map(attempt_to_pb).collect(),
        target: Some(pb::Vec2 { x: sel.target.0, y: sel.target.1 }),
        gap_volume: sel.gap_volume,
        created_at_unix_ms: 0,
        created_by: String::new(),
        threads: *threads as u32,
        robot_pose: Some(pb::Pose2D::from(robot_pose)),
        candidates: match plan {
            Some(o) if include_candidates => o.candidates.iter().map(candidate_to_pb).collect(),
            _ => Vec::new(),
        },
        // Set by the service, which learned the noise (or did not).
        noise_learned_from: 0,
        placed_bodies: placed.as_ref().map_or(0, |w| w.stones.len() as u32),
        placed_not_seen: placed_left(d, &[LeftInMap::NotSeen, LeftInMap::OffMap]),
        placed_covered: placed_left(d, &[LeftInMap::Covered]),
        placed_unstable: placed_left(d, &[LeftInMap::Unstable]),
    }
}
