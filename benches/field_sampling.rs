//! Sampling throughput: the in-memory field against the memory-mapped `.emf` file
//! in each storage dtype, and a tiled region, all holding the same vectors.
//!
//! Run: `cargo bench --bench field_sampling`. Each benchmark samples the same
//! 4096 random points (bilinear, 512 dims); throughput is samples per second.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use embedmatch_core::field::{
    fill_field, write_region, EmbeddingField, FieldMetadata, FieldWriter, Grid, InMemoryField,
    MmapField, Region, StorageDtype,
};
use embedmatch_core::geom::Point;
use embedmatch_embed::EmbedderIdentity;
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use std::path::Path;

const ROWS: usize = 160;
const COLS: usize = 160;
/// CLIP ViT-B/32's embedding size, the paper's model.
const DIMS: usize = 512;
const POINTS: usize = 4096;
const TILE_CELLS: usize = 64;

fn grid() -> Grid {
    Grid::local(
        Point::new(0.0, (ROWS - 1) as f64 * 4.0),
        4.0,
        32.0,
        [ROWS, COLS],
        DIMS,
    )
}

fn cell_vector(row: usize, col: usize, out: &mut [f32]) {
    let mut rng = rand::rngs::StdRng::seed_from_u64((row * COLS + col) as u64);
    out.iter_mut()
        .for_each(|v| *v = rng.random_range(-1.0..1.0));
    let n = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    out.iter_mut().for_each(|v| *v /= n);
}

fn meta(dtype: StorageDtype) -> FieldMetadata {
    FieldMetadata::new(
        grid(),
        EmbedderIdentity {
            name: "bench-random".into(),
            dims: DIMS,
            weights_sha256: "0".repeat(64),
            preprocessing: "seeded uniform per cell".into(),
        },
        vec![],
        dtype,
    )
}

fn write_file(path: &Path, dtype: StorageDtype) -> MmapField {
    let w = FieldWriter::create(path, meta(dtype)).unwrap();
    fill_field(
        &w,
        |r, c, out| {
            cell_vector(r, c, out);
            true
        },
        &|_| {},
    )
    .unwrap();
    MmapField::open(&w.finish().unwrap()).unwrap()
}

fn points() -> Vec<Point> {
    let e = grid().extent();
    let mut rng = rand::rngs::StdRng::seed_from_u64(42);
    (0..POINTS)
        .map(|_| {
            Point::new(
                rng.random_range(e.min_x..e.max_x),
                rng.random_range(e.min_y..e.max_y),
            )
        })
        .collect()
}

fn sample_all(field: &dyn EmbeddingField, pts: &[Point], out: &mut [f32]) -> f32 {
    let mut acc = 0.0;
    for &p in pts {
        field.sample(p, out).unwrap();
        acc += out[0];
    }
    acc
}

fn bench_sampling(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let g = grid();
    let memory = InMemoryField::from_fn(g.clone(), |p, out| {
        let (r, c) = g.nearest_cell(p).unwrap();
        cell_vector(r, c, out);
    })
    .unwrap();
    let pts = points();
    let mut out = vec![0.0f32; DIMS];
    let mut group = c.benchmark_group("sample_512d");
    group.throughput(Throughput::Elements(POINTS as u64));
    group.bench_function("memory_f32", |b| {
        b.iter(|| black_box(sample_all(&memory, &pts, &mut out)))
    });
    for dtype in StorageDtype::ALL {
        let field = write_file(&dir.path().join(format!("f_{dtype}.emf")), dtype);
        // Warm the page cache: this measures decoding, not the disk.
        sample_all(&field, &pts, &mut out);
        group.bench_with_input(BenchmarkId::new("mmap", dtype), &field, |b, f| {
            b.iter(|| black_box(sample_all(f, &pts, &mut out)))
        });
    }
    let region_dir = dir.path().join("region");
    write_region(
        &region_dir,
        &meta(StorageDtype::F32),
        TILE_CELLS,
        |_, _| true,
        |r, c, out| {
            cell_vector(r, c, out);
            true
        },
        &|_| {},
    )
    .unwrap();
    let region = Region::open(&region_dir).unwrap();
    sample_all(&region, &pts, &mut out);
    group.bench_function("region_f32_tiles64", |b| {
        b.iter(|| black_box(sample_all(&region, &pts, &mut out)))
    });
    group.finish();
}

criterion_group!(benches, bench_sampling);
criterion_main!(benches);
