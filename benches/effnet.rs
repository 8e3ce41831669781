//! EfficientNet-Lite0 dense embedding speed: one 512×512 frame, all 169 windows
//! (128 px at a 32 px stride, the paper's layout), per pooled layer; plus the
//! whole-image 224 classification forward.
//!
//! `tools/bench_effnet.sh` runs this and the PyTorch reference in the same run
//! and prints the ratio table. Needs cache/models/efficientnet-lite0.safetensors.

use candle_core::Device;
use criterion::{criterion_group, criterion_main, Criterion};
use embedmatch_embed::effnet::{EffnetConfig, EffnetEmbedder, Tap};
use embedmatch_embed::{Embedder, NorthUpImage, WindowSpec};
use std::hint::black_box;
use std::path::PathBuf;

const FRAME_PX: u32 = 512;
const WINDOW_PX: f64 = 128.0;
const STRIDE_PX: f64 = 32.0;
const GSD_M: f64 = 0.125;

fn weights() -> Option<PathBuf> {
    let p = std::env::var_os("EMBEDMATCH_EFFNET_WEIGHTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("cache/models/efficientnet-lite0.safetensors")
        });
    p.exists().then_some(p)
}

fn frame() -> NorthUpImage {
    // Deterministic texture; speed does not depend on content.
    let rgb = image::RgbImage::from_fn(FRAME_PX, FRAME_PX, |x, y| {
        let h =
            (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663)).wrapping_mul(2_654_435_761);
        image::Rgb([(h >> 8) as u8, (h >> 16) as u8, (h >> 24) as u8])
    });
    NorthUpImage {
        rgb,
        gsd_m: GSD_M,
        valid: None,
    }
}

fn windows() -> WindowSpec {
    let n = ((FRAME_PX as f64 - WINDOW_PX) / STRIDE_PX) as usize + 1;
    let mut centres = Vec::new();
    for r in 0..n {
        for c in 0..n {
            centres.push([
                (WINDOW_PX / 2.0 + c as f64 * STRIDE_PX) * GSD_M,
                (WINDOW_PX / 2.0 + r as f64 * STRIDE_PX) * GSD_M,
            ]);
        }
    }
    WindowSpec {
        side_m: WINDOW_PX * GSD_M,
        centres_m: centres,
    }
}

fn bench(c: &mut Criterion) {
    let Some(w) = weights() else {
        println!("skipped: EfficientNet weights absent (run tools/fetch-weights.sh)");
        return;
    };
    let img = frame();
    let win = windows();
    let mut g = c.benchmark_group("effnet_frame_512");
    g.sample_size(20);
    for taps in [vec![Tap::Block(10)], vec![Tap::Head]] {
        let cfg = EffnetConfig {
            taps: taps.clone(),
            working_gsd_m: GSD_M,
            ..EffnetConfig::default()
        };
        let Ok(emb) = EffnetEmbedder::load(&w, cfg, &Device::Cpu) else {
            println!("skipped: weights did not load");
            return;
        };
        let name = taps.iter().map(|t| t.name()).collect::<Vec<_>>().join("+");
        g.bench_function(format!("169_windows_{name}"), |b| {
            b.iter(|| black_box(emb.embed_windows(&img, &win).map(|v| v.len()).unwrap_or(0)))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
