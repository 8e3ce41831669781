//! A complete `.emf` file, memory-mapped read-only.
//!
//! Opening validates everything but the data itself (header, version, metadata,
//! sizes, completeness) from a few kilobytes, so a field of any size opens in
//! milliseconds; the page cache brings in only the cells sampling touches.
//! The data is checked lazily instead: the first read of a cell in a row block
//! verifies that whole block (its CRC-32, every present vector finite, every
//! nodata cell zero after its marker) and caches the verdict in a per-block state
//! byte, so steady-state sampling pays one relaxed atomic load per cell. A bad
//! block reads as holding no embedding and is reported by
//! [`EmbeddingField::damage`]. [`MmapField::verify`] checks every block on demand.

use super::format::{open_field_file, EmfInfo, FieldMetadata, Layout};
use super::{EmbeddingField, FieldError, Grid, StorageDtype};
use memmap2::{Advice, Mmap};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};

/// Verdicts of the lazy check of a row block.
const BLOCK_UNCHECKED: u8 = 0;
const BLOCK_GOOD: u8 = 1;
const BLOCK_BAD_CHECKSUM: u8 = 2;
const BLOCK_BAD_VALUES: u8 = 3;
/// No damaged block found yet.
const NO_DAMAGE: usize = usize::MAX;

pub struct MmapField {
    path: PathBuf,
    meta: FieldMetadata,
    layout: Layout,
    block_crc: Vec<u32>,
    mmap: Mmap,
    /// The `BLOCK_*` verdict of each row's block, stored per row so that the hot
    /// path indexes by row without a division.
    row_state: Vec<AtomicU8>,
    /// The lowest-numbered damaged block found so far, or [`NO_DAMAGE`].
    first_damaged: AtomicUsize,
}

/// What is wrong with a bad row block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockFault {
    /// Its bytes do not match their recorded checksum.
    Checksum,
    /// The checksum matches, but a vector is not finite or a nodata cell is not
    /// its marker and zeros: bytes edited and re-checksummed, or a broken writer.
    Values,
}

/// A row block that cannot be used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BadBlock {
    pub block: usize,
    /// Rows `[first_row, end_row)`.
    pub first_row: usize,
    pub end_row: usize,
    pub fault: BlockFault,
}

impl BadBlock {
    fn new(layout: &Layout, b: usize, fault: BlockFault) -> BadBlock {
        let (first, end) = layout.block_row_range(b as u64);
        BadBlock {
            block: b,
            first_row: first as usize,
            end_row: end as usize,
            fault,
        }
    }

    /// The error for this block of the file at `path`.
    pub fn to_error(self, path: &Path) -> FieldError {
        let (path, block, first_row, end_row) =
            (path.to_path_buf(), self.block, self.first_row, self.end_row);
        match self.fault {
            BlockFault::Checksum => FieldError::ChecksumMismatch {
                path,
                block,
                first_row,
                end_row,
            },
            BlockFault::Values => FieldError::NonFiniteBlock {
                path,
                block,
                first_row,
                end_row,
            },
        }
    }
}

