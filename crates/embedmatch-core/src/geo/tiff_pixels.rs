//! The pixel layout of a TIFF image and the decoding of one chunk to 8-bit RGB.
//!
//! A "unit" is one strip or tile position; in a planar file it spans one chunk per
//! sample plane. Decoding works unit by unit so that memory never holds more than
//! the units a window touches.

use super::cache::ChunkCache;
use super::chunk::RgbChunk;
use super::codec::{self, Compression};
use super::error::Problem;
use super::geotiff::{read_geo_tags, GeoTags};
use super::tiff_file::{tag, Ifd, TiffFile};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The largest decoded chunk accepted; a bigger strip or tile is refused so that one
/// chunk cannot exhaust memory.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;
/// Image and chunk sides beyond this are taken as corruption.
const MAX_SIDE: u64 = i32::MAX as u64;
const PHOTOMETRIC_MIN_IS_WHITE: u64 = 0;
const PHOTOMETRIC_MIN_IS_BLACK: u64 = 1;
const PHOTOMETRIC_RGB: u64 = 2;
const PHOTOMETRIC_PALETTE: u64 = 3;
const PHOTOMETRIC_YCBCR: u64 = 6;
const PHOTOMETRIC_MASK: u64 = 4;
/// NewSubfileType bit of a transparency mask (GDAL's internal nodata mask).
const SUBFILE_MASK: u64 = 4;
/// Directories searched for an internal mask after the image's own.
const MAX_DIRECTORIES: usize = 64;
/// Byte budget of the decoded chunks of an external mask kept between image chunks.
const EXTERNAL_MASK_CACHE_BYTES: usize = 32 << 20;
const PREDICTOR_NONE: u64 = 1;
const PREDICTOR_HORIZONTAL: u64 = 2;
const SAMPLE_FORMAT_UINT: u64 = 1;
const EXTRA_SAMPLE_ASSOCIATED_ALPHA: u64 = 1;
const EXTRA_SAMPLE_UNASSOCIATED_ALPHA: u64 = 2;
const U16_MAX: f64 = 65535.0;
/// GDAL's metadata XML is read only up to this size (it is a few hundred bytes).
const MAX_GDAL_METADATA_BYTES: u64 = 1 << 20;
/// Alpha below this, through lossy JPEG, is transparent: the codec's noise leaves
/// small non-zero values (up to about 8 at quality 90) where the alpha was 0.
const JPEG_ALPHA_OPAQUE_FROM: u16 = 16;

#[derive(Clone, Debug, PartialEq)]
enum Photometric {
    /// A 1-bit transparency mask: 1 = data.
    Mask,
    MinIsWhite,
    MinIsBlack,
    Rgb,
    Palette(Vec<[u8; 3]>),
    YCbCr,
}

impl Photometric {
    fn colour_samples(&self) -> usize {
        match self {
            Photometric::Rgb | Photometric::YCbCr => 3,
            _ => 1,
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Photometric::Mask => "mask",
            Photometric::MinIsWhite => "grey (min-is-white)",
            Photometric::MinIsBlack => "grey",
            Photometric::Rgb => "RGB",
            Photometric::Palette(_) => "palette",
            Photometric::YCbCr => "YCbCr",
        }
    }
}

/// An open TIFF image whose pixels are decoded on demand.
#[derive(Debug)]
pub(crate) struct TiffPixels {
    file: TiffFile,
    pub width: u32,
    pub height: u32,
    /// Chunk size: the tile size, or (width, rows per strip).
    pub chunk_w: u32,
    pub chunk_h: u32,
    tiled: bool,
    pub across: u32,
    pub down: u32,
    planar: bool,
    samples: usize,
    bits: u16,
    photometric: Photometric,
    alpha: Option<usize>,
    compression: Compression,
    predictor: u64,
    offsets: Vec<u64>,
    counts: Vec<u64>,
    jpeg_tables: Option<Vec<u8>>,
    nodata: Option<f64>,
    sample_max: f64,
    /// A mask of the image, if it has one.
    mask: Option<Mask>,
}

