//! The `.emf` byte layout (docs/FORMAT.md): fixed header, JSON metadata, page-aligned
//! vectors, and an index section of per-row-block checksums and a completion bitmap.
//!
//! Everything a reader needs to trust a file before touching its data is here:
//! [`EmfInfo::read`] parses and cross-checks the header, the metadata and the index
//! while reading only a few kilobytes, whatever the size of the data section.

use super::{FieldError, Grid, StorageDtype};
use crate::EmbedderIdentity;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::path::{Path, PathBuf};

/// First eight bytes of every `.emf` file. The high-bit byte and the CR-LF / ^Z / LF
/// tail catch 7-bit and text-mode transfers, as in PNG.
pub const MAGIC: [u8; 8] = *b"\x89EMF\r\n\x1a\n";
/// The layout version this build writes and the newest it reads (see FORMAT.md,
/// "Versioning").
pub const FORMAT_VERSION: u32 = 1;
/// Bytes of the fixed header in format version 1.
pub const FIXED_HEADER_LEN: usize = 64;
/// The data section starts on a multiple of this, so that it can be mapped and cast
/// in place and so that row blocks fall on page boundaries for the page cache.
pub const DATA_ALIGN: u64 = 4096;
/// Default rows per checksummed, resumable block.
pub const DEFAULT_BLOCK_ROWS: u32 = 16;
/// Start of the index section.
const INDEX_MAGIC: [u8; 8] = *b"EMFINDEX";
/// Bytes of the index section before the per-block checksums (magic, state).
const INDEX_HEADER_LEN: u64 = 16;
/// Byte offset, inside the index section, of the state word.
pub(crate) const STATE_OFFSET_IN_INDEX: u64 = 8;
/// State word of a file that is still being written.
pub(crate) const STATE_PARTIAL: u64 = 0;
/// State word of a finished file ("COMPLETE" in ASCII, little-endian).
pub(crate) const STATE_COMPLETE: u64 = u64::from_le_bytes(*b"COMPLETE");
/// Largest metadata block a reader accepts; real metadata is a few kilobytes, so a
/// larger length means a damaged header, not a file to allocate for.
const MAX_JSON_LEN: u64 = 16 << 20;
/// Suffix of a file that is still being written.
pub const PARTIAL_SUFFIX: &str = ".partial";

/// One raster the field was computed from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceRaster {
    /// As given at prep time; informational.
    pub path: String,
    /// SHA-256 of the file's bytes, lowercase hex.
    pub sha256: String,
}

/// How a field was made, so that it can be made again: the tool and its version, an
/// equivalent command line, and the settings that shape the vectors but live
/// nowhere else in the metadata (render GSD, context margin, tiling).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// e.g. `embedmatch-prep`.
    pub tool: String,
    pub tool_version: String,
    /// A command line that reproduces the field (arguments that only change how it
    /// runs — threads, resume, progress — left out, so that a resume agrees).
    pub command: Vec<String>,
    /// Named settings, e.g. `{"gsd_m": 0.25, "context_m": 0.0}`.
    pub settings: serde_json::Map<String, serde_json::Value>,
}

/// The JSON metadata block.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldMetadata {
    pub grid: Grid,
    pub embedder: EmbedderIdentity,
    pub sources: Vec<SourceRaster>,
    pub dtype: StorageDtype,
    /// Rows per checksummed block.
    pub block_rows: u32,
    /// RFC 3339 UTC time the file was first created (kept across resumes); absent
    /// where the writer keeps wall-clock time out of the bytes (prep, whose tiles
    /// are a function of the inputs and settings alone, so that a sharded run and a
    /// single process write the same files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_utc: Option<String>,
    /// How the field was made; absent in fields from writers that record none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

