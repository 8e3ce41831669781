//! What the lazy row-block check of memory-mapped fields costs: opening a 1 km²
//! field, its first alignment (which verifies every block it reads) and
//! alignment in steady state (every block already verified). Prints a table.
//!
//! Run: `cargo bench -p embedmatch-core --bench field_integrity`.

use embedmatch_core::align::{align, AlignConfig, Method, Prior};
#[path = "../../../tests/support/field_common.rs"]
mod field_common;

use embedmatch_core::field::{
    EmbeddingField, FieldMetadata, Grid, MmapField, StorageDtype, DEFAULT_BLOCK_ROWS,
};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{Mea, WindowSet};
use std::path::Path;
use std::time::Instant;

/// 1 km × 1 km on a 4 m lattice, 112-d f16 vectors: an 8 m effnet-lite0 field.
const SIDE_CELLS: usize = 251;
const CELL_M: f64 = 4.0;
const DIMS: usize = 112;
/// Opens (and first alignments, each on a freshly opened field) measured.
const FRESH_RUNS: usize = 30;
/// Steady-state alignments measured on one open field.
const STEADY_RUNS: usize = 300;
const EMAX_M: f64 = 30.0;

/// The fixtures' smooth field (the field tests' own) on the bench's lattice.
fn meta() -> FieldMetadata {
    let north_west = Point::new(0.0, 1000.0);
    let grid = Grid::local(north_west, CELL_M, 8.0, [SIDE_CELLS, SIDE_CELLS], DIMS);
    field_common::meta(grid, StorageDtype::F16, DEFAULT_BLOCK_ROWS)
}

fn write(path: &Path) {
    field_common::write_field(path, &meta());
}

/// A 7×7 frame of windows 8 m apart, sampled from the field at `truth`.
fn frame(field: &dyn EmbeddingField, truth: Point) -> WindowSet {
    let mut set = WindowSet::new(DIMS);
    let mut v = vec![0.0f32; DIMS];
    for i in -3..=3 {
        for j in -3..=3 {
            let o = Point::new(8.0 * f64::from(i), 8.0 * f64::from(j));
            field.sample(truth + o, &mut v).unwrap();
            set.push(o, &v).unwrap();
        }
    }
    set
}

fn align_once(field: &MmapField, set: &WindowSet, prior: Prior) -> f64 {
    let t = Instant::now();
    let mea = Mea::new(field, set);
    let fix = align(&mea, Method::Search, Some(prior), &AlignConfig::default()).unwrap();
    std::hint::black_box(fix);
    t.elapsed().as_secs_f64() * 1e3
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.emf");
    write(&path);
    let truth = Point::new(500.0, 500.0);
    let set = frame(&MmapField::open(&path).unwrap(), truth);
    let prior = Prior {
        position: truth + Point::new(9.0, -7.0),
        emax_m: EMAX_M,
    };
    let mut open_ms = Vec::new();
    let mut first_ms = Vec::new();
    for _ in 0..FRESH_RUNS {
        let t = Instant::now();
        let f = MmapField::open(&path).unwrap();
        open_ms.push(t.elapsed().as_secs_f64() * 1e3);
        first_ms.push(align_once(&f, &set, prior));
    }
    let f = MmapField::open(&path).unwrap();
    align_once(&f, &set, prior);
    let steady_ms: Vec<f64> = (0..STEADY_RUNS)
        .map(|_| align_once(&f, &set, prior))
        .collect();
    let bytes = std::fs::metadata(&path).unwrap().len();
    println!(
        "field: {SIDE_CELLS}×{SIDE_CELLS} cells of {CELL_M} m, {DIMS}-d f16, {:.1} MB; search, e_max {EMAX_M} m, 49 windows",
        bytes as f64 / 1e6
    );
    println!("| step | median ms | runs |");
    println!("|---|---|---|");
    println!("| open | {:.3} | {FRESH_RUNS} |", median(open_ms));
    println!(
        "| first alignment after open | {:.3} | {FRESH_RUNS} |",
        median(first_ms)
    );
    println!(
        "| alignment, steady state | {:.3} | {STEADY_RUNS} |",
        median(steady_ms)
    );
}
