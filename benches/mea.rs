//! One MEA evaluation (169 windows, D = 512) and one full alignment per method.
//!
//! `cargo bench --bench mea`

use criterion::{criterion_group, criterion_main, Criterion};
use embedmatch_core::align::{align, AlignConfig, Method, Prior};
use embedmatch_core::field::{Grid, InMemoryField};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea, WindowSet};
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

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
