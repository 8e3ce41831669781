//! The crash-safe, resumable `.emf` writer.
//!
//! A field is written under `<name>.partial`, preallocated to its final size. That
//! file is made whole-headed under a scratch name first and linked into place, so
//! a kill while it is being created cannot leave a `.partial` that no run can
//! resume. Rows
//! arrive in any order from any number of threads; when the last row of a row block
//! is in, the block's data is synced, then its checksum and completion bit are
//! recorded. A crash at any point loses at most the unfinished blocks: reopening the
//! partial file with the same metadata resumes, re-checking every block it reports
//! done. Only when every block is in is the file marked complete, synced and renamed
//! to its final name, so a file under the final name is always whole.

use super::format::{
    empty_index, encode_header, partial_path, read_exact_at, scratch_path, write_all_at, EmfInfo,
    FieldMetadata, Layout, STATE_COMPLETE, STATE_OFFSET_IN_INDEX,
};
use super::{dtype::EncodeError, FieldError};
use rayon::prelude::*;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum BlockState {
    /// Some rows may still be missing.
    Open,
    /// Every row is in; its data is being synced before the block is recorded done.
    Sealing,
    /// Synced, checksum and bit recorded.
    Done,
}

struct WriterState {
    /// CRC-32 of each row written in this session (rows of unfinished blocks).
    row_crc: Vec<Option<u32>>,
    blocks: Vec<BlockState>,
    bitmap: Vec<u8>,
}

/// How a new file is laid out on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriterOptions {
    /// Reserve the whole file's disk space up front (`posix_fallocate`), so that a
    /// long prep cannot fail half-way for lack of space. Without it the file is
    /// sparse until written.
    pub reserve_space: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            reserve_space: true,
        }
    }
}

/// Writes one `.emf` file. `Sync`: share it by reference between producer threads.
pub struct FieldWriter {
    final_path: PathBuf,
    partial_path: PathBuf,
    file: File,
    meta: FieldMetadata,
    layout: Layout,
    state: Mutex<WriterState>,
    resumed_blocks: usize,
    /// Whether creating and finishing the file sync it and its directory. Only
    /// writers of many small placeholder files turn this off, and make them
    /// durable together afterwards ([`sync_filesystem_of`]).
    durable: bool,
}

impl FieldWriter {
    /// Starts writing `path` (through `path.partial`), or resumes a partial file
    /// left by an earlier run if its metadata equals `meta` (creation time aside).
    pub fn create(path: &Path, meta: FieldMetadata) -> Result<FieldWriter, FieldError> {
        Self::create_with(path, meta, WriterOptions::default())
    }

    pub fn create_with(
        path: &Path,
        meta: FieldMetadata,
        options: WriterOptions,
    ) -> Result<FieldWriter, FieldError> {
        if path.exists() {
            return Err(FieldError::AlreadyExists {
                path: path.to_path_buf(),
            });
        }
        let partial = partial_path(path);
        if partial.exists() {
            Self::resume(path, &partial, &meta)
        } else {
            Self::start(path, &partial, meta, options, true)
        }
    }

