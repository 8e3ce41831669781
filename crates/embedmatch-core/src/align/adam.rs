//! Adam on MEA (the improvement the paper's discussion proposes), driven by the
//! field's analytic gradient: one evaluation per step instead of four.

use super::{local_fix, AcceptRule, AlignError, Fix, Prior, TraceStep};
use crate::geom::Point;
use crate::mea::Mea;

pub const DEFAULT_ITERATIONS: usize = 80;
/// Step size in metres: Adam moves each coordinate by about this much per step.
pub const DEFAULT_STEP_M: f64 = 3.0;
/// Per-iteration decay of the step, so the last steps settle below a cell
/// (3 m × 0.94^80 ≈ 2 cm). Iterations, step and decay: best of a sweep with
/// `bench-synth --method adam` (README).
pub const DEFAULT_STEP_DECAY: f64 = 0.94;

#[derive(Clone, Debug, PartialEq)]
pub struct AdamConfig {
    pub iterations: usize,
    pub step_m: f64,
    pub step_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            iterations: DEFAULT_ITERATIONS,
            step_m: DEFAULT_STEP_M,
            step_decay: DEFAULT_STEP_DECAY,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-9,
        }
    }
}

pub(super) fn align(
    mea: &Mea,
    prior: Prior,
    cfg: &AdamConfig,
    rule: &AcceptRule,
) -> Result<Fix, AlignError> {
    if !(cfg.step_m.is_finite() && cfg.step_m > 0.0) {
        return Err(AlignError::InvalidConfig(
            "adam: step must be positive".into(),
        ));
    }
    let before = mea.evaluations();
    let start = prior.position;
    let (s0, mut g) = mea
        .score_with_gradient(start)
        .ok_or(AlignError::NoCoverage {
            x: start.x,
            y: start.y,
        })?;
    let mut trace = vec![TraceStep {
        position: start,
        score: Some(s0.score),
    }];
    let mut p = start;
    let (mut m, mut v) = ([0.0f64; 2], [0.0f64; 2]);
    let mut step = cfg.step_m;
    for t in 1..=cfg.iterations {
        let grad = [g.x, g.y];
        let mut delta = [0.0; 2];
        for k in 0..2 {
            m[k] = cfg.beta1 * m[k] + (1.0 - cfg.beta1) * grad[k];
            v[k] = cfg.beta2 * v[k] + (1.0 - cfg.beta2) * grad[k] * grad[k];
            let mh = m[k] / (1.0 - cfg.beta1.powi(t as i32));
            let vh = v[k] / (1.0 - cfg.beta2.powi(t as i32));
            delta[k] = step * mh / (vh.sqrt() + cfg.epsilon);
        }
        p = p + Point::new(delta[0], delta[1]);
        step *= cfg.step_decay;
        match mea.score_with_gradient(p) {
            Some((s, gn)) => {
                trace.push(TraceStep {
                    position: p,
                    score: Some(s.score),
                });
                g = gn;
            }
            None => {
                trace.push(TraceStep {
                    position: p,
                    score: None,
                });
                break;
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
