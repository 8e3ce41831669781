//! Procedural scene rendering throughput: a 1 Mpx window (250 m at 0.25 m/px) in
//! each domain, and layout generation of a 1 km² scene. The full-raster timing is
//! printed by `embedmatch synth scene` itself.
//!
//! `cargo bench --bench scene_render`

use criterion::{criterion_group, criterion_main, Criterion};
use embedmatch_core::geom::Point;
use embedmatch_sim::scene::{Domain, Scene, SceneSpec};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("scene");
    group.sample_size(10);
    group.bench_function("layout 1000 m", |b| {
        b.iter(|| black_box(Scene::generate(SceneSpec::square(1000.0, 0.25, 4)).expect("scene")))
    });
    let scene = Scene::generate(SceneSpec::square(1000.0, 0.25, 4)).expect("scene");
    let tl = scene.spec().top_left + Point::new(375.0, -375.0);
    for d in Domain::ALL {
        group.bench_function(format!("render 1000x1000 px {}", d.name()), |b| {
            b.iter(|| {
                black_box(
                    scene
                        .render_window(d, tl, 0.25, 1000, 1000)
                        .expect("render"),
                )
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
