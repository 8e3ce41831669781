//! Trajectory I/O (TUM, GeoJSON) and the loop's bookkeeping with scripted
//! odometry and fixes.

use embedmatch_core::align::{AlignError, Confidence, Fix, Prior, Refusal, Surface};
use embedmatch_core::geom::Point;
use embedmatch_online::slam::tracker::{DEFAULT_FIX_SIGMA_M, DOUBTED_SIGMA_FRACTION};
use embedmatch_online::slam::tum::{aligned_poses, format_tum, parse_tum, TumOdometry};
use embedmatch_online::slam::{
    geojson::geojson, read_tum, write_geojson, write_tum, EmbedMatchSlam, FixOutcome,
    GeoJsonOptions, ImagePoint, LocalAlign, LocalAlignError, Motion, SequenceRule, SlamConfig,
    SlamError, TumPose,
};
use std::cell::RefCell;

fn pose(t: f64, x: f64, y: f64) -> TumPose {
    TumPose {
        timestamp: t,
        t: [x, y, 50.0],
        q: [0.0, 0.0, 0.0, 1.0],
    }
}

#[test]
fn tum_round_trips_exactly_and_skips_comments() {
    let poses = vec![
        pose(1305031102.175304, 1.0 / 3.0, -2.5),
        pose(1305031102.2, 1e-7, 12345.678901234),
    ];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("traj.txt");
    write_tum(&path, &poses).unwrap();
    let back = read_tum(&path).unwrap();
    assert_eq!(back, poses);
    let text = format!("# header\n\n{}  \n# trailing\n", format_tum(&poses));
    assert_eq!(parse_tum(&text, "x").unwrap(), poses);
    // No temporary file is left beside the output.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn malformed_tum_lines_name_the_file_the_line_and_the_problem() {
    let ok = "0 0 0 0 0 0 0 1\n";
    let cases = [
        ("0 0 0 0 0 0 1\n", 1, "expected 8 values"),
        (
            &format!("{ok}1 0 0 zero 0 0 0 1\n"),
            2,
            "tz \"zero\" is not a finite number",
        ),
        (
            &format!("{ok}1 0 0 0 0 0 0 nan\n"),
            2,
            "qw \"nan\" is not a finite number",
        ),
        (&format!("{ok}1 0 0 0 0 0 0 0.5\n"), 2, "norm 0.5000, not 1"),
        (
            &format!("{ok}{ok}"),
            2,
            "timestamp 0 is not after the previous one",
        ),
    ];
    for (text, line, want) in cases {
        let e = parse_tum(text, "flight.tum").unwrap_err().to_string();
        assert!(e.starts_with(&format!("flight.tum: line {line}: ")), "{e}");
        assert!(e.contains(want), "{e} (wanted {want})");
    }
    let e = parse_tum("# only a comment\n\n", "empty.tum")
        .unwrap_err()
        .to_string();
    assert!(e.contains("empty.tum: no poses"), "{e}");
    let e = read_tum(std::path::Path::new("/nonexistent/x.tum"))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("/nonexistent/x.tum: "), "{e}");
    let mut bad = pose(0.0, 0.0, 0.0);
    bad.t[0] = f64::NAN;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.tum");
    assert!(write_tum(&path, &[bad]).is_err());
    assert!(!path.exists());
}

fn fix_at(p: Point, accepted: bool) -> Fix {
    Fix {
        position: p,
        score: 0.7,
        evaluations: 100,
        confidence_evaluations: 0,
        trace: Vec::new(),
        confidence: Confidence {
            peak: 0.7,
            second: Some(0.4),
            margin: 0.3,
            z: if accepted { 4.0 } else { 1.0 },
            contrast: 0.35,
            prominence: 0.3 / 0.35,
            on_rim: false,
            peak_gap: 0.0,
            samples: 50,
            eligible: true,
            accepted,
            votes: None,
            refused: if accepted {
                Vec::new()
            } else {
                vec![Refusal::Z {
                    value: 1.0,
                    min: 3.0,
                }]
            },
        },
        surface: None,
    }
}

/// Odometry that reports one scripted result per call.
struct Scripted(Vec<Result<Motion, LocalAlignError>>);

impl LocalAlign<usize> for Scripted {
    fn relative_motion(&mut self, _: &usize, _: &usize) -> Result<Motion, LocalAlignError> {
        self.0.remove(0)
    }
}

fn step(x: f64, sigma: f64) -> Result<Motion, LocalAlignError> {
    Ok(Motion {
        delta: Point::new(x, 0.0),
        sigma_m: sigma,
        quality: 1.0,
    })
}

