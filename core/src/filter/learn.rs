//! Level 5's noise learned from the record: the paper's future work
//! ("study the deviation between the intended and the observed pose").
//!
//! Every placement report holds the pose the plan predicted (`intended`)
//! and, once the robot has rescanned, the pose the stone was seen in
//! (`observed`). What can be read from a pair is the stone's horizontal
//! offset and its turn about the vertical: its height and tilt at rest are
//! decided by what it lies on, not by the gripper. So the estimate has
//! a horizontal part and a yaw part, each robust to the stones that
//! rolled, slid off or were pushed (the outliers a deposition record
//! always has):
//!
//! 1. **Bias**: the componentwise median of the horizontal offsets (and of
//!    the yaw offsets).
//! 2. **Scale, robust start**: the radius of a 2-D isotropic normal about
//!    its centre is Rayleigh distributed with median `sigma *
//!    sqrt(2 ln 2)`, so `sigma0 = median radius / 1.1774`; for the yaw, a
//!    1-D normal, `sigma0 = 1.4826 * MAD`.
//! 3. **Outliers**: deviations further than [`OUTLIER_K`] `sigma0` from
//!    the bias are left out (a normal sample has 1.1 % of its 2-D radii
//!    and 0.27 % of its 1-D values there).
//! 4. **Scale, efficient**: the mean square of the inliers, corrected for
//!    the truncation at `OUTLIER_K` sigma (the mean of a chi-square
//!    variable cut at `k^2`): `E[r^2 | r <= 3 sigma] = 1.8989 sigma^2` for
//!    the radius (two axes), `E[z^2 | |z| <= 3 sigma] = 0.97334 sigma^2`
//!    for the yaw. Steps 3 and 4 repeat with the cut at `OUTLIER_K` times
//!    the refined sigma until the inliers stay the same (the outliers
//!    inflate `sigma0`, so the first cut is too wide).
//!
//! [`learned_noise`] turns an estimate into level 5's [`PlacementNoise`]:
//! see there for what it keeps and what it attributes to the gripper.

use nalgebra::Isometry3;

use crate::nav::path::angle_diff;
use crate::params::PlacementNoise;

/// Deviations fewer than this give no estimate.
pub const MIN_DEVIATIONS: usize = 3;

/// Deviations further than this many robust sigmas from the bias are
/// outliers.
pub const OUTLIER_K: f64 = 3.0;

/// The most times the outlier cut moves with the refined sigma.
const REFINEMENTS: usize = 20;

/// `sqrt(2 ln 2)`: the median of a Rayleigh variable of scale 1.
const RAYLEIGH_MEDIAN: f64 = 1.177_410_022_515_474_6;
/// `1 / Phi^-1(3/4)`: a normal's sigma over its median absolute deviation.
const MAD_TO_SIGMA: f64 = 1.482_602_218_505_602;
/// `E[r^2 | r <= 3]` for the radius of a 2-D standard normal: `2 - 9
/// e^-4.5 / (1 - e^-4.5)`.
const TRUNCATED_2D: f64 = 1.898_895_865_677_63;
/// `E[z^2 | |z| <= 3]` for a standard normal: `1 - 6 phi(3) / (2 Phi(3) - 1)`.
const TRUNCATED_1D: f64 = 0.973_336_924_662_541_5;

/// How far a stone came to rest from its predicted pose: the observed pose
/// against the intended one, in the site frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deviation {
    /// Horizontal offset of the body frame's origin, observed - intended, m.
    pub dx: f64,
    /// The same along y, m.
    pub dy: f64,
    /// The turn about the vertical from the intended to the observed
    /// orientation (the twist of `observed * intended^-1` about z), in
    /// `(-pi, pi]`, rad.
    pub dyaw: f64,
}

impl Deviation {
    /// The deviation of `observed` from `intended`.
    pub fn between(intended: &Isometry3<f64>, observed: &Isometry3<f64>) -> Self {
        let d = observed.translation.vector - intended.translation.vector;
        let q = observed.rotation * intended.rotation.inverse();
        // Swing-twist: the twist about z of a unit quaternion (w, x, y, z)
        // is the rotation by 2 atan2(z, w).
        let dyaw = angle_diff(2.0 * q.k.atan2(q.w), 0.0);
        Self { dx: d.x, dy: d.y, dyaw }
    }
}

