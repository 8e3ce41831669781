//! Acceptance thresholds per embedder. The defaults of [`AcceptRule`] were
//! calibrated on synthetic fields; a real embedder's MEA surfaces have their own
//! contrast, so its thresholds are measured on its own evaluation frames and stored
//! here by embedder name.

use crate::align::AcceptRule;
use crate::embed::EmbedderIdentity;

/// `(embedder name, rule)`. EfficientNet-Lite0 (block 10, 16 m windows, 4 m
/// cells): calibrated with `cargo run --release --example online_eval -- --calibrate`
/// on procedural two-season scenes (summer field, autumn frames, heading 0–360°,
/// tilt ≤ 20°, altitude ±5 %, priors 19 m off and priors outside e_max); see the
/// README, "Online alignment".
pub const CALIBRATED_RULES: &[(&str, AcceptRule)] = &[(
    crate::embed::effnet::EMBEDDER_NAME,
    AcceptRule {
        min_margin: EFFNET_MIN_MARGIN,
        min_z: EFFNET_MIN_Z,
    },
)];

/// Measured on 80 correct-prior frames (19 m off) and 80 wrong-prior frames
/// (truth 45 m off, e_max 30 m), seeds 5 and 11: wrong-prior fixes that were not
/// on the rim had margin ≤ 0.031 and z ≤ 2.4; with margin ≥ 0.035 and z ≥ 2.0,
/// 79 % of correct-prior frames are accepted, no wrong-prior one, and every
/// accepted fix is on the true hill (≤ 6 m) — but only 70 % are within 2 m: the
/// embedder's cross-season accuracy (median 1.7 m), not the rule, limits that.
/// The synthetic default z ≥ 3 would reject nearly all: these MEA surfaces are
/// broad (peak width ≈ the 16 m window), so their z-scores are low.
pub const EFFNET_MIN_MARGIN: f64 = 0.035;
pub const EFFNET_MIN_Z: f64 = 2.0;

/// The calibrated rule for the embedder that made a field; the synthetic-field
/// defaults for any other.
pub fn accept_rule_for(identity: &EmbedderIdentity) -> AcceptRule {
    CALIBRATED_RULES
        .iter()
        .find(|(name, _)| *name == identity.name)
        .map_or_else(AcceptRule::default, |(_, r)| *r)
}