    fn start(
        path: &Path,
        partial: &Path,
        meta: FieldMetadata,
        options: WriterOptions,
        durable: bool,
    ) -> Result<FieldWriter, FieldError> {
        let (header, layout) =
            encode_header(&meta).map_err(|what| FieldError::InvalidMetadata {
                path: path.to_path_buf(),
                what,
            })?;
        let scratch = scratch_path(partial);
        // Not truncated on open: a scratch file another run is creating is locked,
        // and is refused below before anything in it changes.
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&scratch)
            .map_err(|e| FieldError::io(&scratch, "cannot create", e))?;
        lock(&file, &scratch)?;
        let io = |what: &'static str| move |e| FieldError::io(partial, what, e);
        let prepare = || -> Result<(), FieldError> {
            // A scratch file left by a run killed while creating it holds no rows.
            file.set_len(0).map_err(io("cannot size"))?;
            file.set_len(layout.file_len()).map_err(io("cannot size"))?;
            if options.reserve_space {
                reserve_space(&file, layout.file_len())
                    .map_err(io("cannot reserve disk space for"))?;
            }
            write_all_at(&file, &header, 0).map_err(io("cannot write header of"))?;
            write_all_at(&file, &empty_index(&layout), layout.index_offset)
                .map_err(io("cannot write index of"))?;
            if durable {
                file.sync_all().map_err(io("cannot sync"))?;
            }
            Ok(())
        };
        if let Err(e) = prepare() {
            // Nothing of it is usable; a full disk must not keep a full-size file.
            let _ = std::fs::remove_file(&scratch);
            return Err(e);
        }
        // A hard link never replaces: a `.partial` that appeared meanwhile (another
        // run) is kept and this run stops.
        let linked = std::fs::hard_link(&scratch, partial);
        let _ = std::fs::remove_file(&scratch);
        match linked {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                return Err(FieldError::Locked {
                    path: partial.to_path_buf(),
                })
            }
            Err(e) => return Err(FieldError::io(partial, "cannot create", e)),
        }
        if durable {
            sync_parent_dir(partial)?;
        }
        let blocks = layout.blocks as usize;
        Ok(FieldWriter {
            final_path: path.to_path_buf(),
            partial_path: partial.to_path_buf(),
            file,
            state: Mutex::new(WriterState {
                row_crc: vec![None; meta.grid.rows],
                blocks: vec![BlockState::Open; blocks],
                bitmap: vec![0; blocks.div_ceil(8)],
            }),
            meta,
            layout,
            resumed_blocks: 0,
            durable,
        })
    }

    fn resume(
        path: &Path,
        partial: &Path,
        meta: &FieldMetadata,
    ) -> Result<FieldWriter, FieldError> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(partial)
            .map_err(|e| FieldError::io(partial, "cannot open", e))?;
        lock(&file, partial)?;
        // A kill between linking the new file into place and removing its scratch
        // name leaves that name behind; it is the same file.
        let _ = std::fs::remove_file(scratch_path(partial));
        let info = EmfInfo::read_from(&file, partial).map_err(|e| match e {
            FieldError::Io { .. } => e,
            other => FieldError::UnusablePartial {
                source: Box::new(other),
            },
        })?;
        if let Some(field) = info.meta.first_difference(meta) {
            return Err(FieldError::MetadataMismatch {
                path: partial.to_path_buf(),
                field,
            });
        }
        let layout = info.layout;
        let mut blocks = vec![BlockState::Open; layout.blocks as usize];
        let mut bitmap = vec![0u8; blocks.len().div_ceil(8)];
        let mut buf = Vec::new();
        let mut resumed_blocks = 0;
        for (b, state) in blocks.iter_mut().enumerate() {
            if !info.done[b] {
                continue;
            }
            // A block recorded done is trusted only if its bytes still match.
            let range = layout.block_byte_range(b as u64);
            buf.resize(range.len(), 0);
            read_exact_at(&file, &mut buf, layout.data_offset + range.start as u64)
                .map_err(|e| FieldError::io(partial, "cannot read", e))?;
            if crc32fast::hash(&buf) == info.block_crc[b] {
                *state = BlockState::Done;
                bitmap[b / 8] |= 1 << (b % 8);
                resumed_blocks += 1;
            }
        }
        // Drop bits of blocks that failed the check, so the file on disk agrees.
        write_all_at(&file, &bitmap, layout.bitmap_offset())
            .map_err(|e| FieldError::io(partial, "cannot write", e))?;
        Ok(FieldWriter {
            final_path: path.to_path_buf(),
            partial_path: partial.to_path_buf(),
            file,
            state: Mutex::new(WriterState {
                row_crc: vec![None; info.meta.grid.rows],
                blocks,
                bitmap,
            }),
            meta: info.meta,
            layout,
            resumed_blocks,
            durable: true,
        })
    }

    /// The metadata being written (on resume: the partial file's, with its original
    /// creation time).
    pub fn metadata(&self) -> &FieldMetadata {
        &self.meta
    }

    pub fn partial_path(&self) -> &Path {
        &self.partial_path
    }

    /// Row blocks found done and intact when resuming.
    pub fn resumed_blocks(&self) -> usize {
        self.resumed_blocks
    }

    /// Rows that still have to be written, ascending.
    pub fn missing_rows(&self) -> Vec<usize> {
        let state = self.lock_state();
        (0..self.meta.grid.rows)
            .filter(|&r| {
                state.blocks[r / self.layout.block_rows as usize] == BlockState::Open
                    && state.row_crc[r].is_none()
            })
            .collect()
    }

    /// Writes row `row`: `cols × dims` values, every cell holding an embedding.
    pub fn write_row(&self, row: usize, values: &[f32]) -> Result<(), FieldError> {
        self.write_row_masked(row, values, None)
    }

    /// Writes row `row`; cells with `valid[c] == false` are stored as holding no
    /// embedding (their values are ignored).
    pub fn write_row_masked(
        &self,
        row: usize,
        values: &[f32],
        valid: Option<&[bool]>,
    ) -> Result<(), FieldError> {
        let g = &self.meta.grid;
        if row >= g.rows {
            return Err(FieldError::RowOutOfRange { row, rows: g.rows });
        }
        if values.len() != g.cols * g.dims {
            return Err(FieldError::RowLength {
                row,
                expected: g.cols * g.dims,
                got: values.len(),
            });
        }
        if let Some(valid) = valid {
            if valid.len() != g.cols {
                return Err(FieldError::RowLength {
                    row,
                    expected: g.cols,
                    got: valid.len(),
                });
            }
        }
        let dtype = self.meta.dtype;
        let cell_bytes = self.layout.cell_bytes as usize;
        let mut bytes = vec![0u8; self.layout.row_bytes as usize];
        for (col, (cell, v)) in bytes
            .chunks_exact_mut(cell_bytes)
            .zip(values.chunks_exact(g.dims))
            .enumerate()
        {
            let present = valid.is_none_or(|m| m[col]);
            dtype
                .encode(present.then_some(v), g.dims, cell)
                .map_err(|e| match e {
                    EncodeError::NotFinite { .. } => FieldError::NotFinite { row, col },
                    EncodeError::OutOfRange { value, .. } => FieldError::OutOfDtypeRange {
                        row,
                        col,
                        value,
                        dtype,
                    },
                })?;
        }
        let crc = crc32fast::hash(&bytes);
        let block = row / self.layout.block_rows as usize;
        {
            let mut state = self.lock_state();
            if state.blocks[block] != BlockState::Open {
                return Err(FieldError::RowAlreadyWritten { row });
            }
            // Under the lock, so that the recorded checksum is that of the bytes
            // that ended up on disk even if a row is written twice concurrently.
            write_all_at(
                &self.file,
                &bytes,
                self.layout.data_offset + row as u64 * self.layout.row_bytes,
            )
            .map_err(|e| FieldError::io(&self.partial_path, "cannot write", e))?;
            state.row_crc[row] = Some(crc);
            let (first, end) = self.layout.block_row_range(block as u64);
            if !(first..end).all(|r| state.row_crc[r as usize].is_some()) {
                return Ok(());
            }
            state.blocks[block] = BlockState::Sealing;
        }
        self.seal_block(block)
    }

    /// Records a block whose rows are all written: data first, then checksum + bit.
    fn seal_block(&self, block: usize) -> Result<(), FieldError> {
        let io = |e| FieldError::io(&self.partial_path, "cannot write", e);
        let reopen = |this: &Self| this.lock_state().blocks[block] = BlockState::Open;
        // The data must be durable before the bit that vouches for it.
        if let Err(e) = self.file.sync_data() {
            reopen(self);
            return Err(FieldError::io(&self.partial_path, "cannot sync", e));
        }
        let mut state = self.lock_state();
        let (first, end) = self.layout.block_row_range(block as u64);
        let mut crc = crc32fast::Hasher::new();
        for r in first..end {
            let Some(row_crc) = state.row_crc[r as usize] else {
                // Unreachable by construction (a sealing block takes no rows); treat
                // as unfinished rather than trust it.
                state.blocks[block] = BlockState::Open;
                return Ok(());
            };
            crc.combine(&crc32fast::Hasher::new_with_initial_len(
                row_crc,
                self.layout.row_bytes,
            ));
        }
        let crc = crc.finalize();
        write_all_at(
            &self.file,
            &crc.to_le_bytes(),
            self.layout.crc_offset(block as u64),
        )
        .map_err(io)?;
        state.bitmap[block / 8] |= 1 << (block % 8);
        let byte = state.bitmap[block / 8];
        write_all_at(
            &self.file,
            &[byte],
            self.layout.bitmap_offset() + (block / 8) as u64,
        )
        .map_err(io)?;
        state.blocks[block] = BlockState::Done;
        for r in first..end {
            state.row_crc[r as usize] = None;
        }
        drop(state);
        // Make the record itself durable, so that work recorded done stays done.
        self.file
            .sync_data()
            .map_err(|e| FieldError::io(&self.partial_path, "cannot sync", e))
    }

    /// Marks the file complete and gives it its final name. Fails, leaving the
    /// partial file to resume from, while any row is missing.
    pub fn finish(self) -> Result<PathBuf, FieldError> {
        let missing = {
            let state = self.lock_state();
            state
                .blocks
                .iter()
                .filter(|b| **b != BlockState::Done)
                .count()
        };
        if missing > 0 {
            return Err(FieldError::Incomplete {
                path: self.partial_path.clone(),
                done: self.layout.blocks as usize - missing,
                total: self.layout.blocks as usize,
            });
        }
        let partial = self.partial_path.as_path();
        let io = |what: &'static str| move |e| FieldError::io(partial, what, e);
        if self.durable {
            self.file.sync_all().map_err(io("cannot sync"))?;
        }
        write_all_at(
            &self.file,
            &STATE_COMPLETE.to_le_bytes(),
            self.layout.index_offset + STATE_OFFSET_IN_INDEX,
        )
        .map_err(io("cannot write"))?;
        if self.durable {
            self.file.sync_all().map_err(io("cannot sync"))?;
        }
        if self.final_path.exists() {
            return Err(FieldError::AlreadyExists {
                path: self.final_path.clone(),
            });
        }
        std::fs::rename(&self.partial_path, &self.final_path).map_err(io("cannot rename"))?;
        if self.durable {
            sync_parent_dir(&self.final_path)?;
        }
        Ok(self.final_path.clone())
    }

    fn lock_state(&self) -> std::sync::MutexGuard<'_, WriterState> {
        // A panicking producer cannot leave the state half-updated in a way that
        // matters: every update is a single assignment after the I/O succeeded.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// Writes every missing row of `writer` in parallel (rayon), `cell(row, col, out)`
