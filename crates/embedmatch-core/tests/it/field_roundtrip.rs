//! `.emf` round trips and writer behaviour: what is written is what is sampled.

use crate::field_common::*;
use embedmatch_core::field::{
    fill_field, partial_path, EmbeddingField, EmfInfo, FieldError, FieldWriter, MmapField,
    StorageDtype,
};
use embedmatch_core::geom::Point;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use std::sync::Mutex;

fn random_points(grid: &embedmatch_core::field::Grid, n: usize, seed: u64) -> Vec<Point> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let e = grid.extent();
    (0..n)
        .map(|_| {
            Point::new(
                rng.random_range(e.min_x..=e.max_x),
                rng.random_range(e.min_y..=e.max_y),
            )
        })
        .collect()
}

#[test]
fn every_dtype_samples_like_the_in_memory_field_within_its_bound() {
    let dir = tempfile::tempdir().unwrap();
    let g = grid(23, 31, 40);
    let reference = memory_field(&g);
    let points = random_points(&g, 500, 7);
    for dtype in StorageDtype::ALL {
        let path = write_field(
            &dir.path().join(format!("f_{dtype}.emf")),
            &meta(g.clone(), dtype, 5),
        );
        let field = MmapField::open(&path).unwrap();
        assert_eq!(field.grid(), &g);
        assert_eq!(field.metadata().dtype, dtype);
        field.verify().unwrap();
        // Unit vectors: every component is at most 1 in magnitude.
        let bound = dtype.error_bound(1.0) + 1e-6;
        let (mut a, mut b) = (vec![0.0; g.dims], vec![0.0; g.dims]);
        let (mut ax, mut ay, mut bx, mut by) = (
            vec![0.0; g.dims],
            vec![0.0; g.dims],
            vec![0.0; g.dims],
            vec![0.0; g.dims],
        );
        let mut worst = 0.0f32;
        for &p in &points {
            reference.sample(p, &mut a).unwrap();
            field.sample(p, &mut b).unwrap();
            reference
                .sample_with_gradient(p, &mut a, &mut ax, &mut ay)
                .unwrap();
            field
                .sample_with_gradient(p, &mut b, &mut bx, &mut by)
                .unwrap();
            if dtype == StorageDtype::F32 {
                assert_eq!(a, b, "f32 must sample bit-identically at {p:?}");
                assert_eq!((&ax, &ay), (&bx, &by));
            }
            for (x, y) in a.iter().zip(&b) {
                worst = worst.max((x - y).abs());
            }
        }
        assert!(
            worst <= bound,
            "{dtype}: worst error {worst} exceeds bound {bound}"
        );
        if dtype != StorageDtype::F32 {
            assert!(
                worst > 0.0,
                "{dtype}: lossy storage that loses nothing is suspicious"
            );
        }
        let file_len = std::fs::metadata(&path).unwrap().len();
        assert_eq!(field.layout().cell_bytes as usize, dtype.cell_bytes(g.dims));
        assert!(file_len >= (g.cells() * dtype.cell_bytes(g.dims)) as u64);
    }
}

#[test]
fn nodata_cells_are_not_covered() {
    let dir = tempfile::tempdir().unwrap();
    let g = grid(10, 12, 8);
    let hole = (4usize, 6usize);
    for dtype in StorageDtype::ALL {
        let path = dir.path().join(format!("holes_{dtype}.emf"));
        let writer = FieldWriter::create(&path, meta(g.clone(), dtype, 3)).unwrap();
        fill_field(
            &writer,
            |r, c, out| {
                cell_vector(r, c, out);
                (r, c) != hole
            },
            &|_| {},
        )
        .unwrap();
        let field = MmapField::open(&writer.finish().unwrap()).unwrap();
        let mut out = vec![0.0; 8];
        assert!(
            !field.accumulate_cell(hole.0, hole.1, &mut [(1.0, &mut out)]),
            "{dtype}"
        );
        assert!(
            field.accumulate_cell(hole.0, hole.1 + 1, &mut [(1.0, &mut out)]),
            "{dtype}"
        );
        let centre = g.cell_center(hole.0, hole.1);
        let near = Point::new(centre.x + 0.3 * g.cell_m, centre.y - 0.2 * g.cell_m);
        assert!(
            field.sample(near, &mut out).is_err(),
            "{dtype}: a hole corner must not be interpolated"
        );
        let far = g.cell_center(1, 1);
        assert!(field
            .sample(Point::new(far.x + 1.0, far.y - 1.0), &mut out)
            .is_ok());
    }
}

#[test]
fn rows_in_any_order_from_many_threads_give_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let g = grid(40, 9, 6);
    let m = meta(g.clone(), StorageDtype::F16, 4);
    let sequential = write_field(&dir.path().join("seq.emf"), &m);
    let path = dir.path().join("par.emf");
    let writer = FieldWriter::create(&path, m).unwrap();
    let mut rows: Vec<usize> = (0..g.rows).collect();
    rows.shuffle(&mut rand::rngs::StdRng::seed_from_u64(3));
    let queue = Mutex::new(rows);
    std::thread::scope(|s| {
        for _ in 0..8 {
            s.spawn(|| loop {
                let Some(r) = queue.lock().unwrap().pop() else {
                    break;
                };
                let mut v = vec![0.0; g.cols * g.dims];
                for (c, cell) in v.chunks_exact_mut(g.dims).enumerate() {
                    cell_vector(r, c, cell);
                }
                writer.write_row(r, &v).unwrap();
            });
        }
    });
    let path = writer.finish().unwrap();
    assert_eq!(data_section(&path), data_section(&sequential));
    assert_eq!(
        EmfInfo::read(&path).unwrap().block_crc,
        EmfInfo::read(&sequential).unwrap().block_crc
    );
}

