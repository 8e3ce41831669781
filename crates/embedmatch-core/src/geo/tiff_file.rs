//! The TIFF container: header (classic or BigTIFF, either byte order) and image file
//! directories, read with bounds checks against the file's length so that a
//! truncated or hostile file gives an error, never a panic or a huge allocation.

use super::error::Problem;
use std::collections::BTreeMap;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

/// More entries than this in one directory is taken as corruption.
const MAX_IFD_ENTRIES: u64 = 4096;
/// The largest tag payload read into memory (offset arrays of huge rasters fit easily).
const MAX_TAG_BYTES: u64 = 512 << 20;

/// TIFF tags the reader uses.
pub(crate) mod tag {
    pub const NEW_SUBFILE_TYPE: u16 = 254;
    pub const IMAGE_WIDTH: u16 = 256;
    pub const IMAGE_LENGTH: u16 = 257;
    pub const BITS_PER_SAMPLE: u16 = 258;
    pub const COMPRESSION: u16 = 259;
    pub const PHOTOMETRIC: u16 = 262;
    pub const STRIP_OFFSETS: u16 = 273;
    pub const SAMPLES_PER_PIXEL: u16 = 277;
    pub const ROWS_PER_STRIP: u16 = 278;
    pub const STRIP_BYTE_COUNTS: u16 = 279;
    pub const PLANAR_CONFIGURATION: u16 = 284;
    pub const PREDICTOR: u16 = 317;
    pub const COLOR_MAP: u16 = 320;
    pub const TILE_WIDTH: u16 = 322;
    pub const TILE_LENGTH: u16 = 323;
    pub const TILE_OFFSETS: u16 = 324;
    pub const TILE_BYTE_COUNTS: u16 = 325;
    pub const EXTRA_SAMPLES: u16 = 338;
    pub const SAMPLE_FORMAT: u16 = 339;
    pub const JPEG_TABLES: u16 = 347;
    pub const YCBCR_SUBSAMPLING: u16 = 530;
    pub const MODEL_PIXEL_SCALE: u16 = 33550;
    pub const MODEL_TIEPOINT: u16 = 33922;
    pub const MODEL_TRANSFORMATION: u16 = 34264;
    pub const GEO_KEY_DIRECTORY: u16 = 34735;
    pub const GDAL_METADATA: u16 = 42112;
    pub const GDAL_NODATA: u16 = 42113;
}

/// An open TIFF file: positioned reads only, so it can be shared between threads.
#[derive(Debug)]
pub(crate) struct TiffFile {
    file: File,
    len: u64,
    little_endian: bool,
    big_tiff: bool,
}

#[derive(Clone, Debug)]
struct Entry {
    field_type: u16,
    count: u64,
    /// The value bytes when they fit in the entry, else the offset of the value.
    inline: Option<Vec<u8>>,
    offset: u64,
}

/// One image file directory: tag number to entry.
#[derive(Clone, Debug, Default)]
pub(crate) struct Ifd {
    entries: BTreeMap<u16, Entry>,
    /// Offset of the next directory in the chain (0: none).
    next: u64,
}

fn type_size(field_type: u16) -> Option<u64> {
    Some(match field_type {
        1 | 2 | 6 | 7 => 1,
        3 | 8 => 2,
        4 | 9 | 11 | 13 => 4,
        5 | 10 | 12 | 16 | 17 | 18 => 8,
        _ => return None,
    })
}

impl TiffFile {
    /// Opens the file and reads its header; returns the file and its first directory.
    pub(crate) fn open(path: &Path) -> Result<(TiffFile, Ifd), Problem> {
        let (file, _) = crate::fsutil::open_regular_capped(path, u64::MAX).map_err(Problem::Io)?;
        let len = file.metadata().map_err(Problem::Io)?.len();
        if len < 8 {
            return Err(Problem::malformed("too short to be a TIFF file"));
        }
        let mut head = [0u8; 16];
        let n = len.min(16) as usize;
        file.read_exact_at(&mut head[..n], 0)?;
        let little_endian = match &head[..2] {
            b"II" => true,
            b"MM" => false,
            _ => return Err(Problem::malformed("not a TIFF file (bad byte-order mark)")),
        };
        let mut tf = TiffFile {
            file,
            len,
            little_endian,
            big_tiff: false,
        };
        let magic = tf.u16_from(&head[2..4]);
        let first_ifd = match magic {
            42 => u64::from(tf.u32_from(&head[4..8])),
            43 => {
                if n < 16 {
                    return Err(Problem::malformed("BigTIFF header truncated"));
                }
                if tf.u16_from(&head[4..6]) != 8 {
                    return Err(Problem::unsupported(
                        "BigTIFF with offset size other than 8",
                    ));
                }
                tf.big_tiff = true;
                tf.u64_from(&head[8..16])
            }
            m => return Err(Problem::malformed(format!("not a TIFF file (magic {m})"))),
        };
        let ifd = tf.read_ifd(first_ifd)?;
        Ok((tf, ifd))
    }

