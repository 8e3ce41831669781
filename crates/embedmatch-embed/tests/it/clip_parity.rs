//! CLIP parity with the PyTorch reference (`tools/clip_parity.py`, Hugging Face
//! `CLIPVisionModelWithProjection`) on a small randomly initialised vision tower:
//! the model alone, Pillow-exact window resampling, windows end to end, a whole
//! non-square image, and an f16 weights file.

use crate::parity::max_abs_diff;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device};
use embedmatch_embed::clip::{
    ClipBackend, ClipEmbedder, ClipOptions, ClipVisionShape, ComputeDtype,
};
use embedmatch_embed::preprocess::resize_bicubic_box;
use embedmatch_embed::weights::SafetensorsFile;
use embedmatch_embed::{Embedder, NorthUpImage, WindowSpec};

/// The bound for f32 parity.
const F32_TOLERANCE: f32 = 1e-4;
/// f16 arithmetic through two layers of a small tower, on unit vectors.
/// Least cosine between a bf16-computed embedding and PyTorch's f32 one.
const BF16_MIN_COSINE: f32 = 0.999;
const F16_COMPUTE_TOLERANCE: f32 = 1e-2;

fn fixtures() -> PathBuf {
    crate::inputs::fixture("clip")
}

fn shape(dir: &Path) -> ClipVisionShape {
    let text = std::fs::read_to_string(dir.join("config.json")).expect("config.json");
    serde_json::from_str(&text).expect("config parses")
}

fn expected(dir: &Path, name: &str) -> (Vec<usize>, Vec<f32>) {
    let f = SafetensorsFile::open(&dir.join("expected.safetensors")).expect("expected file");
    let t = f.to_candle(name, DType::F32, &Device::Cpu).expect(name);
    let dims = t.dims().to_vec();
    (
        dims,
        t.flatten_all().and_then(|t| t.to_vec1()).expect("values"),
    )
}

fn expected_u8(dir: &Path, name: &str) -> Vec<u8> {
    let f = SafetensorsFile::open(&dir.join("expected.safetensors")).expect("expected file");
    let e = f.entry(name).expect(name).clone();
    f.bytes(&e).to_vec()
}

fn load(dir: &Path, file: &str, options: ClipOptions) -> ClipEmbedder {
    ClipEmbedder::load(&dir.join(file), &shape(dir), options).expect("weights load")
}

fn check_model_alone(dir: &Path, options: ClipOptions, tolerance: f32) -> f32 {
    let clip = load(dir, "weights.safetensors", options);
    let (dims, pixels) = expected(dir, "pixel_values");
    let (_, want) = expected(dir, "image_embeds");
    let got = clip.project_pixels(&pixels, dims[0]).expect("forward");
    let diff = max_abs_diff(&got, &want);
    println!("model alone, max |rust - pytorch| = {diff:.3e}");
    assert!(diff <= tolerance, "max abs diff {diff} > {tolerance}");
    diff
}

fn with_backend(backend: ClipBackend) -> ClipOptions {
    ClipOptions {
        backend,
        ..ClipOptions::default()
    }
}

#[test]
fn model_alone_matches_pytorch_image_embeds_fused() {
    check_model_alone(&fixtures(), with_backend(ClipBackend::Fused), F32_TOLERANCE);
}

#[test]
fn model_alone_matches_pytorch_image_embeds_candle() {
    check_model_alone(
        &fixtures(),
        with_backend(ClipBackend::Candle),
        F32_TOLERANCE,
    );
}

#[test]
fn batching_and_threads_do_not_change_the_result() {
    let dir = fixtures();
    for backend in [ClipBackend::Fused, ClipBackend::Candle] {
        let options = ClipOptions {
            batch_size: 2,
            threads: Some(1),
            backend,
            ..ClipOptions::default()
        };
        check_model_alone(&dir, options, F32_TOLERANCE);
    }
}

