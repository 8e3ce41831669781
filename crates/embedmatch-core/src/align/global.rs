//! Alignment with no prior (the paper's open question): a coarse scan of the whole
//! field, then a dense local search around the best few distinct candidates.

use super::consensus::{scan_with_windows, VOTE_COMPETITION_RADIUS_M};
use super::search::refine;
use super::{AcceptRule, AlignError, Fix, TraceStep};
use crate::geom::Point;
use crate::mea::Mea;
use rayon::prelude::*;

/// Coarse lattice step in field cells. MEA peaks are about a window wide, so two
/// 4 m cells never step over a 16 m window's peak.
pub const DEFAULT_COARSE_STEP_CELLS: usize = 2;
/// Distinct coarse maxima examined at full resolution.
pub const DEFAULT_CANDIDATES: usize = 8;

#[derive(Clone, Debug, PartialEq)]
pub struct GlobalConfig {
    pub coarse_step_cells: usize,
    pub candidates: usize,
}

impl Default for GlobalConfig {
    fn default() -> Self {
        Self {
            coarse_step_cells: DEFAULT_COARSE_STEP_CELLS,
            candidates: DEFAULT_CANDIDATES,
        }
    }
}

pub(super) fn align(mea: &Mea, cfg: &GlobalConfig, rule: &AcceptRule) -> Result<Fix, AlignError> {
    if cfg.coarse_step_cells == 0 || cfg.candidates == 0 {
        return Err(AlignError::InvalidConfig(
            "global: coarse step and candidate count must be at least 1".into(),
        ));
    }
    let before = mea.evaluations();
    let grid = mea.field().grid().clone();
    let k = cfg.coarse_step_cells;
    let nodes: Vec<Point> = (0..grid.rows)
        .step_by(k)
        .flat_map(|r| (0..grid.cols).step_by(k).map(move |c| (r, c)))
        .map(|(r, c)| grid.cell_center(r, c))
        .collect();
    let mut coarse: Vec<(Point, f64)> = nodes
        .par_iter()
        .filter_map(|&p| mea.score(p).map(|s| (p, s.score)))
        .collect();
    let centre = grid.extent().center();
    if coarse.is_empty() {
        return Err(AlignError::NoCoverage {
            x: centre.x,
            y: centre.y,
        });
    }
    let mut ranked = coarse.clone();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
    let separation = grid.window_m;
    let mut picked: Vec<(Point, f64)> = Vec::new();
    for c in ranked {
        if picked.len() == cfg.candidates {
            break;
        }
        if picked.iter().all(|p| p.0.distance(c.0) > separation) {
            picked.push(c);
        }
    }
    let radius = k as f64 * grid.cell_m * std::f64::consts::SQRT_2;
    let mut trace: Vec<TraceStep> = picked
        .iter()
        .map(|&(p, s)| TraceStep {
            position: p,
            score: Some(s),
        })
        .collect();
    let mut best: Option<(Point, f64)> = None;
    for &(cand, _) in &picked {
        let local = super::lattice_disk(mea, cand, radius);
        let samples = super::scan(mea, &local);
        let Some((node, ns)) = samples.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)) else {
            continue;
        };
        let mut steps = vec![TraceStep {
            position: node,
            score: Some(ns),
        }];
        refine(
            mea,
            node,
            ns,
            super::search::DEFAULT_REFINE_LEVELS,
            &mut steps,
        );
        let top = super::confidence::best_of(&steps).unwrap_or((node, ns));
        coarse.extend(samples);
        trace.extend(steps);
        if best.is_none_or(|b| top.1 > b.1) {
            best = Some(top);
        }
    }
    let (position, score) = best.ok_or(AlignError::NoCoverage {
        x: centre.x,
        y: centre.y,
    })?;
    let (_, windows) = scan_with_windows(
        mea,
        &super::lattice_disk(mea, position, VOTE_COMPETITION_RADIUS_M),
    );
    let confidence = super::judge_fix(mea, (position, score), &coarse, Some(&windows), None, rule);
    Ok(Fix::reusing_scan(
        (position, score),
        mea.evaluations() - before,
        trace,
        confidence,
    ))
}
