//! Odometry self-calibration from accepted fixes.
//!
//! Visual odometry on frames rectified with the drone's compass and barometer
//! inherits their biases: a heading bias of δ turns every measured step by δ, an
//! altitude bias of ε scales it by 1 + ε. Between two accepted fixes the map says
//! how far the drone truly went; the odometry says how far it thinks it went.
//! Writing both displacements as complex numbers, the bias is the one complex
//! factor `a = s·e^{iδ}` with `fix ≈ a · odometry`; its least-squares estimate
//! over all fix pairs is `Σ conj(o)·f / Σ |o|²`. Corrected steps `a · Δ` then
//! drift only with the odometry's random error, not its bias, so the estimate
//! stays close between fixes over stretches the map cannot resolve.
//!
//! The estimate starts from the prior "no bias" and moves away from it as fix
//! pairs come in, each weighted by what it can resolve: the posterior mean of
//! `a` under a prior of σ [`BIAS_PRIOR_SIGMA`] around 1 and fixes of the
//! loop's default error σ ([`DEFAULT_FIX_SIGMA_M`]) is `(Σ conj(o)·f + λ) / (Σ |o|² + λ)` with
//! λ = [`PRIOR_WEIGHT_M2`]. One 60 m pair already removes two thirds of the
//! bias; the flights' largest errors were in their first frames, where a bias
//! left uncorrected until the pairs spanned 150 m had added a metre a frame.

use super::tracker::DEFAULT_FIX_SIGMA_M;
use embedmatch_core::geom::Point;
use serde::{Deserialize, Serialize};

/// Shortest odometry baseline between two fixes that is used: the fixes' own
/// errors (≈ 1–2 m) over it must be small against the bias it measures.
pub const MIN_BASELINE_M: f64 = 60.0;
/// A pair implying a scale off by more than this share, or a rotation beyond
/// [`MAX_ROTATION_DEG`], holds a wrong fix and is left out.
pub const MAX_SCALE_ERROR: f64 = 0.15;
pub const MAX_ROTATION_DEG: f64 = 10.0;
/// Weight kept by earlier pairs at each new one: biases drift slowly.
pub const FORGETTING: f64 = 0.97;
/// σ of each component of the bias factor before any fix: a compass good to
/// about 2° (0.035 rad) and a barometer to about 3 % of the altitude.
pub const BIAS_PRIOR_SIGMA: f64 = 0.033;
/// Weight of the prior in the units of Σ|o|² (m²): a pair over a baseline `o`
/// measures the factor with variance 2·σ_f²/|o|² (two fixes' errors, σ_f the
/// loop's default fix σ [`DEFAULT_FIX_SIGMA_M`]), the prior
/// holds it at 1 with variance σ_a², so λ = 2·σ_f²/σ_a² ≈ 1800 m². Weaker
/// priors (600, 200 m²) left as many or fewer of the 36 tuning flights within
/// their goal (docs/RESULTS.md).
pub const PRIOR_WEIGHT_M2: f64 =
    2.0 * DEFAULT_FIX_SIGMA_M * DEFAULT_FIX_SIGMA_M / (BIAS_PRIOR_SIGMA * BIAS_PRIOR_SIGMA);

/// The running estimate of the odometry's rotation and scale bias.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OdometryCalibration {
    /// Σ conj(o)·f (real, imaginary) and Σ |o|², with forgetting.
    num: (f64, f64),
    den: f64,
    /// The last fix used as a baseline's start: (fix position, raw odometry).
    anchor: Option<(Point, Point)>,
}

impl OdometryCalibration {
    /// Forgets the last fix as a baseline's start (the odometry jumped since), and
    /// keeps the bias estimated so far.
    pub fn restart_baseline(&mut self) {
        self.anchor = None;
    }

    /// Records an accepted fix at `fix`, where uncorrected odometry stood at
    /// `odometry` (dead reckoning from the start).
    pub fn add_fix(&mut self, fix: Point, odometry: Point) {
        let Some((fa, oa)) = self.anchor else {
            self.anchor = Some((fix, odometry));
            return;
        };
        let (o, f) = (odometry - oa, fix - fa);
        let len = o.norm();
        if len < MIN_BASELINE_M {
            return;
        }
        self.anchor = Some((fix, odometry));
        let oo = len * len;
        let (re, im) = (o.x * f.x + o.y * f.y, o.x * f.y - o.y * f.x);
        let (scale, rot) = ((re * re + im * im).sqrt() / oo, im.atan2(re).to_degrees());
        if (scale - 1.0).abs() > MAX_SCALE_ERROR || rot.abs() > MAX_ROTATION_DEG {
            return;
        }
        self.num = (FORGETTING * self.num.0 + re, FORGETTING * self.num.1 + im);
        self.den = FORGETTING * self.den + oo;
    }