    pub(crate) fn is_big_tiff(&self) -> bool {
        self.big_tiff
    }

    pub(crate) fn is_little_endian(&self) -> bool {
        self.little_endian
    }

    /// The directory after `ifd` in the chain, if any.
    pub(crate) fn next_ifd(&self, ifd: &Ifd) -> Result<Option<Ifd>, Problem> {
        if ifd.next == 0 {
            return Ok(None);
        }
        self.read_ifd(ifd.next).map(Some)
    }

    /// Reads `len` bytes at `offset`, refusing ranges outside the file.
    pub(crate) fn read_at(&self, offset: u64, len: u64) -> Result<Vec<u8>, Problem> {
        let end = offset
            .checked_add(len)
            .ok_or_else(|| Problem::malformed("data offset overflows"))?;
        if end > self.len {
            return Err(Problem::malformed(format!(
                "data at bytes {offset}..{end} lies past the end of the {}-byte file (truncated?)",
                self.len
            )));
        }
        let mut buf = vec![0u8; len as usize];
        self.file.read_exact_at(&mut buf, offset)?;
        Ok(buf)
    }

    fn u16_from(&self, b: &[u8]) -> u16 {
        let a = [b[0], b[1]];
        if self.little_endian {
            u16::from_le_bytes(a)
        } else {
            u16::from_be_bytes(a)
        }
    }

    fn u32_from(&self, b: &[u8]) -> u32 {
        let a = [b[0], b[1], b[2], b[3]];
        if self.little_endian {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        }
    }

