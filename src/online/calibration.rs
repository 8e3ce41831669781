//! Acceptance thresholds per embedder and window size. The defaults of
//! [`AcceptRule`] were calibrated on synthetic fields; a real embedder's MEA
//! surfaces have their own contrast — which also changes with the window the
//! field pools over — so thresholds are measured on evaluation frames and stored
//! here by embedder name and window side.

use crate::align::AcceptRule;
use crate::embed::EmbedderIdentity;

/// One calibrated rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibratedRule {
    pub embedder: &'static str,
    pub window_m: f64,
    /// What `align` reports as accepted: precision first.
    pub rule: AcceptRule,
    /// What a tracking loop fuses: recall first. The loop weighs each fix by its
    /// σ and refuses one far from its prediction, so a fix 2–3 m off still
    /// helps it; going without fixes lets odometry drift.
    pub loop_rule: AcceptRule,
}

/// EfficientNet-Lite0, 8 m windows on 4 m cells (the prep default). Calibrated
/// on scene seed 3 (`embedmatch eval --frames 150 --seed 7 --methods search
/// --refine-scale 0.05`, 150 correct priors ≤ 19 m off and 38 wrong ones 5–20 m
/// beyond e_max), validated on scene seed 1 with the same draw: the rule with the
/// highest precision that accepted no wrong prior and still accepts about half
/// the frames. Calibration: 49 % accepted, 97.3 % of them within 2 m; validation:
/// 29 % accepted, 97.7 % within 2 m; no wrong prior in either. No threshold pair
/// reaches 99 % at a useful share: the 2–3 m fixes the rule lets through have the
/// margins and z of correct ones (biased peaks on the true hill).
pub const EFFNET_8M_MIN_MARGIN: f64 = 0.03;
pub const EFFNET_8M_MIN_Z: f64 = 3.25;
/// The loop's rule for the same field: on the calibration scene 77 % accepted,
/// 90 % of them within 2 m, 1 of 38 wrong priors; on the validation scene 53 %,
/// 91 %, none. On the 3 km demo flights (seeds 1–3) it keeps the maximum error at
/// 4.46 / 4.86 / 3.07 m where the precision-first rule gives 8.38 / 6.38 / 4.34 m
/// with half as many fixes.
pub const EFFNET_8M_LOOP_MIN_MARGIN: f64 = 0.035;
pub const EFFNET_8M_LOOP_MIN_Z: f64 = 2.0;

/// EfficientNet-Lite0, 16 m windows on 4 m cells (the paper's proportions):
/// measured on 80 correct-prior frames (19 m off) and 80 wrong-prior frames (truth
/// 45 m off, e_max 30 m), seeds 5 and 11: wrong-prior fixes that were not on the
/// rim had margin ≤ 0.031 and z ≤ 2.4; with margin ≥ 0.035 and z ≥ 2.0, 79 % of
/// correct-prior frames are accepted, no wrong-prior one, and every accepted fix
/// is on the true hill (≤ 6 m) — but only 70 % are within 2 m. The synthetic
/// default z ≥ 3 would reject nearly all: these MEA surfaces are broad (peak width
/// ≈ the 16 m window), so their z-scores are low.
pub const EFFNET_16M_MIN_MARGIN: f64 = 0.035;
pub const EFFNET_16M_MIN_Z: f64 = 2.0;

pub const CALIBRATED_RULES: &[CalibratedRule] = &[
    CalibratedRule {
        embedder: crate::embed::effnet::EMBEDDER_NAME,
        window_m: 8.0,
        rule: AcceptRule {
            min_margin: EFFNET_8M_MIN_MARGIN,
            min_z: EFFNET_8M_MIN_Z,
        },
        loop_rule: AcceptRule {
            min_margin: EFFNET_8M_LOOP_MIN_MARGIN,
            min_z: EFFNET_8M_LOOP_MIN_Z,
        },
    },
    CalibratedRule {
        embedder: crate::embed::effnet::EMBEDDER_NAME,
        window_m: 16.0,
        rule: AcceptRule {
            min_margin: EFFNET_16M_MIN_MARGIN,
            min_z: EFFNET_16M_MIN_Z,
        },
        loop_rule: AcceptRule {
            min_margin: EFFNET_16M_MIN_MARGIN,
            min_z: EFFNET_16M_MIN_Z,
        },
    },
];

/// The calibrated rule for the embedder that made a field and the window it
/// pools over — for a window without its own calibration, that of the nearest
/// calibrated window of the same embedder; the synthetic-field defaults for any
/// other embedder.
pub fn accept_rule_for(identity: &EmbedderIdentity, window_m: f64) -> AcceptRule {
    calibrated(identity, window_m).map_or_else(AcceptRule::default, |r| r.rule)
}

/// As [`accept_rule_for`], the rule a tracking loop fuses fixes by.
pub fn loop_rule_for(identity: &EmbedderIdentity, window_m: f64) -> AcceptRule {
    calibrated(identity, window_m).map_or_else(AcceptRule::default, |r| r.loop_rule)
}

fn calibrated(identity: &EmbedderIdentity, window_m: f64) -> Option<&'static CalibratedRule> {
    CALIBRATED_RULES
        .iter()
        .filter(|r| r.embedder == identity.name)
        .min_by(|a, b| {
            (a.window_m - window_m)
                .abs()
                .total_cmp(&(b.window_m - window_m).abs())
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(name: &str) -> EmbedderIdentity {
        EmbedderIdentity {
            name: name.into(),
            dims: 112,
            weights_sha256: String::new(),
            preprocessing: String::new(),
        }
    }

    #[test]
    fn rules_follow_the_window_and_fall_back_to_the_nearest() {
        let e = id(crate::embed::effnet::EMBEDDER_NAME);
        assert_eq!(accept_rule_for(&e, 8.0).min_z, EFFNET_8M_MIN_Z);
        assert_eq!(accept_rule_for(&e, 16.0).min_z, EFFNET_16M_MIN_Z);
        assert_eq!(accept_rule_for(&e, 10.0).min_z, EFFNET_8M_MIN_Z);
        assert_eq!(accept_rule_for(&e, 32.0).min_z, EFFNET_16M_MIN_Z);
        assert_eq!(
            accept_rule_for(&id("synthetic"), 8.0),
            AcceptRule::default()
        );
        assert_eq!(loop_rule_for(&e, 8.0).min_z, EFFNET_8M_LOOP_MIN_Z);
        assert!(loop_rule_for(&e, 8.0).min_z < accept_rule_for(&e, 8.0).min_z);
    }
}
