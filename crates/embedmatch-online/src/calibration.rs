//! Acceptance thresholds per embedder and window size. The defaults of
//! [`AcceptRule`] were calibrated on synthetic fields; a real embedder's MEA
//! surfaces have their own contrast — which also changes with the window the
//! field pools over — so thresholds are measured on evaluation frames and stored
//! here by embedder name and window side.

use embedmatch_core::align::AcceptRule;
use embedmatch_embed::EmbedderIdentity;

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

/// EfficientNet-Lite0, 8 m windows on 4 m cells (the prep default): the share of
/// windows that vote for the fix ([`embedmatch_core::align::AcceptRule::min_votes`])
/// alone, chosen by leave-one-domain-out on the appearance-domain suite
/// (`tools/domain-suite.sh`: 14 domains — procedural scenes 21–24 with summer map
/// and autumn frames and the reverse, an oblique 15–30° domain, and the wildnav
/// tiles under another camera and day, another season, oblique frames, 40 m and
/// 200 m frames; 60 correct and 15 wrong priors each, `search --refine-scale
/// 0.05`). Among the rules on votes, prominence and z that keep every
/// calibration domain at ≥ 99 % precision with no wrong prior, the one with the
/// most accepted fixes within 2 m: chosen on all 14 it is votes ≥ 0.70 (34.6 %
/// accepted, 291 of 291 within 2 m, 0 of 210 wrong priors). Held out one at a
/// time, 13 of 14 domains keep 100 % precision (the oblique procedural domain
/// 93.8 %, 15 of 16); recall 9–37 % across the procedural season change, 76–92 %
/// on the tiles under a camera or season change, 13–26 % at 40 m and 200 m
/// frames. The rule it replaces (votes ≥ 0.46 and MEA at the fix ≥ 0.69,
/// calibrated on one procedural season) put 92.9 % and 88.9 % of its accepted
/// fixes within 2 m on two of these domains: the MEA bar measures how alike two
/// images look, which the domain sets, not whether the fix is right.
pub const EFFNET_8M_MIN_VOTES: f64 = 0.70;
/// The loop's rule for the same field, recall first: margin ≥ 0.035 and z ≥ 2.0
/// (68 % / 49 % accepted on the calibration scenes, plain MEA; 72 % / 54 % with
/// the window weights, 4 and 2 wrong priors) and a low vote bar that only
/// refuses what few windows support — on the runs above it cut the wrong priors
/// accepted from 5/3/6/8/1 to 2/2/2/5/1 (wildnav 4 → 0, same season 5 → 2) for
/// 1–3 % of the accepted correct ones. On the 3 km demo flights (seeds 1–3) the
/// maximum error is 3.80 / 4.80 / 3.36 m with the window weights; with the plain
/// MEA 4.75 / 4.86 / 3.01 m (margin/z alone: 4.46 / 4.86 / 3.07 m; votes ≥ 0.30
/// alone: 4.28 / 4.92 / 4.98 m).
pub const EFFNET_8M_LOOP_MIN_MARGIN: f64 = 0.035;
pub const EFFNET_8M_LOOP_MIN_Z: f64 = 2.0;
pub const EFFNET_8M_LOOP_MIN_VOTES: f64 = 0.20;

