//! CLIP ViT-B/32 speed on the CPU against PyTorch, in the same run.
//!
//! Randomly initialised full-size weights (speed does not depend on the values)
//! are written to a temporary safetensors file and loaded through the normal path.
//! Two measures, best of `EMBEDMATCH_BENCH_ROUNDS` rounds (default 2) with the
//! implementations interleaved so that they see the same machine load:
//!
//! * `forward`: one batch of 169 preprocessed 224×224 inputs;
//! * `frame`: a 512×512 frame cut into the paper's 13×13 windows of 128 px at a
//!   32 px stride: crop + Pillow-bicubic resize + normalise + forward + normalise.
//!
//! The PyTorch reference is `tools/bench_reference.py`, run with
//! `EMBEDMATCH_PYTHON` (default `python3`; it needs torch, transformers, pillow);
//! when that fails the table says so and gives no ratio.
//! Rows: `EMBEDMATCH_BENCH_ROWS`, comma-separated from `fused`, `candle`,
//! `candle-f16`, `fused-bf16` (AMX tiles; default `fused,candle`, plus
//! `fused-bf16` where the CPU has AMX-BF16). Threads: `EMBEDMATCH_BENCH_THREADS`
//! (default: all cores), applied to both sides.
//!
//!     cargo bench --bench embed_clip

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use embedmatch_embed::clip::random_weights::write_random_weights;
use embedmatch_embed::clip::{
    ClipBackend, ClipEmbedder, ClipOptions, ClipVisionShape, ComputeDtype,
};
use embedmatch_embed::{Embedder, NorthUpImage, WindowSpec};
use rand::{Rng, SeedableRng};

const BATCH: usize = 169;
const FRAME_PX: u32 = 512;
const WINDOW_PX: f64 = 128.0;
const STRIDE_PX: f64 = 32.0;
struct Row {
    name: String,
    /// `f32` or `bf16`: rows are compared with PyTorch in the same precision.
    dtype: &'static str,
    forward_s: f64,
    frame_s: f64,
}

fn time<T>(f: impl FnOnce() -> T) -> f64 {
    let t0 = Instant::now();
    std::hint::black_box(f());
    t0.elapsed().as_secs_f64()
}

fn python_reference(threads: usize, dtype: &str) -> Result<(String, f64, f64), String> {
    let python = std::env::var("EMBEDMATCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/bench_reference.py");
    let out = Command::new(&python)
        .arg(&script)
        .args([
            "--threads",
            &threads.to_string(),
            "--batch",
            &BATCH.to_string(),
            "--repeats",
            "1",
            "--dtype",
            dtype,
        ])
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "{python} {}: {}",
            script.display(),
            err.lines().last().unwrap_or("failed")
        ));
    }
    let line = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value =
        serde_json::from_str(line.trim()).map_err(|e| format!("reference output: {e}"))?;
    let f = |k: &str| {
        v[k].as_f64()
            .ok_or_else(|| format!("reference output lacks {k}"))
    };
    Ok((
        v["implementation"]
            .as_str()
            .unwrap_or("pytorch")
            .to_string(),
        f("forward_s_best")?,
        f("frame_s_best")?,
    ))
}

