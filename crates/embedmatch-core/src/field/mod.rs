//! Embedding fields: a lattice of window embeddings over the map, sampled bilinearly.
//!
//! Every field — in memory, memory-mapped from an `.emf` file, or a region of many
//! tiles — implements [`EmbeddingField`], so MEA and the optimisers never know where
//! the vectors live.

mod dtype;
mod format;
mod grid;
pub mod kernels;
mod memory;
mod mmap;
mod pairs;
mod random;
mod region;
mod writer;

pub use dtype::{StorageDtype, F16_MAX};
pub use format::{
    is_sha256_hex, partial_path, scratch_path, utc_now_rfc3339, EmfInfo, FieldMetadata, Layout,
    Provenance, SourceRaster, DATA_ALIGN, DEFAULT_BLOCK_ROWS, FIXED_HEADER_LEN, FORMAT_VERSION,
    MAGIC, PARTIAL_SUFFIX,
};
pub use grid::{CellCoord, Grid, Stencil, LOCAL_CRS_NAME, MAX_DIMS, MAX_MAP_COORD_M, MAX_VALUES};
pub use kernels::{axpy, dot, dot_and_norm2};
pub use memory::{copy_patch, InMemoryField};
pub use mmap::{verify_file, BadBlock, BlockFault, MmapField};
pub use pairs::{place_pairs, PlacePair, MAX_PAIRS};
pub use random::{normalise, RandomField};
pub use region::{
    open_field, tile_spans, write_manifest, write_region, write_region_with, Region,
    RegionManifest, TileEntry, TileKind, MANIFEST_NAME, MAX_MAPPED_TILES, MAX_REGION_TILES,
    REGION_FORMAT_VERSION,
};
pub use writer::{fill_field, write_zero_field, FieldWriter, WriterOptions};

