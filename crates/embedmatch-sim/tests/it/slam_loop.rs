//! The EmbedMatch SLAM loop on a synthetic flight: a smooth random embedding
//! field stands in for the map, frames are synthetic window sets at the true
//! positions, and odometry is simulated with a scale bias, a heading bias and
//! white noise. Odometry alone must drift with the distance flown; with Embed
//! Match the global error must stay under a bound that does not grow.

use embedmatch_core::align::{self, AlignConfig, AlignError, Fix, Method, Prior};
use embedmatch_core::field::{Grid, InMemoryField};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea, WindowSet};
use embedmatch_online::slam::{
    report::flight_csv, tracker::DEFAULT_MIN_EMAX_M, EmbedMatchSlam, FixOutcome, FlightReport,
    ImagePoint, LocalAlign, LocalAlignError, Motion, SlamConfig, TrajectoryErrors,
};
use embedmatch_sim::{FrameNoise, FrameSynth, RandomField};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const DIMS: usize = 64;
const FRAME_M: f64 = 64.0;
const WINDOW_M: f64 = 16.0;
const CELL_M: f64 = 4.0;
const SPACING_M: f64 = 20.0;

/// A synthetic image point: what the camera saw (window vectors) and, for the
/// simulated odometry only, where it truly was.
struct SimFrame {
    truth: Point,
    windows: WindowSet,
}

/// Visual odometry with the errors real VO has: a scale bias (altitude error), a
/// heading bias (yaw misalignment) and per-step noise. It reports a σ of 5 % of
/// the step, which covers its actual error (about 3 % plus noise).
struct DriftingOdometry {
    scale_error: f64,
    heading_bias_rad: f64,
    noise: Normal<f64>,
    rng: StdRng,
}

impl LocalAlign<SimFrame> for DriftingOdometry {
    fn relative_motion(&mut self, a: &SimFrame, b: &SimFrame) -> Result<Motion, LocalAlignError> {
        let d = b.truth - a.truth;
        let (s, c) = self.heading_bias_rad.sin_cos();
        let k = 1.0 + self.scale_error;
        let delta = Point::new(
            k * (c * d.x - s * d.y) + self.noise.sample(&mut self.rng),
            k * (s * d.x + c * d.y) + self.noise.sample(&mut self.rng),
        );
        Ok(Motion {
            delta,
            sigma_m: 0.05 * d.norm(),
            quality: 1.0,
        })
    }
}

/// A smooth meandering path heading east, sampled every `SPACING_M` of arc.
fn path(length_m: f64) -> Vec<Point> {
    let y = |x: f64| {
        60.0 * (std::f64::consts::TAU * x / 520.0).sin()
            + 25.0 * (std::f64::consts::TAU * x / 170.0 + 1.0).sin()
    };
    let mut pts = vec![Point::new(0.0, y(0.0))];
    let (mut x, mut arc, mut last) = (0.0, 0.0, pts[0]);
    while arc < length_m {
        x += 0.25;
        let p = Point::new(x, y(x));
        arc += p.distance(last);
        last = p;
        if arc >= SPACING_M * pts.len() as f64 {
            pts.push(p);
        }
    }
    pts
}

struct World {
    model: RandomField,
    /// Repeated texture: the world repeats itself every this many metres east and
    /// north (a grid of identical fields).
    period_m: Option<f64>,
    field: InMemoryField,
}

impl World {
    /// The true embedding at map point `p`.
    fn eval(&self, p: Point, out: &mut [f32]) {
        let p = match self.period_m {
            Some(period) => Point::new(p.x.rem_euclid(period), p.y.rem_euclid(period)),
            None => p,
        };
        self.model.eval(p, out);
    }
}

fn world(length_m: f64, seed: u64) -> World {
    repeating_world(length_m, seed, None)
}

fn repeating_world(length_m: f64, seed: u64, period_m: Option<f64>) -> World {
    let model = RandomField::new(DIMS, 8.0, seed).unwrap();
    let (x0, x1, y0, y1) = (-120.0, length_m + 120.0, -200.0, 200.0);
    let cols = ((x1 - x0) / CELL_M) as usize + 1;
    let rows = ((y1 - y0) / CELL_M) as usize + 1;
    let grid = Grid::local(Point::new(x0, y1), CELL_M, WINDOW_M, [rows, cols], DIMS);
    let mut w = World {
        model,
        period_m,
        field: InMemoryField::new(grid.clone(), vec![0.0; grid.cells() * DIMS]).unwrap(),
    };
    w.field = InMemoryField::from_fn(grid, |p, out| w.eval(p, out)).unwrap();
    w
}

struct Flight {
    truth: Vec<Point>,
    vo: Vec<Point>,
    em: Vec<Point>,
    outcomes: Vec<FixOutcome>,
    emax: Vec<Option<f64>>,
    points: Vec<ImagePoint>,
}

impl Flight {
    /// Fixes accepted more than 5 m from the truth, anywhere on the flight.
    fn wrong_accepted(&self) -> usize {
        self.outcomes
            .iter()
            .zip(&self.truth)
            .filter(|(o, t)| matches!(o, FixOutcome::Accepted(s) if s.position.distance(**t) > 5.0))
            .count()
    }
}

