//! Open time of a large sparse field: validating and mapping a ~10 GB `.emf` file
//! must not depend on its data size. The fixture is a complete all-zero field whose
//! data section is a hole in the file, so it costs no disk space.
//!
//! Run: `cargo bench --bench field_open`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use embedmatch_core::field::{
    write_zero_field, EmbeddingField, EmfInfo, FieldMetadata, Grid, MmapField, StorageDtype,
};
use embedmatch_embed::EmbedderIdentity;
use std::hint::black_box;

/// Cells per side: 2290² cells × 512 dims × 4 B ≈ 10.7 GB, and a 64 MB one.
const SIDES: [usize; 2] = [2290, 180];
const DIMS: usize = 512;

fn meta(side: usize) -> FieldMetadata {
    FieldMetadata::new(
        Grid::local(
            embedmatch_core::geom::Point::new(0.0, 0.0),
            4.0,
            32.0,
            [side, side],
            DIMS,
        ),
        EmbedderIdentity {
            name: "bench-zero".into(),
            dims: DIMS,
            weights_sha256: "0".repeat(64),
            preprocessing: "none".into(),
        },
        vec![],
        StorageDtype::F32,
    )
}

fn bench_open(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let mut group = c.benchmark_group("open");
    for side in SIDES {
        let path =
            write_zero_field(&dir.path().join(format!("zero_{side}.emf")), meta(side)).unwrap();
        let bytes = std::fs::metadata(&path).unwrap().len();
        let label = format!("{:.2}GB", bytes as f64 / 1e9);
        group.bench_with_input(
            BenchmarkId::new("header_and_index", &label),
            &path,
            |b, p| b.iter(|| black_box(EmfInfo::read(p).unwrap().blocks_done())),
        );
        group.bench_with_input(BenchmarkId::new("mmap_open", &label), &path, |b, p| {
            b.iter(|| black_box(MmapField::open(p).unwrap().grid().rows))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_open);
criterion_main!(benches);
