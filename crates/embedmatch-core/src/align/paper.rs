//! The paper's optimiser (Karbowski et al., §2.2), kept faithful as the reference:
//! gradient ascent on MEA with the gradient from symmetric difference quotients,
//! step h = 10 % of the frame width, learning rate halved whenever MEA stops
//! rising, a fixed number of iterations, best position seen returned.
//!
//! The paper gives no learning rate we can reuse: a rate in m² per unit of
//! gradient depends on the MEA surface's contrast, which changes with the field,
//! the embedder and the season. So the rate is set from the surface itself
//! ([`LearningRate::Contrast`]): near a peak of contrast `c` and width `w`, the
//! gradient is about `c·d/w²` at a distance `d`, so a rate of `α·h²/c` (h the
//! difference step, which is of the order of `w`) moves a share of the way to
//! the peak that does not depend on the contrast, nor on where in the basin
//! the prior lies. The contrast is the MEA at the prior and on two rings of the
//! e_max disk, their maximum less their mean. The rate is then halved as the
//! paper does. Setting the first step's length instead
//! ([`LearningRate::FirstStep`], the rate is that length over the first
//! gradient) depends on the first gradient, which is small where the prior
//! lies in the basin's flat tail and large on its flank, and a fixed rate
//! ([`LearningRate::Fixed`]) depends on the contrast.

use super::confidence::best_of;
use super::{local_fix, AcceptRule, AlignError, Fix, Prior, TraceStep};
use crate::geom::Point;
use crate::mea::Mea;

/// Iterations of gradient ascent (paper: about 10).
pub const PAPER_ITERATIONS: usize = 10;
/// Difference-quotient step as a fraction of the frame width (paper: 10 %).
pub const PAPER_STEP_FRACTION: f64 = 0.1;
/// Frame width assumed when the caller does not give one: the synthetic default
/// (a 512 px frame at 0.125 m/px).
pub const DEFAULT_FRAME_WIDTH_M: f64 = 64.0;
/// A fixed rate, m² per unit of MEA gradient, for [`LearningRate::Fixed`]: the
/// paper gives no value we can reuse (it depends on the embedder's MEA
/// contrast); this one measured best of {100, 200, 400, 800, 1600} on field
/// seed 1. Also the rate where a first gradient is zero (the step is then zero
/// anyway).
pub const DEFAULT_LEARNING_RATE: f64 = 400.0;
/// The first step's length as a share of the frame width, for
/// [`LearningRate::FirstStep`]: the best of 5–30 % on field seeds 1–5.
pub const DEFAULT_FIRST_STEP_FRACTION: f64 = 0.05;
/// α of [`LearningRate::Contrast`]: rate = α·h²/contrast. Chosen on field seeds
/// 1–5 (`bench-synth --method paper`, 200 frames, 20° and 60°; within 1 m:
/// 99.5–100 % at 1.25 and 100 % at 1.5, 96–99.5 % at 2, 93–97.5 % at 3, where
/// steps overshoot; 94–100 % at 1.0, and none at 0.5, where ten steps are too
/// short to reach the peak). On 30 field seeds drawn at random after the
/// choice, and on seed 713170 (where the first-step rate had failed): 100 % on
/// every one at both noises (docs/RESULTS.md).
pub const DEFAULT_CONTRAST_ALPHA: f64 = 1.25;
/// MEA samples on each of the two rings (at half e_max and at e_max) that
/// measure the surface's contrast for [`LearningRate::Contrast`]. Where fewer
/// than this many of the two rings' samples lie on the field (a prior near its
/// edge), the contrast is not measured and the first step is set instead
/// ([`DEFAULT_FIRST_STEP_FRACTION`]).
pub const CONTRAST_RING_SAMPLES: usize = 8;

/// How the paper optimiser's learning rate is set (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LearningRate {
    /// m² per unit of MEA gradient, as the paper has it.
    Fixed(f64),
    /// The first step is this share of the frame width long.
    FirstStep(f64),
    /// α·h²/contrast, the contrast measured on the e_max disk.
    Contrast(f64),
}