/// The noise read from a set of deviations; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseEstimate {
    /// Deviations given.
    pub deviations: usize,
    /// Left out as horizontal outliers (beyond [`OUTLIER_K`] sigma).
    pub outliers: usize,
    /// Left out of the yaw estimate as yaw outliers.
    pub yaw_outliers: usize,
    /// Median horizontal offset (x, y), m.
    pub bias: (f64, f64),
    /// Standard deviation per horizontal axis about the bias, m.
    pub horizontal_sigma: f64,
    /// Median yaw offset, rad.
    pub yaw_bias: f64,
    /// Standard deviation of the yaw about its bias, rad.
    pub yaw_sigma: f64,
}

/// The estimate of `deviations` (non-finite ones are skipped); `None` with
/// fewer than [`MIN_DEVIATIONS`] finite ones.
pub fn estimate(deviations: &[Deviation]) -> Option<NoiseEstimate> {
    let d: Vec<Deviation> = deviations.iter().copied().filter(|d| d.dx.is_finite() && d.dy.is_finite() && d.dyaw.is_finite()).collect();
    if d.len() < MIN_DEVIATIONS {
        return None;
    }
    let bias = (median(d.iter().map(|d| d.dx)), median(d.iter().map(|d| d.dy)));
    let radii: Vec<f64> = d.iter().map(|d| (d.dx - bias.0).hypot(d.dy - bias.1)).collect();
    let sigma0 = median(radii.iter().copied()) / RAYLEIGH_MEDIAN;
    let (horizontal_sigma, outliers) = truncated_sigma(&radii, sigma0, TRUNCATED_2D);

    let yaw_bias = median(d.iter().map(|d| d.dyaw));
    let yaw: Vec<f64> = d.iter().map(|d| angle_diff(d.dyaw, yaw_bias).abs()).collect();
    let yaw0 = median(yaw.iter().copied()) * MAD_TO_SIGMA;
    let (yaw_sigma, yaw_outliers) = truncated_sigma(&yaw, yaw0, TRUNCATED_1D);
    Some(NoiseEstimate { deviations: d.len(), outliers, yaw_outliers, bias, horizontal_sigma, yaw_bias, yaw_sigma })
}

/// Sigma from the mean square of the inliers among `values` (distances
/// from the centre), those within [`OUTLIER_K`] sigma, where `truncated`
/// is that mean square for a sigma of 1; and the outlier count. The cut
/// starts at the robust `sigma0` (which outliers inflate) and moves with
/// the refined sigma until the inliers no longer change.
fn truncated_sigma(values: &[f64], sigma0: f64, truncated: f64) -> (f64, usize) {
    let mut sigma = sigma0;
    let mut inliers = usize::MAX;
    for _ in 0..REFINEMENTS {
        let cut = OUTLIER_K * sigma;
        let (n, sum) = values.iter().filter(|&&v| v <= cut).fold((0usize, 0.0), |(n, s), v| (n + 1, s + v * v));
        if sigma <= 0.0 || n == 0 {
            return (0.0, values.len() - n);
        }
        if n == inliers {
            break;
        }
        inliers = n;
        sigma = (sum / n as f64 / truncated).sqrt();
    }
    (sigma, values.len() - inliers)
}

/// Whether plans on a site whose noise is `fixed` use the learned noise,
/// with `observed` deviations on record: `learn_min_reports` is set and
/// reached, and there are enough for an estimate ([`MIN_DEVIATIONS`]).
pub fn plans_learn(fixed: &PlacementNoise, observed: usize) -> bool {
    fixed.learn_min_reports > 0 && observed >= fixed.learn_min_reports as usize && observed >= MIN_DEVIATIONS
}

