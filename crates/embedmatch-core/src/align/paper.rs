//! The paper's optimiser (Karbowski et al., §2.2), kept faithful as the reference:
//! gradient ascent on MEA with the gradient from symmetric difference quotients,
//! step h = 10 % of the frame width, learning rate halved whenever MEA stops
//! rising, a fixed number of iterations, best position seen returned.
//!
//! The paper gives no learning rate we can reuse: a rate in m² per unit of
//! gradient depends on the MEA surface's contrast, which changes with the field,
//! the embedder and the season. So the first step's length is set instead, as a
//! share of the frame width ([`PaperConfig::first_step_fraction`]): the rate is
//! that length over the first gradient's magnitude, and is then halved as the
//! paper does. `first_step_fraction: None` keeps a fixed rate
//! ([`PaperConfig::learning_rate`]).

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
/// Initial learning rate, m² per unit of MEA gradient. The paper gives no value we
/// can reuse (it depends on the embedder's MEA contrast); this one measured best of
/// {100, 200, 400, 800, 1600} on the default synthetic fields (README).
pub const DEFAULT_LEARNING_RATE: f64 = 400.0;
/// The first step's length as a share of the frame width (the normalised step).
pub const DEFAULT_FIRST_STEP_FRACTION: f64 = 0.05;

#[derive(Clone, Debug, PartialEq)]
pub struct PaperConfig {
    pub iterations: usize,
    pub step_fraction: f64,
    pub frame_width_m: f64,
    /// Fixed rate, m² per unit of MEA gradient: used when
    /// `first_step_fraction` is `None`, or when the first gradient is zero.
    pub learning_rate: f64,
    /// The first step is this share of the frame width long, whatever the
    /// surface's contrast: the rate is set from the first gradient.
    pub first_step_fraction: Option<f64>,
}

impl Default for PaperConfig {
    fn default() -> Self {
        Self {
            iterations: PAPER_ITERATIONS,
            step_fraction: PAPER_STEP_FRACTION,
            frame_width_m: DEFAULT_FRAME_WIDTH_M,
            learning_rate: DEFAULT_LEARNING_RATE,
            first_step_fraction: Some(DEFAULT_FIRST_STEP_FRACTION),
        }
    }
}

impl PaperConfig {
    fn validate(&self) -> Result<(), AlignError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(self.step_fraction)
            && ok(self.frame_width_m)
            && ok(self.learning_rate)
            && self.first_step_fraction.is_none_or(ok))
        {
            return Err(AlignError::InvalidConfig(
                "paper: step fraction, frame width, learning rate and first step must be positive"
                    .into(),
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
    let mut lr = cfg.learning_rate;
    for k in 0..cfg.iterations {
        let Some(g) = difference_gradient(mea, p, h) else {
            break;
        };
        if k == 0 {
            let norm = g.norm();
            if let Some(f) = cfg.first_step_fraction {
                if norm > 0.0 && norm.is_finite() {
                    lr = f * cfg.frame_width_m / norm;
                }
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
