//! Fixtures shared by the field integration tests: a smooth deterministic
//! unit-vector field that can be evaluated per cell, on disk and in memory.
#![allow(dead_code)]

use embedmatch_core::field::{
    fill_field, FieldMetadata, FieldWriter, Grid, InMemoryField, SourceRaster, StorageDtype,
};
use embedmatch_core::EmbedderIdentity;
use std::path::{Path, PathBuf};

pub fn grid(rows: usize, cols: usize, dims: usize) -> Grid {
    Grid::local(
        embedmatch_core::geom::Point::new(1000.0, 5000.0),
        4.0,
        16.0,
        [rows, cols],
        dims,
    )
}

pub fn meta(grid: Grid, dtype: StorageDtype, block_rows: u32) -> FieldMetadata {
    let mut m = FieldMetadata::new(
        grid.clone(),
        EmbedderIdentity {
            name: "test-smooth".into(),
            dims: grid.dims,
            weights_sha256: "0".repeat(64),
            preprocessing: "analytic sines, seed 1".into(),
        },
        vec![SourceRaster {
            path: "none.tif".into(),
            sha256: "ab".repeat(32),
        }],
        dtype,
    );
    m.block_rows = block_rows;
    m
}

/// Unit vector of cell (row, col): normalised sines of different frequencies, so
/// neighbouring cells are similar and far cells are not.
pub fn cell_vector(row: usize, col: usize, out: &mut [f32]) {
    let (x, y) = (col as f64, row as f64);
    for (k, o) in out.iter_mut().enumerate() {
        let k = k as f64;
        *o = (0.31 * x * (1.0 + 0.13 * k) + 0.17 * y * (1.0 + 0.07 * k) + 0.9 * k).sin() as f32;
    }
    let n = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    for o in out.iter_mut() {
        *o /= n;
    }
}

pub fn write_field(path: &Path, meta: &FieldMetadata) -> PathBuf {
    fill_and_finish(FieldWriter::create(path, meta.clone()).unwrap())
}

/// Writes every missing row of `writer` with [`cell_vector`] and finishes it.
pub fn fill_and_finish(writer: FieldWriter) -> PathBuf {
    fill_field(
        &writer,
        |r, c, out| {
            cell_vector(r, c, out);
            true
        },
        &|_| {},
    )
    .unwrap();
    writer.finish().unwrap()
}

pub fn memory_field(grid: &Grid) -> InMemoryField {
    let mut data = vec![0.0f32; grid.cells() * grid.dims];
    for (i, v) in data.chunks_exact_mut(grid.dims).enumerate() {
        cell_vector(i / grid.cols, i % grid.cols, v);
    }
    InMemoryField::new(grid.clone(), data).unwrap()
}

/// The data section of a complete or partial `.emf` file.
pub fn data_section(path: &Path) -> Vec<u8> {
    let info = embedmatch_core::field::EmfInfo::read(path).unwrap();
    let bytes = std::fs::read(path).unwrap();
    let l = info.layout;
    bytes[l.data_offset as usize..(l.data_offset + l.data_len) as usize].to_vec()
}