    /// The complex factor `(re, im)` that corrects an odometry step: identity
    /// without evidence, drawn towards the pairs' least-squares factor as their
    /// baselines add up ([`PRIOR_WEIGHT_M2`]).
    pub fn factor(&self) -> (f64, f64) {
        let den = self.den + PRIOR_WEIGHT_M2;
        ((self.num.0 + PRIOR_WEIGHT_M2) / den, self.num.1 / den)
    }

    /// `delta` with the estimated bias removed.
    pub fn correct(&self, delta: Point) -> Point {
        let (a, b) = self.factor();
        Point::new(a * delta.x - b * delta.y, b * delta.x + a * delta.y)
    }

    /// The estimated bias: (scale, rotation in degrees counter-clockwise).
    pub fn bias(&self) -> (f64, f64) {
        let (a, b) = self.factor();
        ((a * a + b * b).sqrt(), b.atan2(a).to_degrees())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Odometry that turns every step by 3° and stretches it by 4 %: fixes every
    /// 50 m along a path recover that bias.
    #[test]
    fn fixes_recover_the_rotation_and_scale_bias() {
        let (s, r) = (1.04f64, 3.0f64.to_radians());
        let (cs, sn) = (r.cos() * s, r.sin() * s);
        let mut c = OdometryCalibration::default();
        let mut odo = Point::new(0.0, 0.0);
        let mut truth = Point::new(0.0, 0.0);
        for k in 0..40 {
            let step = Point::new(
                10.0 * (k as f64 * 0.3).cos(),
                10.0 * (k as f64 * 0.3).sin() + 5.0,
            );
            truth = truth + step;
            // What the biased odometry measures for this step.
            odo = odo + Point::new(cs * step.x - sn * step.y, sn * step.x + cs * step.y);
            if k % 5 == 4 {
                // Fixes with 1 m of error.
                let wobble = Point::new((k as f64).sin(), (k as f64).cos());
                c.add_fix(truth + wobble, odo);
            }
        }
        let (scale, rot) = c.bias();
        // fix = a · odometry, so a undoes the bias: 1/1.04 and −3°.
        assert!((scale - 1.0 / s).abs() < 0.01, "scale {scale}");
        assert!((rot + 3.0).abs() < 0.7, "rotation {rot}°");
        let fixed = c.correct(Point::new(cs, sn));
        assert!(fixed.distance(Point::new(1.0, 0.0)) < 0.02, "{fixed:?}");
    }

    /// The flights' first frames: one pair of fixes 100 m apart under a 3°, 4 %
    /// bias already removes most of it (the prior holds back the rest), where a
    /// correction that waits for 150 m of pairs removed none.
    #[test]
    fn one_pair_of_fixes_removes_most_of_the_bias() {
        let (s, r) = (1.04f64, 3.0f64.to_radians());
        let mut c = OdometryCalibration::default();
        c.add_fix(Point::new(0.0, 0.0), Point::new(0.0, 0.0));
        let truth = Point::new(100.0, 0.0);
        let odometry = Point::new(100.0 * s * r.cos(), 100.0 * s * r.sin());
        c.add_fix(truth, odometry);
        let (scale, rot) = c.bias();
        let share = 1e4 / (1e4 + PRIOR_WEIGHT_M2);
        assert!((0.6..0.95).contains(&share), "prior share {share}");
        assert!((rot + 3.0 * share).abs() < 0.05, "rotation {rot}°");
        assert!(rot < -0.6 * 3.0, "rotation {rot}° removes too little");
        assert!(scale < 1.0 - 0.6 * 0.04 / s, "scale {scale}");
        assert!(scale > 1.0 / s, "scale {scale} overshoots");
    }

    #[test]
    fn without_evidence_or_with_a_wrong_fix_the_odometry_is_left_alone() {
        let mut c = OdometryCalibration::default();
        c.add_fix(Point::new(0.0, 0.0), Point::new(0.0, 0.0));
        // Baseline too short.
        c.add_fix(Point::new(30.0, 0.0), Point::new(31.0, 0.0));
        assert_eq!(c.factor(), (1.0, 0.0));
        // A wrong fix: 100 m of odometry, the fix 40 m off sideways.
        c.add_fix(Point::new(100.0, 40.0), Point::new(100.0, 0.0));
        assert_eq!(c.factor(), (1.0, 0.0));
        assert_eq!(c.correct(Point::new(3.0, 4.0)), Point::new(3.0, 4.0));
    }
}