#[test]
fn the_loop_accepts_confident_fixes_and_otherwise_carries_odometry() {
    let odo = Scripted(vec![
        step(10.0, 1.0),
        Err(LocalAlignError::Ambiguous {
            psr: 2.0,
            need: 10.0,
            weak: None,
        }),
        step(10.0, 1.0),
        step(10.0, 1.0),
    ]);
    let priors = RefCell::new(Vec::<Prior>::new());
    // Frame i: 0 accepted at (0.5, 0); 1 rejected; 2 no coverage; 3 accepted; 4 rejected.
    let matcher = |&i: &usize, prior: Prior| -> Result<Fix, AlignError> {
        priors.borrow_mut().push(prior);
        match i {
            0 => Ok(fix_at(Point::new(0.5, 0.0), true)),
            2 => Err(AlignError::NoCoverage { x: 0.0, y: 0.0 }),
            3 => Ok(fix_at(Point::new(31.0, 1.0), true)),
            _ => Ok(fix_at(Point::new(99.0, 99.0), false)),
        }
    };
    let mut cfg = SlamConfig::new(Point::new(0.0, 0.0), 5.0);
    cfg.min_emax_m = 4.0;
    // The paper's loop: an accepted fix replaces the estimate.
    cfg.fix_sigma_m = None;
    let mut slam = EmbedMatchSlam::new(cfg, odo, matcher).unwrap();
    for i in 0..5 {
        slam.push(i).unwrap();
    }
    let pts = slam.into_points();
    let priors = priors.into_inner();
    assert_eq!(pts[0].estimate, Point::new(0.5, 0.0));
    assert!(pts[0].fix.is_accepted() && pts[0].error_radius_m == 2.0);
    // Rejected: the odometry prediction stays, the radius grows by 3σ.
    assert_eq!(pts[1].estimate, Point::new(10.5, 0.0));
    assert!(matches!(pts[1].fix, FixOutcome::Rejected(_)));
    assert!((pts[1].error_radius_m - 5.0).abs() < 1e-12);
    assert_eq!(priors[1].emax_m, 5.0);
    // Lost odometry: the previous step again, with a wide σ; no coverage: no fix.
    assert!(pts[2]
        .odometry_lost
        .as_deref()
        .unwrap()
        .contains("peak-to-sidelobe"));
    assert_eq!(pts[2].estimate, Point::new(20.5, 0.0));
    assert!(matches!(pts[2].fix, FixOutcome::Failed { .. }));
    let lost_sigma = pts[2].motion.unwrap().sigma_m;
    assert!(lost_sigma >= 5.0, "{lost_sigma}");
    assert_eq!(priors[2].emax_m, 5.0 + 3.0 * lost_sigma);
    assert_eq!(pts[3].estimate, Point::new(31.0, 1.0));
    assert_eq!(pts[4].predicted, Point::new(41.0, 1.0));
    // Odometry alone never sees a fix.
    assert_eq!(pts[4].odometry_only, Point::new(40.0, 0.0));
}

#[test]
fn fatal_errors_stop_the_loop_with_the_image_point_named() {
    let odo = Scripted(vec![Err(LocalAlignError::GsdMismatch { a: 0.1, b: 0.2 })]);
    let matcher = |_: &usize, _: Prior| Ok(fix_at(Point::default(), true));
    let mut slam =
        EmbedMatchSlam::new(SlamConfig::new(Point::default(), 1.0), odo, matcher).unwrap();
    slam.push(0).unwrap();
    let e = slam.push(1).unwrap_err();
    assert!(matches!(e, SlamError::LocalAlign { index: 1, .. }), "{e}");
    assert!(e.to_string().contains("ground sample distances"), "{e}");

    let bad = |_: &usize, _: Prior| -> Result<Fix, AlignError> {
        Err(AlignError::DimsMismatch { frame: 3, field: 4 })
    };
    let mut slam = EmbedMatchSlam::new(
        SlamConfig::new(Point::default(), 1.0),
        Scripted(vec![]),
        bad,
    )
    .unwrap();
    assert!(slam
        .push(0)
        .unwrap_err()
        .to_string()
        .contains("image point 0"));

    let mut cfg = SlamConfig::new(Point::default(), 1.0);
    cfg.max_emax_m = 1.0;
    assert!(EmbedMatchSlam::new(cfg, Scripted(vec![]), bad).is_err());
}