fn main() {
    let shape = ClipVisionShape::VIT_B32;
    let rounds: usize = std::env::var("EMBEDMATCH_BENCH_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let threads: usize = std::env::var("EMBEDMATCH_BENCH_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let rows_wanted = std::env::var("EMBEDMATCH_BENCH_ROWS").unwrap_or_else(|_| {
        if embedmatch_embed::amx::available() {
            "fused,fused-bf16,candle".into()
        } else {
            "fused,candle".into()
        }
    });

    let dir = tempfile::tempdir().expect("tempdir");
    let weights = dir.path().join("clip-random.safetensors");
    write_random_weights(&weights, &shape, 7).expect("write weights");

    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let s = shape.image_size;
    let pixels: Vec<f32> = (0..BATCH * 3 * s * s)
        .map(|_| rng.random_range(-1.8f32..2.1))
        .collect();
    let frame = NorthUpImage {
        rgb: image::RgbImage::from_fn(FRAME_PX, FRAME_PX, |_, _| {
            image::Rgb([rng.random(), rng.random(), rng.random()])
        }),
        gsd_m: 1.0,
        valid: None,
    };
    let per_side = ((f64::from(FRAME_PX) - WINDOW_PX) / STRIDE_PX) as usize + 1;
    let windows = WindowSpec {
        side_m: WINDOW_PX,
        centres_m: (0..per_side * per_side)
            .map(|i| {
                let (r, c) = ((i / per_side) as f64, (i % per_side) as f64);
                [
                    WINDOW_PX / 2.0 + c * STRIDE_PX,
                    WINDOW_PX / 2.0 + r * STRIDE_PX,
                ]
            })
            .collect(),
    };
    assert_eq!(windows.centres_m.len(), BATCH);

    let mut impls: Vec<(String, &'static str, ClipEmbedder)> = Vec::new();
    for name in rows_wanted.split(',').map(str::trim) {
        let (backend, dtype) = match name {
            "fused" => (ClipBackend::Fused, ComputeDtype::F32),
            "candle" => (ClipBackend::Candle, ComputeDtype::F32),
            "candle-f16" => (ClipBackend::Candle, ComputeDtype::F16),
            "fused-bf16" => (ClipBackend::Fused, ComputeDtype::Bf16),
            other => panic!("unknown bench row {other}"),
        };
        let options = ClipOptions {
            batch_size: BATCH,
            threads: Some(threads),
            dtype,
            backend,
            ..ClipOptions::default()
        };
        let clip = ClipEmbedder::load(&weights, &shape, options).expect("load");
        // Warm-up on a few inputs (allocator, thread pool).
        clip.project_pixels(&pixels[..4 * 3 * s * s], 4)
            .expect("warm-up");
        let precision = if dtype == ComputeDtype::Bf16 {
            "bf16"
        } else {
            "f32"
        };
        impls.push((format!("embedmatch {name}"), precision, clip));
    }

    let mut rows: Vec<Row> = impls
        .iter()
        .map(|(n, dtype, _)| Row {
            name: n.clone(),
            dtype,
            forward_s: f64::INFINITY,
            frame_s: f64::INFINITY,
        })
        .collect();
    let mut precisions: Vec<&'static str> = vec!["f32"];
    if rows.iter().any(|r| r.dtype == "bf16") {
        precisions.push("bf16");
    }
    let mut references: Vec<Row> = Vec::new();
    let mut reference_error = None;
    for round in 0..rounds {
        for ((_, _, clip), row) in impls.iter().zip(rows.iter_mut()) {
            row.forward_s = row.forward_s.min(time(|| {
                clip.project_pixels(&pixels, BATCH).expect("forward")
            }));
            row.frame_s = row.frame_s.min(time(|| {
                clip.embed_windows(&frame, &windows).expect("frame")
            }));
        }
        for &dtype in &precisions {
            if reference_error.is_some() {
                break;
            }
            match python_reference(threads, dtype) {
                Ok((name, fwd, frm)) => {
                    if !references.iter().any(|r| r.dtype == dtype) {
                        references.push(Row {
                            name,
                            dtype,
                            forward_s: f64::INFINITY,
                            frame_s: f64::INFINITY,
                        });
                    }
                    let r = references.iter_mut().find(|r| r.dtype == dtype).unwrap();
                    r.forward_s = r.forward_s.min(fwd);
                    r.frame_s = r.frame_s.min(frm);
                }
                Err(e) => reference_error = Some(e),
            }
        }
        eprintln!("round {} of {rounds} done", round + 1);
    }

    println!(
        "CLIP ViT-B/32 on the CPU, {threads} threads, best of {rounds} rounds (random full-size weights)"
    );
    println!(
        "| implementation | batch {BATCH} forward (windows/s) | one {BATCH}-window frame (windows/s) | forward vs PyTorch (same precision) | frame vs PyTorch (same precision) |"
    );
    println!("|---|---|---|---|---|");
    let per_s = |t: f64| BATCH as f64 / t;
    let all: Vec<&Row> = references.iter().chain(rows.iter()).collect();
    for r in all {
        let theirs = references.iter().find(|x| x.dtype == r.dtype);
        let ratio = |mine: f64, theirs: Option<f64>| {
            theirs.map_or("n/a".to_string(), |t| format!("{:.2}x", t / mine))
        };
        println!(
            "| {} | {:.2} | {:.2} | {} | {} |",
            r.name,
            per_s(r.forward_s),
            per_s(r.frame_s),
            ratio(r.forward_s, theirs.map(|x| x.forward_s)),
            ratio(r.frame_s, theirs.map(|x| x.frame_s)),
        );
    }
    if let Some(e) = reference_error {
        println!("PyTorch reference not measured: {e}");
    }
}
