//! What the storage dtype costs in accuracy: file size per cell, and the change in
//! MEA and in alignment error against f32, on a synthetic field.
//!
//! The same random world is written as f32, f16 and int8 `.emf` files; frames are
//! synthesised from the world itself (not from any stored field), so every dtype
//! is judged against the same truth. Prints a table.
//!
//! Run: `cargo bench --bench field_dtype` (add `-- --trials N` to change the count).

use embedmatch_core::align::{align, AlignConfig, Method, Prior};
use embedmatch_core::field::{
    fill_field, FieldMetadata, FieldWriter, Grid, MmapField, StorageDtype,
};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea};
use embedmatch_core::stats::median;
use embedmatch_embed::EmbedderIdentity;
use embedmatch_sim::{FrameNoise, FrameSynth, RandomField};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// CLIP ViT-B/32's embedding size.
const D: usize = 512;
const CELL_M: f64 = 4.0;
const CORR_M: f64 = 8.0;
const FIELD_CELLS: usize = 65;
/// The paper's frame and prior error (30 % of the width).
const FRAME_M: f64 = 64.0;
const INIT_ERROR_M: f64 = 0.3 * FRAME_M;
const DEFAULT_TRIALS: usize = 100;
const METHODS: [Method; 3] = [Method::Paper, Method::Adam, Method::Search];
/// bench-synth's default noise.
const NOISE: FrameNoise = FrameNoise {
    noise_deg: 60.0,
    dropout: 0.1,
    shift: 0.3,
};

fn grid() -> Grid {
    Grid::local(
        Point::new(0.0, (FIELD_CELLS - 1) as f64 * CELL_M),
        CELL_M,
        16.0,
        [FIELD_CELLS, FIELD_CELLS],
        D,
    )
}

