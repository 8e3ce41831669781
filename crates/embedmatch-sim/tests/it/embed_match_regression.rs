//! Regression tests of Embed Match on synthetic embedding fields with fixed seeds:
//! the paper's Fig. 4 experiment, the optimisers' success rates, global search and
//! the rejection of wrong priors.

use embedmatch_core::align::{LearningRate, Method, PaperConfig};
use embedmatch_core::field::Grid;
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea};
use embedmatch_sim::robustness::{self, RobustnessConfig};
use embedmatch_sim::{FrameNoise, FrameSynth, RandomField};
use rand::rngs::StdRng;
use rand::SeedableRng;

/// "Moderate noise": every window vector turned by 45°, a tenth of the frame
/// occluded, a domain shift of 0.2.
fn moderate() -> FrameNoise {
    FrameNoise {
        noise_deg: 45.0,
        dropout: 0.1,
        shift: 0.2,
    }
}

fn config(methods: Vec<Method>) -> RobustnessConfig {
    RobustnessConfig {
        trials: 200,
        seed: 11,
        dims: 256,
        noise: moderate(),
        methods,
        ..Default::default()
    }
}

#[test]
fn mea_peaks_at_the_truth_on_a_5x5_grid_of_5m_cells() {
    // Paper Fig. 4: MEA of the frame evaluated at the truth and 24 positions around
    // it on a 5 m lattice; the truth must score highest.
    let world = RandomField::new(256, 8.0, 5).unwrap();
    let grid = Grid::local(Point::new(0.0, 200.0), 4.0, 16.0, [51, 51], 256);
    let field = world.rasterize(grid).unwrap();
    let synth =
        FrameSynth::new(256, square_layout(64.0, 16.0, 4.0).unwrap(), moderate(), 5).unwrap();
    let mut rng = StdRng::seed_from_u64(5);
    for k in 0..10 {
        let truth = Point::new(70.0 + 6.3 * k as f64, 130.0 - 5.1 * k as f64);
        let frame = synth.frame_of(&world, truth, &mut rng).unwrap();
        let mea = Mea::new(&field, &frame);
        let at_truth = mea.score(truth).unwrap().score;
        for i in -2..=2 {
            for j in -2..=2 {
                if i == 0 && j == 0 {
                    continue;
                }
                let p = truth + Point::new(5.0 * i as f64, 5.0 * j as f64);
                let s = mea.score(p).unwrap().score;
                assert!(
                    s < at_truth,
                    "trial {k}: MEA {s} at ({i},{j}) ≥ {at_truth} at the truth"
                );
            }
        }
    }
}

#[test]
fn paper_and_search_recover_the_truth_from_30_percent_errors() {
    let report = robustness::run(&config(vec![Method::Paper, Method::Search]), None).unwrap();
    let paper = &report.methods[0];
    let search = &report.methods[1];
    assert_eq!(report.init_error_m, 0.3 * 64.0);
    assert!(
        paper.success_rate_1m >= 0.90,
        "paper: {:.3} within 1 m",
        paper.success_rate_1m
    );
    assert!(
        search.success_rate_1m >= 0.99,
        "search: {:.3} within 1 m",
        search.success_rate_1m
    );
    // A fix the confidence accepts should almost always be right.
    assert!(search.accepted_precision >= 0.99, "{:?}", search);
}

#[test]
fn adam_recovers_the_truth_from_30_percent_errors() {
    let report = robustness::run(&config(vec![Method::Adam]), None).unwrap();
    let adam = &report.methods[0];
    assert!(
        adam.success_rate_1m >= 0.95,
        "adam: {:.3} within 1 m",
        adam.success_rate_1m
    );
}

#[test]
fn truth_outside_emax_is_never_accepted() {
    let mut cfg = config(vec![Method::Paper, Method::Adam, Method::Search]);
    cfg.trials = 120;
    cfg.outside_share = 0.5;
    let report = robustness::run(&cfg, None).unwrap();
    for m in &report.methods {
        assert_eq!(m.outside_trials, 60);
        assert_eq!(
            m.outside_accepted, 0,
            "{}: accepted a fix with the truth beyond e_max",
            m.method
        );
        // The inside trials still get accepted: the rule is not just "reject all".
        assert!(
            m.accepted >= 40,
            "{}: only {} accepted",
            m.method,
            m.accepted
        );
    }
}

#[test]
fn global_finds_the_truth_on_a_500m_field_without_a_prior() {
    let cfg = RobustnessConfig {
        trials: 6,
        seed: 3,
        dims: 128,
        field_m: 500.0,
        noise: moderate(),
        methods: vec![Method::Global],
        ..Default::default()
    };
    let report = robustness::run(&cfg, None).unwrap();
    let g = &report.methods[0];
    assert_eq!(g.success_rate_1m, 1.0, "{g:?}");
    assert_eq!(g.accepted, 6, "{g:?}");
}

/// Success within 1 m of the paper's optimiser under `rate` on field `seed`.
fn paper_within_1m(seed: u64, noise_deg: f64, rate: LearningRate) -> f64 {
    let cfg = RobustnessConfig {
        trials: 100,
        seed,
        noise: FrameNoise {
            noise_deg,
            ..RobustnessConfig::default().noise
        },
        methods: vec![Method::Paper],
        paper_rate: rate,
        ..Default::default()
    };
    robustness::run(&cfg, None).unwrap().methods[0].success_rate_1m
}

/// A field seed on which a first step of 5 % of the frame overshoots: the rate
/// set from the first gradient depends on where in the basin the prior lies,
/// the rate set from the disk's contrast does not.
#[test]
fn the_rate_from_the_contrast_holds_where_the_first_step_rate_overshoots() {
    let first_step = paper_within_1m(713_170, 20.0, LearningRate::FirstStep(0.05));
    let contrast = paper_within_1m(713_170, 20.0, PaperConfig::default().rate);
    println!("field seed 713170, 20°: first step {first_step:.2}, contrast {contrast:.2}");
    assert!(first_step < 0.9, "first step: {first_step:.2}");
    assert!(contrast >= 0.97, "contrast: {contrast:.2}");
}

/// The paper's optimiser with its normalised step, on field seeds drawn
/// here at random (printed, so a failure can be rerun), at the benchmark's
/// default noise (60°) and at 20°, where a fixed learning rate overshoots the
/// steeper surfaces (seeds 1–15 at 20°: 64–96 % within 1 m with the fixed rate).
#[test]
fn the_normalised_paper_step_succeeds_on_random_field_seeds() {
    let seeds: Vec<u64> = (0..3)
        .map(|_| rand::random::<u64>() % 1_000_000 + 100)
        .collect();
    for &seed in &seeds {
        for noise_deg in [20.0, 60.0] {
            let within = paper_within_1m(seed, noise_deg, PaperConfig::default().rate);
            println!(
                "field seed {seed}, noise {noise_deg}°: {:.1} % within 1 m",
                100.0 * within
            );
            assert!(
                within >= 0.93,
                "field seed {seed}, noise {noise_deg}°: {:.1} % within 1 m",
                100.0 * within
            );
        }
    }
}
