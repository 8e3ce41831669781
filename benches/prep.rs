//! Prep throughput and memory, per embedder: runs the release `embedmatch-prep` on
//! procedural summer scenes at 0.25 m/px (each embedder's default window, 4 m stride) and prints
//! windows/s, km² per minute and peak resident memory (the binary's own VmHWM).
//!
//!   cargo bench --bench prep
//!
//! Environment: PREP_BENCH_SIZE_M (side of the scene for fast embedders, default
//! 1000), PREP_BENCH_SMALL_M (side for per-window models, default 96),
//! PREP_BENCH_LARGE_M (also prep a scene this large with the test embedder, to
//! show that memory does not grow with the region), PREP_BENCH_THREADS.
//! EfficientNet is skipped when its weights are not under cache/models/. CLIP's
//! weights cannot be fetched here: without cache/models/clip-vit-base-patch32.safetensors
//! the bench writes randomly initialised weights of the real ViT-B/32 shapes (the
//! forward pass costs the same), and labels the row as speed only.

use embedmatch_sim::scene::{Domain, Scene, SceneSpec};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const EXE: &str = env!("CARGO_BIN_EXE_embedmatch-prep");
const GSD_M: f64 = 0.25;
const SEED: u64 = 17;
const DEFAULT_SIZE_M: f64 = 1000.0;
const DEFAULT_SMALL_M: f64 = 96.0;
const EFFNET_WEIGHTS: &str = "cache/models/efficientnet-lite0.safetensors";
const CLIP_WEIGHTS: &str = "cache/models/clip-vit-base-patch32.safetensors";

fn env_f64(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn work_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/prep-bench");
    std::fs::create_dir_all(&d).expect("cannot create target/prep-bench");
    d
}

/// The summer scene of side `size_m`, generated once and kept under target/.
fn scene(size_m: f64) -> PathBuf {
    let path = work_dir().join(format!("summer-{size_m}m-seed{SEED}.tif"));
    if !path.exists() {
        let t = Instant::now();
        let s = Scene::generate(SceneSpec::square(size_m, GSD_M, SEED)).expect("scene");
        let tmp = path.with_extension("tif.partial");
        s.write_geotiff(Domain::Summer, &tmp, &mut |_, _| {}, None)
            .expect("write scene");
        std::fs::rename(&tmp, &path).expect("rename scene");
        eprintln!(
            "generated {} in {:.1} s",
            path.display(),
            t.elapsed().as_secs_f64()
        );
    }
    path
}

struct Row {
    embedder: String,
    side_m: f64,
    result: Result<serde_json::Value, String>,
}

fn run(embedder: &str, weights: Option<&str>, map: &Path, side_m: f64) -> Row {
    let out = work_dir().join(format!("region-{embedder}-{side_m}m"));
    let _ = std::fs::remove_dir_all(&out);
    let mut cmd = Command::new(EXE);
    cmd.arg(map)
        .args([
            "--embedder",
            embedder,
            "--gsd",
            &GSD_M.to_string(),
            "--json",
        ])
        .arg("--out")
        .arg(&out);
    if let Some(w) = weights {
        cmd.args(["--weights", w]);
    }
    if let Ok(n) = std::env::var("PREP_BENCH_THREADS") {
        cmd.args(["--threads", &n]);
    }
    let result = match cmd.output() {
        Ok(o) if o.status.success() => {
            serde_json::from_slice(&o.stdout).map_err(|e| format!("bad summary: {e}"))
        }
        Ok(o) => Err(String::from_utf8_lossy(&o.stderr).trim().to_string()),
        Err(e) => Err(e.to_string()),
    };
    let _ = std::fs::remove_dir_all(&out);
    Row {
        embedder: embedder.into(),
        side_m,
        result,
    }
}

fn main() {
    // `cargo bench` passes --bench; anything else (e.g. a filter) is ignored.
    let size = env_f64("PREP_BENCH_SIZE_M").unwrap_or(DEFAULT_SIZE_M);
    let small = env_f64("PREP_BENCH_SMALL_M").unwrap_or(DEFAULT_SMALL_M);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let weights = |p: &str| {
        let w = root.join(p);
        w.is_file().then(|| w.display().to_string())
    };
    let mut rows = vec![run("test-colour", None, &scene(size), size)];
    let mut times: Vec<(&str, Vec<f64>)> = Vec::new();
    match weights(EFFNET_WEIGHTS) {
        Some(w) => {
            let (best, all) = best_of(repeats(), || {
                run("effnet-lite0", Some(&w), &scene(size), size)
            });
            times.push(("effnet-lite0", all));
            rows.push(best);
        }
        None => eprintln!("effnet-lite0: skipped, no {EFFNET_WEIGHTS} (tools/fetch-weights.sh)"),
    }
    match weights(CLIP_WEIGHTS) {
        Some(w) => rows.push(run("clip-vit-b32", Some(&w), &scene(small), small)),
        None => {
            let w = random_clip_weights();
            let mut row = run(
                "clip-vit-b32",
                Some(&w.display().to_string()),
                &scene(small),
                small,
            );
            row.embedder = "clip (random)".into();
            rows.push(row);
        }
    }
    if let Some(large) = env_f64("PREP_BENCH_LARGE_M") {
        rows.push(run("test-colour", None, &scene(large), large));
    }
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "prep at {GSD_M} m/px, each embedder's default window, 4 m stride, f16; {} ({cores} cores), load average {}",
        cpu_name(),
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    for (name, all) in &times {
        let shown: Vec<String> = all.iter().map(|t| format!("{t:.2}")).collect();
        println!(
            "{name}: fastest of {} runs shown; all runs, seconds: {}",
            all.len(),
            shown.join(", ")
        );
    }
    println!(
        "{:<14} {:>8} {:>10} {:>9} {:>11} {:>9} {:>10} {:>12}",
        "embedder",
        "area km²",
        "windows",
        "seconds",
        "windows/s",
        "km²/min",
        "peak RSS",
        "vs test-col"
    );
    let baseline = rows
        .first()
        .and_then(|r| r.result.as_ref().ok())
        .and_then(|v| v["windows_per_second"].as_f64());
    for r in &rows {
        match &r.result {
            Ok(v) => {
                let o = &v["outcome"];
                let wps = v["windows_per_second"].as_f64().unwrap_or(f64::NAN);
                println!(
                    "{:<14} {:>8.3} {:>10} {:>9.1} {:>11.0} {:>9.3} {:>7.0} MB {:>11.3}×",
                    r.embedder,
                    r.side_m * r.side_m / 1e6,
                    o["windows_embedded"],
                    o["seconds"].as_f64().unwrap_or(f64::NAN),
                    wps,
                    v["km2_per_minute"].as_f64().unwrap_or(f64::NAN),
                    o["peak_rss_bytes"].as_f64().unwrap_or(f64::NAN) / 1e6,
                    baseline.map_or(f64::NAN, |b| wps / b)
                );
            }
            Err(e) => println!(
                "{:<14} {:>8.3} failed: {e}",
                r.embedder,
                r.side_m * r.side_m / 1e6
            ),
        }
    }
}