#[test]
fn writer_refuses_bad_rows_and_unfinished_files_stay_partial() {
    let dir = tempfile::tempdir().unwrap();
    let g = grid(8, 5, 3);
    let path = dir.path().join("w.emf");
    let writer = FieldWriter::create(&path, meta(g.clone(), StorageDtype::F32, 4)).unwrap();
    let row = vec![0.5f32; 15];
    assert!(matches!(
        writer.write_row(8, &row),
        Err(FieldError::RowOutOfRange { row: 8, rows: 8 })
    ));
    assert!(matches!(
        writer.write_row(0, &row[..14]),
        Err(FieldError::RowLength {
            expected: 15,
            got: 14,
            ..
        })
    ));
    let mut nan = row.clone();
    nan[7] = f32::NAN;
    assert!(matches!(
        writer.write_row(0, &nan),
        Err(FieldError::NotFinite { row: 0, col: 2 })
    ));
    for r in 0..4 {
        writer.write_row(r, &row).unwrap();
    }
    // Block 0 is finished: its rows are closed.
    assert!(matches!(
        writer.write_row(2, &row),
        Err(FieldError::RowAlreadyWritten { row: 2 })
    ));
    assert_eq!(writer.missing_rows(), vec![4, 5, 6, 7]);
    // A second writer on the same file is locked out.
    assert!(matches!(
        FieldWriter::create(&path, meta(g.clone(), StorageDtype::F32, 4)),
        Err(FieldError::Locked { .. })
    ));
    let partial = partial_path(&path);
    assert!(matches!(
        writer.finish(),
        Err(FieldError::Incomplete {
            done: 1,
            total: 2,
            ..
        })
    ));
    assert!(!path.exists() && partial.exists());
    let info = EmfInfo::read(&partial).unwrap();
    assert!(!info.complete);
    assert_eq!(info.missing_rows(), vec![4, 5, 6, 7]);
    assert!(matches!(
        MmapField::open(&partial),
        Err(FieldError::Incomplete {
            done: 1,
            total: 2,
            ..
        })
    ));

    // Different metadata: refused, naming the field.
    let mut other = meta(g.clone(), StorageDtype::F16, 4);
    other.created_utc = Some("2001-01-01T00:00:00Z".into());
    match FieldWriter::create(&path, other) {
        Err(FieldError::MetadataMismatch { field, .. }) => assert_eq!(field, "dtype"),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("resumed with a different dtype"),
    }
    let mut other = meta(g.clone(), StorageDtype::F32, 4);
    other.embedder.weights_sha256 = "1".repeat(64);
    let err = FieldWriter::create(&path, other).err().unwrap();
    assert!(err.to_string().contains("embedder.weights_sha256"), "{err}");

    // Same metadata (another creation time): resumes where it stopped.
    let writer = FieldWriter::create(&path, meta(g, StorageDtype::F32, 4)).unwrap();
    assert_eq!(writer.resumed_blocks(), 1);
    assert_eq!(writer.metadata().created_utc, info.meta.created_utc);
    for r in writer.missing_rows() {
        writer.write_row(r, &row).unwrap();
    }
    let done = writer.finish().unwrap();
    let field = MmapField::open(&done).unwrap();
    field.verify().unwrap();
    let mut out = [0.0; 3];
    field
        .sample(field.grid().cell_center(7, 4), &mut out)
        .unwrap();
    assert_eq!(out, [0.5; 3]);
    assert!(matches!(
        FieldWriter::create(&done, meta(field.grid().clone(), StorageDtype::F32, 4)),
        Err(FieldError::AlreadyExists { .. })
    ));
}

#[test]
fn resume_rewrites_a_block_whose_bytes_no_longer_match() {
    let dir = tempfile::tempdir().unwrap();
    let g = grid(6, 4, 2);
    let path = dir.path().join("r.emf");
    let m = meta(g.clone(), StorageDtype::F32, 3);
    let writer = FieldWriter::create(&path, m.clone()).unwrap();
    let row = vec![0.25f32; 8];
    for r in 0..3 {
        writer.write_row(r, &row).unwrap();
    }
    drop(writer);
    // Damage block 0 behind the writer's back (a torn write on power loss).
    let partial = partial_path(&path);
    let info = EmfInfo::read(&partial).unwrap();
    let mut bytes = std::fs::read(&partial).unwrap();
    bytes[info.layout.data_offset as usize + 5] ^= 0x40;
    std::fs::write(&partial, &bytes).unwrap();
    let writer = FieldWriter::create(&path, m).unwrap();
    assert_eq!(writer.resumed_blocks(), 0);
    assert_eq!(writer.missing_rows(), (0..6).collect::<Vec<_>>());
    for r in 0..6 {
        writer.write_row(r, &row).unwrap();
    }
    MmapField::open(&writer.finish().unwrap())
        .unwrap()
        .verify()
        .unwrap();
}

#[test]
fn zero_field_is_sparse_complete_and_verifies() {
    let dir = tempfile::tempdir().unwrap();
    let g = grid(37, 20, 16);
    let path = embedmatch_core::field::write_zero_field(
        &dir.path().join("z.emf"),
        meta(g.clone(), StorageDtype::Int8, 8),
    )
    .unwrap();
    let field = MmapField::open(&path).unwrap();
    field.verify().unwrap();
    let mut out = vec![1.0; 16];
    let e = g.extent();
    field.sample(e.center(), &mut out).unwrap();
    assert!(out.iter().all(|v| *v == 0.0));
}