fn write(dir: &std::path::Path, world: &RandomField, dtype: StorageDtype) -> (MmapField, u64) {
    let meta = FieldMetadata::new(
        grid(),
        EmbedderIdentity {
            name: "synthetic".into(),
            dims: D,
            weights_sha256: String::new(),
            preprocessing: "dtype bench".into(),
        },
        vec![],
        dtype,
    );
    let g = grid();
    let w = FieldWriter::create(&dir.join(format!("{dtype}.emf")), meta).unwrap();
    fill_field(
        &w,
        |r, c, out| {
            world.eval(g.cell_center(r, c), out);
            true
        },
        &|_| {},
    )
    .unwrap();
    let path = w.finish().unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    (MmapField::open(&path).unwrap(), len)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let trials = args
        .iter()
        .position(|a| a == "--trials")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_TRIALS);
    let dir = tempfile::tempdir().unwrap();
    let world = RandomField::new(D, CORR_M, 1).unwrap();
    let fields: Vec<(StorageDtype, MmapField, u64)> = StorageDtype::ALL
        .iter()
        .map(|&d| {
            let (f, len) = write(dir.path(), &world, d);
            (d, f, len)
        })
        .collect();
    let synth = FrameSynth::new(D, square_layout(FRAME_M, 16.0, 4.0).unwrap(), NOISE, 1).unwrap();
    let mut rng = StdRng::seed_from_u64(7);
    let inner = grid()
        .extent()
        .shrunk(0.5 * FRAME_M + INIT_ERROR_M + 2.0 * CELL_M);
    let cases: Vec<_> = (0..trials)
        .map(|_| {
            let truth = Point::new(
                rng.random_range(inner.min_x..=inner.max_x),
                rng.random_range(inner.min_y..=inner.max_y),
            );
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let prior = truth + Point::new(a.cos(), a.sin()) * INIT_ERROR_M;
            // MEA is compared at the truth and at an unrelated position.
            let elsewhere = Point::new(
                rng.random_range(inner.min_x..=inner.max_x),
                rng.random_range(inner.min_y..=inner.max_y),
            );
            let frame = synth.frame_of(&world, truth, &mut rng).unwrap();
            (truth, prior, elsewhere, frame)
        })
        .collect();
    let mut cfg = AlignConfig::default();
    cfg.paper.frame_width_m = FRAME_M;
    let cells = grid().cells() as f64;

    println!(
        "synthetic field D={D}, corr {CORR_M} m, cell {CELL_M} m, {FIELD_CELLS}×{FIELD_CELLS} cells; \
         frame {FRAME_M} m, 169 windows, noise {}°, dropout {}, shift {}; prior {INIT_ERROR_M:.1} m off; {trials} trials",
        NOISE.noise_deg, NOISE.dropout, NOISE.shift
    );
    println!(
        "{:<5} {:>9} {:>10} {:>12} {:>12} | {:<6} {:>10} {:>8} {:>14} {:>14}",
        "dtype",
        "B/cell",
        "file B/cell",
        "mean|ΔMEA|",
        "max|ΔMEA|",
        "method",
        "median m",
        "≤1 m",
        "mean|Δfix| m",
        "max|Δfix| m"
    );
    let f32_field = &fields[0].1;
    let reference: Vec<Vec<Point>> = METHODS
        .iter()
        .map(|&m| {
            cases
                .iter()
                .map(|(_, prior, _, frame)| {
                    let p = Prior {
                        position: *prior,
                        emax_m: INIT_ERROR_M + CELL_M,
                    };
                    align(&Mea::new(f32_field, frame), m, Some(p), &cfg)
                        .map(|f| f.position)
                        .unwrap_or(Point::new(f64::NAN, f64::NAN))
                })
                .collect()
        })
        .collect();
    for (dtype, field, len) in &fields {
        let mut dmea = Vec::new();
        for (truth, _, elsewhere, frame) in &cases {
            for p in [*truth, *elsewhere] {
                let a = Mea::new(f32_field, frame).score(p).map(|s| s.score);
                let b = Mea::new(field, frame).score(p).map(|s| s.score);
                if let (Some(a), Some(b)) = (a, b) {
                    dmea.push((a - b).abs());
                }
            }
        }
        let mean_dmea = dmea.iter().sum::<f64>() / dmea.len().max(1) as f64;
        let max_dmea = dmea.iter().copied().fold(0.0, f64::max);
        for (mi, &m) in METHODS.iter().enumerate() {
            let mut errors = Vec::new();
            let mut dfix = Vec::new();
            for (k, (truth, prior, _, frame)) in cases.iter().enumerate() {
                let p = Prior {
                    position: *prior,
                    emax_m: INIT_ERROR_M + CELL_M,
                };
                let Ok(fix) = align(&Mea::new(field, frame), m, Some(p), &cfg) else {
                    errors.push(f64::INFINITY);
                    continue;
                };
                errors.push(fix.position.distance(*truth));
                dfix.push(fix.position.distance(reference[mi][k]));
            }
            let within_1m =
                errors.iter().filter(|e| **e <= 1.0).count() as f64 / errors.len().max(1) as f64;
            let mean_dfix = dfix.iter().sum::<f64>() / dfix.len().max(1) as f64;
            let max_dfix = dfix.iter().copied().fold(0.0, f64::max);
            let (label, bytes, file) = if mi == 0 {
                (
                    dtype.to_string(),
                    dtype.cell_bytes(D).to_string(),
                    format!("{:.1}", *len as f64 / cells),
                )
            } else {
                (String::new(), String::new(), String::new())
            };
            let (mean_s, max_s) = if mi == 0 {
                (format!("{mean_dmea:.2e}"), format!("{max_dmea:.2e}"))
            } else {
                (String::new(), String::new())
            };
            println!(
                "{label:<5} {bytes:>9} {file:>10} {mean_s:>12} {max_s:>12} | {:<6} {:>10.3} {:>7.1}% {:>14.4} {:>14.4}",
                m.name(),
                median(&errors),
                100.0 * within_1m,
                mean_dfix,
                max_dfix
            );
        }
    }
}
