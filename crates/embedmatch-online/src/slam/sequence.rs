//! Temporal evidence: fixes that agree with each other after odometry.
//!
//! One frame's confidence judges a fix by the shape of one MEA surface, and its
//! bars for how alike the frame and the map look (votes, peak MEA) refuse most
//! correct fixes under another season or sensor. A run of fixes tells more:
//! where each fix is right, the offset between it and dead reckoning
//! (`fix − odometry_only`) changes only by the odometry's error between them,
//! while wrong fixes (look-alike places, a prior beyond e_max) scatter. The
//! loop keeps the recent fixes whose own surface shows a unique peak (a margin
//! over the second mode, not on the disk's rim) and accepts a fix once enough of
//! them agree with it.
//!
//! Agreeing fixes are accepted in two cases, and only these:
//! - they also agree with the loop's prediction (odometry since the last
//!   accepted fix), within a tighter gate than a confident fix's: the
//!   sequence then only adds evidence the frame's own bars could not give, and
//!   the fix is fused as any other;
//! - they contradict the prediction, and each of them is one the frame's
//!   confidence accepts: the odometry jumped, and the fix replaces the estimate.
//!
//! So a run of fixes that agree with each other but neither with the prediction
//! nor with the frame rule is never followed. What a single frame cannot show a
//! sequence cannot either: over repeated texture (a grid of identical fields)
//! every copy scores alike, the margin is small, and such fixes never become
//! candidates, however consistent a wrong copy is from frame to frame.

use embedmatch_core::align::Fix;
use embedmatch_core::geom::Point;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Fixes of the last this many image points Embed Match ran on are compared.
pub const DEFAULT_WINDOW: usize = 6;
/// A fix is accepted when it and at least this many fixes in the window, itself
/// included, agree.
pub const DEFAULT_AGREE: usize = 3;
/// Smallest margin of the peak over the second mode (MEA) for a fix to be a
/// candidate: above every wrong fix of the 14-domain appearance suite
/// (effnet-lite0, 8 m field; search fixes more than 5 m off had margins of at
/// most 0.038; the fixes within 2 m had a median of 0.063–0.099 per domain).
/// At 0.03, two fixes about 20 m off with margins of 0.032 and 0.035 were
/// accepted on the procedural flights of scenes 51 and 52.
pub const DEFAULT_MIN_MARGIN: f64 = 0.04;
/// Two fixes agree when their offsets from dead reckoning differ by at most
/// this many combined σ (both fixes' and the odometry's between them).
pub const DEFAULT_GATE_SIGMAS: f64 = 3.0;
/// Two fixes with more odometry σ than this between them (metres) are not
/// compared: across a step the odometry lost, its σ makes the gate so wide that
/// agreement says nothing.
pub const DEFAULT_MAX_BETWEEN_SIGMA_M: f64 = 3.0;
/// A run of fixes that the frames refuse is fused only when the newest lies
/// within this many combined σ of the loop's prediction (the loop's own
/// innovation gate is 3σ). On 180 procedural flights (docs/RESULTS.md) the 225
/// fixes within 5 m of the truth that the rule accepted lay at most 1.43σ from
/// the prediction (median 0.42σ, 95th percentile 1.04σ); the one it accepted
/// far off, a look-alike 21 m away over a flight's repeated fields that three
/// frames in a row scored alike, lay at 2.92σ, and the loop then fused a second
/// look-alike 30 m off from it.
pub const DEFAULT_PREDICTION_GATE_SIGMAS: f64 = 2.0;

/// When a run of fixes that agree is accepted although one frame's confidence
/// refuses each of them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceRule {
    pub window: usize,
    pub agree: usize,
    pub min_margin: f64,
    pub gate_sigmas: f64,
    pub max_between_sigma_m: f64,
    /// How near the prediction, in combined σ, a run the frames refuse must
    /// lie to be fused ([`DEFAULT_PREDICTION_GATE_SIGMAS`]). The loop's own
    /// innovation gate (3σ) still applies: a wider value acts as 3σ.
    #[serde(default = "default_prediction_gate_sigmas")]
    pub prediction_gate_sigmas: f64,
}

fn default_prediction_gate_sigmas() -> f64 {
    DEFAULT_PREDICTION_GATE_SIGMAS
}

impl Default for SequenceRule {
    fn default() -> Self {
        Self {
            window: DEFAULT_WINDOW,
            agree: DEFAULT_AGREE,
            min_margin: DEFAULT_MIN_MARGIN,
            gate_sigmas: DEFAULT_GATE_SIGMAS,
            max_between_sigma_m: DEFAULT_MAX_BETWEEN_SIGMA_M,
            prediction_gate_sigmas: DEFAULT_PREDICTION_GATE_SIGMAS,
        }
    }
}