#[test]
fn an_external_trajectory_is_aligned_and_written_back_as_tum_and_geojson() {
    // The external SLAM drifts east by 1 m per pose; the map says it stays put.
    let input: Vec<TumPose> = (0..5)
        .map(|i| pose(i as f64, 10.0 * i as f64 * 1.1, 0.0))
        .collect();
    let matcher = |p: &TumPose, _: Prior| -> Result<Fix, AlignError> {
        Ok(fix_at(Point::new(p.t[0] / 1.1, 0.0), p.timestamp != 2.0))
    };
    // The paper's loop, one frame's confidence alone: the refused fix at t=2
    // is not taken on the agreement of its neighbours.
    let cfg = SlamConfig {
        fix_sigma_m: None,
        sequence: None,
        ..SlamConfig::new(Point::new(0.0, 0.0), 1.0)
    };
    let mut slam = EmbedMatchSlam::new(cfg, TumOdometry::default(), matcher).unwrap();
    for p in &input {
        slam.push(*p).unwrap();
    }
    let aligned = aligned_poses(&input, slam.points()).unwrap();
    assert!((aligned[4].t[0] - 40.0).abs() < 1e-9, "{:?}", aligned[4]);
    // The rejected fix at t=2 leaves the odometry step on top of the last fix.
    assert!((aligned[2].t[0] - 21.0).abs() < 1e-9, "{:?}", aligned[2]);
    assert_eq!(aligned[3].t[2], 50.0);
    assert_eq!(aligned[3].q, input[3].q);
    assert!(aligned_poses(&input[1..], slam.points()).is_err());

    // GeoJSON around (60° N, 22° E), ~111 km per degree of latitude.
    let to_ll = |p: Point| (60.0 + p.y / 111_000.0, 22.0 + p.x / 55_500.0);
    let options = GeoJsonOptions {
        odometry_track: true,
        rejected_fixes: true,
        timestamps: Some(input.iter().map(|p| p.timestamp).collect()),
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("track.geojson");
    write_geojson(&path, slam.points(), to_ll, &options).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let f = v["features"].as_array().unwrap();
    assert_eq!(v["type"], "FeatureCollection");
    assert_eq!(f[0]["geometry"]["type"], "LineString");
    assert_eq!(f[0]["geometry"]["coordinates"].as_array().unwrap().len(), 5);
    let lon = f[0]["geometry"]["coordinates"][4][0].as_f64().unwrap();
    assert!(
        (lon - (22.0 + 40.0 / 55_500.0)).abs() < 1e-12,
        "lon first: {lon}"
    );
    assert_eq!(f[1]["properties"]["name"], "odometry");
    let fixes: Vec<_> = f
        .iter()
        .filter(|x| x["properties"]["kind"] == "fix")
        .collect();
    assert_eq!(fixes.len(), 5);
    assert_eq!(
        fixes
            .iter()
            .filter(|x| x["properties"]["accepted"] == false)
            .count(),
        1
    );
    assert_eq!(fixes[2]["properties"]["timestamp"], 2.0);
    assert!(fixes[0]["properties"]["score"].as_f64().unwrap() > 0.0);
    // A converter that returns nonsense is an error, and nothing is written.
    let bad = dir.path().join("bad.geojson");
    let e = write_geojson(&bad, slam.points(), |_| (f64::NAN, 0.0), &options).unwrap_err();
    assert!(e.to_string().contains("not a WGS84 position"), "{e}");
    assert!(!bad.exists());
    assert!(geojson(&[], to_ll, &GeoJsonOptions::default()).is_err());
}

/// Fused fixes: each estimate is the inverse-variance mean of the odometry
/// prediction and the fix, so noisy fixes along a well-measured track average
/// down instead of being copied into it.
#[test]
fn fused_fixes_average_the_fix_scatter_along_the_track() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let n = 200;
    let truth = |i: usize| Point::new(5.0 * i as f64, 0.0);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let fixes: Vec<Point> = (0..n)
        .map(|i| truth(i) + Point::new(noise.sample(&mut rng), noise.sample(&mut rng)))
        .collect();
    let run = |fix_sigma_m: Option<f64>| {
        let odo = Scripted((1..n).map(|_| step(5.0, 0.1)).collect());
        let matcher =
            |&i: &usize, _: Prior| -> Result<Fix, AlignError> { Ok(fix_at(fixes[i], true)) };
        let cfg = SlamConfig {
            fix_sigma_m,
            ..SlamConfig::new(Point::new(0.0, 0.0), 1.0)
        };
        let mut slam = EmbedMatchSlam::new(cfg, odo, matcher).unwrap();
        for i in 0..n {
            slam.push(i).unwrap();
        }
        let pts = slam.into_points();
        let se: f64 = pts
            .iter()
            .enumerate()
            .map(|(i, p)| p.estimate.distance(truth(i)).powi(2))
            .sum();
        ((se / n as f64).sqrt(), pts)
    };
    let (replaced, _) = run(None);
    let (fused, pts) = run(Some(1.0));
    println!("RMS error: fixes replace the estimate {replaced:.3} m, fused {fused:.3} m");
    assert!(
        replaced > 1.2,
        "replacing copies the fixes' scatter: {replaced}"
    );
    assert!(
        fused < 0.6 * replaced,
        "fused {fused} vs replaced {replaced}"
    );
    // The first fix meets the start's σ (1 m / 3) and moves the estimate by the gain.
    let (vp, vf) = ((1.0f64 / 3.0).powi(2), 1.0);
    let expected = fixes[0] * (vp / (vp + vf));
    assert!(
        pts[0].estimate.distance(expected) < 1e-9,
        "{:?} vs {expected:?}",
        pts[0].estimate
    );
}

/// A fix at `p` whose peak has `margin` over the second mode; `accepted`: the
/// frame's own confidence accepts it.
fn fix_with_margin(p: Point, accepted: bool, margin: f64) -> Fix {
    let mut fix = fix_at(p, accepted);
    fix.confidence.margin = margin;
    fix.confidence.second = Some(fix.confidence.peak - margin);
    fix
}

/// Flies 20 image points east, 20 m apart, through scripted odometry `steps`
/// and fixes from `fix_for(i, truth)`; returns each point's error against the
/// truth.
fn fly_scripted(
    steps: Vec<Result<Motion, LocalAlignError>>,
    sequence: bool,
    fix_for: impl Fn(usize, Point) -> Fix,
) -> (Vec<f64>, Vec<FixOutcome>) {
    let pts = scripted_points(steps, sequence, fix_for);
    let errors = pts
        .iter()
        .map(|p| p.estimate.distance(truth(p.index)))
        .collect();
    (errors, pts.into_iter().map(|p| p.fix).collect())
}

/// The image points of [`fly_scripted`]'s flight.
fn scripted_points(
    steps: Vec<Result<Motion, LocalAlignError>>,
    sequence: bool,
    fix_for: impl Fn(usize, Point) -> Fix,
) -> Vec<ImagePoint> {
    let mut cfg = SlamConfig::new(Point::new(0.0, 0.0), 5.0);
    if !sequence {
        cfg.sequence = None;
    }
    points_with(steps, cfg, |i, _| fix_for(i, truth(i)))
}

/// The image points of a scripted flight under `cfg`, with fixes from
/// `fix_for(i, prior)`.
fn points_with(
    steps: Vec<Result<Motion, LocalAlignError>>,
    cfg: SlamConfig,
    fix_for: impl Fn(usize, Prior) -> Fix,
) -> Vec<ImagePoint> {
    let matcher = |&i: &usize, prior: Prior| -> Result<Fix, AlignError> { Ok(fix_for(i, prior)) };
    let n = steps.len() + 1;
    let mut slam = EmbedMatchSlam::new(cfg, Scripted(steps), matcher).unwrap();
    for i in 0..n {
        slam.push(i).unwrap();
    }
    slam.into_points()
}

/// Where the scripted flights are at image point `i`: 20 m a step east.
fn truth(i: usize) -> Point {
    Point::new(20.0 * i as f64, 0.0)
}

