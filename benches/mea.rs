//! One MEA evaluation (169 windows, D = 512), one full alignment per method, and
//! what the acceptance rules add to a fix.
//!
//! `cargo bench --bench mea`

use criterion::{criterion_group, criterion_main, Criterion};
use embedmatch_core::align::{align, AcceptRule, AlignConfig, Confidence, Method, Prior, Surface};
use embedmatch_core::field::{Grid, InMemoryField};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea, WindowSet};
use embedmatch_online::slam::sequence::{FixSequence, SequenceRule};
use embedmatch_online::slam::stack::{StackRule, SurfaceStack};
use embedmatch_sim::{FrameNoise, FrameSynth, RandomField};
use rand::rngs::StdRng;
use rand::SeedableRng;
use std::hint::black_box;

const D: usize = 512;

fn setup() -> (InMemoryField, WindowSet, Point) {
    let world = RandomField::new(D, 8.0, 1).unwrap();
    let grid = Grid::local(Point::new(0.0, 256.0), 4.0, 16.0, [65, 65], D);
    let field = world.rasterize(grid).unwrap();
    let noise = FrameNoise {
        noise_deg: 60.0,
        dropout: 0.0,
        shift: 0.3,
    };
    let synth = FrameSynth::new(D, square_layout(64.0, 16.0, 4.0).unwrap(), noise, 1).unwrap();
    let truth = Point::new(121.3, 133.7);
    let mut rng = StdRng::seed_from_u64(1);
    let frame = synth.frame_of(&world, truth, &mut rng).unwrap();
    (field, frame, truth)
}

fn bench(c: &mut Criterion) {
    let (field, frame, truth) = setup();
    let mea = Mea::new(&field, &frame);
    let node = Point::new(120.0, 132.0);
    c.bench_function("mea/score_on_node", |b| {
        b.iter(|| mea.score(black_box(node)))
    });
    c.bench_function("mea/score_off_node", |b| {
        b.iter(|| mea.score(black_box(truth)))
    });
    c.bench_function("mea/score_with_gradient", |b| {
        b.iter(|| mea.score_with_gradient(black_box(truth)))
    });
    let config = AlignConfig::default();
    // The paper's 19 m case: initial error 0.3 × 64 m, e_max 19 m, 4 m cells.
    let prior = Prior {
        position: truth + Point::new(13.4, -13.4),
        emax_m: 19.0,
    };
    for method in Method::ALL {
        c.bench_function(&format!("align/{}", method.name()), |b| {
            b.iter(|| {
                let mea = Mea::new(&field, &frame);
                align(&mea, method, Some(black_box(prior)), &config).unwrap()
            })
        });
    }
}

/// What judging a fix costs beside finding it: the search with and without the
/// window votes the acceptance rule reads, the single-frame rule itself
/// ([`Confidence::assess`] on the search's surface samples), and the loop's
/// sequence rule ([`FixSequence::add`] over a full window), and laying the
/// three earlier surfaces over the current one ([`SurfaceStack::add`], with
/// the surface built from the scan as the search builds it).
fn bench_rules(c: &mut Criterion) {
    let (field, frame, truth) = setup();
    // The loop's smallest e_max.
    let prior = Prior {
        position: truth + Point::new(13.4, -13.4),
        emax_m: 32.0,
    };
    let mut config = AlignConfig::default();
    for votes in [false, true] {
        config.search.count_votes = votes;
        let name = if votes { "with" } else { "without" };
        c.bench_function(&format!("rule/search_{name}_votes"), |b| {
            b.iter(|| {
                let mea = Mea::new(&field, &frame);
                align(&mea, Method::Search, Some(black_box(prior)), &config).unwrap()
            })
        });
    }
    // The surface the rule judges: the search's scan of the e_max disk.
    let mea = Mea::new(&field, &frame);
    let fix = align(&mea, Method::Search, Some(prior), &config).unwrap();
    let samples: Vec<(Point, f64)> = (-8..=8)
        .flat_map(|i| (-8..=8).map(move |j| Point::new(4.0 * i as f64, 4.0 * j as f64)))
        .filter(|o| o.norm() <= prior.emax_m)
        .filter_map(|o| {
            mea.score(prior.position + o)
                .map(|s| (prior.position + o, s.score))
        })
        .collect();
    let rule = AcceptRule::default();
    c.bench_function("rule/assess", |b| {
        b.iter(|| {
            Confidence::assess(
                black_box(fix.position),
                fix.score,
                black_box(&samples),
                Some(0.8),
                Some(prior),
                16.0,
                4.0,
                &rule,
            )
        })
    });
    c.bench_function("rule/surface_from_scan", |b| {
        b.iter(|| Surface::from_samples(black_box(&samples), 4.0, 16.0))
    });
    let surface = Surface::from_samples(&samples, 4.0, 16.0).unwrap();
    let stack_rule = StackRule::default();
    c.bench_function("rule/stack_add", |b| {
        let mut stack = SurfaceStack::default();
        let mut index = 0usize;
        b.iter(|| {
            index += 1;
            // The same surface each frame, the chain moving 0.4 m a frame: the
            // laid surfaces cover most of the current one, as in flight.
            let chain = Point::new(0.4 * index as f64, 0.0);
            stack.add(
                &stack_rule,
                stack_rule.frames,
                index,
                chain,
                0.0,
                surface.clone(),
                prior,
            )
        })
    });
    let seq_rule = SequenceRule::default();
    c.bench_function("rule/sequence_add", |b| {
        let mut seq = FixSequence::default();
        let mut index = 0usize;
        b.iter(|| {
            index += 1;
            let offset = Point::new((index % 7) as f64 * 0.3, 0.0);
            seq.add(
                &seq_rule,
                seq_rule.window,
                index,
                true,
                offset,
                0.3 * index as f64,
                1.0,
            )
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench, bench_rules
}
criterion_main!(benches);
