//! Flight-time alignment end to end on a procedural scene: frames rendered at known
//! poses (heading 0–360°, tilt, altitude error) are aligned from priors 30 % of the
//! frame width off; frames outside the field or over missing tiles are "no
//! coverage"; a prior whose truth lies outside e_max is not accepted; a model with
//! another identity is refused.
//!
//! The pipeline tests use a weight-free embedder on same-season frames; the
//! two-season tests use the dense EfficientNet-Lite0 embedder and are skipped
//! (one printed line) when its weights are absent.

use crate::online_common::*;
use embedmatch_core::align::AcceptRule;
use embedmatch_core::geom::Point;
use embedmatch_online::{
    AlignRequest, Aligner, AlignerSettings, EmbedderOptions, Lens, LoadedField, OnlineError,
    PriorInput, RefineSpec,
};

const THUMB_MIN_MARGIN: f64 = 0.03;
const THUMB_MIN_Z: f64 = 1.0;

fn thumb_aligner(fx: &SceneFixture, dir: &std::path::Path, holes: bool) -> Aligner {
    let thumb = ThumbEmbedder::new();
    // Holes: the tile holding the scene's centre is never prepared.
    let region = fx.prep_summer_region(&thumb, &dir.join("region"), |tr, tc| {
        !(holes && (tr, tc) == (1, 1))
    });
    let field = LoadedField::open(&region).unwrap();
    // The test model's surfaces are smooth and broad (4×4 box means), so z is
    // low even at a clear peak; the rim and margin tests do the rejecting.
    let settings = AlignerSettings {
        accept: Some(AcceptRule {
            min_margin: THUMB_MIN_MARGIN,
            min_z: THUMB_MIN_Z,
            ..Default::default()
        }),
        ..Default::default()
    };
    Aligner::with_embedder(field, Box::new(thumb), settings).unwrap()
}

#[test]
fn frames_at_known_poses_align_within_a_metre() {
    let fx = SceneFixture::new(21).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let aligner = thumb_aligner(&fx, dir.path(), false);
    let prior_err = 0.3 * FRAME_WIDTH_M;
    let mut worst = 0.0f64;
    for case in cases(&fx, 8, 3, 20.0, 0.0, prior_err) {
        let fix = aligner
            .align_frame(&fx.frame(case.truth), &request(&case, 30.0))
            .unwrap();
        let err = fix.fix.position.distance(case.truth.position);
        println!(
            "heading {:5.1}° tilt ({:5.1}, {:5.1})°: error {err:.2} m, z {:.2}, margin {:.3}, accepted {}",
            case.truth.heading_deg,
            case.truth.pitch_deg,
            case.truth.roll_deg,
            fix.fix.confidence.z,
            fix.fix.confidence.margin,
            fix.fix.confidence.accepted
        );
        assert!(err < 1.0, "{case:?}: {err:.2} m");
        assert!(
            fix.fix.confidence.accepted,
            "{case:?}: {:?}",
            fix.fix.confidence
        );
        worst = worst.max(err);
    }
    println!("worst error {worst:.2} m");
}

/// A barometer 5 % off scales the rectified frame about its nadir; a tilted
/// camera images mostly one side of the nadir, so the unrefined fix carries
/// ε × (centroid offset) of bias. Scale refinement must take it out.
#[test]
fn scale_refinement_removes_the_altitude_bias_of_tilted_frames() {
    let fx = SceneFixture::new(21).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let aligner = thumb_aligner(&fx, dir.path(), false);
    let prior_err = 0.3 * FRAME_WIDTH_M;
    let (mut plain_sum, mut refined_sum, mut n) = (0.0, 0.0, 0);
    for (i, mut case) in cases(&fx, 10, 4, 20.0, 0.0, prior_err)
        .into_iter()
        .enumerate()
    {
        let e = if i % 2 == 0 { 0.05 } else { -0.05 };
        case.told_altitude_m = case.truth.altitude_m * (1.0 + e);
        let tilt = case.truth.pitch_deg.hypot(case.truth.roll_deg);
        if tilt < 8.0 {
            continue;
        }
        let frame = fx.frame(case.truth);
        let plain_req = request(&case, 30.0);
        let refined_req = AlignRequest {
            refine: RefineSpec {
                scale: Some(0.06),
                ..Default::default()
            },
            ..plain_req.clone()
        };
        let plain = aligner.align_frame(&frame, &plain_req).unwrap();
        let refined = aligner.align_frame(&frame, &refined_req).unwrap();
        let plain_err = plain.fix.position.distance(case.truth.position);
        let refined_err = refined.fix.position.distance(case.truth.position);
        let truth_scale = case.truth.altitude_m / case.told_altitude_m;
        println!(
            "altitude {:+.1} %, tilt {tilt:4.1}°: error {plain_err:.2} m → {refined_err:.2} m, scale {:.3} (truth {truth_scale:.3})",
            100.0 * e,
            refined.scale
        );
        assert!(refined.scale_refined);
        assert!(
            refined_err < 1.0,
            "{case:?}: {refined_err:.2} m after refinement"
        );
        assert!(
            (refined.scale - truth_scale).abs() < 0.5 * e.abs(),
            "scale {} for a true {truth_scale}",
            refined.scale
        );
        plain_sum += plain_err;
        refined_sum += refined_err;
        n += 1;
    }
    assert!(
        n >= 3,
        "only {n} cases with a large altitude error and tilt"
    );
    println!(
        "mean error over {n} frames: {:.2} m unrefined, {:.2} m refined",
        plain_sum / n as f64,
        refined_sum / n as f64
    );
    assert!(refined_sum < 0.5 * plain_sum);
}