/// Where a pixel is masked out (0) beyond its alpha and nodata.
#[derive(Debug)]
enum Mask {
    /// GDAL's internal mask: a 1-bit directory with the image's chunk grid.
    Internal(Box<TiffPixels>),
    /// GDAL's external mask: `<file>.msk` beside the image, a TIFF of the same
    /// size (8-bit, 0 = masked, or 1-bit), with a chunk grid of its own.
    External(Box<ExternalMask>),
}

struct ExternalMask {
    path: PathBuf,
    px: TiffPixels,
    /// Decoded mask chunks: 0/1 per pixel in `valid` (`rgb` is empty).
    cache: ChunkCache,
}

impl std::fmt::Debug for ExternalMask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExternalMask")
            .field("path", &self.path)
            .field("px", &self.px)
            .finish()
    }
}

/// GDAL's external mask file of `path` (`<path>.msk`), if one is there.
pub fn external_mask_path(path: &Path) -> Option<PathBuf> {
    let mut name = path.file_name()?.to_os_string();
    name.push(".msk");
    let p = path.with_file_name(name);
    p.is_file().then_some(p)
}

fn required(tf: &TiffFile, ifd: &Ifd, t: u16, name: &str) -> Result<u64, Problem> {
    tf.unsigned_one(ifd, t)?
        .ok_or_else(|| Problem::malformed(format!("missing required tag {name} ({t})")))
}

impl TiffPixels {
    /// Reads the georeferencing and image layout of the file's first directory.
    /// `sample_max` is the 16-bit value that maps to 255 (None: 65535).
    pub fn open(path: &Path, sample_max: Option<u16>) -> Result<(TiffPixels, GeoTags), Problem> {
        let (tf, ifd) = TiffFile::open(path)?;
        let geo = read_geo_tags(&tf, &ifd)?;
        let mask_ifd = find_mask_ifd(&tf, &ifd)?;
        let mut px = Self::from_ifd(tf, &ifd, geo.nodata, sample_max, false)?;
        if px.photometric == Photometric::Mask {
            return Err(Problem::unsupported(
                "the first image is a transparency mask",
            ));
        }
        if let Some(m) = mask_ifd {
            let (mtf, _) = TiffFile::open(path)?;
            let mask = Self::from_ifd(mtf, &m, None, None, false)?;
            if mask.photometric != Photometric::Mask
                || (
                    mask.width,
                    mask.height,
                    mask.chunk_w,
                    mask.chunk_h,
                    mask.tiled,
                ) != (px.width, px.height, px.chunk_w, px.chunk_h, px.tiled)
            {
                return Err(Problem::unsupported(
                    "an internal mask whose size or chunking differs from the image's",
                ));
            }
            px.mask = Some(Mask::Internal(Box::new(mask)));
        } else if let Some(mp) = external_mask_path(path) {
            let mask = ExternalMask::open(&mp, &px).map_err(|p| p.in_file("external mask", &mp))?;
            px.mask = Some(Mask::External(Box::new(mask)));
        }
        if px.compression.colour_in_stream() {
            // The stream, not the tags, says how its colours are coded: decode the
            // first stored chunk now, so that a file this reader cannot show is
            // refused at open, before any output is written, not half-way through.
            let first = (0..px.unit_count()).find(|&u| px.counts[u as usize] > 0);
            if let Some(u) = first {
                px.decode_unit(u)?;
            }
        }
        Ok((px, geo))
    }