impl LearningRate {
    fn is_valid(&self) -> bool {
        let (Self::Fixed(v) | Self::FirstStep(v) | Self::Contrast(v)) = *self;
        v.is_finite() && v > 0.0
    }
}

/// `contrast:ALPHA`, `first-step:SHARE` or `fixed:RATE`, as `FromStr` reads it.
impl std::fmt::Display for LearningRate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Contrast(v) => write!(f, "contrast:{v}"),
            Self::FirstStep(v) => write!(f, "first-step:{v}"),
            Self::Fixed(v) => write!(f, "fixed:{v}"),
        }
    }
}

/// `contrast:ALPHA`, `first-step:SHARE` or `fixed:RATE`, each a positive number.
impl std::str::FromStr for LearningRate {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let (kind, value) = text.split_once(':').ok_or_else(|| {
            format!("{text:?}: expected contrast:ALPHA, first-step:SHARE or fixed:RATE")
        })?;
        let v: f64 = value
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v > 0.0)
            .ok_or_else(|| format!("{value:?}: not a positive number"))?;
        match kind {
            "contrast" => Ok(Self::Contrast(v)),
            "first-step" => Ok(Self::FirstStep(v)),
            "fixed" => Ok(Self::Fixed(v)),
            _ => Err(format!("{kind:?}: expected contrast, first-step or fixed")),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct PaperConfig {
    pub iterations: usize,
    pub step_fraction: f64,
    pub frame_width_m: f64,
    /// How the rate is set ([`LearningRate`], [`CONTRAST_RING_SAMPLES`] for
    /// where the contrast cannot be measured).
    pub rate: LearningRate,
}

impl Default for PaperConfig {
    fn default() -> Self {
        Self {
            iterations: PAPER_ITERATIONS,
            step_fraction: PAPER_STEP_FRACTION,
            frame_width_m: DEFAULT_FRAME_WIDTH_M,
            rate: LearningRate::Contrast(DEFAULT_CONTRAST_ALPHA),
        }
    }
}

impl PaperConfig {
    fn validate(&self) -> Result<(), AlignError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(self.step_fraction) && ok(self.frame_width_m) && self.rate.is_valid()) {
            return Err(AlignError::InvalidConfig(
                "paper: step fraction, frame width and learning rate must be positive".into(),
            ));
        }
        Ok(())
    }
}

pub(super) fn align(
    mea: &Mea,
    prior: Prior,
    cfg: &PaperConfig,
    rule: &AcceptRule,
) -> Result<Fix, AlignError> {
    cfg.validate()?;
    let before = mea.evaluations();
    let start = prior.position;
    let s0 = mea.score(start).ok_or(AlignError::NoCoverage {
        x: start.x,
        y: start.y,
    })?;
    let h = cfg.step_fraction * cfg.frame_width_m;
    let mut trace = vec![TraceStep {
        position: start,
        score: Some(s0.score),
    }];
    let mut p = start;
    let mut last = s0.score;
    let rate = resolved_rate(cfg.rate, mea, prior, s0.score, h);
    let mut lr = match rate {
        LearningRate::Fixed(rate) => rate,
        // Set from the first gradient below.
        _ => DEFAULT_LEARNING_RATE,
    };
    for k in 0..cfg.iterations {
        let Some(g) = difference_gradient(mea, p, h) else {
            break;
        };
        if let (0, LearningRate::FirstStep(f)) = (k, rate) {
            let norm = g.norm();
            if norm > 0.0 && norm.is_finite() {
                lr = f * cfg.frame_width_m / norm;
            }
        }
        let next = p + g * lr;
        let s = mea.score(next).map(|s| s.score);
        trace.push(TraceStep {
            position: next,
            score: s,
        });
        match s {
            Some(s) => {
                if s <= last {
                    lr *= 0.5;
                }
                last = s;
                p = next;
            }
            // Walked off the field: go back to the best so far with a smaller step.
            None => {
                lr *= 0.5;
                if let Some((bp, bs)) = best_of(&trace) {
                    p = bp;
                    last = bs;
                }
            }
        }
    }
    Ok(local_fix(
        mea,
        prior,
        trace,
        mea.evaluations() - before,
        rule,
    ))
}