impl SequenceRule {
    pub fn validate(&self) -> Result<(), String> {
        if self.agree < 2 || self.window < self.agree {
            return Err(format!(
                "sequence rule: {} agreeing fixes in a window of {} (need 2 ≤ agree ≤ window)",
                self.agree, self.window
            ));
        }
        if !(self.min_margin.is_finite() && self.min_margin >= 0.0) {
            return Err("sequence rule: the minimum margin must be a non-negative number".into());
        }
        if !(self.gate_sigmas.is_finite() && self.gate_sigmas > 0.0) {
            return Err("sequence rule: the gate must be a positive number of σ".into());
        }
        if !(self.max_between_sigma_m.is_finite() && self.max_between_sigma_m > 0.0) {
            return Err("sequence rule: the odometry σ between fixes must be positive".into());
        }
        if !(self.prediction_gate_sigmas.is_finite() && self.prediction_gate_sigmas > 0.0) {
            return Err(
                "sequence rule: the gate on the prediction must be a positive number of σ".into(),
            );
        }
        Ok(())
    }

    /// Whether a fix's own surface shows a unique peak: the only fixes the rule
    /// compares.
    pub fn is_candidate(&self, fix: &Fix) -> bool {
        let c = &fix.confidence;
        fix.position.is_finite() && c.eligible && !c.on_rim && c.margin >= self.min_margin
    }
}

/// A candidate fix with where dead reckoning stood when it was made.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Candidate {
    /// The image point's index.
    index: usize,
    /// Whether the frame's own confidence accepted it.
    confident: bool,
    /// `fix − odometry_only`: constant along the track where both are right.
    offset: Point,
    /// Σ of the odometry steps' σ from the start to this point, metres.
    odometry_sigma_m: f64,
}

/// How many recent candidates agree with a new one, the new one included.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Agreement {
    pub all: usize,
    /// Those the frame's own confidence accepted.
    pub confident: usize,
}

/// The recent candidates and the agreement between them.
#[derive(Clone, Debug, Default)]
pub struct FixSequence {
    candidates: VecDeque<Candidate>,
}

impl FixSequence {
    /// Records the candidate at image point `index` (`confident`: the frame's
    /// confidence accepted it) and returns how many of the candidates within the
    /// rule's window (`span` image points) agree with it, itself included.
    #[allow(clippy::too_many_arguments)]
    pub fn add(
        &mut self,
        rule: &SequenceRule,
        span: usize,
        index: usize,
        confident: bool,
        offset: Point,
        odometry_sigma_m: f64,
        fix_sigma_m: f64,
    ) -> Agreement {
        while self
            .candidates
            .front()
            .is_some_and(|c| c.index + span <= index)
        {
            self.candidates.pop_front();
        }
        let mut agreement = Agreement {
            all: 1,
            confident: usize::from(confident),
        };
        for c in &self.candidates {
            let between = (odometry_sigma_m - c.odometry_sigma_m).abs();
            let sigma = (2.0 * fix_sigma_m * fix_sigma_m + between * between).sqrt();
            if between <= rule.max_between_sigma_m
                && c.offset.distance(offset) <= rule.gate_sigmas * sigma
            {
                agreement.all += 1;
                agreement.confident += usize::from(c.confident);
            }
        }
        self.candidates.push_back(Candidate {
            index,
            confident,
            offset,
            odometry_sigma_m,
        });
        agreement
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rule_written_before_the_prediction_gate_reads_it_as_the_default() {
        let old = r#"{"window":6,"agree":3,"min_margin":0.04,"gate_sigmas":3.0,"max_between_sigma_m":3.0}"#;
        let rule: SequenceRule = serde_json::from_str(old).unwrap();
        assert_eq!(rule, SequenceRule::default());
        let bad = SequenceRule {
            prediction_gate_sigmas: f64::NAN,
            ..SequenceRule::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn agreement_counts_only_recent_fixes_within_the_gate() {
        let rule = SequenceRule::default();
        let mut seq = FixSequence::default();
        let at = |x: f64| Point::new(x, 0.0);
        let n = |all, confident| Agreement { all, confident };
        assert_eq!(seq.add(&rule, 6, 0, true, at(0.0), 0.0, 1.0), n(1, 1));
        // 3σ of √2 m: 4.2 m apart agree, 4.3 m do not.
        assert_eq!(seq.add(&rule, 6, 1, false, at(4.2), 0.0, 1.0), n(2, 1));
        assert_eq!(seq.add(&rule, 6, 2, false, at(8.5), 0.0, 1.0), n(1, 0));
        // Odometry σ between two fixes widens the gate (3σ of √(2 + 2.5²) m)…
        assert_eq!(seq.add(&rule, 6, 3, true, at(16.5), 2.5, 1.0), n(2, 1));
        // …until it says nothing: past 3 m of σ between them, no comparison.
        assert_eq!(seq.add(&rule, 6, 4, true, at(8.5), 3.1, 1.0), n(1, 1));
        // Index 0 and 1 have left the window of 6 points at index 7.
        assert_eq!(seq.add(&rule, 6, 7, false, at(1.0), 0.0, 1.0), n(1, 0));
    }

    #[test]
    fn nonsense_rules_are_refused() {
        let bad = |f: fn(&mut SequenceRule)| {
            let mut r = SequenceRule::default();
            f(&mut r);
            r.validate().is_err()
        };
        assert!(bad(|r| r.agree = 1));
        assert!(bad(|r| r.window = 2));
        assert!(bad(|r| r.min_margin = f64::NAN));
        assert!(bad(|r| r.gate_sigmas = 0.0));
        assert!(bad(|r| r.max_between_sigma_m = -1.0));
        assert!(SequenceRule::default().validate().is_ok());
    }
}