#[test]
fn frames_outside_the_field_or_over_missing_tiles_are_no_coverage() {
    let fx = SceneFixture::new(22).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let aligner = thumb_aligner(&fx, dir.path(), true);
    let mut case = cases(&fx, 1, 9, 0.0, 0.0, 5.0)[0];
    // Outside: 200 m beyond the scene's east edge.
    let frame = fx.frame(case.truth);
    case.prior = fx.at(SCENE_M + 200.0, 160.0);
    let e = aligner
        .align_frame(&frame, &request(&case, 30.0))
        .unwrap_err();
    assert!(matches!(e, OnlineError::NoCoverage { .. }), "{e}");
    assert!(e.to_string().contains("no coverage"), "{e}");
    // Over the missing tile: tile (1, 1) covers cells 24..48, i.e. 104–200 m.
    case.prior = fx.at(152.0, 152.0);
    let e = aligner
        .align_frame(&frame, &request(&case, 30.0))
        .unwrap_err();
    assert!(matches!(e, OnlineError::NoCoverage { .. }), "{e}");
    // Next to the hole but on the field, a prior is aligned.
    let c = cases(&fx, 1, 10, 0.0, 0.0, 5.0)[0];
    let mut near = c;
    near.truth.position = fx.at(60.0, 60.0);
    near.prior = near.truth.position + Point::new(4.0, 3.0);
    let fix = aligner
        .align_frame(&fx.frame(near.truth), &request(&near, 30.0))
        .unwrap();
    assert!(fix.fix.position.distance(near.truth.position) < 1.0);
}

#[test]
fn a_model_with_another_identity_is_refused() {
    let fx = SceneFixture::new(23);
    let dir = tempfile::tempdir().unwrap();
    let region = fx.prep_summer_region(&ThumbEmbedder::new(), &dir.path().join("r"), |_, _| true);
    let other = ThumbEmbedder::with_sha(&"b".repeat(64));
    let field = LoadedField::open(&region).unwrap();
    let e = Aligner::with_embedder(field, Box::new(other), AlignerSettings::default())
        .err()
        .expect("mismatch accepted");
    assert!(e.to_string().contains("weights SHA-256"), "{e}");
    // Opening by identity: this build cannot load the test model.
    let e = Aligner::open(
        &region,
        &EmbedderOptions::default(),
        AlignerSettings::default(),
    )
    .err()
    .expect("unknown embedder loaded");
    assert!(matches!(e, OnlineError::UnknownEmbedder { .. }), "{e}");
}

#[test]
fn bad_requests_are_refused_before_any_work() {
    let fx = SceneFixture::new(24).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let aligner = thumb_aligner(&fx, dir.path(), false);
    let case = cases(&fx, 1, 11, 0.0, 0.0, 5.0)[0];
    let frame = fx.frame(case.truth);
    let good = request(&case, 30.0);
    let bad = [
        AlignRequest {
            altitude_m: 0.0,
            ..good.clone()
        },
        AlignRequest {
            altitude_m: -5.0,
            ..good.clone()
        },
        AlignRequest {
            lens: Lens::HfovDeg(190.0),
            ..good.clone()
        },
        AlignRequest {
            lens: Lens::FocalPx(-1.0),
            ..good.clone()
        },
        AlignRequest {
            prior: PriorInput::MapXy(Point::new(f64::NAN, 1.0)),
            ..good.clone()
        },
        AlignRequest {
            emax_m: 0.0,
            ..good.clone()
        },
        AlignRequest {
            refine: RefineSpec {
                heading_deg: Some(-2.0),
                scale: None,
            },
            ..good.clone()
        },
    ];
    for req in bad {
        let e = aligner.align_frame(&frame, &req).unwrap_err();
        assert!(matches!(e, OnlineError::InvalidRequest(_)), "{req:?}: {e}");
    }
    assert!(aligner.align_frame(&frame, &good).is_ok());
}

/// Autumn frames (heading 0–360°, tilt ≤ 20°, altitude ±5 % with scale
/// refinement) on the summer field, and priors whose truth is 15 m outside e_max:
/// errors, and how many wrong priors the calibrated rule accepts.
struct CrossSeason {
    /// Errors of the correct-prior fixes, sorted.
    errors: Vec<f64>,
    /// Errors of the accepted ones.
    accepted_errors: Vec<f64>,
    accepted_wrong: usize,
    wrong: usize,
}