/// `rate` with the contrast measured: a contrast rate becomes the fixed rate
/// α·h²/contrast, or a first step of [`DEFAULT_FIRST_STEP_FRACTION`] where the
/// disk's contrast cannot be measured.
fn resolved_rate(
    rate: LearningRate,
    mea: &Mea,
    prior: Prior,
    at_prior: f64,
    h: f64,
) -> LearningRate {
    match rate {
        LearningRate::Contrast(alpha) => match disk_contrast(mea, prior, at_prior) {
            Some(c) => LearningRate::Fixed(alpha * h * h / c),
            None => LearningRate::FirstStep(DEFAULT_FIRST_STEP_FRACTION),
        },
        other => other,
    }
}

/// The MEA surface's contrast on the e_max disk: the maximum less the mean of
/// the MEA at the prior (`at_prior`) and on rings at half e_max and at e_max
/// (the second turned half a sample against the first). `None` where fewer
/// than [`CONTRAST_RING_SAMPLES`] ring samples lie on the field, or the samples
/// show no contrast.
fn disk_contrast(mea: &Mea, prior: Prior, at_prior: f64) -> Option<f64> {
    let mut scores = vec![at_prior];
    let n = CONTRAST_RING_SAMPLES;
    for (ring, radius) in [0.5, 1.0].into_iter().enumerate() {
        for j in 0..n {
            let t = std::f64::consts::TAU * (j as f64 + 0.5 * ring as f64) / n as f64;
            let p = prior.position + Point::from_angle(t) * (radius * prior.emax_m);
            if let Some(s) = mea.score(p) {
                scores.push(s.score);
            }
        }
    }
    if scores.len() < 1 + n {
        return None;
    }
    let mean = scores.iter().sum::<f64>() / scores.len() as f64;
    let max = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let contrast = max - mean;
    (contrast > 0.0 && contrast.is_finite()).then_some(contrast)
}

/// Symmetric difference quotient of MEA at `p`; a component whose samples fall
/// outside coverage is taken one-sided, or as zero when neither side exists.
fn difference_gradient(mea: &Mea, p: Point, h: f64) -> Option<Point> {
    let at = |dx: f64, dy: f64| mea.score(p + Point::new(dx, dy)).map(|s| s.score);
    let centre = || mea.score(p).map(|s| s.score);
    let component = |plus: Option<f64>, minus: Option<f64>| -> Option<f64> {
        match (plus, minus) {
            (Some(a), Some(b)) => Some((a - b) / (2.0 * h)),
            (Some(a), None) => centre().map(|c| (a - c) / h),
            (None, Some(b)) => centre().map(|c| (c - b) / h),
            (None, None) => None,
        }
    };
    let gx = component(at(h, 0.0), at(-h, 0.0));
    let gy = component(at(0.0, h), at(0.0, -h));
    match (gx, gy) {
        (None, None) => None,
        (gx, gy) => Some(Point::new(gx.unwrap_or(0.0), gy.unwrap_or(0.0))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_that_are_not_positive_numbers_are_refused() {
        for rate in [
            LearningRate::Contrast(0.0),
            LearningRate::FirstStep(-0.05),
            LearningRate::Fixed(f64::NAN),
            LearningRate::Contrast(f64::INFINITY),
        ] {
            let cfg = PaperConfig {
                rate,
                ..PaperConfig::default()
            };
            assert!(
                matches!(cfg.validate(), Err(AlignError::InvalidConfig(_))),
                "{rate:?}"
            );
        }
        assert!(PaperConfig::default().validate().is_ok());
    }

    #[test]
    fn rates_read_back_as_they_are_written() {
        for rate in [
            LearningRate::Contrast(DEFAULT_CONTRAST_ALPHA),
            LearningRate::FirstStep(DEFAULT_FIRST_STEP_FRACTION),
            LearningRate::Fixed(DEFAULT_LEARNING_RATE),
        ] {
            assert_eq!(rate.to_string().parse::<LearningRate>(), Ok(rate));
        }
        for bad in ["contrast", "contrast:-1", "contrast:nan", "steep:1"] {
            assert!(bad.parse::<LearningRate>().is_err(), "{bad}");
        }
    }
}
