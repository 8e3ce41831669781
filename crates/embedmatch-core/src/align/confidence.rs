//! How much to trust a fix. A flat MEA surface (uniform fields, snow) or a second
//! peak of nearly equal height means the position is ambiguous; a maximum on the
//! rim of the e_max disk means the truth may lie outside it. Either must be
//! rejectable, or the SLAM loop would pull a good estimate onto a wrong one.

use super::{Prior, TraceStep};
use crate::geom::Point;
use serde::{Deserialize, Serialize};

/// Peaks closer than this fraction of the window size belong to the same hill:
/// windows shifted by half their size still share half their ground.
pub const EXCLUSION_RADIUS_WINDOW_FRACTION: f64 = 0.5;

/// The acceptance rule: a fix is accepted when its margin over the best score
/// outside the exclusion radius, its z-score against the e_max surface and — if
/// the rule sets one — the share of windows that vote for it
/// ([`super::consensus`]) all clear these bars, and its peak is not on the rim of
/// the e_max disk.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AcceptRule {
    pub min_margin: f64,
    pub min_z: f64,
    /// Least share of windows whose own best node lies within the exclusion
    /// radius of the fix; a fix whose votes were not counted fails it.
    #[serde(default)]
    pub min_votes: Option<f64>,
    /// Least MEA at the fix: how much the frame must look like the map there.
    /// Votes say the windows agree on a place; across a season change they can
    /// agree on a peak that the changed shadows and crops have moved by 2–4 m,
    /// and the frames that resemble the map least carry those peaks.
    #[serde(default)]
    pub min_peak: Option<f64>,
    /// Least prominence ([`Confidence::prominence`]): the share of the peak's
    /// rise above the e_max surface's mean that clears the second mode. Unlike
    /// the peak and the margin it does not change when the whole surface is
    /// scaled or shifted — which is what another season, sensor or date does to
    /// how alike the frame and the map look — so a bar on it transfers.
    #[serde(default)]
    pub min_prominence: Option<f64>,
}

/// Calibrated with `embedmatch bench-synth --outside-share 0.3 --json --records` at
/// 30°, 60° and 75° noise (README, "Confidence"): correct fixes had z ≥ 3.2 and
/// margin ≥ 0.09, wrong ones off the rim z ≤ 2.8 and margin ≤ 0.045.
pub const DEFAULT_MIN_MARGIN: f64 = 0.02;
pub const DEFAULT_MIN_Z: f64 = 3.0;
/// A fix closer than this many cells to the e_max rim counts as on the rim: the
/// scan's outermost nodes lie within one cell of it.
pub const RIM_BAND_CELLS: f64 = 0.5;
/// A fix scoring below the best surface sample by more than this share of the
/// surface's contrast (peak − mean) has not reached the top of its hill: a local
/// optimiser stopped early. It is not accepted, even on the right hill.
pub const MAX_PEAK_GAP_FRACTION: f64 = 0.05;

/// Peaks (and window votes) closer than this to a fix belong to its hill.
pub(crate) fn exclusion_radius(window_m: f64) -> f64 {
    EXCLUSION_RADIUS_WINDOW_FRACTION * window_m
}

impl Default for AcceptRule {
    fn default() -> Self {
        Self {
            min_margin: DEFAULT_MIN_MARGIN,
            min_z: DEFAULT_MIN_Z,
            min_votes: None,
            min_peak: None,
            min_prominence: None,
        }
    }
}