    fn u64_from(&self, b: &[u8]) -> u64 {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[..8]);
        if self.little_endian {
            u64::from_le_bytes(a)
        } else {
            u64::from_be_bytes(a)
        }
    }

    fn read_ifd(&self, offset: u64) -> Result<Ifd, Problem> {
        if offset == 0 {
            return Err(Problem::malformed("the file holds no image directory"));
        }
        let (count_size, entry_size, inline_size) = if self.big_tiff {
            (8u64, 20u64, 8u64)
        } else {
            (2, 12, 4)
        };
        let head = self.read_at(offset, count_size)?;
        let count = if self.big_tiff {
            self.u64_from(&head)
        } else {
            u64::from(self.u16_from(&head))
        };
        if count == 0 || count > MAX_IFD_ENTRIES {
            return Err(Problem::malformed(format!(
                "image directory at byte {offset} claims {count} entries"
            )));
        }
        let raw = self.read_at(offset + count_size, count * entry_size)?;
        let mut entries = BTreeMap::new();
        for e in raw.chunks_exact(entry_size as usize) {
            let tag = self.u16_from(&e[0..2]);
            let field_type = self.u16_from(&e[2..4]);
            let (count, value) = if self.big_tiff {
                (self.u64_from(&e[4..12]), &e[12..20])
            } else {
                (u64::from(self.u32_from(&e[4..8])), &e[8..12])
            };
            // Unknown field types are skipped, as the TIFF specification asks.
            let Some(size) = type_size(field_type) else {
                continue;
            };
            let bytes = size.saturating_mul(count);
            let entry = if bytes <= inline_size {
                Entry {
                    field_type,
                    count,
                    inline: Some(value[..bytes as usize].to_vec()),
                    offset: 0,
                }
            } else {
                let offset = if self.big_tiff {
                    self.u64_from(value)
                } else {
                    u64::from(self.u32_from(value))
                };
                Entry {
                    field_type,
                    count,
                    inline: None,
                    offset,
                }
            };
            entries.insert(tag, entry);
        }
        let tail = self.read_at(offset + count_size + count * entry_size, inline_size)?;
        let next = if self.big_tiff {
            self.u64_from(&tail)
        } else {
            u64::from(self.u32_from(&tail))
        };
        Ok(Ifd { entries, next })
    }

    fn entry_bytes(&self, tag: u16, e: &Entry) -> Result<Vec<u8>, Problem> {
        if let Some(b) = &e.inline {
            return Ok(b.clone());
        }
        let size = type_size(e.field_type).unwrap_or(1);
        let len = size
            .checked_mul(e.count)
            .filter(|&l| l <= MAX_TAG_BYTES)
            .ok_or_else(|| Problem::malformed(format!("tag {tag} claims {} values", e.count)))?;
        self.read_at(e.offset, len).map_err(|p| match p {
            Problem::Malformed(w) => Problem::malformed(format!("tag {tag}: {w}")),
            other => other,
        })
    }

    /// The tag's values as unsigned integers; `None` when the tag is absent.
    pub(crate) fn unsigned(&self, ifd: &Ifd, tag: u16) -> Result<Option<Vec<u64>>, Problem> {
        let Some(e) = ifd.entries.get(&tag) else {
            return Ok(None);
        };
        let b = self.entry_bytes(tag, e)?;
        let v: Vec<u64> = match e.field_type {
            1 | 7 => b.iter().map(|&x| u64::from(x)).collect(),
            3 => b
                .chunks_exact(2)
                .map(|c| u64::from(self.u16_from(c)))
                .collect(),
            4 | 13 => b
                .chunks_exact(4)
                .map(|c| u64::from(self.u32_from(c)))
                .collect(),
            16 | 18 => b.chunks_exact(8).map(|c| self.u64_from(c)).collect(),
            t => {
                return Err(Problem::malformed(format!(
                    "tag {tag} has type {t}, expected an unsigned integer"
                )))
            }
        };
        Ok(Some(v))
    }

    /// The tag's single unsigned value; `None` when absent.
    pub(crate) fn unsigned_one(&self, ifd: &Ifd, tag: u16) -> Result<Option<u64>, Problem> {
        match self.unsigned(ifd, tag)? {
            None => Ok(None),
            Some(v) => v
                .first()
                .copied()
                .map(Some)
                .ok_or_else(|| Problem::malformed(format!("tag {tag} has no value"))),
        }
    }

    /// The tag's values as floating point (doubles, floats, rationals or integers).
    pub(crate) fn float(&self, ifd: &Ifd, tag: u16) -> Result<Option<Vec<f64>>, Problem> {
        let Some(e) = ifd.entries.get(&tag) else {
            return Ok(None);
        };
        let v: Vec<f64> = match e.field_type {
            12 => {
                let b = self.entry_bytes(tag, e)?;
                b.chunks_exact(8)
                    .map(|c| f64::from_bits(self.u64_from(c)))
                    .collect()
            }
            11 => {
                let b = self.entry_bytes(tag, e)?;
                b.chunks_exact(4)
                    .map(|c| f64::from(f32::from_bits(self.u32_from(c))))
                    .collect()
            }
            5 => {
                let b = self.entry_bytes(tag, e)?;
                b.chunks_exact(8)
                    .map(|c| f64::from(self.u32_from(&c[..4])) / f64::from(self.u32_from(&c[4..])))
                    .collect()
            }
            _ => match self.unsigned(ifd, tag)? {
                Some(v) => v.into_iter().map(|x| x as f64).collect(),
                None => Vec::new(),
            },
        };
        Ok(Some(v))
    }

    /// The tag's raw bytes (UNDEFINED or BYTE payloads such as JPEG tables).
    pub(crate) fn bytes(&self, ifd: &Ifd, tag: u16) -> Result<Option<Vec<u8>>, Problem> {
        match ifd.entries.get(&tag) {
            None => Ok(None),
            Some(e) => self.entry_bytes(tag, e).map(Some),
        }
    }

    /// The tag's ASCII text, or `None` when it is absent, not ASCII or longer than
    /// `max_bytes` (for advisory tags that can be ignored).
    pub(crate) fn ascii_capped(
        &self,
        ifd: &Ifd,
        tag: u16,
        max_bytes: u64,
    ) -> Result<Option<String>, Problem> {
        match ifd.entries.get(&tag) {
            Some(e) if e.field_type == 2 && e.count <= max_bytes => self.ascii(ifd, tag),
            _ => Ok(None),
        }
    }

    /// The tag's ASCII text without the trailing NULs.
    pub(crate) fn ascii(&self, ifd: &Ifd, tag: u16) -> Result<Option<String>, Problem> {
        let Some(e) = ifd.entries.get(&tag) else {
            return Ok(None);
        };
        if e.field_type != 2 {
            return Err(Problem::malformed(format!("tag {tag} is not ASCII text")));
        }
        let b = self.entry_bytes(tag, e)?;
        let s = String::from_utf8_lossy(&b);
        Ok(Some(s.trim_end_matches('\0').to_string()))
    }
}

impl Ifd {
    pub(crate) fn has(&self, tag: u16) -> bool {
        self.entries.contains_key(&tag)
    }
}