/// EfficientNet-Lite0, 16 m windows on 4 m cells (the paper's proportions).
/// Measured like the 8 m rule (same eval runs on fields prepped with
/// `--window-m 16`, window weights on). The field itself is the limit: 21–32 %
/// of cross-season frames within 1 m and 45–68 % within 2 m (8 m: 38–60 /
/// 65–82 %), so no rule brings its cross-season fixes to 99 % within 2 m at a
/// useful acceptance. The margin/z rule used before (margin ≥ 0.035, z ≥ 2.0,
/// set on 80 frames) accepted 19 of 500 wrong priors on these runs. `align`
/// asks for votes ≥ 0.50, MEA at the fix ≥ 0.85 and margin ≥ 0.02, the rule with
/// the most validation fixes among those that put every accepted calibration
/// fix (scenes 3 and 1, seed 7) within 2 m; accepted / within 2 m: calibration
/// 9 % / 100 % and 0 %; validation scene 2 (seed 11) 6 % / 94.1 %, scene 3
/// (seed 11) 7 % / 100 %, scene 1 (seed 11) 0 %; same season 93 % / 98.9 %;
/// wildnav tiles 97 % / 98.5 %; no wrong prior accepted.
pub const EFFNET_16M_MIN_VOTES: f64 = 0.50;
pub const EFFNET_16M_MIN_PEAK: f64 = 0.85;
pub const EFFNET_16M_MIN_MARGIN: f64 = 0.02;
/// The loop's rule for the 16 m field: the old margin/z pair plus votes ≥ 0.50,
/// which cuts the wrong priors accepted on the runs above from 5/1/3/2/1 (same
/// season 7) to 2/0/2/0/0 (2) for 6–10 points of acceptance (scene 3: 70 → 62 %).
/// 3 km demo flights over the 16 m field, seeds 1–3, maximum error: 5.62 /
/// 25.61 / 4.18 m → 4.33 / 6.82 / 4.12 m; the lawnmower, with fewer fixes over
/// its forest, 17.2 → 34.3 m. Votes ≥ 0.40: 3.80 / 25.49 / 4.12, 34.3 m.
pub const EFFNET_16M_LOOP_MIN_MARGIN: f64 = 0.035;
pub const EFFNET_16M_LOOP_MIN_Z: f64 = 2.0;
pub const EFFNET_16M_LOOP_MIN_VOTES: f64 = 0.50;

pub const CALIBRATED_RULES: &[CalibratedRule] = &[
    CalibratedRule {
        embedder: embedmatch_embed::effnet::EMBEDDER_NAME,
        window_m: 8.0,
        rule: AcceptRule {
            min_margin: 0.0,
            min_z: 0.0,
            min_votes: Some(EFFNET_8M_MIN_VOTES),
            min_peak: None,
            min_prominence: None,
        },
        loop_rule: AcceptRule {
            min_margin: EFFNET_8M_LOOP_MIN_MARGIN,
            min_z: EFFNET_8M_LOOP_MIN_Z,
            min_votes: Some(EFFNET_8M_LOOP_MIN_VOTES),
            min_peak: None,
            min_prominence: None,
        },
    },
    CalibratedRule {
        embedder: embedmatch_embed::effnet::EMBEDDER_NAME,
        window_m: 16.0,
        rule: AcceptRule {
            min_margin: EFFNET_16M_MIN_MARGIN,
            min_z: 0.0,
            min_votes: Some(EFFNET_16M_MIN_VOTES),
            min_peak: Some(EFFNET_16M_MIN_PEAK),
            min_prominence: None,
        },
        loop_rule: AcceptRule {
            min_margin: EFFNET_16M_LOOP_MIN_MARGIN,
            min_z: EFFNET_16M_LOOP_MIN_Z,
            min_votes: Some(EFFNET_16M_LOOP_MIN_VOTES),
            min_peak: None,
            min_prominence: None,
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

    #[test]
    fn rules_follow_the_window_and_fall_back_to_the_nearest() {
        let e = EmbedderIdentity::named(embedmatch_embed::effnet::EMBEDDER_NAME);
        assert_eq!(
            accept_rule_for(&e, 8.0).min_votes,
            Some(EFFNET_8M_MIN_VOTES)
        );
        assert_eq!(
            accept_rule_for(&e, 16.0).min_peak,
            Some(EFFNET_16M_MIN_PEAK)
        );
        assert_eq!(
            accept_rule_for(&e, 10.0).min_votes,
            Some(EFFNET_8M_MIN_VOTES)
        );
        assert_eq!(
            accept_rule_for(&e, 32.0).min_votes,
            Some(EFFNET_16M_MIN_VOTES)
        );
        assert_eq!(
            accept_rule_for(&EmbedderIdentity::named("synthetic"), 8.0),
            AcceptRule::default()
        );
        assert_eq!(loop_rule_for(&e, 8.0).min_z, EFFNET_8M_LOOP_MIN_Z);
        assert!(loop_rule_for(&e, 8.0).min_votes < accept_rule_for(&e, 8.0).min_votes);
    }
}