impl FieldMetadata {
    /// Metadata for a new file created now.
    pub fn new(
        grid: Grid,
        embedder: EmbedderIdentity,
        sources: Vec<SourceRaster>,
        dtype: StorageDtype,
    ) -> Self {
        Self {
            grid,
            embedder,
            sources,
            dtype,
            block_rows: DEFAULT_BLOCK_ROWS,
            created_utc: Some(utc_now_rfc3339()),
            provenance: None,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        self.grid.validate().map_err(|e| e.to_string())?;
        self.grid.check_map_placement()?;
        if self.embedder.dims != self.grid.dims {
            return Err(format!(
                "embedder {} has {} dims but the grid has {}",
                self.embedder.name, self.embedder.dims, self.grid.dims
            ));
        }
        if self.block_rows == 0 {
            return Err("block_rows must be at least 1".into());
        }
        for s in &self.sources {
            if !is_sha256_hex(&s.sha256) {
                return Err(format!(
                    "source raster {} has a malformed sha256 {:?}",
                    s.path, s.sha256
                ));
            }
        }
        self.grid
            .cells()
            .checked_mul(self.dtype.cell_bytes(self.grid.dims))
            .ok_or("data section size overflows")?;
        Ok(())
    }

    /// The first field (dotted path) in which two metadata blocks differ, ignoring
    /// the creation time: what resuming a partial file must agree on.
    pub fn first_difference(&self, other: &FieldMetadata) -> Option<String> {
        let (Ok(a), Ok(b)) = (serde_json::to_value(self), serde_json::to_value(other)) else {
            return Some("metadata".into());
        };
        first_json_difference(&a, &b, "")
    }
}

fn first_json_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
    path: &str,
) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                if path.is_empty() && k == "created_utc" {
                    continue;
                }
                let sub = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) => {
                        if let Some(d) = first_json_difference(p, q, &sub) {
                            return Some(d);
                        }
                    }
                    _ => return Some(sub),
                }
            }
            None
        }
        _ if a == b => None,
        _ => Some(if path.is_empty() {
            "metadata".into()
        } else {
            path.into()
        }),
    }
}

pub fn is_sha256_hex(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// Where each section of a file lies; a pure function of the metadata.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub json_len: u64,
    pub data_offset: u64,
    pub data_len: u64,
    pub index_offset: u64,
    pub index_len: u64,
    pub cell_bytes: u64,
    pub row_bytes: u64,
    pub rows: u64,
    pub block_rows: u64,
    pub blocks: u64,
}

impl Layout {
    pub fn new(meta: &FieldMetadata, json_len: u64) -> Option<Layout> {
        let cell_bytes = meta.dtype.cell_bytes(meta.grid.dims) as u64;
        let row_bytes = cell_bytes.checked_mul(meta.grid.cols as u64)?;
        let rows = meta.grid.rows as u64;
        let data_len = row_bytes.checked_mul(rows)?;
        let data_offset = align_up(FIXED_HEADER_LEN as u64 + json_len, DATA_ALIGN)?;
        let block_rows = u64::from(meta.block_rows).max(1);
        let blocks = rows.div_ceil(block_rows);
        let index_offset = align_up(data_offset.checked_add(data_len)?, 8)?;
        let index_len = INDEX_HEADER_LEN + 4 * blocks + blocks.div_ceil(8);
        index_offset.checked_add(index_len)?;
        Some(Layout {
            json_len,
            data_offset,
            data_len,
            index_offset,
            index_len,
            cell_bytes,
            row_bytes,
            rows,
            block_rows,
            blocks,
        })
    }

    pub fn file_len(&self) -> u64 {
        self.index_offset + self.index_len
    }

    /// Rows `[first, end)` of block `b`.
    pub fn block_row_range(&self, b: u64) -> (u64, u64) {
        let first = b * self.block_rows;
        (first, (first + self.block_rows).min(self.rows))
    }

    /// Byte range of block `b` inside the data section (relative to its start).
    pub fn block_byte_range(&self, b: u64) -> std::ops::Range<usize> {
        let (first, end) = self.block_row_range(b);
        (first * self.row_bytes) as usize..(end * self.row_bytes) as usize
    }

    pub fn crc_offset(&self, b: u64) -> u64 {
        self.index_offset + INDEX_HEADER_LEN + 4 * b
    }

    pub fn bitmap_offset(&self) -> u64 {
        self.index_offset + INDEX_HEADER_LEN + 4 * self.blocks
    }
}

fn align_up(x: u64, a: u64) -> Option<u64> {
    Some(x.checked_add(a - 1)? / a * a)
}

/// The fixed header, as stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FixedHeader {
    version: u32,
    header_len: u32,
    json_len: u64,
    data_offset: u64,
    data_len: u64,
    index_offset: u64,
    index_len: u64,
    header_crc: u32,
}