/// Runs of the slowest row (default 3, `PREP_BENCH_REPEATS`): a 2-core
/// machine shared with others varies by ±10 % from run to run.
fn repeats() -> usize {
    std::env::var("PREP_BENCH_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3)
        .max(1)
}

/// The fastest of `n` runs, and every run's seconds.
fn best_of(n: usize, run: impl Fn() -> Row) -> (Row, Vec<f64>) {
    let seconds = |r: &Row| {
        r.result
            .as_ref()
            .ok()
            .and_then(|v| v["outcome"]["seconds"].as_f64())
            .unwrap_or(f64::INFINITY)
    };
    let rows: Vec<Row> = (0..n).map(|_| run()).collect();
    let all: Vec<f64> = rows.iter().map(seconds).collect();
    let best = rows
        .into_iter()
        .min_by(|a, b| seconds(a).total_cmp(&seconds(b)))
        .expect("n ≥ 1");
    (best, all)
}

/// The CPU's model name as the kernel reports it.
fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|n| n.trim().to_string())
        })
        .unwrap_or_else(|| "CPU not named by the kernel".into())
}

/// ViT-B/32 vision tower + projection with random weights (f16), Hugging Face names.
fn random_clip_weights() -> PathBuf {
    use safetensors::tensor::{Dtype, TensorView};
    let path = work_dir().join("clip-vit-b32-random-f16.safetensors");
    if path.exists() {
        return path;
    }
    let (d, i, layers, patch, positions, proj) = (768, 3072, 12, 32, 50, 512);
    let mut shapes: Vec<(String, Vec<usize>)> = vec![
        ("vision_model.embeddings.class_embedding".into(), vec![d]),
        (
            "vision_model.embeddings.patch_embedding.weight".into(),
            vec![d, 3, patch, patch],
        ),
        (
            "vision_model.embeddings.position_embedding.weight".into(),
            vec![positions, d],
        ),
        ("vision_model.pre_layrnorm.weight".into(), vec![d]),
        ("vision_model.pre_layrnorm.bias".into(), vec![d]),
    ];
    for l in 0..layers {
        let p = format!("vision_model.encoder.layers.{l}");
        for proj in ["q_proj", "k_proj", "v_proj", "out_proj"] {
            shapes.push((format!("{p}.self_attn.{proj}.weight"), vec![d, d]));
            shapes.push((format!("{p}.self_attn.{proj}.bias"), vec![d]));
        }
        for ln in ["layer_norm1", "layer_norm2"] {
            shapes.push((format!("{p}.{ln}.weight"), vec![d]));
            shapes.push((format!("{p}.{ln}.bias"), vec![d]));
        }
        shapes.push((format!("{p}.mlp.fc1.weight"), vec![i, d]));
        shapes.push((format!("{p}.mlp.fc1.bias"), vec![i]));
        shapes.push((format!("{p}.mlp.fc2.weight"), vec![d, i]));
        shapes.push((format!("{p}.mlp.fc2.bias"), vec![d]));
    }
    shapes.push(("vision_model.post_layernorm.weight".into(), vec![d]));
    shapes.push(("vision_model.post_layernorm.bias".into(), vec![d]));
    shapes.push(("visual_projection.weight".into(), vec![proj, d]));
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = shapes
        .into_iter()
        .map(|(name, shape)| {
            let n: usize = shape.iter().product();
            let norm = name.contains("norm") && name.ends_with("weight");
            let bytes = (0..n)
                .flat_map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let u = (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
                    let v = if norm { 1.0 } else { 0.04 * u };
                    half::f16::from_f32(v).to_le_bytes()
                })
                .collect();
            (name, shape, bytes)
        })
        .collect();
    let views: Vec<(String, TensorView)> = data
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                TensorView::new(Dtype::F16, s.clone(), b).expect("view"),
            )
        })
        .collect();
    safetensors::serialize_to_file(views, None, &path).expect("write random CLIP weights");
    path
}