/// Flies the path; frames inside `degraded` (a range of image-point indices) are
/// so noisy that the map cannot place them, as over snow or uniform fields.
fn fly(w: &World, truth: &[Point], degraded: std::ops::Range<usize>, seed: u64) -> Flight {
    let offsets = square_layout(FRAME_M, WINDOW_M, 4.0).unwrap();
    // The robustness benchmark's default degradation (bench-synth).
    let usual = FrameNoise {
        noise_deg: 60.0,
        dropout: 0.1,
        shift: 0.3,
    };
    let snow = FrameNoise {
        noise_deg: 88.0,
        dropout: 0.3,
        shift: 0.2,
    };
    let good = FrameSynth::new(DIMS, offsets.clone(), usual, seed).unwrap();
    let bad = FrameSynth::new(DIMS, offsets, snow, seed).unwrap();
    let mut rng = StdRng::seed_from_u64(seed);
    let odometry = DriftingOdometry {
        scale_error: 0.02,
        heading_bias_rad: 1.5f64.to_radians(),
        noise: Normal::new(0.0, 0.2).unwrap(),
        rng: StdRng::seed_from_u64(seed ^ 0xabc),
    };
    let config = AlignConfig::default();
    let field = &w.field;
    let matcher = move |f: &SimFrame, prior: Prior| -> Result<Fix, AlignError> {
        let mea = Mea::new(field, &f.windows);
        align::align(&mea, Method::Search, Some(prior), &config)
    };
    let mut slam = EmbedMatchSlam::new(SlamConfig::new(truth[0], 1.0), odometry, matcher).unwrap();
    for (i, &t) in truth.iter().enumerate() {
        let synth = if degraded.contains(&i) { &bad } else { &good };
        let source = |p: Point, out: &mut [f32]| {
            w.eval(p, out);
            true
        };
        let windows = synth.frame(source, t, &mut rng).unwrap();
        slam.push(SimFrame { truth: t, windows }).unwrap();
    }
    let points = slam.into_points();
    Flight {
        truth: truth.to_vec(),
        vo: points.iter().map(|p| p.odometry_only).collect(),
        em: points.iter().map(|p| p.estimate).collect(),
        outcomes: points.iter().map(|p| p.fix.clone()).collect(),
        emax: points.iter().map(|p| p.emax_m).collect(),
        points,
    }
}

#[test]
fn embed_match_keeps_the_global_error_bounded_while_odometry_drifts() {
    let length = 1500.0;
    let truth = path(length);
    let w = world(truth.iter().map(|p| p.x).fold(0.0, f64::max), 17);
    let flight = fly(&w, &truth, 0..0, 17);
    let vo = TrajectoryErrors::new(&flight.truth, &flight.vo).unwrap();
    let em = TrajectoryErrors::new(&flight.truth, &flight.em).unwrap();
    let accepted = flight.outcomes.iter().filter(|o| o.is_accepted()).count();
    let d = vo.total_distance_m();
    println!(
        "{} image points over {d:.0} m: odometry alone max {:.1} m, final {:.1} m, growth {:.1} m/km; \
         with Embed Match max {:.2} m, final {:.2} m, RMSE {:.2} m, growth {:.2} m/km; accepted {accepted}",
        truth.len(),
        vo.max_m,
        vo.final_m,
        vo.growth_m_per_km(),
        em.max_m,
        em.final_m,
        em.rmse_m,
        em.growth_m_per_km(),
    );
    for (a, b) in vo.by_distance(500.0).iter().zip(em.by_distance(500.0)) {
        println!(
            "  {:4.0}–{:4.0} m: odometry max {:5.1} m, Embed Match max {:4.2} m",
            a.from_m, a.to_m, a.max_m, b.max_m
        );
    }
    assert!(d > 1400.0, "flew {d} m");
    // Odometry alone: the error grows with the distance flown.
    let vo_thirds = [
        vo.max_between(0.0, d / 3.0).unwrap(),
        vo.max_between(d / 3.0, 2.0 * d / 3.0).unwrap(),
        vo.max_between(2.0 * d / 3.0, d).unwrap(),
    ];
    assert!(
        vo_thirds[0] < vo_thirds[1] && vo_thirds[1] < vo_thirds[2],
        "{vo_thirds:?}"
    );
    assert!(vo.final_m > 30.0, "odometry final error {}", vo.final_m);
    assert!(vo.growth_m_per_km() > 15.0, "{}", vo.growth_m_per_km());
    // With Embed Match: bounded by the target, and not growing.
    assert!(em.max_m <= 3.0, "Embed Match max error {} m", em.max_m);
    let em_first = em.max_between(0.0, d / 3.0).unwrap();
    let em_last = em.max_between(2.0 * d / 3.0, d).unwrap();
    assert!(
        em_last <= em_first + 1.0,
        "first third {em_first}, last {em_last}"
    );
    assert!(em.growth_m_per_km().abs() < 1.0, "{}", em.growth_m_per_km());
    assert!(accepted * 10 >= truth.len() * 9, "only {accepted} accepted");
}