/// Level 5's noise from an estimate, for a site whose fixed noise is
/// `fixed`:
///
/// - The observed spread is the stand pose error and the gripper's error
///   together (the record cannot tell them apart), so the gripper gets
///   what is left over the robot's stand sigmas, which stay as set (they
///   are the localisation's, known to the robot's team): `position_sigma^2
///   = horizontal^2 + |bias|^2 / 2 - stand_position_sigma^2` and
///   `orientation_sigma^2 = yaw^2 + yaw_bias^2 - stand_yaw_sigma^2`, at
///   least 0. The stand yaw's lever arm (the release's distance from the
///   stand pose times its heading error) is not subtracted, which leaves
///   the gripper a little more than its share.
/// - A bias is not corrected (level 5's errors have zero mean): it goes
///   into the sigma, so that the mean square offset level 5 samples is the
///   one observed.
/// - The tilt at rest is decided by what the stone lies on, so the yaw's
///   sigma serves for all three axes of the gripper's orientation error.
/// - `height_sigma` stays as set: a stone's height at rest says nothing
///   about the height it was let go at.
pub fn learned_noise(fixed: &PlacementNoise, e: &NoiseEstimate) -> PlacementNoise {
    let horizontal = e.horizontal_sigma.powi(2) + 0.5 * (e.bias.0.powi(2) + e.bias.1.powi(2));
    let yaw = e.yaw_sigma.powi(2) + e.yaw_bias.powi(2);
    PlacementNoise {
        position_sigma: (horizontal - fixed.stand_position_sigma.powi(2)).max(0.0).sqrt().min(1.0),
        orientation_sigma: (yaw - fixed.stand_yaw_sigma.powi(2)).max(0.0).sqrt().min(std::f64::consts::PI),
        ..fixed.clone()
    }
}