impl MmapField {
    /// Opens a complete field. A partial file (still being written, or renamed
    /// before it was finished) is refused with [`FieldError::Incomplete`].
    pub fn open(path: &Path) -> Result<MmapField, FieldError> {
        let file = open_field_file(path)?;
        let info = EmfInfo::read_from(&file, path)?;
        if !info.complete {
            return Err(FieldError::Incomplete {
                path: path.to_path_buf(),
                done: info.blocks_done(),
                total: info.done.len(),
            });
        }
        // SAFETY: the map is read-only and the format's writer never modifies a
        // complete file (it writes only under the `.partial` name). Another program
        // truncating the file while it is mapped would fault the reader; that is the
        // documented contract of memory-mapped fields (docs/FORMAT.md).
        let mmap =
            unsafe { Mmap::map(&file) }.map_err(|e| FieldError::io(path, "cannot map", e))?;
        if (mmap.len() as u64) < info.layout.file_len() {
            return Err(FieldError::Truncated {
                path: path.to_path_buf(),
                expected: info.layout.file_len(),
                actual: mmap.len() as u64,
            });
        }
        // Sampling jumps around the map: read-ahead would only evict useful pages.
        let _ = mmap.advise(Advice::Random);
        let row_state = (0..info.layout.rows)
            .map(|_| AtomicU8::new(BLOCK_UNCHECKED))
            .collect();
        Ok(MmapField {
            path: path.to_path_buf(),
            meta: info.meta,
            layout: info.layout,
            block_crc: info.block_crc,
            mmap,
            row_state,
            first_damaged: AtomicUsize::new(NO_DAMAGE),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn metadata(&self) -> &FieldMetadata {
        &self.meta
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Checks every row block against its checksum and its values; returns the
    /// first bad one.
    pub fn verify(&self) -> Result<(), FieldError> {
        let data = DataSection::of(&self.mmap, &self.layout, self.meta.dtype);
        match data.first_bad_block(&self.block_crc, None) {
            None => Ok(()),
            Some(bad) => Err(bad.to_error(&self.path)),
        }
    }

    /// Whether the row block holding `row` may be read, verifying it on first use.
    #[inline]
    fn row_usable(&self, row: usize) -> bool {
        match self.row_state[row].load(Ordering::Relaxed) {
            BLOCK_GOOD => true,
            BLOCK_UNCHECKED => self.check_block(row / self.layout.block_rows as usize),
            _ => false,
        }
    }

    /// Verifies block `b` and records the verdict. Threads racing on one block
    /// each compute the same verdict, so no lock is needed.
    #[cold]
    fn check_block(&self, b: usize) -> bool {
        let data = DataSection::of(&self.mmap, &self.layout, self.meta.dtype);
        let verdict = match data.block_fault(b, self.block_crc[b]) {
            None => BLOCK_GOOD,
            Some(BlockFault::Checksum) => BLOCK_BAD_CHECKSUM,
            Some(BlockFault::Values) => BLOCK_BAD_VALUES,
        };
        let (first, end) = self.layout.block_row_range(b as u64);
        for state in &self.row_state[first as usize..end as usize] {
            state.store(verdict, Ordering::Relaxed);
        }
        if verdict != BLOCK_GOOD {
            self.first_damaged.fetch_min(b, Ordering::Relaxed);
        }
        verdict == BLOCK_GOOD
    }

    #[inline]
    fn cell_bytes(&self, row: usize, col: usize) -> &[u8] {
        let l = &self.layout;
        let start = (l.data_offset + row as u64 * l.row_bytes + col as u64 * l.cell_bytes) as usize;
        &self.mmap[start..start + l.cell_bytes as usize]
    }
}

/// Whether one stored cell is what a writer could have written: a present vector
/// decodes to finite values; a nodata cell is its marker followed by zeros.
fn cell_well_formed(dtype: StorageDtype, cell: &[u8], scratch: &mut [f32]) -> bool {
    if dtype.decode(cell, scratch) {
        scratch.iter().all(|v| v.is_finite())
    } else {
        let marker = match dtype {
            StorageDtype::F16 => 2,
            StorageDtype::F32 | StorageDtype::Int8 => 4,
        };
        cell[marker..].iter().all(|&b| b == 0)
    }
}

/// The data section of a mapped file, with what checking its blocks needs.
struct DataSection<'a> {
    data: &'a [u8],
    layout: &'a Layout,
    dtype: StorageDtype,
}

impl<'a> DataSection<'a> {
    fn of(file: &'a [u8], layout: &'a Layout, dtype: StorageDtype) -> Self {
        let start = layout.data_offset as usize;
        DataSection {
            data: &file[start..start + layout.data_len as usize],
            layout,
            dtype,
        }
    }

    /// What is wrong with block `b`, whose recorded checksum is `crc`.
    fn block_fault(&self, b: usize, crc: u32) -> Option<BlockFault> {
        let bytes = &self.data[self.layout.block_byte_range(b as u64)];
        if crc32fast::hash(bytes) != crc {
            return Some(BlockFault::Checksum);
        }
        let dims = (self.layout.cell_bytes as usize - dtype_overhead(self.dtype))
            / dtype_width(self.dtype);
        let mut scratch = vec![0.0f32; dims];
        let well_formed = bytes
            .chunks_exact(self.layout.cell_bytes as usize)
            .all(|cell| cell_well_formed(self.dtype, cell, &mut scratch));
        (!well_formed).then_some(BlockFault::Values)
    }

    /// The first block (in row order) that is bad; only blocks with `done[b]` are
    /// checked when `done` is given.
    fn first_bad_block(&self, block_crc: &[u32], done: Option<&[bool]>) -> Option<BadBlock> {
        (0..self.layout.blocks as usize)
            .into_par_iter()
            .filter(|&b| done.is_none_or(|d| d[b]))
            .filter_map(|b| self.block_fault(b, block_crc[b]).map(|f| (b, f)))
            .find_first(|_| true)
            .map(|(b, fault)| BadBlock::new(self.layout, b, fault))
    }
}

/// Bytes of a cell before its components (the int8 scale).
fn dtype_overhead(dtype: StorageDtype) -> usize {
    dtype.cell_bytes(0)
}

/// Bytes per component.
fn dtype_width(dtype: StorageDtype) -> usize {
    dtype.cell_bytes(1) - dtype.cell_bytes(0)
}

/// Verifies the recorded-done blocks of any `.emf` file, complete or partial.
pub fn verify_file(path: &Path) -> Result<(EmfInfo, Option<BadBlock>), FieldError> {
    let file = open_field_file(path)?;
    let info = EmfInfo::read_from(&file, path)?;
    // SAFETY: read-only map, see `MmapField::open`.
    let mmap = unsafe { Mmap::map(&file) }.map_err(|e| FieldError::io(path, "cannot map", e))?;
    if (mmap.len() as u64) < info.layout.file_len() {
        return Err(FieldError::Truncated {
            path: path.to_path_buf(),
            expected: info.layout.file_len(),
            actual: mmap.len() as u64,
        });
    }
    let _ = mmap.advise(Advice::Sequential);
    let bad = DataSection::of(&mmap, &info.layout, info.meta.dtype)
        .first_bad_block(&info.block_crc, Some(&info.done));
    Ok((info, bad))
}

impl EmbeddingField for MmapField {
    fn grid(&self) -> &Grid {
        &self.meta.grid
    }

    fn damage(&self) -> Result<(), FieldError> {
        match self.first_damaged.load(Ordering::Relaxed) {
            NO_DAMAGE => Ok(()),
            b => {
                let first_row = b * self.layout.block_rows as usize;
                let fault = match self.row_state[first_row].load(Ordering::Relaxed) {
                    BLOCK_BAD_CHECKSUM => BlockFault::Checksum,
                    _ => BlockFault::Values,
                };
                Err(BadBlock::new(&self.layout, b, fault).to_error(&self.path))
            }
        }
    }

    #[inline]
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        if row >= self.meta.grid.rows || col >= self.meta.grid.cols || !self.row_usable(row) {
            return false;
        }
        self.meta.dtype.accumulate(self.cell_bytes(row, col), terms)
    }

    #[inline]
    fn dot_cell(&self, row: usize, col: usize, v: &[f32]) -> Option<(f32, f32)> {
        if row >= self.meta.grid.rows
            || col >= self.meta.grid.cols
            || v.len() != self.meta.grid.dims
            || !self.row_usable(row)
        {
            return None;
        }
        self.meta.dtype.dot_and_norm2(self.cell_bytes(row, col), v)
    }
}