/// Odometry for `points` image points east at 20 m a step, σ 0.3 m, with one
/// wrong step at `jump_at` that puts dead reckoning 30 m off: `Turned`, a step of
/// 22 m turned by 89° (its length and its change, 30 m, are what a right-angle
/// turn gives, so no gate on the motion can see it), or `Sideways`, 30 m north
/// added to the step (its length jumps from 20 to 36 m).
fn odometry(points: usize, jump_at: Option<(usize, Jump)>) -> Vec<Result<Motion, LocalAlignError>> {
    let turned = Point::new(
        22.0 * 89f64.to_radians().cos(),
        22.0 * 89f64.to_radians().sin(),
    );
    (1..points)
        .map(|i| {
            let delta = match jump_at {
                Some((at, Jump::Turned)) if at == i => turned,
                Some((at, Jump::Sideways)) if at == i => Point::new(20.0, 30.0),
                Some((at, Jump::Reversed)) if at == i => Point::new(-15.0, 0.0),
                _ => Point::new(20.0, 0.0),
            };
            Ok(Motion {
                delta,
                sigma_m: 0.3,
                quality: 1.0,
            })
        })
        .collect()
}

#[derive(Clone, Copy)]
enum Jump {
    Turned,
    Sideways,
    /// A 15 m step west among 20 m steps east: 35 m off, and a reversal, which
    /// the direction gate lets through (a drone may turn back).
    Reversed,
}

/// A few decimetres of scatter, different at every point.
fn scatter(i: usize) -> Point {
    Point::new(
        0.3 * ((i * 7) % 5) as f64 / 4.0 - 0.15,
        0.2 * (i % 3) as f64 - 0.2,
    )
}

#[test]
fn a_30_m_odometry_jump_that_changes_the_step_length_is_refused_as_lost() {
    let right = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), true, 0.08);
    let pts = scripted_points(odometry(20, Some((8, Jump::Sideways))), true, right);
    let lost = pts[8].odometry_lost.as_deref().unwrap_or("");
    assert!(
        lost.contains("where the recent ones were 20.0 m"),
        "{lost:?}"
    );
    // The previous step is assumed instead: the estimate never leaves the truth.
    let worst = pts
        .iter()
        .map(|p| p.estimate.distance(truth(p.index)))
        .fold(0.0, f64::max);
    assert!(worst < 1.0, "max error {worst:.2} m");
}

/// After a wrong step that the gates let through, the right steps differ from
/// it as much as it differed from them; they must not all be refused against
/// it. Fixes are unconfident here, so only the odometry moves the estimate.
#[test]
fn right_steps_after_a_wrong_one_are_not_refused_against_it() {
    let unsure = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), false, 0.0);
    let pts = scripted_points(odometry(20, Some((8, Jump::Reversed))), false, unsure);
    assert!(pts[8].odometry_lost.is_none(), "{:?}", pts[8].odometry_lost);
    // The first right step after it differs from it by 35 m: refused as lost
    // (the wrong step is assumed again), then the steps agree with each other.
    assert!(pts[9].odometry_lost.is_some());
    let lost_after: Vec<usize> = pts[10..]
        .iter()
        .filter(|p| p.odometry_lost.is_some())
        .map(|p| p.index)
        .collect();
    assert!(lost_after.is_empty(), "lost again at {lost_after:?}");
    // Two 35 m errors, then none added.
    let end = pts[19].odometry_only.distance(truth(19));
    assert!(
        (end - 70.0).abs() < 1.0,
        "odometry alone {end:.1} m off at the end"
    );
}

#[test]
fn confident_fixes_that_agree_recover_a_30_m_odometry_jump() {
    // The frame at the jump refuses its own fix, so the repeated-step rule
    // (the test below) cannot see the jump there; the confident fixes after it
    // are not where the wrong step repeated would be either.
    let right = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), i != 8, 0.08);
    let (with, outcomes) = fly_scripted(odometry(20, Some((8, Jump::Turned))), true, right);
    let (without, _) = fly_scripted(odometry(20, Some((8, Jump::Turned))), false, right);
    // Before the jump both loops hold the truth; the jump puts both 30 m off.
    assert!(
        with[7] < 1.0 && without[7] < 1.0,
        "{} {}",
        with[7],
        without[7]
    );
    assert!(with[8] > 25.0, "{}", with[8]);
    // Three agreeing confident fixes (points 9, 10, 11) overrule the prediction.
    assert!(
        with[11] < 1.0,
        "with the sequence rule: {:.1} m at point 11",
        with[11]
    );
    assert!(matches!(&outcomes[11], FixOutcome::Accepted(s) if s.by_sequence));
    assert!(with[11..].iter().all(|&e| e < 1.0), "{with:?}");
    // One frame's confidence alone: the innovation gate refuses the right fixes
    // until the prediction's σ has grown past the jump.
    assert!(
        without[12] > 25.0,
        "single-frame loop: {:.1} m at point 12",
        without[12]
    );
}

#[test]
fn unconfident_fixes_that_agree_with_each_other_never_overrule_the_odometry() {
    // Wrong fixes 30 m off in a consistent way (a copy of the place, a shifted
    // map), each with a clear peak but refused by its frame's confidence: they
    // agree with each other, not with the prediction, and are never followed.
    let (errors, outcomes) = fly_scripted(odometry(8, None), true, |i, truth| {
        fix_with_margin(truth + Point::new(0.0, 30.0) + scatter(i), false, 0.08)
    });
    assert!(outcomes.iter().all(|o| !o.is_accepted()), "{outcomes:?}");
    assert!(errors.iter().all(|&e| e < 1e-9), "{errors:?}");
}

#[test]
fn repeated_texture_gives_no_candidates_however_consistent_the_wrong_copy() {
    // One period of repeated texture east (25 m), the frame rule refusing: every
    // copy scores alike, so the margin over the second mode is tiny.
    let (errors, outcomes) = fly_scripted(odometry(8, None), true, |i, truth| {
        fix_with_margin(truth + Point::new(25.0, 0.0) + scatter(i), false, 0.005)
    });
    assert!(outcomes.iter().all(|o| !o.is_accepted()), "{outcomes:?}");
    assert!(
        outcomes
            .iter()
            .all(|o| o.summary().is_some_and(|s| s.agreeing.is_none())),
        "{outcomes:?}"
    );
    assert!(errors.iter().all(|&e| e < 1e-9), "{errors:?}");
}

