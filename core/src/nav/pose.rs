//! Whether the robot can stand at a planar pose (x, y, yaw) on a height map.
//!
//! The model (DESIGN.md "Navigability"):
//! - Wheels are point contacts on the bilinear terrain
//!   ([`HeightMap::sample`]) at the robot model's wheel contact points.
//! - The body plane is the least-squares plane `z = a + b px + c py`
//!   through the wheel contact heights, in the robot frame (px forward, py
//!   left). This models a suspended chassis, like the paper's rover (III-D),
//!   that averages its wheels; a rigid chassis would rest on three of four
//!   wheels instead (the plane through the three supports whose plane has
//!   the fourth below it), which tilts more on twisted ground. With the
//!   usual symmetric four wheels the fit is the mean of the two diagonals'
//!   planes. At least three non-collinear wheels are needed.
//! - Pitch is the angle of the body's forward axis above the horizontal,
//!   `atan(b)`; roll the angle of its left axis, `asin(c / (|n| sqrt(1 +
//!   b^2)))` with `n = (-b, -c, 1)`. Both must be within the model's limits.
//! - The body's underside is the plane raised by the ground clearance over
//!   the whole footprint (length x width, centred on the pose); it must stay
//!   on or above the terrain. It is checked at every cell centre inside the
//!   footprint and at points every cell along the footprint's border.
//!   Between cell centres the terrain is bilinear, and a bilinear function
//!   minus a plane is harmonic, so its extremes lie on grid lines or on the
//!   border: the check is exact but for the border sampling.
//! - The footprint must lie on the map.

use std::fmt;

use nalgebra::{Matrix3, Vector3};

use crate::geom::HeightMap;
use crate::model::{Pose2D, RobotModel};

/// Why a pose is not navigable.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseFailure {
    /// Part of the footprint lies off the map.
    OffMap,
    /// Fewer than three wheels, or all on one line: no plane to rest on.
    DegenerateWheels,
    /// |pitch| over the limit, rad.
    Pitch {
        /// rad, positive nose up.
        pitch: f64,
        /// rad.
        max: f64,
    },
    /// |roll| over the limit, rad.
    Roll {
        /// rad, positive left side up.
        roll: f64,
        /// rad.
        max: f64,
    },
    /// The underside touches the terrain: the most negative clearance, m,
    /// and where (world x, y).
    Clearance {
        /// m, negative.
        clearance: f64,
        /// World metres.
        at: (f64, f64),
    },
}

impl fmt::Display for PoseFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::OffMap => write!(f, "the footprint leaves the map"),
            Self::DegenerateWheels => write!(f, "the wheel contacts do not span a plane"),
            Self::Pitch { pitch, max } => write!(f, "pitch {:.1} deg exceeds max pitch {:.1} deg", pitch.to_degrees(), max.to_degrees()),
            Self::Roll { roll, max } => write!(f, "roll {:.1} deg exceeds max roll {:.1} deg", roll.to_degrees(), max.to_degrees()),
            Self::Clearance { clearance, at } => {
                write!(f, "the body touches the terrain ({:.3} m into it) at ({:.3}, {:.3})", -clearance, at.0, at.1)
            }
        }
    }
}

/// The outcome of [`pose_check`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoseCheck {
    /// True when the robot can stand there.
    pub navigable: bool,
    /// Height of the body plane under the robot's centre, m (the ground
    /// level the robot stands at).
    pub z: f64,
    /// rad, positive nose up.
    pub pitch: f64,
    /// rad, positive left side up.
    pub roll: f64,
    /// Least distance from the underside down to the terrain over the
    /// footprint, m; negative when the body touches.
    pub min_clearance: f64,
    /// The first failed condition (off map, wheels, pitch, roll, clearance
    /// in that order), `None` when navigable.
    pub reason: Option<PoseFailure>,
}

/// A robot model prepared for many pose checks: the plane-fit weights
/// (which depend only on the wheel layout) and the footprint's border
/// points.
#[derive(Debug, Clone)]
pub struct PoseChecker {
    robot: RobotModel,
    /// Rows map the wheel heights to (a, b, c); `None` when degenerate.
    fit: Option<Vec<[f64; 3]>>,
    /// Border sample points in the robot frame, for a given cell size.
    border: Vec<(f64, f64)>,
    cell: f64,
    /// How far the footprint may reach past the map's edge
    /// ([`Self::with_edge_slack`]), m.
    edge_slack: f64,
}