#[test]
fn f16_weights_file_matches_pytorch_with_the_same_rounded_weights() {
    let dir = fixtures();
    let clip = load(&dir, "weights_f16.safetensors", ClipOptions::default());
    let (dims, pixels) = expected(&dir, "pixel_values");
    let (_, want) = expected(&dir, "image_embeds_f16_weights");
    let got = clip.project_pixels(&pixels, dims[0]).expect("forward");
    let diff = max_abs_diff(&got, &want);
    println!("f16 weights, f32 compute: max diff {diff:.3e}");
    assert!(diff <= F32_TOLERANCE, "{diff}");
}

#[test]
fn f16_compute_stays_close_on_unit_vectors() {
    let dir = fixtures();
    let options = ClipOptions {
        dtype: ComputeDtype::F16,
        ..ClipOptions::default()
    };
    let clip = load(&dir, "weights.safetensors", options);
    let (dims, pixels) = expected(&dir, "pixel_values");
    let (_, want) = expected(&dir, "image_embeds");
    let got = clip.embed_pixels(&pixels, dims[0]).expect("forward");
    let p = clip.shape().projection_dim;
    let want: Vec<f32> = want
        .chunks(p)
        .flat_map(|r| {
            let n = r.iter().map(|x| x * x).sum::<f32>().sqrt();
            r.iter().map(move |x| x / n).collect::<Vec<_>>()
        })
        .collect();
    let diff = max_abs_diff(&got, &want);
    println!("f16 compute: max diff on unit vectors {diff:.3e}");
    assert!(diff <= F16_COMPUTE_TOLERANCE, "{diff}");
}

/// bf16 products on AMX tiles against PyTorch's f32 embedding: 8 bits of
/// mantissa in every product's inputs.
fn bf16_options(backend: ClipBackend) -> ClipOptions {
    ClipOptions {
        dtype: ComputeDtype::Bf16,
        backend,
        ..ClipOptions::default()
    }
}

/// Refused where it cannot run: candle has no bf16 matmul on the CPU, and the
/// fused pass needs AMX-BF16.
#[test]
fn bf16_is_refused_by_the_candle_backend() {
    let dir = fixtures();
    let Err(refused) = ClipEmbedder::load(
        &dir.join("weights.safetensors"),
        &shape(&dir),
        bf16_options(ClipBackend::Candle),
    ) else {
        panic!("candle bf16 loaded");
    };
    assert!(refused.to_string().contains("AMX-BF16"), "{refused}");
}

#[test]
#[cfg_attr(not(has_amx_bf16), ignore = "needs a CPU with AMX-BF16")]
fn bf16_compute_stays_close_on_unit_vectors() {
    let dir = fixtures();
    let (dims, pixels) = expected(&dir, "pixel_values");
    let (_, want) = expected(&dir, "image_embeds");
    let bf16 = bf16_options;
    assert!(
        embedmatch_embed::amx::available(),
        "the CPU lists amx_bf16 but the kernel does not grant the tile state"
    );
    {
        let clip = load(&dir, "weights.safetensors", bf16(ClipBackend::Auto));
        let got = clip.embed_pixels(&pixels, dims[0]).expect("forward");
        let p = clip.shape().projection_dim;
        let mut worst_cos = 1.0f32;
        for (g, w) in got.chunks(p).zip(want.chunks(p)) {
            let n = w.iter().map(|x| x * x).sum::<f32>().sqrt();
            let cos = g.iter().zip(w).map(|(a, b)| a * b / n).sum::<f32>();
            worst_cos = worst_cos.min(cos);
        }
        println!("bf16 compute (AMX tiles): worst cosine to the f32 reference {worst_cos:.5}");
        assert!(worst_cos >= BF16_MIN_COSINE, "{worst_cos}");
    }
}

#[derive(serde::Deserialize)]
struct Window {
    side_m: f64,
    centre_m: [f64; 2],
}

#[derive(serde::Deserialize)]
struct Windows {
    gsd_m: f64,
    windows: Vec<Window>,
}