#[test]
fn unconfident_fixes_that_agree_with_the_prediction_and_each_other_are_accepted() {
    // Odometry with a 2 % scale error; the fixes are right but every frame's
    // confidence refuses them (another season): the loop follows odometry alone
    // without the sequence rule, and the map with it.
    let steps = || (1..20).map(|_| step(20.4, 0.3)).collect();
    let right = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), false, 0.06);
    let (with, outcomes) = fly_scripted(steps(), true, right);
    let (without, _) = fly_scripted(steps(), false, right);
    assert!(outcomes[..2].iter().all(|o| !o.is_accepted()));
    assert!(
        outcomes[2..].iter().all(|o| o.is_accepted()),
        "{outcomes:?}"
    );
    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
    assert!(
        max(&with) < 1.5,
        "with the sequence rule: max {:.2} m",
        max(&with)
    );
    assert!(
        max(&without) > 7.0,
        "odometry alone: max {:.2} m",
        max(&without)
    );
}

/// 20 m steps at the given headings (degrees, counter-clockwise from east),
/// the steps at `lost` lost by LocalAlign; no fix is ever a candidate. Returns
/// each point's error.
fn dead_reckoned_errors(headings: &[f64], lost: &[usize]) -> Vec<f64> {
    dead_reckoned_errors_with(headings, lost, SlamConfig::new(Point::new(0.0, 0.0), 5.0))
}

/// [`dead_reckoned_errors`] under `cfg`.
fn dead_reckoned_errors_with(headings: &[f64], lost: &[usize], cfg: SlamConfig) -> Vec<f64> {
    let steps: Vec<Point> = headings
        .iter()
        .map(|h| Point::new(20.0 * h.to_radians().cos(), 20.0 * h.to_radians().sin()))
        .collect();
    let odometry = steps
        .iter()
        .enumerate()
        .map(|(k, &delta)| {
            if lost.contains(&(k + 1)) {
                Err(LocalAlignError::Ambiguous {
                    psr: 6.0,
                    need: 10.0,
                    weak: None,
                })
            } else {
                Ok(Motion {
                    delta,
                    sigma_m: 0.3,
                    quality: 1.0,
                })
            }
        })
        .collect();
    let none = |_: usize, prior: Prior| fix_with_margin(prior.position, false, 0.0);
    let pts = points_with(odometry, cfg, none);
    let mut truth = Point::new(0.0, 0.0);
    pts.iter()
        .map(|p| {
            if p.index > 0 {
                truth = truth + steps[p.index - 1];
            }
            p.estimate.distance(truth)
        })
        .collect()
}

#[test]
fn a_lost_step_on_a_curve_goes_on_turning() {
    // A curve of 15° a step; steps 6 and 7 lost. Repeating step 5 would put
    // point 6 2·20·sin 7.5° = 5.2 m off, point 7 15.5 m.
    let curve: Vec<f64> = (0..10).map(|k| 15.0 * k as f64).collect();
    let errors = dead_reckoned_errors(&curve, &[6, 7]);
    assert!(errors[6] < 1e-6 && errors[7] < 1e-6, "{errors:?}");
    // After lost steps 3 and 4, the turn between steps 2 and 5 (45°) is three
    // steps' turn: steps 6 and 7 lost again go on at 15° a step (read as one
    // step's turn, 45° would pass no bound and the step would be repeated).
    let errors = dead_reckoned_errors(&curve, &[3, 4, 6, 7]);
    assert!(errors[7] - errors[5] < 1e-6, "{errors:?}");
    // Without the odometry gates (the paper's loop) the step is repeated.
    let mut paper = SlamConfig::new(Point::new(0.0, 0.0), 5.0);
    paper.gate_odometry = false;
    let errors = dead_reckoned_errors_with(&curve, &[6], paper);
    let repeated = 2.0 * 20.0 * 7.5f64.to_radians().sin();
    assert!((errors[6] - repeated).abs() < 1e-6, "{errors:?}");
}

#[test]
fn a_lost_step_after_a_corner_repeats_the_straight_line() {
    // East, then a right-angle corner to the south and a lost step: the turn
    // (90°) is no curve to go on with.
    let corner = [0.0, 0.0, 0.0, 0.0, -90.0, -90.0, -90.0];
    let errors = dead_reckoned_errors(&corner, &[6]);
    assert!(errors[6] < 1e-6, "{errors:?}");
}

/// A run of three fixes the frames refuse, `sigmas` combined σ north of the
/// prediction (exact odometry, so the prediction is the truth), at points 5–7;
/// every other fix has no second mode and is no candidate. Returns the outcomes
/// under `gate`, the sequence rule's gate on the prediction.
fn refused_run_at(sigmas: f64, gate: f64) -> Vec<FixOutcome> {
    let none = |_: usize, prior: Prior| fix_with_margin(prior.position, false, 0.0);
    let cfg = || SlamConfig::new(Point::new(0.0, 0.0), 5.0);
    // The prediction's σ at each point, where no fix is accepted.
    let sigma: Vec<f64> = points_with(odometry(12, None), cfg(), none)
        .iter()
        .map(|p| p.sigma_m)
        .collect();
    let run = |i: usize, prior: Prior| {
        if (5..=7).contains(&i) {
            let combined = (sigma[i] * sigma[i] + DEFAULT_FIX_SIGMA_M * DEFAULT_FIX_SIGMA_M).sqrt();
            fix_with_margin(truth(i) + Point::new(0.0, sigmas * combined), false, 0.06)
        } else {
            none(i, prior)
        }
    };
    let mut c = cfg();
    c.sequence.as_mut().unwrap().prediction_gate_sigmas = gate;
    points_with(odometry(12, None), c, run)
        .into_iter()
        .map(|p| p.fix)
        .collect()
}

