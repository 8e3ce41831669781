//! A complete `.emf` file, memory-mapped read-only.
//!
//! Opening validates everything but the data itself (header, version, metadata,
//! sizes, completeness) from a few kilobytes, so a field of any size opens in
//! milliseconds; the page cache brings in only the cells sampling touches.
//! [`MmapField::verify`] checks every row block's checksum on demand.

use super::format::{open_field_file, EmfInfo, FieldMetadata, Layout};
use super::{EmbeddingField, FieldError, Grid};
use memmap2::{Advice, Mmap};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

pub struct MmapField {
    path: PathBuf,
    meta: FieldMetadata,
    layout: Layout,
    block_crc: Vec<u32>,
    mmap: Mmap,
}

/// A row block whose bytes do not match their recorded checksum.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BadBlock {
    pub block: usize,
    /// Rows `[first_row, end_row)`.
    pub first_row: usize,
    pub end_row: usize,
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
        Ok(MmapField {
            path: path.to_path_buf(),
            meta: info.meta,
            layout: info.layout,
            block_crc: info.block_crc,
            mmap,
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

    /// Checks every row block against its checksum; returns the first bad one.
    pub fn verify(&self) -> Result<(), FieldError> {
        match first_bad_block(&self.mmap, &self.layout, &self.block_crc, None) {
            None => Ok(()),
            Some(bad) => Err(FieldError::ChecksumMismatch {
                path: self.path.clone(),
                block: bad.block,
                first_row: bad.first_row,
                end_row: bad.end_row,
            }),
        }
    }

    #[inline]
    fn cell_bytes(&self, row: usize, col: usize) -> &[u8] {
        let l = &self.layout;
        let start = (l.data_offset + row as u64 * l.row_bytes + col as u64 * l.cell_bytes) as usize;
        &self.mmap[start..start + l.cell_bytes as usize]
    }
}

/// The first block (in row order) whose bytes do not match `block_crc`; only
/// blocks with `done[b]` are checked when `done` is given.
pub(crate) fn first_bad_block(
    file: &[u8],
    layout: &Layout,
    block_crc: &[u32],
    done: Option<&[bool]>,
) -> Option<BadBlock> {
    let data = &file[layout.data_offset as usize..(layout.data_offset + layout.data_len) as usize];
    (0..layout.blocks as usize)
        .into_par_iter()
        .filter(|&b| done.is_none_or(|d| d[b]))
        .find_first(|&b| crc32fast::hash(&data[layout.block_byte_range(b as u64)]) != block_crc[b])
        .map(|b| {
            let (first, end) = layout.block_row_range(b as u64);
            BadBlock {
                block: b,
                first_row: first as usize,
                end_row: end as usize,
            }
        })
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
    let bad = first_bad_block(&mmap, &info.layout, &info.block_crc, Some(&info.done));
    Ok((info, bad))
}

impl EmbeddingField for MmapField {
    fn grid(&self) -> &Grid {
        &self.meta.grid
    }

    #[inline]
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        if row >= self.meta.grid.rows || col >= self.meta.grid.cols {
            return false;
        }
        self.meta.dtype.accumulate(self.cell_bytes(row, col), terms)
    }

    #[inline]
    fn dot_cell(&self, row: usize, col: usize, v: &[f32]) -> Option<(f32, f32)> {
        if row >= self.meta.grid.rows
            || col >= self.meta.grid.cols
            || v.len() != self.meta.grid.dims
        {
            return None;
        }
        self.meta.dtype.dot_and_norm2(self.cell_bytes(row, col), v)
    }
}