impl PoseChecker {
    /// Prepares `robot` for maps with cells of `cell` metres.
    pub fn new(robot: &RobotModel, cell: f64) -> Self {
        let w = &robot.wheel_contacts;
        let mut m = Matrix3::zeros();
        for p in w {
            let v = Vector3::new(1.0, p.x, p.y);
            m += v * v.transpose();
        }
        // Collinear wheels make the normal matrix singular; the determinant
        // is scaled by the wheel spread to make the test unit-free.
        let spread: f64 = w.iter().map(|p| p.x * p.x + p.y * p.y).sum::<f64>().max(1e-30);
        let fit = if w.len() >= 3 && m.determinant().abs() > 1e-9 * spread * spread * w.len() as f64 {
            m.try_inverse().map(|inv| {
                w.iter()
                    .map(|p| {
                        let r = inv * Vector3::new(1.0, p.x, p.y);
                        [r[0], r[1], r[2]]
                    })
                    .collect()
            })
        } else {
            None
        };
        let (hl, hw) = (robot.length * 0.5, robot.width * 0.5);
        let step = cell.max(1e-6);
        let mut border = Vec::new();
        let nl = (robot.length / step).ceil().max(1.0) as usize;
        let nw = (robot.width / step).ceil().max(1.0) as usize;
        for i in 0..=nl {
            let px = -hl + robot.length * i as f64 / nl as f64;
            border.push((px, -hw));
            border.push((px, hw));
        }
        for j in 1..nw {
            let py = -hw + robot.width * j as f64 / nw as f64;
            border.push((-hl, py));
            border.push((hl, py));
        }
        Self { robot: robot.clone(), fit, border, cell, edge_slack: 0.0 }
    }

    /// The same checker with the footprint allowed `slack` metres past the
    /// map's edge on every side (the wheels never): for a footprint grown
    /// by a margin ([`RobotModel::with_footprint_margin`]), whose margin
    /// keeps the body from things on the map that may shift towards it.
    /// Past the edge nothing is mapped to shift, so the margin may hang
    /// over it while the robot's own footprint stays on the map. Under the
    /// overhang the clearance is checked against the edge's heights (the
    /// map's samples clamp there). A negative or NaN slack counts as none.
    pub fn with_edge_slack(mut self, slack: f64) -> Self {
        self.edge_slack = if slack > 0.0 { slack } else { 0.0 };
        self
    }

    /// The robot this checker was built for.
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// World position of a robot-frame point at `pose`.
    #[inline]
    pub fn to_world(pose: &Pose2D, px: f64, py: f64) -> (f64, f64) {
        let (s, c) = pose.yaw.sin_cos();
        (pose.x + c * px - s * py, pose.y + s * px + c * py)
    }

    /// The check; see the module docs. `h.cell` should equal the cell the
    /// checker was built for (the border spacing follows it).
    pub fn check(&self, h: &HeightMap, pose: &Pose2D) -> PoseCheck {
        debug_assert!((h.cell - self.cell).abs() <= 1e-12 * self.cell.max(1.0));
        let fail = |reason| PoseCheck { navigable: false, z: f64::NAN, pitch: f64::NAN, roll: f64::NAN, min_clearance: f64::NAN, reason: Some(reason) };
        if !self.on_map(h, pose) {
            return fail(PoseFailure::OffMap);
        }
        let (a, b, c, pitch, roll) = match self.attitude(h, pose) {
            Ok(t) => t,
            Err(e) => return fail(e),
        };
        let (min_clearance, at) = self.min_clearance(h, pose, (a, b, c));
        let reason = if let Err(e) = self.attitude_ok(pitch, roll) {
            Some(e)
        } else if min_clearance < -1e-12 {
            Some(PoseFailure::Clearance { clearance: min_clearance, at })
        } else {
            None
        };
        PoseCheck { navigable: reason.is_none(), z: a, pitch, roll, min_clearance, reason }
    }

    /// True when the footprint's corners (less the edge slack,
    /// [`Self::with_edge_slack`]) and the wheels lie on the map.
    pub fn on_map(&self, h: &HeightMap, pose: &Pose2D) -> bool {
        let r = &self.robot;
        let (hl, hw) = ((r.length * 0.5 - self.edge_slack).max(0.0), (r.width * 0.5 - self.edge_slack).max(0.0));
        let (bx0, by0, bx1, by1) = h.bounds();
        let on = |(px, py): (f64, f64)| {
            let (x, y) = Self::to_world(pose, px, py);
            x >= bx0 && x <= bx1 && y >= by0 && y <= by1
        };
        [(-hl, -hw), (-hl, hw), (hl, -hw), (hl, hw)].into_iter().all(on) && r.wheel_contacts.iter().all(|p| on((p.x, p.y)))
    }

    /// The body plane `(a, b, c)` and `(pitch, roll)`; the footprint is
    /// assumed on the map.
    fn attitude(&self, h: &HeightMap, pose: &Pose2D) -> Result<(f64, f64, f64, f64, f64), PoseFailure> {
        let fit = self.fit.as_ref().ok_or(PoseFailure::DegenerateWheels)?;
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for (p, wgt) in self.robot.wheel_contacts.iter().zip(fit) {
            let (x, y) = Self::to_world(pose, p.x, p.y);
            let z = h.sample(x, y);
            a += wgt[0] * z;
            b += wgt[1] * z;
            c += wgt[2] * z;
        }
        let pitch = b.atan();
        let roll = (c / ((1.0 + b * b + c * c).sqrt() * (1.0 + b * b).sqrt())).asin();
        Ok((a, b, c, pitch, roll))
    }

