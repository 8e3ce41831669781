//! The camera warps on a 512×512 frame: rendering a drone frame from a map raster,
//! and rectifying it back to north-up (the per-frame cost before embedding),
//! nadir and tilted, with and without lens distortion.
//!
//! `cargo bench --bench camera_warp`

use criterion::{criterion_group, criterion_main, Criterion};
use embedmatch_core::camera::{
    rectify, render_frame, Camera, Intrinsics, MapRaster, Pose, RectifyOptions, Supersample,
};
use embedmatch_core::geom::Point;
use embedmatch_sim::scene::{Domain, Scene, SceneSpec};
use std::hint::black_box;

const MAP_GSD: f64 = 0.25;

fn map() -> MapRaster {
    let scene = Scene::generate(SceneSpec::square(400.0, MAP_GSD, 1)).expect("scene");
    let tl = scene.spec().top_left;
    scene
        .map_raster(Domain::Autumn, tl, MAP_GSD, 1600, 1600)
        .expect("map")
}

fn camera(pitch: f64, roll: f64, k1: f64) -> Camera {
    let intr = Intrinsics::from_hfov(512, 512, 60.0)
        .and_then(|i| i.with_distortion(k1, 0.0))
        .expect("intrinsics");
    let map_centre = Point::new(430_200.0, 5_550_800.0);
    let pose = Pose {
        position: map_centre,
        altitude_m: 110.0,
        heading_deg: 37.0,
        pitch_deg: pitch,
        roll_deg: roll,
    };
    Camera::new(intr, pose).expect("camera")
}

fn bench(c: &mut Criterion) {
    let map = map();
    for (name, pitch, roll, k1) in [
        ("nadir", 0.0, 0.0, 0.0),
        ("tilted", 15.0, -10.0, 0.0),
        ("tilted+distortion", 15.0, -10.0, -0.08),
    ] {
        let cam = camera(pitch, roll, k1);
        c.bench_function(&format!("render_frame 512x512 {name}"), |b| {
            b.iter(|| black_box(render_frame(&map, &cam, Supersample::Fixed(1)).expect("render")))
        });
        let frame = render_frame(&map, &cam, Supersample::Fixed(1)).expect("render");
        let opts = RectifyOptions::centred(0.25, 512, 512);
        c.bench_function(&format!("rectify 512x512 -> 512x512 {name}"), |b| {
            b.iter(|| black_box(rectify(&frame.rgb, None, &cam, &opts).expect("rectify")))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
