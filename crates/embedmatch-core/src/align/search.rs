//! Dense search: MEA on every field node inside the e_max disk, then sub-cell
//! refinement. With the field precomputed a node costs one lookup per window, so
//! scanning the whole disk is cheaper than being clever — and it cannot be caught
//! by a local maximum inside e_max.

use super::confidence::best_of;
use super::consensus::scan_with_windows;
use super::{lattice_disk, scan, AcceptRule, AlignError, Fix, Prior, Surface, TraceStep};
use crate::geom::Point;
use crate::mea::Mea;

/// Levels of the pattern search after the quadratic fit: steps of ¼, ⅛, 1/16 and
/// 1/32 of a cell, so the last step is about 0.1 m on a 4 m lattice.
pub const DEFAULT_REFINE_LEVELS: usize = 4;

#[derive(Clone, Debug, PartialEq)]
pub struct SearchConfig {
    /// Refine below the lattice (quadratic fit, then pattern search).
    pub refine: bool,
    pub refine_levels: usize,
    /// Keep every window's score at every scanned node and count the windows'
    /// votes for the fix ([`super::consensus`]); without them a rule that asks
    /// for votes accepts nothing.
    pub count_votes: bool,
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            refine: true,
            refine_levels: DEFAULT_REFINE_LEVELS,
            count_votes: true,
        }
    }
}

pub(super) fn align(
    mea: &Mea,
    prior: Prior,
    cfg: &SearchConfig,
    rule: &AcceptRule,
) -> Result<Fix, AlignError> {
    let before = mea.evaluations();
    let nodes = lattice_disk(mea, prior.position, prior.emax_m);
    let (samples, windows) = if cfg.count_votes {
        let (samples, windows) = scan_with_windows(mea, &nodes);
        (samples, Some(windows))
    } else {
        (scan(mea, &nodes), None)
    };
    let (node, node_score) = samples
        .iter()
        .copied()
        .fold(None, |b: Option<(Point, f64)>, (p, s)| match b {
            Some((_, bs)) if bs >= s => b,
            _ => Some((p, s)),
        })
        .ok_or(AlignError::NoCoverage {
            x: prior.position.x,
            y: prior.position.y,
        })?;
    let mut trace = vec![TraceStep {
        position: node,
        score: Some(node_score),
    }];
    if cfg.refine {
        refine(mea, node, node_score, cfg.refine_levels, &mut trace);
    }
    let (position, score) = best_of(&trace).unwrap_or((node, node_score));
    let confidence = super::judge_fix(
        mea,
        (position, score),
        &samples,
        windows.as_ref(),
        Some(prior),
        rule,
    );
    let grid = mea.field().grid();
    let surface = Surface::from_samples(&samples, grid.cell_m, grid.window_m);
    Ok(Fix::reusing_scan(
        (position, score),
        mea.evaluations() - before,
        trace,
        confidence,
    )
    .with_surface(surface))
}

/// Sub-cell refinement around a lattice maximum: a separable parabola through the
/// node and its four neighbours, then a shrinking compass search.
pub(super) fn refine(
    mea: &Mea,
    node: Point,
    node_score: f64,
    levels: usize,
    trace: &mut Vec<TraceStep>,
) {
    let s = mea.field().grid().cell_m;
    let at = |p: Point| mea.score(p).map(|m| m.score);
    let vertex = |minus: Option<f64>, plus: Option<f64>| -> f64 {
        match (minus, plus) {
            (Some(a), Some(b)) => {
                let curvature = a - 2.0 * node_score + b;
                if curvature < 0.0 {
                    (0.5 * (a - b) / curvature).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            }
            _ => 0.0,
        }
    };
    let dx = vertex(
        at(node + Point::new(-s, 0.0)),
        at(node + Point::new(s, 0.0)),
    );
    let dy = vertex(
        at(node + Point::new(0.0, -s)),
        at(node + Point::new(0.0, s)),
    );
    let (mut best, mut best_score) = (node, node_score);
    if dx != 0.0 || dy != 0.0 {
        let q = node + Point::new(dx * s, dy * s);
        let qs = at(q);
        trace.push(TraceStep {
            position: q,
            score: qs,
        });
        if let Some(qs) = qs.filter(|&v| v > best_score) {
            best = q;
            best_score = qs;
        }
    }
    let mut step = 0.25 * s;
    for _ in 0..levels {
        let mut moved = true;
        // At most two moves per level: the parabola already put us near the peak.
        for _ in 0..2 {
            if !moved {
                break;
            }
            moved = false;
            for d in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
                let p = best + Point::new(d.0 * step, d.1 * step);
                let ps = at(p);
                if let Some(v) = ps.filter(|&v| v > best_score) {
                    trace.push(TraceStep {
                        position: p,
                        score: ps,
                    });
                    best = p;
                    best_score = v;
                    moved = true;
                }
            }
        }
        step *= 0.5;
    }
}
