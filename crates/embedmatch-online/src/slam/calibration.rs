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
/// The correction is applied once the pairs span this much odometry, metres.
pub const MIN_EVIDENCE_M: f64 = 150.0;

/// The running estimate of the odometry's rotation and scale bias.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OdometryCalibration {
    /// Σ conj(o)·f (real, imaginary) and Σ |o|², with forgetting.
    num: (f64, f64),
    den: f64,
    /// Odometry metres behind the estimate (without forgetting).
    evidence_m: f64,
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
        self.evidence_m += len;
    }

    /// The complex factor `(re, im)` that corrects an odometry step, identity
    /// until enough evidence is in.
    pub fn factor(&self) -> (f64, f64) {
        if self.evidence_m < MIN_EVIDENCE_M || self.den <= 0.0 {
            return (1.0, 0.0);
        }
        (self.num.0 / self.den, self.num.1 / self.den)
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