#[test]
fn a_run_the_frames_refuse_is_fused_only_near_the_prediction() {
    let default_gate = SequenceRule::default().prediction_gate_sigmas;
    let accepted =
        |o: &[FixOutcome]| -> Vec<usize> { (0..o.len()).filter(|&i| o[i].is_accepted()).collect() };
    // 2.5 combined σ off: inside the loop's 3σ gate, where a look-alike that
    // three frames scored alike lay on the flights; refused.
    assert_eq!(
        accepted(&refused_run_at(2.5, default_gate)),
        Vec::<usize>::new()
    );
    // The same run under a 3σ gate on the prediction is fused at its third fix.
    assert_eq!(accepted(&refused_run_at(2.5, 3.0)), vec![7]);
    // 1.5σ off, as far as right fixes the rule accepted on the flights lay: fused.
    assert_eq!(accepted(&refused_run_at(1.5, default_gate)), vec![7]);
}

/// Odometry east at 20 m a step whose step at point 8 is a weak correlation
/// peak (below the PSR bar) measuring `weak`.
fn odometry_with_weak_step(weak: Option<Point>) -> Vec<Result<Motion, LocalAlignError>> {
    let mut steps = odometry(20, None);
    steps[7] = Err(LocalAlignError::Ambiguous {
        psr: 8.0,
        need: 10.0,
        weak: weak.map(|delta| Motion {
            delta,
            sigma_m: 0.3,
            quality: 8.0,
        }),
    });
    steps
}

#[test]
fn a_weak_peak_that_agrees_with_the_previous_step_is_the_step_and_others_are_lost() {
    let unsure = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), false, 0.0);
    // A turn of 33° at 20 m: 11 m from the previous step, inside the 18 m gate
    // (0.8 of the step plus 2 m). Dead reckoning would repeat the previous step
    // and be 11 m off.
    let turn = Point::new(16.8, 10.9);
    let pts = scripted_points(odometry_with_weak_step(Some(turn)), false, unsure);
    assert!(pts[8].odometry_lost.is_none(), "{:?}", pts[8].odometry_lost);
    let used = pts[8].motion.expect("a motion at point 8");
    assert!(used.delta.distance(turn) < 1e-9, "{:?}", used.delta);
    // Its σ admits that a wrong peak may lie anywhere in the gate.
    assert!(
        (used.sigma_m - 18.0 / 3.0).abs() < 1e-9,
        "σ {:.3} m",
        used.sigma_m
    );
    for (weak, why) in [
        (Some(Point::new(-15.0, 0.0)), "a reversal"),
        (
            Some(Point::new(10.0, 17.3)),
            "a 60° turn, 20 m from the previous step",
        ),
        (None, "no candidate"),
    ] {
        let pts = scripted_points(odometry_with_weak_step(weak), false, unsure);
        let lost = pts[8].odometry_lost.as_deref().unwrap_or("");
        assert!(
            lost.contains("no clear correlation peak"),
            "{why}: {lost:?}"
        );
        // The previous step is assumed instead.
        let used = pts[8].motion.expect("a motion at point 8");
        assert!(
            used.delta.distance(Point::new(20.0, 0.0)) < 1e-9,
            "{why}: {:?}",
            used.delta
        );
    }
}

/// East at 20 m a step, with the step at point 8 measured as `at8` (σ 0.3 m).
fn odometry_with_step_8(at8: Point) -> Vec<Result<Motion, LocalAlignError>> {
    let mut steps = odometry(20, None);
    steps[7] = Ok(Motion {
        delta: at8,
        sigma_m: 0.3,
        quality: 1.0,
    });
    steps
}

#[test]
fn a_step_that_turns_back_keeps_the_sigma_of_a_doubted_step() {
    let right = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), true, 0.08);
    // A wrong peak that measures the 20 m step reversed: 40 m from the truth.
    let pts = scripted_points(odometry_with_step_8(Point::new(-20.0, 0.0)), false, right);
    let errors: Vec<f64> = pts
        .iter()
        .map(|p| p.estimate.distance(truth(p.index)))
        .collect();
    println!("errors after a reversed step: {:.1?}", &errors[8..]);
    assert!(pts[8].odometry_lost.is_none(), "{:?}", pts[8].odometry_lost);
    // With its own σ (0.3 m) the fixes, 40 m from the prediction, are outside
    // the innovation gate: measured, the loop then stays 39.9 m off to the end
    // (sequence rule off). With a doubted step's σ, two thirds of its length,
    // two steps of error are inside the 3σ gate and the fix at point 8 is fused.
    let back = (8..errors.len()).find(|&i| errors[i] < 1.0);
    assert!(back.is_some_and(|i| i <= 9), "back within 1 m at {back:?}");
    let used = pts[8].motion.expect("a motion at point 8");
    assert!(
        (used.sigma_m - 20.0 * DOUBTED_SIGMA_FRACTION).abs() < 1e-9,
        "σ {:.2} m",
        used.sigma_m
    );
    // A turn of 60° keeps its own σ (with fixes that no frame accepts, so
    // that none can contradict the step).
    let unsure = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), false, 0.08);
    let pts = scripted_points(odometry_with_step_8(Point::new(10.0, 17.3)), false, unsure);
    let used = pts[8].motion.expect("a motion at point 8");
    assert!((used.sigma_m - 0.3).abs() < 1e-9, "σ {:.2} m", used.sigma_m);
}