    fn from_ifd(
        tf: TiffFile,
        ifd: &Ifd,
        nodata: Option<f64>,
        sample_max: Option<u16>,
        mask_source: bool,
    ) -> Result<TiffPixels, Problem> {
        let width = required(&tf, ifd, tag::IMAGE_WIDTH, "ImageWidth")?;
        let height = required(&tf, ifd, tag::IMAGE_LENGTH, "ImageLength")?;
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
            return Err(Problem::malformed(format!("image size {width}×{height}")));
        }
        let samples = tf.unsigned_one(ifd, tag::SAMPLES_PER_PIXEL)?.unwrap_or(1);
        if samples == 0 || samples > 64 {
            return Err(Problem::malformed(format!("{samples} samples per pixel")));
        }
        let samples = samples as usize;
        if let Some(fmt) = tf.unsigned(ifd, tag::SAMPLE_FORMAT)? {
            if fmt.iter().any(|&f| f != SAMPLE_FORMAT_UINT) {
                return Err(Problem::unsupported(
                    "signed or floating-point samples (unsigned integers are supported)",
                ));
            }
        }
        let bits_v = tf
            .unsigned(ifd, tag::BITS_PER_SAMPLE)?
            .unwrap_or_else(|| vec![1]);
        let bits = bits_v.first().copied().unwrap_or(1);
        if bits_v.iter().any(|&b| b != bits) {
            return Err(Problem::unsupported(format!(
                "samples of different bit depths {bits_v:?}"
            )));
        }
        let is_mask = tf.unsigned_one(ifd, tag::PHOTOMETRIC)? == Some(PHOTOMETRIC_MASK)
            || (mask_source && bits == 1);
        if is_mask && (bits != 1 || samples != 1) {
            return Err(Problem::unsupported(format!(
                "a transparency mask of {samples}×{bits}-bit samples"
            )));
        }
        if bits != 8 && bits != 16 && !is_mask {
            return Err(Problem::unsupported(format!(
                "{bits}-bit samples (8 and 16 bit are supported)"
            )));
        }
        let bits = bits as u16;
        let compression =
            Compression::from_code(tf.unsigned_one(ifd, tag::COMPRESSION)?.unwrap_or(1))?;
        let photometric = match tf.unsigned_one(ifd, tag::PHOTOMETRIC)? {
            Some(PHOTOMETRIC_MIN_IS_WHITE) => Photometric::MinIsWhite,
            Some(PHOTOMETRIC_MIN_IS_BLACK) if samples < 3 => Photometric::MinIsBlack,
            Some(PHOTOMETRIC_RGB) => Photometric::Rgb,
            Some(PHOTOMETRIC_YCBCR) => Photometric::YCbCr,
            Some(PHOTOMETRIC_PALETTE) => Photometric::Palette(read_palette(&tf, ifd, bits)?),
            Some(PHOTOMETRIC_MASK) => Photometric::Mask,
            None if samples >= 3 => Photometric::Rgb,
            None => Photometric::MinIsBlack,
            Some(PHOTOMETRIC_MIN_IS_BLACK) if samples >= 3 => {
                // GDAL writes RGB it was told to store as PHOTOMETRIC=MINISBLACK with
                // the bands' colours in its metadata, and reads them back as RGB.
                if gdal_says_rgb(&tf, ifd)? {
                    Photometric::Rgb
                } else {
                    Photometric::MinIsBlack
                }
            }
            Some(p) => {
                return Err(Problem::unsupported(format!(
                    "photometric interpretation {p} (grey, RGB, palette and YCbCr are supported)"
                )))
            }
        };
        if samples < photometric.colour_samples() {
            return Err(Problem::malformed(format!(
                "{} image with {samples} sample(s) per pixel",
                photometric.name()
            )));
        }
        if photometric == Photometric::YCbCr && compression != Compression::Jpeg {
            let sub = tf
                .unsigned(ifd, tag::YCBCR_SUBSAMPLING)?
                .unwrap_or_else(|| vec![2, 2]);
            if sub.len() < 2 || sub[0] != 1 || sub[1] != 1 {
                return Err(Problem::unsupported(
                    "subsampled YCbCr outside JPEG compression",
                ));
            }
        }
        if compression == Compression::Webp
            && (bits != 8
                || !(3..=4).contains(&samples)
                || photometric != Photometric::Rgb
                || tf.unsigned_one(ifd, tag::PLANAR_CONFIGURATION)? == Some(2))
        {
            return Err(Problem::unsupported(format!(
                "WEBP compression of {samples} {bits}-bit {} sample(s) per pixel \
                 (interleaved 8-bit RGB or RGBA is supported)",
                photometric.name()
            )));
        }
        if compression == Compression::Jpeg && bits != 8 {
            return Err(Problem::unsupported("JPEG compression with 16-bit samples"));
        }
        let extra = tf.unsigned(ifd, tag::EXTRA_SAMPLES)?.unwrap_or_default();
        if extra.len() > samples {
            // Found by fuzzing: the position of the alpha sample underflowed.
            return Err(Problem::malformed(format!(
                "ExtraSamples lists {} samples, more than the {samples} samples per pixel",
                extra.len()
            )));
        }
        let alpha = extra
            .iter()
            .position(|&e| {
                e == EXTRA_SAMPLE_ASSOCIATED_ALPHA || e == EXTRA_SAMPLE_UNASSOCIATED_ALPHA
            })
            .map(|i| samples - extra.len() + i)
            .filter(|&i| i < samples && i >= photometric.colour_samples());
        let planar = match tf
            .unsigned_one(ifd, tag::PLANAR_CONFIGURATION)?
            .unwrap_or(1)
        {
            1 => false,
            2 => true,
            p => return Err(Problem::malformed(format!("planar configuration {p}"))),
        };
        let predictor = tf
            .unsigned_one(ifd, tag::PREDICTOR)?
            .unwrap_or(PREDICTOR_NONE);
        if predictor != PREDICTOR_NONE && predictor != PREDICTOR_HORIZONTAL {
            return Err(Problem::unsupported(format!(
                "predictor {predictor} (none and horizontal are supported)"
            )));
        }
        let tiled = ifd.has(tag::TILE_WIDTH);
        let (chunk_w, chunk_h, off_tag, cnt_tag) = if tiled {
            let tw = required(&tf, ifd, tag::TILE_WIDTH, "TileWidth")?;
            let th = required(&tf, ifd, tag::TILE_LENGTH, "TileLength")?;
            (tw, th, tag::TILE_OFFSETS, tag::TILE_BYTE_COUNTS)
        } else {
            let rps = tf
                .unsigned_one(ifd, tag::ROWS_PER_STRIP)?
                .unwrap_or(height)
                .min(height);
            (width, rps, tag::STRIP_OFFSETS, tag::STRIP_BYTE_COUNTS)
        };
        if chunk_w == 0 || chunk_h == 0 || chunk_w > MAX_SIDE || chunk_h > MAX_SIDE {
            return Err(Problem::malformed(format!(
                "chunk size {chunk_w}×{chunk_h}"
            )));
        }
        let spp_chunk = if planar { 1 } else { samples as u64 };
        let chunk_bytes = chunk_w
            .saturating_mul(chunk_h)
            .saturating_mul(spp_chunk)
            .saturating_mul(u64::from(bits.max(8) / 8));
        if chunk_bytes > MAX_CHUNK_BYTES {
            return Err(Problem::TooLarge(format!(
                "one {} holds {} MiB decoded (limit {} MiB); re-tile the file, e.g. \
                 gdal_translate -co TILED=YES",
                if tiled { "tile" } else { "strip" },
                chunk_bytes >> 20,
                MAX_CHUNK_BYTES >> 20
            )));
        }
        let across = width.div_ceil(chunk_w);
        let down = height.div_ceil(chunk_h);
        let planes = if planar { samples as u64 } else { 1 };
        let n_chunks = across.saturating_mul(down).saturating_mul(planes);
        let offsets = tf
            .unsigned(ifd, off_tag)?
            .ok_or_else(|| Problem::malformed("missing chunk offsets tag"))?;
        let counts = tf
            .unsigned(ifd, cnt_tag)?
            .ok_or_else(|| Problem::malformed("missing chunk byte counts tag"))?;
        if (offsets.len() as u64) < n_chunks || (counts.len() as u64) < n_chunks {
            return Err(Problem::malformed(format!(
                "{} chunk offsets and {} byte counts for {n_chunks} chunks",
                offsets.len(),
                counts.len()
            )));
        }
        let jpeg_tables = if compression == Compression::Jpeg {
            tf.bytes(ifd, tag::JPEG_TABLES)?
        } else {
            None
        };
        Ok(TiffPixels {
            file: tf,
            width: width as u32,
            height: height as u32,
            chunk_w: chunk_w as u32,
            chunk_h: chunk_h as u32,
            tiled,
            across: across as u32,
            down: down as u32,
            planar,
            samples,
            bits,
            photometric,
            alpha,
            compression,
            predictor,
            offsets,
            counts,
            jpeg_tables,
            nodata,
            sample_max: sample_max.map_or(U16_MAX, f64::from),
            mask: None,
        })
    }

    pub fn unit_count(&self) -> u32 {
        self.across * self.down
    }

    /// A one-line description of the layout, for messages and reports.
    pub fn describe(&self) -> String {
        format!(
            "{}{} {}×{} {}{} {}-bit, {} {}×{}, {}{}{}",
            if self.file.is_big_tiff() {
                "BigTIFF"
            } else {
                "TIFF"
            },
            if self.file.is_little_endian() {
                ""
            } else {
                " (big-endian)"
            },
            self.width,
            self.height,
            self.photometric.name(),
            if self.alpha.is_some() { "+alpha" } else { "" },
            self.bits,
            if self.tiled { "tiles" } else { "strips" },
            self.chunk_w,
            self.chunk_h,
            if self.planar { "planar, " } else { "" },
            self.compression.name(),
            match &self.mask {
                None => "",
                Some(Mask::Internal(_)) => ", internal mask",
                Some(Mask::External(_)) => ", external mask",
            },
        )
    }

    /// The size of a unit as stored (width, height) and as it lies in the image
    /// (width, height cropped at the right and bottom edges). Strips carry only
    /// the rows that exist; tiles are always whole.
    fn unit_size(&self, unit: u32) -> (usize, usize, usize, usize) {
        let (ucol, urow) = (unit % self.across, unit / self.across);
        let out_w = (self.width - ucol * self.chunk_w).min(self.chunk_w) as usize;
        let out_h = (self.height - urow * self.chunk_h).min(self.chunk_h) as usize;
        let stored_h = if self.tiled {
            self.chunk_h as usize
        } else {
            out_h
        };
        (self.chunk_w as usize, stored_h, out_w, out_h)
    }

    /// Decodes the unit at (col, row) of the chunk grid, cropped to the image.
    pub fn decode_unit(&self, unit: u32) -> Result<RgbChunk, Problem> {
        let (cw, ch, out_w, out_h) = self.unit_size(unit);
        let planes = if self.planar { self.samples } else { 1 };
        let spp = if self.planar { 1 } else { self.samples };
        let mut data: Vec<Vec<u16>> = Vec::with_capacity(planes);
        let mut jpeg_colour = None;
        for p in 0..planes {
            let ci = p * self.unit_count() as usize + unit as usize;
            let (off, cnt) = (self.offsets[ci], self.counts[ci]);
            if cnt == 0 {
                // A sparse chunk (GDAL's SPARSE_OK): nothing was written there. GDAL
                // reads it as the nodata value, or 0 without one.
                data.push(vec![self.sparse_fill(); cw * ch * spp]);
                if self.photometric == Photometric::YCbCr {
                    // GDAL reads YCbCr files as RGB, so the fill is black.
                    jpeg_colour = Some(JpegColour::Rgb);
                }
                continue;
            }
            let raw = self.file.read_at(off, cnt)?;
            let samples = if self.compression == Compression::Webp {
                codec::decode_webp(&raw, cw, ch, spp)?
                    .into_iter()
                    .map(u16::from)
                    .collect()
            } else if self.compression == Compression::Jpeg {
                let (s, cs) = self.decode_jpeg_chunk(&raw, cw, ch, spp)?;
                jpeg_colour = Some(cs);
                s
            } else {
                self.decode_plain_chunk(&raw, cw, ch, spp)?
            };
            data.push(samples);
        }
        let sample = |plane_or_pixel: usize, k: usize| -> u16 {
            if self.planar {
                data[k][plane_or_pixel]
            } else {
                data[0][plane_or_pixel * spp + k]
            }
        };
        let photometric = match jpeg_colour {
            Some(JpegColour::YCbCr) => &Photometric::YCbCr,
            Some(JpegColour::Rgb) => &Photometric::Rgb,
            Some(JpegColour::Grey) | None => &self.photometric,
        };
        let ncol = photometric.colour_samples();
        let alpha_opaque_from = if self.compression == Compression::Jpeg {
            JPEG_ALPHA_OPAQUE_FROM
        } else {
            1
        };
        let mut rgb = vec![0u8; 3 * out_w * out_h];
        let mut valid = vec![1u8; out_w * out_h];
        let to8 = |v: u16| -> u8 {
            if self.bits == 8 {
                v as u8
            } else {
                (f64::from(v) * 255.0 / self.sample_max)
                    .round()
                    .clamp(0.0, 255.0) as u8
            }
        };
        for y in 0..out_h {
            for x in 0..out_w {
                let i = y * cw + x;
                let o = y * out_w + x;
                if let Some(a) = self.alpha {
                    if sample(i, a) < alpha_opaque_from {
                        valid[o] = 0;
                    }
                }
                if let Some(nd) = self.nodata {
                    if (0..ncol).all(|k| f64::from(sample(i, k)) == nd) {
                        valid[o] = 0;
                    }
                }
                let px = match photometric {
                    // Refused as a main image in `open`; shown as grey if ever reached.
                    Photometric::Mask | Photometric::MinIsBlack => {
                        let g = to8(sample(i, 0));
                        [g, g, g]
                    }
                    Photometric::MinIsWhite => {
                        let g = 255 - to8(sample(i, 0));
                        [g, g, g]
                    }
                    Photometric::Palette(map) => map
                        .get(usize::from(sample(i, 0)))
                        .copied()
                        .unwrap_or([0, 0, 0]),
                    Photometric::Rgb => [to8(sample(i, 0)), to8(sample(i, 1)), to8(sample(i, 2))],
                    Photometric::YCbCr => {
                        ycbcr_to_rgb(to8(sample(i, 0)), to8(sample(i, 1)), to8(sample(i, 2)))
                    }
                };
                rgb[3 * o..3 * o + 3].copy_from_slice(&px);
            }
        }
        match &self.mask {
            None => {}
            Some(Mask::Internal(mask)) => {
                let m = mask.decode_mask_unit(unit)?;
                for (v, m) in valid.iter_mut().zip(&m) {
                    if *m == 0 {
                        *v = 0;
                    }
                }
            }
            Some(Mask::External(mask)) => {
                let x0 = (unit % self.across) as usize * self.chunk_w as usize;
                let y0 = (unit / self.across) as usize * self.chunk_h as usize;
                mask.apply(x0, y0, out_w, out_h, &mut valid)
                    .map_err(|p| p.in_file("external mask", &mask.path))?;
            }
        }
        Ok(RgbChunk {
            width: out_w,
            height: out_h,
            rgb,
            valid,
        })
    }

    /// The mask values (1 = data) of one unit of a mask image, cropped to it.
    fn mask_values(&self, unit: u32) -> Result<Vec<u8>, Problem> {
        if self.bits == 1 {
            return self.decode_mask_unit(unit);
        }
        let c = self.decode_unit(unit)?;
        Ok(c.rgb.chunks_exact(3).map(|p| u8::from(p[0] != 0)).collect())
    }

    /// The sample value of a chunk that was never written: GDAL's nodata, else 0.
    fn sparse_fill(&self) -> u16 {
        let max = if self.bits == 8 { 255.0 } else { U16_MAX };
        match self.nodata {
            Some(nd) if (0.0..=max).contains(&nd) && nd.fract() == 0.0 => nd as u16,
            _ => 0,
        }
    }

    /// Decodes one unit of a 1-bit mask to 0/1 per pixel, cropped to the image.
    fn decode_mask_unit(&self, unit: u32) -> Result<Vec<u8>, Problem> {
        let (cw, ch, out_w, out_h) = self.unit_size(unit);
        let ci = unit as usize;
        let (off, cnt) = (self.offsets[ci], self.counts[ci]);
        if cnt == 0 {
            return Ok(vec![0; out_w * out_h]);
        }
        let raw = self.file.read_at(off, cnt)?;
        let row_bytes = cw.div_ceil(8);
        let bytes = codec::decompress(self.compression, &raw, row_bytes * ch)?;
        let mut out = Vec::with_capacity(out_w * out_h);
        for y in 0..out_h {
            let row = &bytes[y * row_bytes..(y + 1) * row_bytes];
            out.extend((0..out_w).map(|x| (row[x / 8] >> (7 - x % 8)) & 1));
        }
        Ok(out)
    }

    fn decode_plain_chunk(
        &self,
        raw: &[u8],
        cw: usize,
        ch: usize,
        spp: usize,
    ) -> Result<Vec<u16>, Problem> {
        let bps = usize::from(self.bits / 8);
        let expected = cw * ch * spp * bps;
        let bytes = codec::decompress(self.compression, raw, expected)?;
        let row = cw * spp;
        if self.bits == 8 {
            let mut b = bytes;
            if self.predictor == PREDICTOR_HORIZONTAL {
                codec::undo_predictor_u8(&mut b, row, spp);
            }
            Ok(b.into_iter().map(u16::from).collect())
        } else {
            let le = self.file.is_little_endian();
            let mut v: Vec<u16> = bytes
                .chunks_exact(2)
                .map(|c| {
                    if le {
                        u16::from_le_bytes([c[0], c[1]])
                    } else {
                        u16::from_be_bytes([c[0], c[1]])
                    }
                })
                .collect();
            if self.predictor == PREDICTOR_HORIZONTAL {
                codec::undo_predictor_u16(&mut v, row, spp);
            }
            Ok(v)
        }
    }

    fn decode_jpeg_chunk(
        &self,
        raw: &[u8],
        cw: usize,
        ch: usize,
        spp: usize,
    ) -> Result<(Vec<u16>, JpegColour), Problem> {
        let jp = codec::decode_jpeg(raw, self.jpeg_tables.as_deref(), cw, ch)?;
        if jp.width < cw || jp.height < ch {
            return Err(Problem::malformed(format!(
                "JPEG chunk is {}×{}, the chunk is {cw}×{ch}",
                jp.width, jp.height
            )));
        }
        if jp.components != spp {
            return Err(Problem::unsupported(format!(
                "JPEG chunk with {} components in a {spp}-sample image",
                jp.components
            )));
        }
        let colour = match jp.colour {
            c @ (JpegColour::YCbCr | JpegColour::Rgb) if spp >= 3 => c,
            _ => JpegColour::Grey,
        };
        let mut out = Vec::with_capacity(cw * ch * spp);
        for y in 0..ch {
            let start = y * jp.width * spp;
            out.extend(
                jp.data[start..start + cw * spp]
                    .iter()
                    .map(|&b| u16::from(b)),
            );
        }
        Ok((out, colour))
    }
}

