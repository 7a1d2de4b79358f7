//! Conversions from the planner core's domain types to `cairn.v1`
//! messages, and back for messages that are already valid (feature
//! `domain`). The server and the simulated world both need them; the
//! validating conversions of requests, which name the field at fault,
//! are the server's.

use crate::v1 as pb;
use cairn_core::geom::{HeightMap, TriMesh};
use cairn_core::model::{ArmModel, Pose2D, RobotModel, Wrist};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

impl From<&HeightMap> for pb::HeightMap {
    fn from(m: &HeightMap) -> Self {
        let HeightMap { nx, ny, cell, origin_x, origin_y, heights } = m;
        pb::HeightMap { nx: *nx as u32, ny: *ny as u32, cell: *cell, origin_x: *origin_x, origin_y: *origin_y, heights: heights.clone() }
    }
}

impl From<&RobotModel> for pb::RobotModel {
    /// Every field set, so a stored robot reads back exactly.
    fn from(r: &RobotModel) -> Self {
        let RobotModel { length, width, wheel_contacts, ground_clearance, max_pitch, max_roll, max_step_height, mass, max_slope, arm, wheel_radius, wrist } = r;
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
            wrist: pb::Wrist::from(*wrist) as i32,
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
}

impl From<Wrist> for pb::Wrist {
    fn from(w: Wrist) -> Self {
        match w {
            Wrist::YawOnly => pb::Wrist::YawOnly,
            Wrist::Free => pb::Wrist::Free,
        }
    }
}

impl From<&Pose2D> for pb::Pose2D {
    fn from(p: &Pose2D) -> Self {
        let Pose2D { x, y, yaw } = *p;
        pb::Pose2D { x, y, yaw }
    }
}

impl From<&pb::Pose2D> for Pose2D {
    fn from(p: &pb::Pose2D) -> Self {
        let pb::Pose2D { x, y, yaw } = *p;
        Pose2D { x, y, yaw }
    }
}

impl From<&TriMesh> for pb::Mesh {
    fn from(m: &TriMesh) -> Self {
        pb::Mesh { vertices: m.flat_vertices(), triangles: m.flat_triangles() }
    }
}

impl From<Vector3<f64>> for pb::Vec3 {
    fn from(v: Vector3<f64>) -> Self {
        pb::Vec3 { x: v.x, y: v.y, z: v.z }
    }
}

/// A stone pose (position and orientation of the body frame) as a message.
pub fn pose_to_pb(position: &Vector3<f64>, rotation: &UnitQuaternion<f64>) -> pb::Pose {
    let q = rotation.coords;
    pb::Pose { position: Some((*position).into()), orientation: Some(pb::Quaternion { x: q.x, y: q.y, z: q.z, w: q.w }) }
}

/// An isometry as a message pose.
pub fn isometry_to_pb(p: &Isometry3<f64>) -> pb::Pose {
    pose_to_pb(&p.translation.vector, &p.rotation)
}

/// A message pose as an isometry: a missing position is the origin, a
/// missing orientation the identity; the quaternion is normalised.
pub fn isometry_from_pb(p: &pb::Pose) -> Isometry3<f64> {
    let t = p.position.unwrap_or_default();
    let q = p.orientation.unwrap_or(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 });
    Isometry3::from_parts(Translation3::new(t.x, t.y, t.z), UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_and_grids_round_trip() {
        let iso = Isometry3::from_parts(Translation3::new(0.1, -0.2, 0.3), UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1));
        let back = isometry_from_pb(&isometry_to_pb(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
        let p = Pose2D { x: 1.0, y: 2.0, yaw: 0.5 };
        assert_eq!(Pose2D::from(&pb::Pose2D::from(&p)), p);
        let m = HeightMap::flat(3, 2, 0.5, 0.25);
        let msg = pb::HeightMap::from(&m);
        assert_eq!((msg.nx, msg.ny, msg.heights.len()), (3, 2, 6));
        let r = pb::RobotModel::from(&RobotModel::default());
        assert_eq!(r.wheel_contacts.len(), 4);
        assert!(r.arm.is_some() && r.max_slope.is_some() && r.wheel_radius.is_some());
    }
}