use crate::geom::Point;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    #[error("invalid field grid: {0}")]
    InvalidGrid(String),
    #[error("invalid synthetic setting: {0}")]
    InvalidSynthetic(String),
    #[error(
        "the two fields are on different lattices ({} {}×{} cells of {} m at ({}, {}) vs {} {}×{} of {} m at ({}, {})): prepare both conditions of the same ground with the same settings",
        a.crs, a.rows, a.cols, a.cell_m, a.origin_x, a.origin_y,
        b.crs, b.rows, b.cols, b.cell_m, b.origin_x, b.origin_y
    )]
    DifferentLattices { a: Box<Grid>, b: Box<Grid> },
    #[error("field data has {got} values, the grid needs {expected}")]
    DataLength { expected: usize, got: usize },
    #[error("cell ({row}, {col}) is outside the {rows}×{cols} grid")]
    CellOutOfRange {
        row: usize,
        col: usize,
        rows: usize,
        cols: usize,
    },
    #[error("vector for cell ({row}, {col}) is not finite")]
    NotFinite { row: usize, col: usize },
    #[error("vector for cell ({row}, {col}) has a component {value} outside the range of {dtype}")]
    OutOfDtypeRange {
        row: usize,
        col: usize,
        value: f32,
        dtype: StorageDtype,
    },
    // The message quotes its source; the CLI's one line drops a cause that an
    // outer message already quotes, so it is printed once.
    #[error("{}: {op}: {error}", path.display())]
    Io {
        path: PathBuf,
        op: &'static str,
        #[source]
        error: std::io::Error,
    },
    #[error("{}: not an embedding field file (wrong magic)", path.display())]
    NotEmf { path: PathBuf },
    #[error("{}: format version {found} is newer than this build reads (up to {supported}); upgrade embedmatch", path.display())]
    NewerVersion {
        path: PathBuf,
        found: u32,
        supported: u32,
    },
    #[error("{}: damaged: {what}", path.display())]
    Corrupt { path: PathBuf, what: String },
    #[error("{}: damaged: metadata JSON: {source}", path.display())]
    MetadataJson {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{}: truncated: {actual} bytes, the header needs {expected}", path.display())]
    Truncated {
        path: PathBuf,
        expected: u64,
        actual: u64,
    },
    #[error("{}: incomplete: {done} of {total} row blocks written (resume the writer to finish it)", path.display())]
    Incomplete {
        path: PathBuf,
        done: usize,
        total: usize,
    },
    #[error("{}: row block {block} (rows {first_row}..{end_row}) fails its checksum", path.display())]
    ChecksumMismatch {
        path: PathBuf,
        block: usize,
        first_row: usize,
        end_row: usize,
    },
    #[error("{}: row block {block} (rows {first_row}..{end_row}) holds a non-finite or malformed vector although its checksum matches: the file is damaged", path.display())]
    NonFiniteBlock {
        path: PathBuf,
        block: usize,
        first_row: usize,
        end_row: usize,
    },
    #[error("{}: invalid metadata: {what}", path.display())]
    InvalidMetadata { path: PathBuf, what: String },
    #[error("{}: cannot resume: the partial file was started with a different {field}; delete it to start over", path.display())]
    MetadataMismatch { path: PathBuf, field: String },
    #[error("{}: already exists", path.display())]
    AlreadyExists { path: PathBuf },
    /// A `.partial` file whose header or index cannot be read: not one this
    /// writer left (its files get their header before their partial name).
    #[error("{source}; cannot resume from it: delete it to start over")]
    UnusablePartial { source: Box<FieldError> },
    #[error("{}: another writer has it open", path.display())]
    Locked { path: PathBuf },
    #[error("row {row} is outside the field's {rows} rows")]
    RowOutOfRange { row: usize, rows: usize },
    #[error("row {row} has {got} values, expected {expected}")]
    RowLength {
        row: usize,
        expected: usize,
        got: usize,
    },
    #[error("row {row} is already written (its row block is finished)")]
    RowAlreadyWritten { row: usize },
    #[error("{}: region: {what}", path.display())]
    Region { path: PathBuf, what: String },
    /// A tile of a region that did not open, or damage found in a tile since
    /// unmapped; shared, because the region reports it each time it is asked.
    #[error(transparent)]
    Tile(std::sync::Arc<FieldError>),
    #[error("{}: region: manifest JSON: {source}", path.display())]
    ManifestJson {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// The manifest's union grid is invalid.
    #[error("{}: region: {source}", path.display())]
    RegionGrid {
        path: PathBuf,
        #[source]
        source: Box<FieldError>,
    },
    #[error("{}: region: {source}", path.display())]
    ManifestEncode {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
}

impl FieldError {
    pub(crate) fn io(path: &Path, op: &'static str, error: std::io::Error) -> FieldError {
        FieldError::Io {
            path: path.to_path_buf(),
            op,
            error,
        }
    }
}

/// A map point where the field holds no data (outside the grid, or next to a cell
/// without an embedding). Sampling never clamps such a point to the nearest edge.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("no field coverage at ({x:.2}, {y:.2})")]
pub struct NoCoverage {
    pub x: f64,
    pub y: f64,
}

impl NoCoverage {
    pub fn at(p: Point) -> Self {
        Self { x: p.x, y: p.y }
    }
}

/// A lattice of window embeddings that can be sampled anywhere inside its coverage.
///
/// Implementors supply only cell access; bilinear sampling and its gradient are
/// shared, so every storage backend interpolates identically.
pub trait EmbeddingField: Send + Sync {
    /// The lattice. For a multi-tile region, the lattice spanning all its tiles.
    fn grid(&self) -> &Grid;

    /// For every `(weight, out)` term adds `weight ×` the vector of cell
    /// (row, col) to `out`, decoding the stored vector once. Returns `false`, leaving
    /// `out` untouched, when the cell holds no embedding (outside the lattice, a
    /// missing tile, nodata in the source raster).
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool;

    fn dims(&self) -> usize {
        self.grid().dims
    }

    /// The first stored data found damaged so far, if any. Backends that check
    /// their data lazily (a memory-mapped file verifies each row block the first
    /// time it is read) answer a damaged cell as holding no embedding, so that no
    /// damaged vector is ever used, and report the damage here: a caller checks it
    /// after the work that read the field, to refuse a result built around a hole.
    fn damage(&self) -> Result<(), FieldError> {
        Ok(())
    }

    /// `(v·c, c·c)` for the vector `c` of cell (row, col), or `None` when the cell
    /// holds no embedding. MEA on lattice nodes needs only this, so backends that
    /// can compute it without materialising `c` make a dense scan cheaper.
    fn dot_cell(&self, row: usize, col: usize, v: &[f32]) -> Option<(f32, f32)> {
        let mut c = vec![0.0f32; v.len()];
        self.accumulate_cell(row, col, &mut [(1.0, &mut c)])
            .then(|| dot_and_norm2(v, &c))
    }

    /// Bilinearly interpolated (not renormalised) vector at `p`, written to `out`
    /// (length = dims). Corners with zero weight are not needed, so sampling exactly
    /// at a node next to a hole still succeeds.
    fn sample(&self, p: Point, out: &mut [f32]) -> Result<(), NoCoverage> {
        let s = self.grid().stencil(p).ok_or(NoCoverage::at(p))?;
        out.fill(0.0);
        let (fc, fr) = (s.frac_col as f32, s.frac_row as f32);
        let corners = [
            (0, 0, (1.0 - fc) * (1.0 - fr)),
            (0, 1, fc * (1.0 - fr)),
            (1, 0, (1.0 - fc) * fr),
            (1, 1, fc * fr),
        ];
        for (dr, dc, w) in corners {
            if w == 0.0 {
                continue;
            }
            if !self.accumulate_cell(s.row + dr, s.col + dc, &mut [(w, &mut *out)]) {
                return Err(NoCoverage::at(p));
            }
        }
        Ok(())
    }

    /// The interpolated vector and its derivatives with respect to map x and y
    /// (per metre). The bilinear surface has kinks on cell edges; there the
    /// derivative of the cell to the south-east of the edge is returned.
    fn sample_with_gradient(
        &self,
        p: Point,
        value: &mut [f32],
        d_dx: &mut [f32],
        d_dy: &mut [f32],
    ) -> Result<(), NoCoverage> {
        let grid = self.grid();
        let s = grid.stencil(p).ok_or(NoCoverage::at(p))?;
        value.fill(0.0);
        d_dx.fill(0.0);
        d_dy.fill(0.0);
        let (fc, fr) = (s.frac_col as f32, s.frac_row as f32);
        let inv = (1.0 / grid.cell_m) as f32;
        // d/dx = (d/dcol)/cell; d/dy = −(d/drow)/cell because rows run south.
        let corners = [
            (
                0,
                0,
                (1.0 - fc) * (1.0 - fr),
                -(1.0 - fr) * inv,
                (1.0 - fc) * inv,
            ),
            (0, 1, fc * (1.0 - fr), (1.0 - fr) * inv, fc * inv),
            (1, 0, (1.0 - fc) * fr, -fr * inv, -(1.0 - fc) * inv),
            (1, 1, fc * fr, fr * inv, -fc * inv),
        ];
        for (dr, dc, w, wx, wy) in corners {
            let mut terms = [(w, &mut *value), (wx, &mut *d_dx), (wy, &mut *d_dy)];
            if !self.accumulate_cell(s.row + dr, s.col + dc, &mut terms) {
                return Err(NoCoverage::at(p));
            }
        }
        Ok(())
    }
}
