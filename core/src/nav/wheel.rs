//! The wheel surface: what a wheel of a radius rolls on.

use std::borrow::Cow;

use crate::geom::HeightMap;
use crate::model::RobotModel;

/// The surface a wheel of `radius` metres touches as it rolls over `h`:
/// `w(x) = max over |d| <= radius of h(x + d) + sqrt(radius^2 - |d|^2) - radius`,
/// the height map dilated by a sphere cap, on the same grid. `w >= h`;
/// where `h` is flat for a radius around a cell, `w = h` there; a slot
/// narrower than the wheel is bridged, and an edge becomes an arc. With a
/// robot's `wheel_radius > 0`, [`super::find_path`] and [`super::pose_check`] run on this
/// surface: the wheels' contacts and steps, and (conservatively: the body
/// then sees rounded edges a little higher than they are) the clearance.
/// A radius of 0 (or less, or NaN) returns `h` unchanged.
pub fn wheel_surface(h: &HeightMap, radius: f64) -> HeightMap {
    if radius.is_nan() || radius <= 0.0 || h.is_empty() {
        return h.clone();
    }
    let n = (radius / h.cell).floor() as i64;
    let mut cap = Vec::new();
    for dy in -n..=n {
        for dx in -n..=n {
            let d = (dx as f64).hypot(dy as f64) * h.cell;
            if d <= radius {
                cap.push((dx, dy, (radius * radius - d * d).sqrt() - radius));
            }
        }
    }
    let mut w = h.clone();
    for iy in 0..h.ny as i64 {
        for ix in 0..h.nx as i64 {
            let mut m = f64::NEG_INFINITY;
            for &(dx, dy, lift) in &cap {
                let (jx, jy) = (ix + dx, iy + dy);
                if jx >= 0 && jy >= 0 && (jx as usize) < h.nx && (jy as usize) < h.ny {
                    m = m.max(h.at(jx as usize, jy as usize) + lift);
                }
            }
            w.heights[iy as usize * h.nx + ix as usize] = m;
        }
    }
    w
}

/// The surface the robot's wheels roll on: `h` itself for point contacts,
/// else the wheel surface ([`wheel_surface`]). Every navigability
/// search runs on it.
pub fn nav_surface<'a>(h: &'a HeightMap, robot: &RobotModel) -> Cow<'a, HeightMap> {
    if robot.wheel_radius > 0.0 { Cow::Owned(wheel_surface(h, robot.wheel_radius)) } else { Cow::Borrowed(h) }
}