/// filling one cell's vector and returning `false` for a cell without data;
/// `progress(1)` after each row.
pub fn fill_field<F>(
    writer: &FieldWriter,
    cell: F,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(), FieldError>
where
    F: Fn(usize, usize, &mut [f32]) -> bool + Sync,
{
    let (cols, dims) = (writer.meta.grid.cols, writer.meta.grid.dims);
    writer.missing_rows().into_par_iter().try_for_each(|row| {
        let mut values = vec![0.0f32; cols * dims];
        let valid: Vec<bool> = values
            .chunks_exact_mut(dims)
            .enumerate()
            .map(|(col, out)| cell(row, col, out))
            .collect();
        let mask = (!valid.iter().all(|v| *v)).then_some(valid.as_slice());
        writer.write_row_masked(row, &values, mask)?;
        progress(1);
        Ok(())
    })
}

/// Writes a complete field of all-zero vectors without writing its data section:
/// the freshly sized file reads as zeros, so each block's checksum is that of zeros.
/// The file stays sparse. For benchmark fixtures and placeholders (a zero vector
/// has cosine similarity 0 with any frame).
pub fn write_zero_field(path: &Path, meta: FieldMetadata) -> Result<PathBuf, FieldError> {
    write_zero_field_with(path, meta, true)
}

/// [`write_zero_field`] without syncing the file or its directory: five syncs a
/// file would dominate writing thousands of placeholder tiles. Crash-safe against
/// a killed process as the synced writer is (the file gets its name only when
/// complete); against power loss only once [`sync_filesystem_of`] has run.
pub(crate) fn write_zero_field_unsynced(
    path: &Path,
    meta: FieldMetadata,
) -> Result<PathBuf, FieldError> {
    write_zero_field_with(path, meta, false)
}

fn write_zero_field_with(
    path: &Path,
    meta: FieldMetadata,
    durable: bool,
) -> Result<PathBuf, FieldError> {
    if path.exists() {
        return Err(FieldError::AlreadyExists {
            path: path.to_path_buf(),
        });
    }
    if partial_path(path).exists() {
        return Err(FieldError::AlreadyExists {
            path: partial_path(path),
        });
    }
    let partial = partial_path(path);
    let writer = FieldWriter::start(
        path,
        &partial,
        meta,
        WriterOptions {
            reserve_space: false,
        },
        durable,
    )?;
    let layout = writer.layout;
    let full_block_crc = zero_crc(layout.block_rows * layout.row_bytes);
    let mut crcs = Vec::with_capacity(4 * layout.blocks as usize);
    for b in 0..layout.blocks {
        let (first, end) = layout.block_row_range(b);
        let crc = if end - first == layout.block_rows {
            full_block_crc
        } else {
            zero_crc((end - first) * layout.row_bytes)
        };
        crcs.extend_from_slice(&crc.to_le_bytes());
    }
    let io = |e| FieldError::io(&writer.partial_path, "cannot write", e);
    write_all_at(&writer.file, &crcs, layout.crc_offset(0)).map_err(io)?;
    {
        let mut state = writer.lock_state();
        for b in 0..layout.blocks as usize {
            state.bitmap[b / 8] |= 1 << (b % 8);
            state.blocks[b] = BlockState::Done;
        }
        write_all_at(&writer.file, &state.bitmap, layout.bitmap_offset()).map_err(io)?;
    }
    writer.finish()
}

/// CRC-32 of `len` zero bytes, in chunks so that memory stays small.
fn zero_crc(len: u64) -> u32 {
    const CHUNK: u64 = 1 << 20;
    let zeros = vec![0u8; CHUNK.min(len) as usize];
    let mut h = crc32fast::Hasher::new();
    let mut left = len;
    while left > 0 {
        let n = left.min(CHUNK);
        h.update(&zeros[..n as usize]);
        left -= n;
    }
    h.finalize()
}

fn lock(file: &File, path: &Path) -> Result<(), FieldError> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(FieldError::Locked {
            path: path.to_path_buf(),
        }),
        Err(std::fs::TryLockError::Error(e)) => Err(FieldError::io(path, "cannot lock", e)),
    }
}

