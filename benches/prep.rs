//! Prep throughput and memory, per embedder: runs the release `embedmatch-prep` on
//! procedural summer scenes at 0.25 m/px (16 m windows, 4 m stride) and prints
//! windows/s, km² per minute and peak resident memory (the binary's own VmHWM).
//!
//!   cargo bench --bench prep
//!
//! Environment: PREP_BENCH_SIZE_M (side of the scene for fast embedders, default
//! 1000), PREP_BENCH_SMALL_M (side for per-window models, default 160),
//! PREP_BENCH_LARGE_M (also prep a scene this large with the test embedder, to
//! show that memory does not grow with the region), PREP_BENCH_THREADS.
//! Embedders whose weights are not under cache/models/ are listed as skipped.

use embedmatch::synth::scene::{Domain, Scene, SceneSpec};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const EXE: &str = env!("CARGO_BIN_EXE_embedmatch-prep");
const GSD_M: f64 = 0.25;
const SEED: u64 = 17;
const DEFAULT_SIZE_M: f64 = 1000.0;
const DEFAULT_SMALL_M: f64 = 160.0;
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
    match weights(EFFNET_WEIGHTS) {
        Some(w) => rows.push(run("effnet-lite0", Some(&w), &scene(size), size)),
        None => eprintln!("effnet-lite0: skipped, no {EFFNET_WEIGHTS} (tools/fetch-weights.sh)"),
    }
    match weights(CLIP_WEIGHTS) {
        Some(w) => rows.push(run("clip-vit-b32", Some(&w), &scene(small), small)),
        None => eprintln!("clip-vit-b32: skipped, no {CLIP_WEIGHTS}"),
    }
    if let Some(large) = env_f64("PREP_BENCH_LARGE_M") {
        rows.push(run("test-colour", None, &scene(large), large));
    }
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "prep at {GSD_M} m/px, 16 m windows, 4 m stride, f16; {cores} cores, load average {}",
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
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
