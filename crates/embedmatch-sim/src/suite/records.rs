//! One fix as the acceptance rules see it, and a candidate rule's verdict on it.
//!
//! An evaluation records every fix's confidence measures whatever rule it ran
//! under (`eval.json`'s `per_frame`), so any other rule can be applied to the
//! same fixes afterwards: that is how the suite compares and calibrates rules
//! without aligning again.

use super::super::eval::metrics::{Outcome, PRECISION_RADIUS_M};
use serde::Serialize;

/// The measures of one fix that a rule may use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixRecord {
    /// Distance of the fix from the truth; `None` when alignment failed.
    pub error_m: Option<f64>,
    pub wrong_prior: bool,
    /// Shape checks passed: a second mode, converged, off the rim.
    pub eligible: bool,
    pub peak: f64,
    pub margin: f64,
    pub z: f64,
    pub prominence: f64,
    pub votes: Option<f64>,
}

impl FixRecord {
    /// The record of an evaluation outcome; a failed alignment has no measures.
    pub fn from_outcome(o: &Outcome) -> FixRecord {
        let d = &o.detail;
        let f = |k: &str| d.get(k).and_then(|v| v.as_f64());
        let measured = o.error_m.is_some() && f("score").is_some();
        FixRecord {
            error_m: o.error_m,
            wrong_prior: o.wrong_prior,
            eligible: measured && d.get("eligible").and_then(|v| v.as_bool()) == Some(true),
            peak: f("score").unwrap_or(f64::NAN),
            margin: f("margin").unwrap_or(f64::NAN),
            z: f("z").unwrap_or(f64::NAN),
            prominence: f("prominence").unwrap_or(f64::NAN),
            votes: f("votes"),
        }
    }

    /// A correct prior whose fix landed within the precision radius.
    pub fn is_good(&self) -> bool {
        !self.wrong_prior && self.error_m.is_some_and(|e| e <= PRECISION_RADIUS_M)
    }
}

/// A candidate rule: the bars of a rule file (an absent bar is no bar).
pub use embedmatch_online::rule_file::RuleBars as Bars;

/// What the suite asks of a rule's bars.
pub trait Verdict {
    /// Whether the rule accepts the fix, as
    /// [`embedmatch_core::align::Confidence::assess`] decides (eligible and every
    /// bar reached; a NaN never reaches a bar).
    fn accepts(&self, r: &FixRecord) -> bool;
    /// The bars in words, as the tables print them.
    fn describe(&self) -> String;
}

impl Verdict for Bars {
    fn accepts(&self, r: &FixRecord) -> bool {
        let reaches = |v: f64, bar: Option<f64>| bar.is_none_or(|b| v >= b);
        r.eligible
            && reaches(r.margin, self.min_margin)
            && reaches(r.z, self.min_z)
            && reaches(r.peak, self.min_peak)
            && reaches(r.prominence, self.min_prominence)
            && self
                .min_votes
                .is_none_or(|b| r.votes.is_some_and(|v| v >= b))
    }

    fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some(v) = self.min_votes {
            parts.push(format!("votes ≥ {v:.2}"));
        }
        if let Some(v) = self.min_prominence {
            parts.push(format!("prominence ≥ {v:.3}"));
        }
        if let Some(v) = self.min_z {
            parts.push(format!("z ≥ {v:.2}"));
        }
        if let Some(v) = self.min_margin {
            parts.push(format!("margin ≥ {v:.3}"));
        }
        if let Some(v) = self.min_peak {
            parts.push(format!("MEA ≥ {v:.2}"));
        }
        if parts.is_empty() {
            "shape checks only".into()
        } else {
            parts.join(", ")
        }
    }
}

/// A rule's counts on one domain's fixes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Correct priors.
    pub frames: usize,
    /// Correct priors whose fix is within the precision radius.
    pub good: usize,
    /// Accepted fixes, wrong priors included.
    pub accepted: usize,
    /// Accepted fixes within the precision radius of the truth (correct priors).
    pub accepted_good: usize,
    /// Accepted correct priors.
    pub accepted_right_prior: usize,
    pub wrong_priors: usize,
    pub wrong_accepted: usize,
}

impl Counts {
    pub fn of(bars: &Bars, records: &[FixRecord]) -> Counts {
        let mut c = Counts::default();
        for r in records {
            let accepted = bars.accepts(r);
            if r.wrong_prior {
                c.wrong_priors += 1;
                c.wrong_accepted += usize::from(accepted);
            } else {
                c.frames += 1;
                c.good += usize::from(r.is_good());
                c.accepted_right_prior += usize::from(accepted);
                c.accepted_good += usize::from(accepted && r.is_good());
            }
            c.accepted += usize::from(accepted);
        }
        c
    }

    pub fn add(&mut self, o: &Counts) {
        self.frames += o.frames;
        self.good += o.good;
        self.accepted += o.accepted;
        self.accepted_good += o.accepted_good;
        self.accepted_right_prior += o.accepted_right_prior;
        self.wrong_priors += o.wrong_priors;
        self.wrong_accepted += o.wrong_accepted;
    }

    /// Accepted fixes within the precision radius, over every accepted fix
    /// (wrong priors included); `None` when nothing was accepted.
    pub fn precision(&self) -> Option<f64> {
        (self.accepted > 0).then(|| self.accepted_good as f64 / self.accepted as f64)
    }

    /// Share of the fixes within the precision radius that were accepted;
    /// `None` when there were none.
    pub fn recall(&self) -> Option<f64> {
        (self.good > 0).then(|| self.accepted_good as f64 / self.good as f64)
    }

    /// Accepted share of the correct priors.
    pub fn accepted_share(&self) -> f64 {
        self.accepted_right_prior as f64 / self.frames.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(error_m: f64, wrong: bool, votes: f64, prominence: f64) -> FixRecord {
        FixRecord {
            error_m: Some(error_m),
            wrong_prior: wrong,
            eligible: true,
            peak: 0.6,
            margin: 0.05,
            z: 4.0,
            prominence,
            votes: Some(votes),
        }
    }

    #[test]
    fn counts_follow_the_definitions() {
        let records = [
            rec(0.5, false, 0.6, 0.5),
            rec(3.0, false, 0.6, 0.5),
            rec(1.0, false, 0.2, 0.5),
            rec(40.0, true, 0.7, 0.6),
            FixRecord {
                eligible: false,
                ..rec(0.2, false, 0.9, 0.9)
            },
        ];
        let bars = Bars {
            min_votes: Some(0.5),
            ..Bars::default()
        };
        let c = Counts::of(&bars, &records);
        assert_eq!((c.frames, c.good, c.wrong_priors), (4, 3, 1));
        assert_eq!((c.accepted, c.accepted_good, c.wrong_accepted), (3, 1, 1));
        assert_eq!(c.precision(), Some(1.0 / 3.0));
        assert_eq!(c.recall(), Some(1.0 / 3.0));
        let stricter = Bars {
            min_prominence: Some(0.55),
            ..bars
        };
        assert_eq!(Counts::of(&stricter, &records).accepted, 1);
        // A measure that is NaN never reaches its bar.
        let unmeasured = FixRecord {
            prominence: f64::NAN,
            ..rec(0.1, false, 0.9, 0.9)
        };
        assert!(!stricter.accepts(&unmeasured) && bars.accepts(&unmeasured));
    }
}