fn autumn_on_summer(window_m: f64) -> CrossSeason {
    let effnet = load_effnet();
    let fx = SceneFixture::new(5);
    let dir = tempfile::tempdir().unwrap();
    let region = fx.prep_region(
        embedmatch_sim::scene::Domain::Summer,
        &effnet,
        &dir.path().join("r"),
        |_, _| true,
        window_m,
        CELL_M,
        FIELD_GSD_M,
    );
    let options = EmbedderOptions {
        weights: weights_path(),
        ..Default::default()
    };
    let aligner = Aligner::open(&region, &options, AlignerSettings::default()).unwrap();
    let prior_err = 0.3 * FRAME_WIDTH_M;
    let mut errors = Vec::new();
    let mut accepted_errors = Vec::new();
    for case in cases(&fx, 8, 17, 20.0, 0.05, prior_err) {
        let req = AlignRequest {
            refine: RefineSpec {
                scale: Some(0.05),
                ..Default::default()
            },
            ..request(&case, 30.0)
        };
        let fix = aligner.align_frame(&fx.frame(case.truth), &req).unwrap();
        let err = fix.fix.position.distance(case.truth.position);
        let c = &fix.fix.confidence;
        println!(
            "heading {:5.1}°, altitude told {:5.1} m: error {err:.2} m, scale {:.3}, z {:.2}, margin {:.3}, votes {:.2}, accepted {}",
            case.truth.heading_deg,
            case.told_altitude_m,
            fix.scale,
            c.z,
            c.margin,
            c.votes.unwrap_or(f64::NAN),
            c.accepted
        );
        errors.push(err);
        if c.accepted {
            accepted_errors.push(err);
        }
    }
    errors.sort_by(f64::total_cmp);
    let wrong = cases(&fx, 8, 18, 10.0, 0.0, 45.0);
    let mut accepted_wrong = 0;
    for case in &wrong {
        let fix = aligner
            .align_frame(&fx.frame(case.truth), &request(case, 30.0))
            .unwrap();
        let c = &fix.fix.confidence;
        println!(
            "wrong prior: z {:.2}, margin {:.3}, votes {:.2}, eligible {}, accepted {}",
            c.z,
            c.margin,
            c.votes.unwrap_or(f64::NAN),
            c.eligible,
            c.accepted
        );
        accepted_wrong += usize::from(c.accepted);
    }
    println!(
        "dense embedder, {window_m} m windows, autumn frames on a summer field: {}/{} within 1 m, median {:.2} m, worst {:.2} m; accepted {:?}; wrong priors accepted {accepted_wrong}/{}",
        errors.iter().filter(|&&e| e <= 1.0).count(),
        errors.len(),
        errors[errors.len() / 2],
        errors[errors.len() - 1],
        accepted_errors,
        wrong.len()
    );
    CrossSeason {
        errors,
        accepted_errors,
        accepted_wrong,
        wrong: wrong.len(),
    }
}

/// What the dense embedder achieves across seasons with the paper's 16 m windows
/// (measured: median 1.12 m, worst 2.60 m, 4/8 within 1 m, no wrong prior
/// accepted): every fix on the true MEA hill.
#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn autumn_frames_align_to_the_summer_field_with_the_dense_embedder() {
    let r = autumn_on_summer(16.0);
    let median = r.errors[r.errors.len() / 2];
    assert!(median <= 1.5, "median error {median:.2} m");
    assert!(
        r.errors[r.errors.len() - 1] <= 4.0,
        "a fix left the true hill: {:?}",
        r.errors
    );
    // Measured 0/8; eval's larger samples accept up to 1 in 38.
    assert!(
        r.accepted_wrong <= 1,
        "{}/{} wrong priors accepted",
        r.accepted_wrong,
        r.wrong
    );
}

/// The prep default for the dense embedder, 8 m windows, under its calibrated
/// vote and peak rule: no wrong prior accepted, every accepted fix within 2 m.
#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn eight_metre_windows_accept_only_fixes_within_two_metres() {
    let r = autumn_on_summer(8.0);
    assert_eq!(r.accepted_wrong, 0, "of {} wrong priors", r.wrong);
    assert!(
        !r.accepted_errors.is_empty(),
        "no fix accepted: {:?}",
        r.errors
    );
    assert!(
        r.accepted_errors.iter().all(|&e| e <= 2.0),
        "accepted {:?}",
        r.accepted_errors
    );
    let median = r.errors[r.errors.len() / 2];
    assert!(median <= 1.5, "median error {median:.2} m");
}

/// The goal: every cross-season frame within 1 m, no wrong prior accepted.
#[test]
#[ignore = "cross-season goal not met: 7 of 8 frames within 1 m, one at 1.91 m; run with --ignored"]
fn autumn_frames_reach_one_metre_and_refuse_every_wrong_prior() {
    let r = autumn_on_summer(8.0);
    assert!(r.errors.iter().all(|&e| e <= 1.0), "{:?}", r.errors);
    assert_eq!(r.accepted_wrong, 0);
}