pub(crate) use codec::JpegColour;

impl ExternalMask {
    fn open(path: &Path, image: &TiffPixels) -> Result<ExternalMask, Problem> {
        let (tf, ifd) = TiffFile::open(path)?;
        let px = TiffPixels::from_ifd(tf, &ifd, None, None, true)?;
        if (px.width, px.height) != (image.width, image.height) {
            return Err(Problem::malformed(format!(
                "is {}×{} px, the image {}×{}",
                px.width, px.height, image.width, image.height
            )));
        }
        if !matches!(px.photometric, Photometric::MinIsBlack | Photometric::Mask) {
            return Err(Problem::unsupported(format!(
                "a {} mask (grey or 1-bit masks are supported)",
                px.photometric.name()
            )));
        }
        Ok(ExternalMask {
            path: path.to_path_buf(),
            px,
            cache: ChunkCache::new(EXTERNAL_MASK_CACHE_BYTES),
        })
    }

    /// Clears `valid` (a `w`×`h` block at image pixel (`x0`, `y0`)) where the
    /// mask is 0.
    fn apply(
        &self,
        x0: usize,
        y0: usize,
        w: usize,
        h: usize,
        valid: &mut [u8],
    ) -> Result<(), Problem> {
        let (mw, mh) = (self.px.chunk_w as usize, self.px.chunk_h as usize);
        for mr in y0 / mh..=(y0 + h - 1) / mh {
            for mc in x0 / mw..=(x0 + w - 1) / mw {
                let unit = (mr * self.px.across as usize + mc) as u32;
                let chunk = match self.cache.get(unit) {
                    Some(c) => c,
                    None => {
                        let values = self.px.mask_values(unit)?;
                        let (_, _, out_w, out_h) = self.px.unit_size(unit);
                        let c = Arc::new(RgbChunk {
                            width: out_w,
                            height: out_h,
                            rgb: Vec::new(),
                            valid: values,
                        });
                        self.cache.insert(unit, c.clone());
                        c
                    }
                };
                let (cx, cy) = (mc * mw, mr * mh);
                let (xa, xb) = (x0.max(cx), (x0 + w).min(cx + chunk.width));
                let (ya, yb) = (y0.max(cy), (y0 + h).min(cy + chunk.height));
                for y in ya..yb {
                    for x in xa..xb {
                        if chunk.valid[(y - cy) * chunk.width + (x - cx)] == 0 {
                            valid[(y - y0) * w + (x - x0)] = 0;
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// The first directory after the image's that is a full-size transparency mask.
fn find_mask_ifd(tf: &TiffFile, image: &Ifd) -> Result<Option<Ifd>, Problem> {
    let width = tf.unsigned_one(image, tag::IMAGE_WIDTH)?;
    let height = tf.unsigned_one(image, tag::IMAGE_LENGTH)?;
    let mut current = image.clone();
    for _ in 0..MAX_DIRECTORIES {
        let Some(next) = tf.next_ifd(&current)? else {
            return Ok(None);
        };
        let subfile = tf.unsigned_one(&next, tag::NEW_SUBFILE_TYPE)?.unwrap_or(0);
        if subfile & SUBFILE_MASK != 0
            && tf.unsigned_one(&next, tag::IMAGE_WIDTH)? == width
            && tf.unsigned_one(&next, tag::IMAGE_LENGTH)? == height
        {
            return Ok(Some(next));
        }
        current = next;
    }
    Ok(None)
}

/// Whether GDAL's metadata (tag 42112) names samples 0, 1 and 2 red, green and blue.
fn gdal_says_rgb(tf: &TiffFile, ifd: &Ifd) -> Result<bool, Problem> {
    let Some(xml) = tf.ascii_capped(ifd, tag::GDAL_METADATA, MAX_GDAL_METADATA_BYTES)? else {
        return Ok(false);
    };
    let interp = gdal_colour_interpretation(&xml);
    Ok(["Red", "Green", "Blue"]
        .iter()
        .enumerate()
        .all(|(i, c)| interp.iter().any(|(s, v)| *s == i && v == c)))
}

/// The (sample, colour) pairs of GDAL's `<Item name="COLORINTERP" sample="N"
/// role="colorinterp">Red</Item>` entries.
fn gdal_colour_interpretation(xml: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for item in xml.split("<Item ").skip(1) {
        let Some((attrs, rest)) = item.split_once('>') else {
            continue;
        };
        let attr = |name: &str| {
            let key = format!("{name}=\"");
            let at = attrs.find(&key)? + key.len();
            attrs[at..].split('"').next()
        };
        if attr("name") != Some("COLORINTERP") {
            continue;
        }
        let Some(sample) = attr("sample").and_then(|v| v.parse().ok()) else {
            continue;
        };
        if let Some((value, _)) = rest.split_once("</Item>") {
            out.push((sample, value.trim().to_string()));
        }
    }
    out
}

fn read_palette(tf: &TiffFile, ifd: &Ifd, bits: u16) -> Result<Vec<[u8; 3]>, Problem> {
    let map = tf
        .unsigned(ifd, tag::COLOR_MAP)?
        .ok_or_else(|| Problem::malformed("palette image without a ColorMap"))?;
    let n = 1usize << bits;
    if map.len() < 3 * n {
        return Err(Problem::malformed(format!(
            "ColorMap has {} entries, expected {}",
            map.len(),
            3 * n
        )));
    }
    // The TIFF specification stores 16-bit colours, but some writers store 8-bit
    // ones; like GDAL, a table with no value above 255 is read as 8-bit.
    let shift = if map[..3 * n].iter().all(|&v| v <= 255) {
        0
    } else {
        8
    };
    Ok((0..n)
        .map(|i| {
            let c = |k: usize| ((map[k * n + i] >> shift) & 0xFF) as u8;
            [c(0), c(1), c(2)]
        })
        .collect())
}

/// JFIF (full-range BT.601) YCbCr → RGB, as libjpeg does for JPEG-in-TIFF.
pub(crate) fn ycbcr_to_rgb(y: u8, cb: u8, cr: u8) -> [u8; 3] {
    let y = f32::from(y);
    let cb = f32::from(cb) - 128.0;
    let cr = f32::from(cr) - 128.0;
    let c = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    [
        c(y + 1.402 * cr),
        c(y - 0.344_136 * cb - 0.714_136 * cr),
        c(y + 1.772 * cb),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ycbcr_primaries_convert() {
        assert_eq!(ycbcr_to_rgb(128, 128, 128), [128, 128, 128]);
        // Pure red in JFIF YCbCr is (76, 85, 255).
        let r = ycbcr_to_rgb(76, 85, 255);
        assert!(r[0] >= 253 && r[1] <= 2 && r[2] <= 2, "{r:?}");
    }
}