fn windows(dir: &Path) -> Windows {
    let text = std::fs::read_to_string(dir.join("windows.json")).expect("windows.json");
    serde_json::from_str(&text).expect("windows parse")
}

fn scene(dir: &Path) -> image::RgbImage {
    image::open(dir.join("scene.png"))
        .expect("scene.png")
        .to_rgb8()
}

#[test]
fn window_resampling_is_pillow_exact() {
    let dir = fixtures();
    let s = shape(&dir).image_size as u32;
    let w = windows(&dir);
    let img = scene(&dir);
    let want = expected_u8(&dir, "window_crops_u8");
    let per = (s * s * 3) as usize;
    for (i, win) in w.windows.iter().enumerate() {
        let half = win.side_m / w.gsd_m / 2.0;
        let (cx, cy) = (win.centre_m[0] / w.gsd_m, win.centre_m[1] / w.gsd_m);
        let got = resize_bicubic_box(&img, [cx - half, cy - half, cx + half, cy + half], s, s);
        let differing = got
            .as_raw()
            .iter()
            .zip(&want[i * per..(i + 1) * per])
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(
            differing, 0,
            "window {i}: {differing} bytes differ from Pillow"
        );
    }
}

#[test]
fn windows_end_to_end_match_pytorch() {
    let dir = fixtures();
    let clip = load(&dir, "weights.safetensors", ClipOptions::default());
    let w = windows(&dir);
    let image = NorthUpImage {
        rgb: scene(&dir),
        gsd_m: w.gsd_m,
        valid: None,
    };
    let (_, want) = expected(&dir, "window_embeds");
    let p = clip.identity().dims;
    let mut worst = 0.0f32;
    for (i, win) in w.windows.iter().enumerate() {
        let spec = WindowSpec {
            side_m: win.side_m,
            centres_m: vec![win.centre_m],
        };
        let got = clip.embed_windows(&image, &spec).expect("embed");
        worst = worst.max(max_abs_diff(&got, &want[i * p..(i + 1) * p]));
        let norm = got.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5, "window {i} norm {norm}");
    }
    println!("windows end to end: max diff {worst:.3e}");
    assert!(worst <= F32_TOLERANCE, "{worst}");
}

#[test]
fn whole_image_short_side_resize_and_centre_crop_match_pytorch() {
    let dir = fixtures();
    let clip = load(&dir, "weights.safetensors", ClipOptions::default());
    let whole = image::open(dir.join("whole.png"))
        .expect("whole.png")
        .to_rgb8();
    assert_ne!(whole.width(), whole.height(), "fixture must be non-square");
    let (_, want) = expected(&dir, "whole_embed");
    let got = clip.embed_images(&[whole]).expect("embed");
    let diff = max_abs_diff(&got, &want);
    println!("whole image: max diff {diff:.3e}");
    assert!(diff <= F32_TOLERANCE, "{diff}");
}

/// Full ViT-B/32 shapes: run `python tools/clip_parity.py --full --out DIR` and set
/// `EMBEDMATCH_CLIP_FULL_PARITY=DIR`. Not part of the core suite.
#[test]
#[ignore = "needs EMBEDMATCH_CLIP_FULL_PARITY=DIR from tools/clip_parity.py --full"]
fn full_size_parity_when_generated() {
    let dir = std::env::var_os("EMBEDMATCH_CLIP_FULL_PARITY")
        .expect("set EMBEDMATCH_CLIP_FULL_PARITY to the output of tools/clip_parity.py --full");
    let dir = PathBuf::from(dir);
    assert_eq!(shape(&dir), ClipVisionShape::VIT_B32);
    for backend in [ClipBackend::Fused, ClipBackend::Candle] {
        let diff = check_model_alone(&dir, with_backend(backend), F32_TOLERANCE);
        println!("full ViT-B/32 random weights, {backend:?}: max |rust - pytorch| image_embeds = {diff:.3e}");
    }
}