/// One condition of the rule that a fix failed: what `align` tells its user
/// instead of a bare "not accepted".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "check", rename_all = "snake_case")]
pub enum Refusal {
    /// No sample farther than the exclusion radius: the margin is unmeasured.
    NoSecondPeak,
    /// A local optimiser stopped below the best surface sample.
    NotConverged {
        peak_gap: f64,
    },
    /// The fix lies on the e_max rim: the true maximum may lie outside.
    OnRim,
    Margin {
        value: f64,
        min: f64,
    },
    Z {
        value: f64,
        min: f64,
    },
    /// `value` is `None` when the optimiser did not count votes.
    Votes {
        value: Option<f64>,
        min: f64,
    },
    Peak {
        value: f64,
        min: f64,
    },
    Prominence {
        value: f64,
        min: f64,
    },
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::NoSecondPeak => write!(f, "no second peak to measure the margin against"),
            Refusal::NotConverged { peak_gap } => {
                write!(
                    f,
                    "optimiser stopped {peak_gap:.4} below the best surface sample"
                )
            }
            Refusal::OnRim => write!(f, "fix on the e_max rim"),
            Refusal::Margin { value, min } => write!(f, "margin {value:.4} < {min:.4}"),
            Refusal::Z { value, min } => write!(f, "z {value:.2} < {min:.2}"),
            Refusal::Votes { value: None, min } => {
                write!(f, "window votes not counted (needed {:.0} %)", 100.0 * min)
            }
            Refusal::Votes {
                value: Some(v),
                min,
            } => write!(f, "window votes {:.0} % < {:.0} %", 100.0 * v, 100.0 * min),
            Refusal::Peak { value, min } => {
                write!(
                    f,
                    "MEA at the fix {value:.3} < {min:.3} (frame too unlike the map)"
                )
            }
            Refusal::Prominence { value, min } => {
                write!(f, "prominence {value:.3} < {min:.3}")
            }
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Confidence {
    /// MEA at the fix.
    pub peak: f64,
    /// Best MEA found farther than the exclusion radius from the fix.
    pub second: Option<f64>,
    /// `peak − second`; negative when a better position exists elsewhere.
    pub margin: f64,
    /// `(peak − mean) / std` over the surface samples.
    pub z: f64,
    /// `peak − mean` over the surface samples: how far the peak rises.
    #[serde(default)]
    pub contrast: f64,
    /// `margin / contrast`: the share of the peak's rise that clears the second
    /// mode (1: the rest of the disk is flat at its mean; 0: a second peak as
    /// high). 0 where the surface has no contrast.
    #[serde(default)]
    pub prominence: f64,
    /// The fix lies within half a cell of the e_max rim.
    pub on_rim: bool,
    /// Best surface sample minus the fix's score (> 0: the optimiser stopped short).
    pub peak_gap: f64,
    /// How many surface samples the statistics used.
    pub samples: usize,
    /// The surface's shape allows acceptance (a second peak was measured, the
    /// optimiser converged, the fix is off the rim); the rule's thresholds decide.
    /// Kept apart so that a rule can be calibrated from recorded fixes.
    #[serde(default)]
    pub eligible: bool,
    pub accepted: bool,
    /// Share of the windows whose own best scanned node lies within the exclusion
    /// radius of the fix; `None` where the optimiser did not count them.
    #[serde(default)]
    pub votes: Option<f64>,
    /// Every condition the fix failed; empty exactly when accepted.
    #[serde(default)]
    pub refused: Vec<Refusal>,
}

impl Confidence {
    /// Assesses a fix against surface samples (positions with their MEA) and the
    /// windows' votes, where counted.
    #[allow(clippy::too_many_arguments)]
    pub fn assess(
        fix: Point,
        peak: f64,
        samples: &[(Point, f64)],
        votes: Option<f64>,
        prior: Option<Prior>,
        window_m: f64,
        cell_m: f64,
        rule: &AcceptRule,
    ) -> Confidence {
        let radius = exclusion_radius(window_m);
        let second = samples
            .iter()
            .filter(|(p, _)| p.distance(fix) > radius)
            .map(|&(_, s)| s)
            .fold(None, |m: Option<f64>, s| Some(m.map_or(s, |m| m.max(s))));
        let n = samples.len() as f64;
        let (mean, std) = if samples.is_empty() {
            (peak, 0.0)
        } else {
            let mean = samples.iter().map(|s| s.1).sum::<f64>() / n;
            let var = samples.iter().map(|s| (s.1 - mean).powi(2)).sum::<f64>() / n;
            (mean, var.sqrt())
        };
        let z = if std > 0.0 { (peak - mean) / std } else { 0.0 };
        let margin = second.map_or(0.0, |s| peak - s);
        let contrast = peak - mean;
        let prominence = if contrast > 0.0 {
            margin / contrast
        } else {
            0.0
        };
        let best = samples.iter().map(|s| s.1).fold(peak, f64::max);
        let peak_gap = best - peak;
        let converged = peak_gap <= MAX_PEAK_GAP_FRACTION * (best - mean).max(0.0);
        let on_rim =
            prior.is_some_and(|p| fix.distance(p.position) > p.emax_m - RIM_BAND_CELLS * cell_m);
        let eligible = second.is_some() && converged && !on_rim;
        let mut refused = Vec::new();
        if second.is_none() {
            refused.push(Refusal::NoSecondPeak);
        }
        if !converged {
            refused.push(Refusal::NotConverged { peak_gap });
        }
        if on_rim {
            refused.push(Refusal::OnRim);
        }
        if !reaches(margin, rule.min_margin) {
            refused.push(Refusal::Margin {
                value: margin,
                min: rule.min_margin,
            });
        }
        if !reaches(z, rule.min_z) {
            refused.push(Refusal::Z {
                value: z,
                min: rule.min_z,
            });
        }
        if let Some(min) = rule.min_votes {
            if !votes.is_some_and(|v| v >= min) {
                refused.push(Refusal::Votes { value: votes, min });
            }
        }
        if let Some(min) = rule.min_peak {
            if !reaches(peak, min) {
                refused.push(Refusal::Peak { value: peak, min });
            }
        }
        if let Some(min) = rule.min_prominence {
            if !reaches(prominence, min) {
                refused.push(Refusal::Prominence {
                    value: prominence,
                    min,
                });
            }
        }
        let accepted = refused.is_empty();
        Confidence {
            peak,
            second,
            margin,
            z,
            contrast,
            prominence,
            on_rim,
            peak_gap,
            samples: samples.len(),
            eligible,
            accepted,
            votes,
            refused,
        }
    }
}

/// `value ≥ min`; a NaN statistic never reaches its bar.
fn reaches(value: f64, min: f64) -> bool {
    value >= min
}

/// The best-scoring step of a trace.
pub(crate) fn best_of(trace: &[TraceStep]) -> Option<(Point, f64)> {
    trace
        .iter()
        .filter_map(|t| t.score.map(|s| (t.position, s)))
        .fold(None, |best, (p, s)| match best {
            Some((_, bs)) if bs >= s => best,
            _ => Some((p, s)),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(peak_at: Point, peak: f64, other: f64) -> Vec<(Point, f64)> {
        let mut v = vec![(peak_at, peak)];
        for i in 0..40 {
            let a = i as f64 * 0.157;
            v.push((
                peak_at + Point::new(a.cos(), a.sin()) * 15.0,
                other + 0.001 * (i % 7) as f64,
            ));
        }
        v
    }

    #[test]
    fn a_clear_peak_is_accepted_and_an_ambiguous_one_is_not() {
        let rule = AcceptRule::default();
        let o = Point::new(0.0, 0.0);
        let clear = Confidence::assess(o, 0.9, &ring(o, 0.9, 0.5), None, None, 16.0, 4.0, &rule);
        assert!(clear.accepted, "{clear:?}");
        let flat = Confidence::assess(o, 0.9, &ring(o, 0.9, 0.895), None, None, 16.0, 4.0, &rule);
        assert!(!flat.accepted && flat.margin < rule.min_margin, "{flat:?}");
        assert!(
            flat.refused
                .iter()
                .any(|r| matches!(r, Refusal::Margin { .. })),
            "{flat:?}"
        );
        assert!(clear.refused.is_empty());
    }

    #[test]
    fn a_peak_on_the_rim_is_rejected() {
        let rule = AcceptRule::default();
        let o = Point::new(0.0, 0.0);
        let prior = Prior {
            position: Point::new(-18.0, 0.0),
            emax_m: 19.0,
        };
        let c = Confidence::assess(
            o,
            0.9,
            &ring(o, 0.9, 0.5),
            None,
            Some(prior),
            16.0,
            4.0,
            &rule,
        );
        assert!(c.on_rim && !c.accepted);
        assert_eq!(c.refused, vec![Refusal::OnRim]);
    }

    #[test]
    fn a_fix_below_the_top_of_its_hill_is_rejected() {
        let rule = AcceptRule::default();
        let o = Point::new(0.0, 0.0);
        let mut surface = ring(o, 0.9, 0.5);
        surface.push((Point::new(2.0, 0.0), 0.95));
        let c = Confidence::assess(o, 0.9, &surface, None, None, 16.0, 4.0, &rule);
        assert!(c.peak_gap > 0.04 && !c.accepted, "{c:?}");
    }

    #[test]
    fn a_clear_peak_that_resembles_the_map_too_little_is_rejected() {
        let rule = AcceptRule {
            min_peak: Some(0.69),
            ..AcceptRule::default()
        };
        let o = Point::new(0.0, 0.0);
        let faint = Confidence::assess(o, 0.68, &ring(o, 0.68, 0.3), None, None, 16.0, 4.0, &rule);
        assert!(
            faint.eligible && faint.margin > 0.3 && !faint.accepted,
            "{faint:?}"
        );
        let alike = Confidence::assess(o, 0.7, &ring(o, 0.7, 0.3), None, None, 16.0, 4.0, &rule);
        assert!(alike.accepted, "{alike:?}");
    }
}