/// A matcher that sees only its disk: the truth (with a little scatter) where it
/// lies inside the prior's disk off the rim, else the best place it can reach,
/// on the rim towards the truth, refused as such.
fn disk_bound_fix(i: usize, truth: Point, prior: Prior) -> Fix {
    let to_truth = truth - prior.position;
    let reach = prior.emax_m - 2.0;
    if to_truth.norm() <= reach {
        return fix_with_margin(truth + scatter(i), true, 0.08);
    }
    let mut fix = fix_with_margin(
        prior.position + to_truth * (prior.emax_m / to_truth.norm()),
        false,
        0.08,
    );
    fix.confidence.on_rim = true;
    fix.confidence.eligible = false;
    fix.confidence.refused = vec![Refusal::OnRim];
    fix
}

#[test]
fn a_fix_on_the_rim_is_searched_again_over_a_wider_disk() {
    // A wrong peak measures step 8 as 14 m back west: the prediction is 34 m
    // west of the truth, and the doubted step's σ (9.3 m) gives a disk of 32 m
    // that ends short of it. The fixes replace the estimate here (no fusion):
    // a fused fix is held by the 3σ innovation gate to about the first disk's
    // radius, so one found past it is followed only through the sequence rule.
    let fly = |widen_on_rim: bool| {
        let mut cfg = SlamConfig::new(Point::new(0.0, 0.0), 5.0);
        cfg.sequence = None;
        cfg.fix_sigma_m = None;
        cfg.widen_on_rim = widen_on_rim;
        points_with(
            odometry_with_step_8(Point::new(-14.0, 0.0)),
            cfg,
            |i, prior| disk_bound_fix(i, truth(i), prior),
        )
    };
    let without = fly(false);
    let off = without[8].estimate.distance(truth(8));
    assert!(
        off > 30.0,
        "without the second search: {off:.1} m at point 8"
    );
    let pts = fly(true);
    let p8 = &pts[8];
    // The turned-back step was kept (with a doubted step's σ), not replaced.
    assert!(p8.odometry_lost.is_none(), "{:?}", p8.odometry_lost);
    let emax = p8.emax_m.expect("Embed Match ran at point 8");
    let error = p8.estimate.distance(truth(8));
    println!("point 8: e_max {emax:.1} m, error {error:.2} m");
    // The first disk (32 m) ends short of the truth; the second, 1.5 times as
    // wide, holds it.
    assert!(emax > 45.0, "e_max {emax:.1} m");
    assert!(p8.fix.is_accepted(), "{:?}", p8.fix);
    assert!(error < 1.0, "error at point 8: {error:.2} m");
}

#[test]
fn a_confident_fix_where_the_previous_step_repeated_would_be_overrules_a_wrong_step() {
    // Step 8 is a wrong peak of the right length turned by 89°: it passes every
    // motion gate and puts the prediction 30 m off with a σ of decimetres.
    let right = |i: usize, truth: Point| fix_with_margin(truth + scatter(i), true, 0.08);
    let pts = scripted_points(odometry(20, Some((8, Jump::Turned))), false, right);
    let error = pts[8].estimate.distance(truth(8));
    println!("point 8: error {error:.2} m, {:?}", pts[8].odometry_lost);
    assert!(error < 1.0, "error at point 8: {error:.2} m");
    let lost = pts[8].odometry_lost.as_deref().unwrap_or("");
    assert!(lost.contains("contradicted by a confident fix"), "{lost:?}");
    let used = pts[8].motion.expect("a motion at point 8");
    assert!(
        used.delta.distance(Point::new(20.0, 0.0)) < 1e-9,
        "{:?}",
        used.delta
    );
    assert!(pts[9..]
        .iter()
        .all(|p| p.estimate.distance(truth(p.index)) < 1.0));
    // No fix steers the odometry-only chain: it keeps the wrong step.
    let wrong = pts[19].odometry_only.distance(truth(19));
    assert!(wrong > 25.0, "odometry alone ends {wrong:.1} m off");
    // A confident fix that is neither near the prediction nor near the
    // repeated step is refused, and the measured step stands: here a copy of
    // the place 30 m south of the truth at point 8.
    let copy = |i: usize, truth: Point| {
        let off = if i == 8 {
            Point::new(0.0, -30.0)
        } else {
            Point::default()
        };
        fix_with_margin(truth + off + scatter(i), true, 0.08)
    };
    let pts = scripted_points(odometry(20, Some((8, Jump::Turned))), false, copy);
    assert!(!pts[8].fix.is_accepted(), "{:?}", pts[8].fix);
    assert!(pts[8].odometry_lost.is_none(), "{:?}", pts[8].odometry_lost);
}

/// Odometry whose first step is lost, and that says how far it could have
/// measured one.
struct FirstLost {
    steps: Vec<Result<Motion, LocalAlignError>>,
    reach_m: Option<f64>,
}

impl LocalAlign<usize> for FirstLost {
    fn relative_motion(&mut self, _: &usize, _: &usize) -> Result<Motion, LocalAlignError> {
        self.steps.remove(0)
    }

    fn reach_m(&self, _: &usize) -> Option<f64> {
        self.reach_m
    }
}

/// A flight east, 20 m a step, whose first step is lost; confident fixes at
/// the truth from the second point on. The first lost step's σ and each
/// point's error.
fn first_step_lost(reach_m: Option<f64>) -> (f64, Vec<f64>) {
    let mut steps = vec![Err(LocalAlignError::Ambiguous {
        psr: 2.0,
        need: 10.0,
        weak: None,
    })];
    steps.extend((0..6).map(|_| step(20.0, 0.3)));
    let odo = FirstLost { steps, reach_m };
    let mut cfg = SlamConfig::new(Point::new(0.0, 0.0), 1.0);
    cfg.sequence = None;
    let matcher = |&i: &usize, _: Prior| -> Result<Fix, AlignError> { Ok(fix_at(truth(i), i > 0)) };
    let mut slam = EmbedMatchSlam::new(cfg, odo, matcher).unwrap();
    for i in 0..8 {
        slam.push(i).unwrap();
    }
    let pts = slam.into_points();
    let sigma = pts[1].motion.unwrap().sigma_m;
    let errors = pts
        .iter()
        .map(|p| p.estimate.distance(truth(p.index)))
        .collect();
    (sigma, errors)
}

