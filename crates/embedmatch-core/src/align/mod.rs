//! Embed Match optimisers: move a position estimate to where MEA peaks.
//!
//! `paper` is the paper's procedure, kept faithful as the reference; `adam` is the
//! improvement the paper suggests; `search` scans the e_max disk on the field's
//! lattice and refines below a cell; `global` needs no prior at all. Every method
//! returns the best position seen, its score, its cost in MEA evaluations, the full
//! trace, and a [`Confidence`] that can reject a wrong fix.

mod adam;
mod confidence;
mod consensus;
mod global;
pub mod paper;
pub mod scale;
mod search;
mod surface;

pub use adam::AdamConfig;
pub use confidence::{AcceptRule, Confidence, Refusal};
pub use global::GlobalConfig;
pub use paper::{LearningRate, PaperConfig};
pub use search::SearchConfig;
pub use surface::Surface;

use crate::geom::{coordinate_text, Point};
use crate::mea::Mea;
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    #[error("no field coverage for the frame around ({}, {}): MEA is not available", coordinate_text(*.x), coordinate_text(*.y))]
    NoCoverage { x: f64, y: f64 },
    #[error("invalid prior: {0}")]
    InvalidPrior(String),
    #[error("invalid optimiser setting: {0}")]
    InvalidConfig(String),
    #[error("the frame has no windows")]
    EmptyFrame,
    #[error("frame vectors are {frame}-d but the field holds {field}-d vectors")]
    DimsMismatch { frame: usize, field: usize },
}

/// Largest e_max a prior may carry. A scan of the e_max disk grows with its
/// area: at 1 km it is some 200 000 nodes on a 4 m lattice (about a second),
/// and a radius typed in the wrong unit must not become a scan that never ends.
pub const MAX_EMAX_M: f64 = 1000.0;

/// The position estimate before alignment and the radius the truth is assumed to
/// lie within (the paper's e_max).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prior {
    pub position: Point,
    pub emax_m: f64,
}

impl Prior {
    pub fn validate(&self) -> Result<(), AlignError> {
        if !self.position.is_finite() {
            return Err(AlignError::InvalidPrior("position is not finite".into()));
        }
        if !(self.emax_m.is_finite() && self.emax_m > 0.0) {
            return Err(AlignError::InvalidPrior(
                "e_max must be a positive number of metres".into(),
            ));
        }
        if self.emax_m > MAX_EMAX_M {
            return Err(AlignError::InvalidPrior(format!(
                "e_max {} m is more than the {MAX_EMAX_M} m a search around a prior covers; \
                 method global searches without one",
                self.emax_m
            )));
        }
        Ok(())
    }
}

/// One step of an optimiser: where it looked and what it found there.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceStep {
    pub position: Point,
    /// `None` where MEA was not available.
    pub score: Option<f64>,
}

/// The result of an alignment.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Fix {
    pub position: Point,
    pub score: f64,
    /// MEA evaluations the optimiser itself spent.
    pub evaluations: usize,
    /// Extra evaluations spent only to assess confidence (0 for `search`, which
    /// reuses its scan).
    pub confidence_evaluations: usize,
    pub trace: Vec<TraceStep>,
    pub confidence: Confidence,
    /// The MEA surface of the e_max disk, where the method scanned it
    /// (`search`): what the SLAM loop lays over the surfaces of the frames
    /// before it. Not written out: it is read again only in memory.
    #[serde(skip)]
    pub surface: Option<Surface>,
}

impl Fix {
    /// The fix of a method whose confidence was judged on its own scan, so that
    /// nothing was spent on confidence alone (`search`, `global`).
    pub(crate) fn reusing_scan(
        (position, score): (Point, f64),
        evaluations: usize,
        trace: Vec<TraceStep>,
        confidence: Confidence,
    ) -> Fix {
        Fix {
            position,
            score,
            evaluations,
            confidence_evaluations: 0,
            trace,
            confidence,
            surface: None,
        }
    }

    /// The same fix, keeping the surface it was judged on.
    pub(crate) fn with_surface(self, surface: Option<Surface>) -> Fix {
        Fix { surface, ..self }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Paper,
    Adam,
    Search,
    Global,
}

impl Method {
    pub const ALL: [Method; 4] = [Method::Paper, Method::Adam, Method::Search, Method::Global];

    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Adam => "adam",
            Method::Search => "search",
            Method::Global => "global",
        }
    }
}

/// Settings of every method; a caller picks one with [`Method`].
#[derive(Clone, Debug, Default)]
pub struct AlignConfig {
    pub paper: PaperConfig,
    pub adam: AdamConfig,
    pub search: SearchConfig,
    pub global: GlobalConfig,
    pub accept: AcceptRule,
}