#[test]
fn a_stretch_the_map_cannot_resolve_widens_e_max_and_the_loop_recovers() {
    let truth = path(900.0);
    let w = world(truth.iter().map(|p| p.x).fold(0.0, f64::max), 23);
    let snow = 15..27;
    let flight = fly(&w, &truth, snow.clone(), 23);
    let em = TrajectoryErrors::new(&flight.truth, &flight.em).unwrap();
    let vo = TrajectoryErrors::new(&flight.truth, &flight.vo).unwrap();
    let in_snow = &flight.outcomes[snow.clone()];
    let rejected = in_snow.iter().filter(|o| !o.is_accepted()).count();
    let wrong = flight.wrong_accepted();
    let snow_err = snow.clone().map(|i| em.errors_m[i]).fold(0.0, f64::max);
    let after = (snow.end + 2..truth.len())
        .map(|i| em.errors_m[i])
        .fold(0.0, f64::max);
    let emax_in = flight.emax[snow.end - 1].unwrap();
    println!(
        "snow over points {snow:?}: {rejected}/{} fixes rejected, wrong accepted fixes {wrong}, \
         e_max grew to {emax_in:.1} m, max error in snow {snow_err:.2} m (odometry alone there {:.1} m), \
         max error from 2 points after {after:.2} m",
        snow.len(),
        snow.clone().map(|i| vo.errors_m[i]).fold(0.0, f64::max),
    );
    assert_eq!(wrong, 0);
    // The flight report counts the same, and its CSV has a line per image point.
    let report = FlightReport::new(&flight.truth, &flight.points, 5.0).unwrap();
    assert_eq!(report.summary.wrong_accepted_fixes, wrong);
    assert_eq!(report.summary.frames, truth.len());
    assert_eq!(
        report.summary.accepted_fixes + report.summary.rejected_fixes,
        truth.len()
    );
    assert_eq!(report.summary.em_max_error_m, em.max_m);
    let csv = flight_csv(&flight.truth, &flight.points, &report).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), truth.len() + 1);
    assert_eq!(lines[0].split(',').count(), lines[20].split(',').count());
    assert!(
        lines[snow.start + 1].contains(",rejected,"),
        "{}",
        lines[snow.start + 1]
    );
    assert!(rejected * 10 >= snow.len() * 8, "{rejected} rejected");
    assert!(emax_in > DEFAULT_MIN_EMAX_M + 5.0, "e_max {emax_in}");
    // Without fixes the stretch costs accuracy (less than it did before the loop
    // calibrated its odometry from fix pairs, but clearly).
    let mut elsewhere: Vec<f64> = (0..truth.len())
        .filter(|i| !snow.contains(i))
        .map(|i| em.errors_m[i])
        .collect();
    elsewhere.sort_by(f64::total_cmp);
    let typical = elsewhere[elsewhere.len() / 2];
    assert!(
        snow_err > 2.0 * typical,
        "the snow stretch should cost accuracy: {snow_err} vs typically {typical}"
    );
    assert!(after <= 3.0, "no recovery: {after}");
}

#[test]
fn over_repeated_texture_no_wrong_copy_is_followed() {
    // Identical 24 m fields in both directions: every frame fits a copy of its
    // place inside the e_max disk (radius ≥ 32 m) as well as the place itself.
    let truth = path(600.0);
    let w = repeating_world(
        truth.iter().map(|p| p.x).fold(0.0, f64::max),
        29,
        Some(24.0),
    );
    let flight = fly(&w, &truth, 0..0, 29);
    let wrong = flight.wrong_accepted();
    let candidates_of = |f: &Flight| {
        f.outcomes
            .iter()
            .filter(|o| o.summary().is_some_and(|s| s.agreeing.is_some()))
            .count()
    };
    let candidates = candidates_of(&flight);
    // The same flight over the same texture, not repeated: most fixes are unique.
    let plain = world(truth.iter().map(|p| p.x).fold(0.0, f64::max), 29);
    let unique = candidates_of(&fly(&plain, &truth, 0..0, 29));
    let by_sequence = flight
        .outcomes
        .iter()
        .filter(|o| matches!(o, FixOutcome::Accepted(s) if s.by_sequence))
        .count();
    let margins: Vec<f64> = flight
        .outcomes
        .iter()
        .filter_map(|o| o.summary().map(|s| s.margin))
        .collect();
    let median_margin = embedmatch_core::stats::median(&margins);
    println!(
        "{} points over 24 m repeated texture: wrong accepted {wrong}, sequence candidates \
         {candidates} (without the repetition {unique}), accepted by sequence {by_sequence}, \
         median margin {median_margin:.4}",
        truth.len()
    );
    assert!(
        unique * 10 >= truth.len() * 8,
        "only {unique} unique fixes without repetition"
    );
    assert_eq!(wrong, 0, "a wrong copy was accepted");
    assert!(
        candidates * 10 <= truth.len(),
        "{candidates} of {} fixes looked unique over repeated texture",
        truth.len()
    );
}