/// The bytes of the fixed header and metadata of a new file.
pub(crate) fn encode_header(meta: &FieldMetadata) -> Result<(Vec<u8>, Layout), String> {
    meta.validate()?;
    let json = serde_json::to_vec_pretty(meta).map_err(|e| e.to_string())?;
    let layout = Layout::new(meta, json.len() as u64).ok_or("file size overflows")?;
    let mut fixed = [0u8; FIXED_HEADER_LEN];
    fixed[0..8].copy_from_slice(&MAGIC);
    fixed[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    fixed[12..16].copy_from_slice(&(FIXED_HEADER_LEN as u32).to_le_bytes());
    fixed[16..24].copy_from_slice(&layout.json_len.to_le_bytes());
    fixed[24..32].copy_from_slice(&layout.data_offset.to_le_bytes());
    fixed[32..40].copy_from_slice(&layout.data_len.to_le_bytes());
    fixed[40..48].copy_from_slice(&layout.index_offset.to_le_bytes());
    fixed[48..56].copy_from_slice(&layout.index_len.to_le_bytes());
    let crc = header_crc(&fixed[..56], &json);
    fixed[56..60].copy_from_slice(&crc.to_le_bytes());
    let mut out = fixed.to_vec();
    out.extend_from_slice(&json);
    Ok((out, layout))
}

/// The index section of a new file: no block done, state partial.
pub(crate) fn empty_index(layout: &Layout) -> Vec<u8> {
    let mut out = vec![0u8; layout.index_len as usize];
    out[..8].copy_from_slice(&INDEX_MAGIC);
    out[8..16].copy_from_slice(&STATE_PARTIAL.to_le_bytes());
    out
}

fn header_crc(fixed_prefix: &[u8], json: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(fixed_prefix);
    h.update(json);
    h.finalize()
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut x = [0u8; 8];
    x.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(x)
}

/// What a file's header and index say, read without touching the data section.
#[derive(Clone, Debug)]
pub struct EmfInfo {
    pub path: PathBuf,
    pub version: u32,
    pub meta: FieldMetadata,
    pub layout: Layout,
    /// The finished flag set by the writer after every block was in and synced.
    pub complete: bool,
    /// Per block: recorded done in the completion bitmap.
    pub done: Vec<bool>,
    /// Per block: the recorded CRC-32 of its bytes (meaningful where `done`).
    pub block_crc: Vec<u32>,
}

impl EmfInfo {
    /// Parses and cross-checks the header, metadata and index of `path`.
    pub fn read(path: &Path) -> Result<EmfInfo, FieldError> {
        let file = open_field_file(path)?;
        Self::read_from(&file, path)
    }

    pub(crate) fn read_from(file: &File, path: &Path) -> Result<EmfInfo, FieldError> {
        let corrupt = |what: String| FieldError::Corrupt {
            path: path.to_path_buf(),
            what,
        };
        let file_len = file
            .metadata()
            .map_err(|e| FieldError::io(path, "cannot stat", e))?
            .len();
        if file_len < 8 {
            return Err(FieldError::NotEmf {
                path: path.to_path_buf(),
            });
        }
        let mut magic = [0u8; 8];
        read_exact_at(file, &mut magic, 0)
            .map_err(|e| FieldError::io(path, "cannot read header", e))?;
        if magic != MAGIC {
            return Err(FieldError::NotEmf {
                path: path.to_path_buf(),
            });
        }
        if file_len < FIXED_HEADER_LEN as u64 {
            return Err(FieldError::Truncated {
                path: path.to_path_buf(),
                expected: FIXED_HEADER_LEN as u64,
                actual: file_len,
            });
        }
        let mut fixed = [0u8; FIXED_HEADER_LEN];
        read_exact_at(file, &mut fixed, 0)
            .map_err(|e| FieldError::io(path, "cannot read header", e))?;
        let h = FixedHeader {
            version: u32_at(&fixed, 8),
            header_len: u32_at(&fixed, 12),
            json_len: u64_at(&fixed, 16),
            data_offset: u64_at(&fixed, 24),
            data_len: u64_at(&fixed, 32),
            index_offset: u64_at(&fixed, 40),
            index_len: u64_at(&fixed, 48),
            header_crc: u32_at(&fixed, 56),
        };
        // The version is checked before the checksum: a newer file is not damaged,
        // and its header may be laid out differently.
        if h.version > FORMAT_VERSION {
            return Err(FieldError::NewerVersion {
                path: path.to_path_buf(),
                found: h.version,
                supported: FORMAT_VERSION,
            });
        }
        if h.version == 0 {
            return Err(corrupt("header: format version 0 does not exist".into()));
        }
        if h.header_len as usize != FIXED_HEADER_LEN {
            return Err(corrupt(format!(
                "header: fixed header length {} (version 1 has {FIXED_HEADER_LEN})",
                h.header_len
            )));
        }
        if u32_at(&fixed, 60) != 0 {
            return Err(corrupt("header: reserved bytes are not zero".into()));
        }
        if h.json_len > MAX_JSON_LEN {
            return Err(corrupt(format!(
                "header: metadata length {} is implausible",
                h.json_len
            )));
        }
        let json_end = FIXED_HEADER_LEN as u64 + h.json_len;
        if file_len < json_end {
            return Err(FieldError::Truncated {
                path: path.to_path_buf(),
                expected: json_end,
                actual: file_len,
            });
        }
        let mut json = vec![0u8; h.json_len as usize];
        read_exact_at(file, &mut json, FIXED_HEADER_LEN as u64)
            .map_err(|e| FieldError::io(path, "cannot read metadata", e))?;
        if header_crc(&fixed[..56], &json) != h.header_crc {
            return Err(corrupt(
                "header checksum mismatch (header or metadata damaged)".into(),
            ));
        }
        let meta: FieldMetadata =
            serde_json::from_slice(&json).map_err(|source| FieldError::MetadataJson {
                path: path.to_path_buf(),
                source,
            })?;
        // A CRS or position a map cannot have is a wrong file, not a damaged one.
        meta.grid
            .check_map_placement()
            .map_err(|what| FieldError::InvalidMetadata {
                path: path.to_path_buf(),
                what,
            })?;
        meta.validate()
            .map_err(|e| corrupt(format!("metadata: {e}")))?;
        let layout = Layout::new(&meta, h.json_len)
            .ok_or_else(|| corrupt("metadata: file size overflows".into()))?;
        let stored = (h.data_offset, h.data_len, h.index_offset, h.index_len);
        let expected = (
            layout.data_offset,
            layout.data_len,
            layout.index_offset,
            layout.index_len,
        );
        if stored != expected {
            return Err(corrupt(format!(
                "header section offsets {stored:?} disagree with the metadata {expected:?}"
            )));
        }
        if file_len < layout.file_len() {
            return Err(FieldError::Truncated {
                path: path.to_path_buf(),
                expected: layout.file_len(),
                actual: file_len,
            });
        }
        if file_len > layout.file_len() {
            return Err(corrupt(format!(
                "{} bytes of trailing data after the index",
                file_len - layout.file_len()
            )));
        }
        // The padding is not covered by the header checksum; it must be zeros so that
        // every byte before the data is accounted for.
        let mut padding = vec![0u8; (layout.data_offset - json_end) as usize];
        read_exact_at(file, &mut padding, json_end)
            .map_err(|e| FieldError::io(path, "cannot read header", e))?;
        if padding.iter().any(|b| *b != 0) {
            return Err(corrupt(
                "header padding before the data section is not zero".into(),
            ));
        }
        // Read from the end of the data, so the alignment gap before the index is
        // checked too.
        let data_end = layout.data_offset + layout.data_len;
        let mut tail = vec![0u8; (layout.file_len() - data_end) as usize];
        read_exact_at(file, &mut tail, data_end)
            .map_err(|e| FieldError::io(path, "cannot read index", e))?;
        let (gap, index) = tail.split_at((layout.index_offset - data_end) as usize);
        if gap.iter().any(|b| *b != 0) {
            return Err(corrupt("padding before the index is not zero".into()));
        }
        if index[..8] != INDEX_MAGIC {
            return Err(corrupt("index section has no index magic".into()));
        }
        let state = u64_at(index, STATE_OFFSET_IN_INDEX as usize);
        let complete = match state {
            STATE_COMPLETE => true,
            STATE_PARTIAL => false,
            other => {
                return Err(corrupt(format!(
                    "index state word {other:#x} is neither partial nor complete"
                )))
            }
        };
        let blocks = layout.blocks as usize;
        let crc_start = INDEX_HEADER_LEN as usize;
        let block_crc = (0..blocks)
            .map(|b| u32_at(index, crc_start + 4 * b))
            .collect();
        let bitmap = &index[crc_start + 4 * blocks..];
        let done: Vec<bool> = (0..blocks)
            .map(|b| bitmap[b / 8] & (1 << (b % 8)) != 0)
            .collect();
        if bitmap_has_stray_bits(bitmap, blocks) {
            return Err(corrupt(
                "completion bitmap has bits set past the last block".into(),
            ));
        }
        if complete && !done.iter().all(|d| *d) {
            return Err(corrupt(
                "marked complete but the completion bitmap has missing blocks".into(),
            ));
        }
        Ok(EmfInfo {
            path: path.to_path_buf(),
            version: h.version,
            meta,
            layout,
            complete,
            done,
            block_crc,
        })
    }

    pub fn blocks_done(&self) -> usize {
        self.done.iter().filter(|d| **d).count()
    }

    /// Rows of every block that is not recorded done.
    pub fn missing_rows(&self) -> Vec<usize> {
        let mut rows = Vec::new();
        for (b, done) in self.done.iter().enumerate() {
            if !done {
                let (first, end) = self.layout.block_row_range(b as u64);
                rows.extend(first as usize..end as usize);
            }
        }
        rows
    }
}

fn bitmap_has_stray_bits(bitmap: &[u8], blocks: usize) -> bool {
    (blocks..bitmap.len() * 8).any(|b| bitmap[b / 8] & (1 << (b % 8)) != 0)
}

#[cfg(unix)]
pub(crate) fn read_exact_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, offset)
}

