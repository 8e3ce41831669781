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

/// Placeholder values until the calibration run below replaces them.
pub const EFFNET_MIN_MARGIN: f64 = 0.02;
pub const EFFNET_MIN_Z: f64 = 3.0;

/// The calibrated rule for the embedder that made a field; the synthetic-field
/// defaults for any other.
pub fn accept_rule_for(identity: &EmbedderIdentity) -> AcceptRule {
    CALIBRATED_RULES
        .iter()
        .find(|(name, _)| *name == identity.name)
        .map_or_else(AcceptRule::default, |(_, r)| *r)
}