/// The median (mean of the middle two for an even count); 0 when empty.
fn median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// `n` deviations of N(bias, sigma) per axis and N(yaw_bias, yaw) in
    /// yaw, and `bad` outliers far off (stones that rolled away).
    fn draws(seed: u64, n: usize, bad: usize, (bx, by, sigma): (f64, f64, f64), (yb, ys): (f64, f64)) -> Vec<Deviation> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let g = Normal::new(0.0, 1.0).unwrap();
        let mut out: Vec<Deviation> = (0..n)
            .map(|_| Deviation { dx: bx + sigma * g.sample(&mut rng), dy: by + sigma * g.sample(&mut rng), dyaw: angle_diff(yb + ys * g.sample(&mut rng), 0.0) })
            .collect();
        for _ in 0..bad {
            let (r, a) = (rng.random_range(0.05..0.3), rng.random_range(0.0..std::f64::consts::TAU));
            out.push(Deviation { dx: r * a.cos(), dy: r * a.sin(), dyaw: rng.random_range(-3.0..3.0) });
        }
        out
    }

    #[test]
    fn recovers_a_known_noise_through_outliers() {
        // 20000 normal deviations and 10 % stones that rolled away: the
        // sigmas come back within 1.5 % (their standard error is about
        // 0.4 %; without the truncation's correction they would be 2.6 %
        // low), the biases within a tenth of sigma.
        for seed in 0..2 {
            let d = draws(seed, 20_000, 2_000, (0.004, -0.002, 0.003), (0.02, 0.05));
            let e = estimate(&d).unwrap();
            assert_eq!(e.deviations, 22_000);
            assert!((e.horizontal_sigma / 0.003 - 1.0).abs() < 0.015, "{e:?}");
            assert!((e.yaw_sigma / 0.05 - 1.0).abs() < 0.015, "{e:?}");
            assert!((e.bias.0 - 0.004).abs() < 0.0003 && (e.bias.1 + 0.002).abs() < 0.0003, "{e:?}");
            assert!((e.yaw_bias - 0.02).abs() < 0.005, "{e:?}");
            // The rolled stones are all out, and few of the normal ones.
            assert!((2_000..=2_000 + 20_000 * 3 / 100).contains(&e.outliers), "{e:?}");
        }
    }

    #[test]
    fn a_plain_mean_square_would_not_survive_the_outliers() {
        // The oracle for the robust part: the same sample's plain RMS is
        // many times the true sigma.
        let d = draws(7, 500, 50, (0.0, 0.0, 0.002), (0.0, 0.03));
        let rms = (d.iter().map(|d| d.dx * d.dx + d.dy * d.dy).sum::<f64>() / (2.0 * d.len() as f64)).sqrt();
        let e = estimate(&d).unwrap();
        assert!(rms > 10.0 * 0.002, "{rms}");
        assert!((e.horizontal_sigma / 0.002 - 1.0).abs() < 0.1, "{e:?}");
    }

    #[test]
    fn scales_with_the_deviations_and_ignores_their_order() {
        let d = draws(3, 300, 20, (0.001, 0.002, 0.004), (0.0, 0.04));
        let e = estimate(&d).unwrap();
        let scaled: Vec<Deviation> = d.iter().map(|v| Deviation { dx: 2.5 * v.dx, dy: 2.5 * v.dy, dyaw: v.dyaw }).rev().collect();
        let s = estimate(&scaled).unwrap();
        assert!((s.horizontal_sigma - 2.5 * e.horizontal_sigma).abs() < 1e-12);
        assert!((s.bias.0 - 2.5 * e.bias.0).abs() < 1e-12 && (s.bias.1 - 2.5 * e.bias.1).abs() < 1e-12);
        assert!((s.yaw_sigma - e.yaw_sigma).abs() < 1e-15 && s.outliers == e.outliers);
    }

    #[test]
    fn too_few_or_identical_deviations() {
        let one = Deviation { dx: 0.01, dy: 0.0, dyaw: 0.0 };
        assert!(estimate(&[one, one]).is_none());
        assert!(estimate(&[one, one, Deviation { dx: f64::NAN, ..one }]).is_none());
        let e = estimate(&[one, one, one]).unwrap();
        assert_eq!((e.horizontal_sigma, e.yaw_sigma, e.outliers, e.bias), (0.0, 0.0, 0, (0.01, 0.0)));
    }

    #[test]
    fn the_deviation_of_two_poses() {
        let intended = Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.05), UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0));
        // Turned 0.25 rad about the world's vertical and moved: the yaw
        // offset is the turn, whatever the stone's own tilt.
        let observed = Isometry3::from_parts(Translation3::new(0.103, 0.196, 0.04), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.25) * intended.rotation);
        let d = Deviation::between(&intended, &observed);
        assert!((d.dx - 0.003).abs() < 1e-12 && (d.dy + 0.004).abs() < 1e-12);
        assert!((d.dyaw - 0.25).abs() < 1e-12, "{d:?}");
        // Across the cut at pi.
        let back = Isometry3::from_parts(observed.translation, UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 3.1) * intended.rotation);
        let far = Isometry3::from_parts(observed.translation, UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -3.1) * intended.rotation);
        assert!((angle_diff(Deviation::between(&intended, &far).dyaw, Deviation::between(&intended, &back).dyaw) - 0.0831853).abs() < 1e-6);
    }

    #[test]
    fn the_gripper_gets_what_the_stand_does_not_explain() {
        let fixed = PlacementNoise::default();
        let e = NoiseEstimate { deviations: 10, outliers: 0, yaw_outliers: 0, bias: (0.0, 0.0), horizontal_sigma: 0.005, yaw_bias: 0.0, yaw_sigma: 0.04 };
        let n = learned_noise(&fixed, &e);
        assert!((n.position_sigma.powi(2) + fixed.stand_position_sigma.powi(2) - 0.005f64.powi(2)).abs() < 1e-15);
        assert!((n.orientation_sigma.powi(2) + fixed.stand_yaw_sigma.powi(2) - 0.04f64.powi(2)).abs() < 1e-15);
        assert_eq!((n.height_sigma, n.stand_position_sigma, n.stand_yaw_sigma), (fixed.height_sigma, fixed.stand_position_sigma, fixed.stand_yaw_sigma));
        // A bias counts as spread; a spread below the stand's leaves the
        // gripper none.
        let biased = learned_noise(&fixed, &NoiseEstimate { bias: (0.004, 0.0), ..e.clone() });
        assert!((biased.position_sigma.powi(2) - (0.005f64.powi(2) + 0.5 * 0.004f64.powi(2) - 0.003f64.powi(2))).abs() < 1e-15);
        let small = learned_noise(&fixed, &NoiseEstimate { horizontal_sigma: 0.001, yaw_sigma: 0.001, ..e });
        assert_eq!((small.position_sigma, small.orientation_sigma), (0.0, 0.0));
    }
}