#[cfg(unix)]
pub(crate) fn write_all_at(file: &File, buf: &[u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::write_all_at(file, buf, offset)
}

#[cfg(windows)]
pub(crate) fn read_exact_at(
    file: &File,
    mut buf: &mut [u8],
    mut offset: u64,
) -> std::io::Result<()> {
    use std::os::windows::fs::FileExt;
    while !buf.is_empty() {
        match file.seek_read(buf, offset)? {
            0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            n => {
                buf = &mut buf[n..];
                offset += n as u64;
            }
        }
    }
    Ok(())
}

#[cfg(windows)]
pub(crate) fn write_all_at(file: &File, mut buf: &[u8], mut offset: u64) -> std::io::Result<()> {
    use std::os::windows::fs::FileExt;
    while !buf.is_empty() {
        let n = file.seek_write(buf, offset)?;
        buf = &buf[n..];
        offset += n as u64;
    }
    Ok(())
}

/// Opens a field file a user named: a regular file (a FIFO or a device is refused
/// before anything blocks on it; the header check bounds what is read).
pub(crate) fn open_field_file(path: &Path) -> Result<File, FieldError> {
    crate::fsutil::open_regular_capped(path, u64::MAX)
        .map(|(file, _)| file)
        .map_err(|e| FieldError::io(path, "cannot open", e))
}

/// The `.partial` name a file is written under until it is complete.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(PARTIAL_SUFFIX);
    PathBuf::from(s)
}

