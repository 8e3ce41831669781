//! The JSON shape of a fix, as `embedmatch align --json` and the stream print it.

use super::aligner::OnlineFix;
use embedmatch_core::align::TraceStep;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceReport {
    pub margin: f64,
    pub z: f64,
    /// Share of the frame's windows that peak near the fix on their own.
    #[serde(default)]
    pub votes: Option<f64>,
    pub accepted: bool,
    /// Each condition of the acceptance rule the fix failed, in words.
    #[serde(default)]
    pub refused: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimingsReport {
    pub load: f64,
    pub rectify: f64,
    pub embed: f64,
    pub align: f64,
    pub total: f64,
}

/// One optimiser step: map position and MEA (`null` where not available).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceReport {
    pub x: f64,
    pub y: f64,
    pub score: Option<f64>,
}

impl From<&TraceStep> for TraceReport {
    fn from(t: &TraceStep) -> Self {
        Self {
            x: t.position.x,
            y: t.position.y,
            score: t.score,
        }
    }
}

/// A fix for machines. `lat`/`lon` are `null` for a field in local metres;
/// `heading_deg` and `scale` appear only when refined.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FixReport {
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    pub x: f64,
    pub y: f64,
    pub crs: String,
    pub score: f64,
    pub confidence: ConfidenceReport,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub heading_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub scale: Option<f64>,
    pub evaluations: usize,
    pub timings_ms: TimingsReport,
    pub trace: Vec<TraceReport>,
}

impl FixReport {
    pub fn new(fix: &OnlineFix, crs: &str) -> FixReport {
        let c = &fix.fix.confidence;
        let t = &fix.timings;
        FixReport {
            lat: fix.lat_lon.map(|l| l.lat),
            lon: fix.lat_lon.map(|l| l.lon),
            x: fix.fix.position.x,
            y: fix.fix.position.y,
            crs: crs.to_string(),
            score: fix.fix.score,
            confidence: ConfidenceReport {
                margin: c.margin,
                z: c.z,
                votes: c.votes,
                accepted: c.accepted,
                refused: c.refused.iter().map(ToString::to_string).collect(),
            },
            heading_deg: fix.heading_refined.then_some(fix.heading_deg),
            scale: fix.scale_refined.then_some(fix.scale),
            evaluations: fix.evaluations,
            timings_ms: TimingsReport {
                load: t.load_ms,
                rectify: t.rectify_ms,
                embed: t.embed_ms,
                align: t.align_ms,
                total: t.total_ms,
            },
            trace: fix.fix.trace.iter().map(TraceReport::from).collect(),
        }
    }
}