#[cfg(target_os = "linux")]
fn reserve_space(file: &File, len: u64) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let Ok(len) = libc::off_t::try_from(len) else {
        return Err(std::io::ErrorKind::InvalidInput.into());
    };
    // SAFETY: a plain syscall on a file descriptor we own, no pointers involved.
    match unsafe { libc::posix_fallocate(file.as_raw_fd(), 0, len) } {
        0 => Ok(()),
        // Filesystems without fallocate: the file stays sparse, which is correct,
        // just without the early out-of-space failure.
        libc::EOPNOTSUPP | libc::EINVAL => Ok(()),
        errno => Err(std::io::Error::from_raw_os_error(errno)),
    }
}

#[cfg(not(target_os = "linux"))]
fn reserve_space(_file: &File, _len: u64) -> std::io::Result<()> {
    Ok(())
}

/// Makes everything written to the filesystem holding `dir` durable (one
/// `syncfs` on Linux), after files written with syncing turned off.
pub(crate) fn sync_filesystem_of(dir: &Path) -> Result<(), FieldError> {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let d = File::open(dir).map_err(|e| FieldError::io(dir, "cannot open directory", e))?;
        // SAFETY: syncfs only reads the descriptor, which `d` keeps open.
        if unsafe { libc::syncfs(d.as_raw_fd()) } != 0 {
            return Err(FieldError::io(
                dir,
                "cannot sync the filesystem of",
                std::io::Error::last_os_error(),
            ));
        }
    }
    #[cfg(all(unix, not(target_os = "linux")))]
    {
        let _ = dir;
        // SAFETY: sync takes no arguments and cannot fail.
        unsafe { libc::sync() };
    }
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// Makes a create or rename in the file's directory durable.
fn sync_parent_dir(path: &Path) -> Result<(), FieldError> {
    #[cfg(unix)]
    {
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| FieldError::io(dir, "cannot sync directory", e))?;
    }
    #[cfg(not(unix))]
    let _ = path;
    Ok(())
}