/// The name a new `.partial` file has while its header is written, before it is
/// linked into place (see `FieldWriter`).
pub fn scratch_path(partial: &Path) -> PathBuf {
    let mut s = partial.as_os_str().to_owned();
    s.push(".new");
    PathBuf::from(s)
}

/// Current UTC time as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    rfc3339_from_unix(secs)
}

/// Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
fn rfc3339_from_unix(secs: i64) -> String {
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        sod / 3600,
        sod % 3600 / 60,
        sod % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unix_times_format_as_civil_dates() {
        assert_eq!(rfc3339_from_unix(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339_from_unix(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339_from_unix(1_700_000_000), "2023-11-14T22:13:20Z");
    }

    #[test]
    fn json_differences_are_named_by_path() {
        let a = serde_json::json!({"grid": {"rows": 3, "cols": 4}, "created_utc": "x"});
        let b = serde_json::json!({"grid": {"rows": 3, "cols": 5}, "created_utc": "y"});
        assert_eq!(first_json_difference(&a, &b, ""), Some("grid.cols".into()));
        assert_eq!(first_json_difference(&a, &a, ""), None);
        let c = serde_json::json!({"grid": {"rows": 3, "cols": 4}, "created_utc": "z"});
        assert_eq!(first_json_difference(&a, &c, ""), None);
    }

    #[test]
    fn sha256_hex_is_recognised() {
        assert!(is_sha256_hex(&"ab".repeat(32)));
        assert!(!is_sha256_hex(&"AB".repeat(32)));
        assert!(!is_sha256_hex("abc"));
    }
}