    fn attitude_ok(&self, pitch: f64, roll: f64) -> Result<(), PoseFailure> {
        let r = &self.robot;
        if pitch.abs() > r.max_pitch + 1e-12 {
            Err(PoseFailure::Pitch { pitch, max: r.max_pitch })
        } else if roll.abs() > r.max_roll + 1e-12 {
            Err(PoseFailure::Roll { roll, max: r.max_roll })
        } else {
            Ok(())
        }
    }

    /// `check(h, pose).navigable`, faster: given `terrain_max`, a height no
    /// terrain sample under the footprint exceeds (e.g. the highest cell
    /// within the footprint's reach plus one cell), the clearance scan is
    /// skipped when even the underside's lowest corner is above it.
    pub fn navigable_below(&self, h: &HeightMap, pose: &Pose2D, terrain_max: f64) -> bool {
        let r = &self.robot;
        let (hl, hw) = (r.length * 0.5, r.width * 0.5);
        if !self.on_map(h, pose) {
            return false;
        }
        let Ok((a, b, c, pitch, roll)) = self.attitude(h, pose) else { return false };
        if self.attitude_ok(pitch, roll).is_err() {
            return false;
        }
        let lowest = a - b.abs() * hl - c.abs() * hw + r.ground_clearance;
        lowest >= terrain_max || self.min_clearance(h, pose, (a, b, c)).0 >= -1e-12
    }

    /// The least underside-to-terrain distance over the footprint and where.
    fn min_clearance(&self, h: &HeightMap, pose: &Pose2D, (a, b, c): (f64, f64, f64)) -> (f64, (f64, f64)) {
        let r = &self.robot;
        let (hl, hw) = (r.length * 0.5, r.width * 0.5);
        let under = |px: f64, py: f64| a + b * px + c * py + r.ground_clearance;
        let mut best = (f64::INFINITY, (pose.x, pose.y));
        for &(px, py) in &self.border {
            let (x, y) = Self::to_world(pose, px, py);
            let cl = under(px, py) - h.sample(x, y);
            if cl < best.0 {
                best = (cl, (x, y));
            }
        }
        // Cell centres inside the footprint, row by row: the rectangle
        // |c x + s y| <= hl, |-s x + c y| <= hw (x, y relative to the pose)
        // cuts each row in one interval of x.
        let (s, co) = pose.yaw.sin_cos();
        let reach = hl.hypot(hw);
        let iy0 = ((pose.y - reach - h.origin_y) / h.cell).ceil().max(0.0) as usize;
        let iy1 = (((pose.y + reach - h.origin_y) / h.cell).floor() as i64).min(h.ny as i64 - 1);
        for iy in iy0 as i64..=iy1 {
            let y = h.origin_y + iy as f64 * h.cell - pose.y;
            let (mut lo, mut hi) = (-reach, reach);
            for (a, b, lim) in [(co, s * y, hl), (-s, co * y, hw)] {
                // |a x + b| <= lim
                if a.abs() < 1e-12 {
                    if b.abs() > lim {
                        hi = lo - 1.0;
                    }
                } else {
                    let (p, q) = ((-lim - b) / a, (lim - b) / a);
                    lo = lo.max(p.min(q));
                    hi = hi.min(p.max(q));
                }
            }
            if hi < lo {
                continue;
            }
            let ix0 = ((pose.x + lo - h.origin_x) / h.cell - 1e-9).ceil().max(0.0) as usize;
            let ix1 = (((pose.x + hi - h.origin_x) / h.cell + 1e-9).floor() as i64).min(h.nx as i64 - 1);
            let row = iy as usize * h.nx;
            for ix in ix0 as i64..=ix1 {
                let x = h.origin_x + ix as f64 * h.cell - pose.x;
                let (px, py) = (co * x + s * y, -s * x + co * y);
                let cl = under(px, py) - h.heights[row + ix as usize];
                if cl < best.0 {
                    best = (cl, (x + pose.x, y + pose.y));
                }
            }
        }
        best
    }
}

/// Whether `robot` can stand at `pose` on `h`; see the module docs. For
/// many checks with one robot, build a [`PoseChecker`] once.
pub fn pose_check(h: &HeightMap, robot: &RobotModel, pose: Pose2D) -> PoseCheck {
    let w = super::wheel::wheel_surface(h, robot.wheel_radius);
    PoseChecker::new(robot, h.cell).check(&w, &pose)
}