#[test]
fn a_first_step_lost_gets_the_sigma_of_any_step_within_reach() {
    // No reach known: no motion with a σ of 1 m, and the right fixes 20 m
    // away are refused by the gate while the odometry carries the error.
    let (sigma, errors) = first_step_lost(None);
    assert_eq!(sigma, 1.0);
    assert!(errors[1..].iter().all(|&e| e > 19.0), "{errors:?}");
    // A 25 m reach: σ 12.5 m, and the fix at the lost point itself is fused.
    let (sigma, errors) = first_step_lost(Some(25.0));
    assert_eq!(sigma, 12.5);
    assert!(errors[1..].iter().all(|&e| e < 1.0), "{errors:?}");
}

/// A scanned surface on the 4 m lattice inside the prior's disk: 0.3 plus a
/// Gaussian hill of each `(centre, height)`.
fn surface_around(prior: Prior, hills: &[(Point, f64)]) -> Surface {
    let c = prior.position;
    let r = (prior.emax_m / 4.0).ceil() as i64 + 1;
    let (c0, r0) = ((c.x / 4.0).round() as i64, (c.y / 4.0).round() as i64);
    let mut samples = Vec::new();
    for row in r0 - r..=r0 + r {
        for col in c0 - r..=c0 + r {
            let p = Point::new(4.0 * col as f64, 4.0 * row as f64);
            if p.distance(c) <= prior.emax_m {
                let v = 0.3
                    + hills
                        .iter()
                        .map(|&(h, a)| a * (-(p.distance(h).powi(2)) / 32.0).exp())
                        .sum::<f64>();
                samples.push((p, v));
            }
        }
    }
    Surface::from_samples(&samples, 4.0, 8.0).unwrap()
}

/// Where a frame's wrong hill lies: somewhere else around the truth each time.
fn elsewhere(i: usize) -> Point {
    let a = 2.4 * i as f64;
    Point::new(18.0 * a.cos(), 18.0 * a.sin())
}

/// A flight east with 2 % too long odometry steps (σ 1.5 m, as the simulated
/// compass and barometer bound a 20 m step) and every frame's fix
/// refused by its own rule (margin 0.01: no sequence candidate either), each
/// frame's surface carrying the `hills(i, truth)`; the fix lies on the
/// highest.
fn stacked_flight(
    stack: bool,
    hills: impl Fn(usize, Point) -> Vec<(Point, f64)>,
) -> Vec<ImagePoint> {
    let steps = (1..20).map(|_| step(20.4, 1.5)).collect();
    let mut cfg = SlamConfig::new(Point::new(0.0, 0.0), 5.0);
    if !stack {
        cfg.stack = None;
    }
    points_with(steps, cfg, |i, prior| {
        let hills = hills(i, truth(i));
        let best = hills
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(prior.position, |h| h.0);
        let mut fix = fix_with_margin(best, false, 0.01);
        fix.surface = Some(surface_around(prior, &hills));
        fix
    })
}

#[test]
fn surfaces_laid_over_each_other_vouch_for_fixes_each_frame_refuses() {
    // Another season: the right hill rises only 0.1 and a look-alike elsewhere
    // in each frame almost as high (0.09), so every frame's rule refuses.
    let hills = |i: usize, t: Point| vec![(t, 0.1), (t + elsewhere(i), 0.09)];
    let with = stacked_flight(true, hills);
    let without = stacked_flight(false, hills);
    let max = |pts: &[ImagePoint]| {
        pts.iter()
            .map(|p| p.estimate.distance(truth(p.index)))
            .fold(0.0, f64::max)
    };
    assert!(without.iter().all(|p| !p.fix.is_accepted()));
    assert!(
        max(&without) > 7.0,
        "odometry alone: max {:.2} m",
        max(&without)
    );
    let by_stack = with
        .iter()
        .filter(|p| p.fix.summary().is_some_and(|s| s.by_stack))
        .count();
    // Taken only once the prediction's σ has grown to 6 m: every few frames.
    assert!(by_stack >= 4, "{by_stack} fixes accepted on the stack");
    assert!(max(&with) < 2.0, "with the stack: max {:.2} m", max(&with));
}

#[test]
fn a_look_alike_seen_in_every_frame_is_not_taken_on_the_stack() {
    // Repeated texture: a copy of the place 20 m north in every frame, scoring
    // as the truth does and chosen by every frame's maximum. The mean surface
    // keeps both hills, so its margin stays nil.
    // The copy comes last, so each frame's fix lies on it.
    let copies = |_: usize, t: Point| vec![(t, 0.1), (t + Point::new(0.0, 20.0), 0.1)];
    let pts = stacked_flight(true, copies);
    assert!(pts
        .iter()
        .all(|p| p.fix.summary().is_some_and(|s| s.position.y == 20.0)));
    assert!(pts.iter().all(|p| !p.fix.is_accepted()), "{:?}", pts.last());
    let stacked: Vec<_> = pts
        .iter()
        .filter_map(|p| p.fix.summary().and_then(|s| s.stacked.as_ref()))
        .collect();
    assert!(
        stacked.len() >= 15,
        "{} points laid surfaces",
        stacked.len()
    );
    assert!(stacked.iter().all(|k| k.margin < 0.01 && !k.accepted));
}