/// Aligns the frame behind `mea`. `prior` is ignored by [`Method::Global`] (it may
/// be `None` only for that method).
pub fn align(
    mea: &Mea,
    method: Method,
    prior: Option<Prior>,
    config: &AlignConfig,
) -> Result<Fix, AlignError> {
    if mea.windows().is_empty() {
        return Err(AlignError::EmptyFrame);
    }
    if mea.windows().dims() != mea.field().dims() {
        return Err(AlignError::DimsMismatch {
            frame: mea.windows().dims(),
            field: mea.field().dims(),
        });
    }
    let need_prior = || {
        prior.ok_or_else(|| {
            AlignError::InvalidPrior(format!("method {} needs a prior", method.name()))
        })
    };
    match method {
        Method::Paper => {
            let p = need_prior()?;
            p.validate()?;
            paper::align(mea, p, &config.paper, &config.accept)
        }
        Method::Adam => {
            let p = need_prior()?;
            p.validate()?;
            adam::align(mea, p, &config.adam, &config.accept)
        }
        Method::Search => {
            let p = need_prior()?;
            p.validate()?;
            search::align(mea, p, &config.search, &config.accept)
        }
        Method::Global => global::align(mea, &config.global, &config.accept),
    }
}

/// Every lattice node of the field within `radius` of `centre`: the positions a
/// scan evaluates. On nodes, frame windows laid at multiples of the cell size fall
/// exactly on field cells, so the scan reads stored vectors without interpolation.
pub(crate) fn lattice_disk(mea: &Mea, centre: Point, radius: f64) -> Vec<Point> {
    let grid = mea.field().grid();
    let s = grid.cell_m;
    let c = grid.to_cell(centre);
    let r_cells = (radius / s).ceil() as i64 + 1;
    let (c0, r0) = (c.col.round() as i64, c.row.round() as i64);
    let mut nodes = Vec::new();
    for dr in -r_cells..=r_cells {
        for dc in -r_cells..=r_cells {
            let (col, row) = (c0 + dc, r0 + dr);
            let p = Point::new(
                grid.origin_x + col as f64 * s,
                grid.origin_y - row as f64 * s,
            );
            if p.distance(centre) <= radius {
                nodes.push(p);
            }
        }
    }
    nodes
}

/// MEA at each of `points` that has a score, in their order; scored in parallel.
pub(crate) fn scan(mea: &Mea, points: &[Point]) -> Vec<(Point, f64)> {
    use rayon::prelude::*;
    points
        .par_iter()
        .filter_map(|&p| mea.score(p).map(|s| (p, s.score)))
        .collect()
}

/// The fix of a local method (`paper`, `adam`): the best step of its trace, with a
/// confidence from one scan of the e_max disk, so that the fix can be compared with
/// the rest of the surface. The trace always starts at a scored prior.
pub(crate) fn local_fix(
    mea: &Mea,
    prior: Prior,
    trace: Vec<TraceStep>,
    evaluations: usize,
    rule: &AcceptRule,
) -> Fix {
    let (position, score) = confidence::best_of(&trace).unwrap_or((prior.position, f64::NAN));
    let before = mea.evaluations();
    let nodes = lattice_disk(mea, prior.position, prior.emax_m);
    let (samples, windows) = consensus::scan_with_windows(mea, &nodes);
    let confidence = judge_fix(
        mea,
        (position, score),
        &samples,
        Some(&windows),
        Some(prior),
        rule,
    );
    Fix {
        position,
        score,
        evaluations,
        confidence_evaluations: mea.evaluations() - before,
        trace,
        confidence,
        surface: None,
    }
}

/// The confidence of the fix `(position, score)` against a scan of the surface
/// around it (`samples`, and the windows' best positions where they were kept), in
/// the units of `mea`'s field: every method judges its fix this one way.
pub(crate) fn judge_fix(
    mea: &Mea,
    (position, score): (Point, f64),
    samples: &[(Point, f64)],
    windows: Option<&consensus::WindowScores>,
    prior: Option<Prior>,
    rule: &AcceptRule,
) -> Confidence {
    let grid = mea.field().grid();
    let votes =
        windows.and_then(|w| w.votes(position, confidence::exclusion_radius(grid.window_m)));
    Confidence::assess(
        position,
        score,
        samples,
        votes,
        prior,
        grid.window_m,
        grid.cell_m,
        rule,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prior_needs_a_finite_position_and_a_bounded_emax() {
        let at = |x: f64, emax_m: f64| Prior {
            position: Point::new(x, 0.0),
            emax_m,
        };
        assert!(at(0.0, 30.0).validate().is_ok());
        assert!(at(0.0, MAX_EMAX_M).validate().is_ok());
        for bad in [
            at(f64::NAN, 30.0),
            at(0.0, 0.0),
            at(0.0, -5.0),
            at(0.0, f64::INFINITY),
            at(0.0, 1e9),
        ] {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains("prior"), "{e}");
        }
        let e = at(0.0, 1e9).validate().unwrap_err().to_string();
        assert!(e.contains("1000") && e.contains("global"), "{e}");
    }
}
