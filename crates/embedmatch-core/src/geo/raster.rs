//! A georeferenced raster opened for windowed reading.
//!
//! GeoTIFFs are read chunk by chunk (strips or tiles) through a bounded LRU cache of
//! decoded chunks, so a raster far larger than memory can be read window by window.
//! PNG and JPEG cannot be read in parts; they are decoded whole, within an explicit
//! byte bound, and need a world file.

use super::cache::ChunkCache;
use super::chunk::RgbChunk;
use super::crs::Crs;
use super::error::RasterError;
/// GDAL's external mask beside a GeoTIFF (`<file>.msk`), which the reader honours
/// when the file has no internal mask; part of the raster's inputs.
pub use super::tiff_pixels::external_mask_path;
use super::tiff_pixels::TiffPixels;
use super::transform::GeoTransform;
use super::world_file::{find_world_file, parse_world_file};
use crate::geom::Point;
use image::{GrayImage, RgbImage};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Default byte budget of the decoded-chunk cache of one raster.
pub const DEFAULT_CACHE_BYTES: usize = 256 << 20;
/// Default bound on a PNG/JPEG decoded whole (they cannot be read by parts).
pub const DEFAULT_MAX_WHOLE_IMAGE_BYTES: u64 = 2 << 30;
/// Largest world file read: six numbers on six lines.
const MAX_WORLD_FILE_BYTES: u64 = 64 << 10;
/// The largest window one `read_window` call returns (pixels).
pub const MAX_WINDOW_PIXELS: u64 = 1 << 28;
/// The decoded chunks one window read holds at a time beyond the cache (bytes, at
/// 4 per pixel): the chunks a window touches are decoded and copied in batches of
/// about this size, so a window over wide strips or 1-row chunks (whose chunks
/// are far wider than the window) holds at most this much, not every chunk it
/// touches. A single chunk larger than this (at most
/// `tiff_pixels::MAX_CHUNK_BYTES`) is a batch of its own.
pub const READ_BATCH_BYTES: usize = 32 << 20;
/// Mask value of a valid pixel in [`RgbWindow::valid`].
pub const VALID: u8 = 255;

/// How to open a raster.
#[derive(Clone, Debug)]
pub struct OpenOptions {
    /// The CRS of the raster's map coordinates. Required for a world-file raster;
    /// for a GeoTIFF it overrides the EPSG code of its GeoKeys.
    pub crs: Option<Crs>,
    /// An explicit world file; otherwise one beside the image is looked for
    /// (used only when the file has no GeoTIFF georeferencing).
    pub world_file: Option<PathBuf>,
    /// Byte budget of the decoded-chunk cache.
    pub cache_bytes: usize,
    /// Bound on the decoded size of an image that must be decoded whole (PNG/JPEG).
    pub max_whole_image_bytes: u64,
    /// The 16-bit sample value shown as 255 (default 65535); e.g. 4095 for 12-bit data.
    pub sample_max_16bit: Option<u16>,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            crs: None,
            world_file: None,
            cache_bytes: DEFAULT_CACHE_BYTES,
            max_whole_image_bytes: DEFAULT_MAX_WHOLE_IMAGE_BYTES,
            sample_max_16bit: None,
        }
    }
}

impl OpenOptions {
    pub fn with_crs(crs: Crs) -> Self {
        Self {
            crs: Some(crs),
            ..Self::default()
        }
    }
}

/// A rectangle of pixels; it may reach outside the raster (those pixels are invalid).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelWindow {
    pub col: i64,
    pub row: i64,
    pub width: u32,
    pub height: u32,
}

impl PixelWindow {
    pub fn new(col: i64, row: i64, width: u32, height: u32) -> Self {
        Self {
            col,
            row,
            width,
            height,
        }
    }
}

/// The pixels of a window: RGB, and a mask that is [`VALID`] where a pixel is data
/// (inside the raster, not nodata, not transparent) and 0 elsewhere.
#[derive(Clone, Debug)]
pub struct RgbWindow {
    pub rgb: RgbImage,
    pub valid: GrayImage,
}

enum Source {
    Tiff(TiffPixels),
    /// A PNG/JPEG, decoded whole on first use into the cache (as chunk 0).
    Whole {
        width: u32,
        height: u32,
        max_bytes: u64,
    },
}

/// An open georeferenced raster.
pub struct Raster {
    path: PathBuf,
    width: u32,
    height: u32,
    transform: GeoTransform,
    crs: Crs,
    nodata: Option<f64>,
    description: String,
    source: Source,
    cache: ChunkCache,
}

impl std::fmt::Debug for Raster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Raster")
            .field("path", &self.path)
            .field("description", &self.description)
            .field("crs", &self.crs)
            .field("transform", &self.transform)
            .finish()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FileKind {
    Tiff,
    Png,
    Jpeg,
}

fn sniff(path: &Path) -> Result<FileKind, RasterError> {
    use std::io::Read;
    let io = |source| RasterError::Io {
        path: path.to_path_buf(),
        source,
    };
    // A raster is read in bounded chunks, so its size needs no cap here; a FIFO
    // or a device is refused before anything blocks on it.
    let (mut f, _) = crate::fsutil::open_regular_capped(path, u64::MAX).map_err(io)?;
    let mut head = [0u8; 8];
    let n = f.read(&mut head).map_err(io)?;
    let h = &head[..n];
    if h.starts_with(b"II*\0")
        || h.starts_with(b"MM\0*")
        || h.starts_with(b"II+\0")
        || h.starts_with(b"MM\0+")
    {
        Ok(FileKind::Tiff)
    } else if h.starts_with(b"\x89PNG") {
        Ok(FileKind::Png)
    } else if h.starts_with(&[0xFF, 0xD8]) {
        Ok(FileKind::Jpeg)
    } else {
        Err(RasterError::Unsupported {
            path: path.to_path_buf(),
            what: "not a TIFF, PNG or JPEG file".into(),
        })
    }
}

impl Raster {
    /// Opens a GeoTIFF, or a TIFF/PNG/JPEG with a world file and a CRS given in
    /// `opts`. A raster with neither is refused.
    pub fn open(path: impl AsRef<Path>, opts: &OpenOptions) -> Result<Raster, RasterError> {
        let path = path.as_ref();
        let kind = sniff(path)?;
        let mut user_defined_crs = false;
        let (source, tags_transform, tags_epsg, nodata, description) = match kind {
            FileKind::Tiff => {
                let (px, geo) =
                    TiffPixels::open(path, opts.sample_max_16bit).map_err(|p| p.at(path))?;
                let d = px.describe();
                user_defined_crs = geo.user_defined_crs;
                (Source::Tiff(px), geo.transform, geo.epsg, geo.nodata, d)
            }
            FileKind::Png | FileKind::Jpeg => {
                let (width, height) = whole_dimensions(path, opts.max_whole_image_bytes)?;
                let d = format!(
                    "{} {width}×{height}",
                    if kind == FileKind::Png { "PNG" } else { "JPEG" },
                );
                let src = Source::Whole {
                    width,
                    height,
                    max_bytes: opts.max_whole_image_bytes,
                };
                (src, None, None, None, d)
            }
        };
        let transform = match tags_transform {
            Some(t) => t,
            None => {
                let wf = opts.world_file.clone().or_else(|| find_world_file(path));
                let Some(wf) = wf else {
                    return Err(RasterError::NoGeoreferencing {
                        path: path.to_path_buf(),
                    });
                };
                let text = crate::fsutil::read_text_capped(&wf, MAX_WORLD_FILE_BYTES).map_err(
                    |source| RasterError::Io {
                        path: wf.clone(),
                        source,
                    },
                )?;
                parse_world_file(&text).map_err(|what| RasterError::WorldFile { path: wf, what })?
            }
        };
        let crs = match (&opts.crs, tags_epsg) {
            (Some(c), _) => c.clone(),
            (None, Some(code)) => Crs::from_epsg(code).map_err(|source| RasterError::Crs {
                path: path.to_path_buf(),
                source,
            })?,
            (None, None) if user_defined_crs => {
                return Err(RasterError::Unsupported {
                    path: path.to_path_buf(),
                    what: "user-defined CRS in the GeoKey directory (no EPSG code); give the \
                           CRS explicitly (e.g. --crs EPSG:2180)"
                        .into(),
                })
            }
            (None, None) => {
                return Err(RasterError::NoCrs {
                    path: path.to_path_buf(),
                })
            }
        };
        let (width, height) = match &source {
            Source::Tiff(px) => (px.width, px.height),
            Source::Whole { width, height, .. } => (*width, *height),
        };
        Ok(Raster {
            path: path.to_path_buf(),
            width,
            height,
            transform,
            crs,
            nodata,
            description,
            source,
            cache: ChunkCache::new(opts.cache_bytes),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Pixel → map coordinates in [`Self::crs`].
    pub fn transform(&self) -> &GeoTransform {
        &self.transform
    }

    pub fn crs(&self) -> &Crs {
        &self.crs
    }

    /// The GDAL_NODATA value, compared with the raw samples (before 16→8-bit scaling);
    /// a pixel whose colour samples all equal it is invalid.
    pub fn nodata(&self) -> Option<f64> {
        self.nodata
    }

    /// The file's layout in words (container, size, photometric, chunking, compression).
    pub fn description(&self) -> &str {
        &self.description
    }

    /// The map positions of the raster's four outer corners (TL, TR, BR, BL).
    pub fn corners(&self) -> [Point; 4] {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let t = &self.transform;
        [
            t.pixel_to_map(0.0, 0.0),
            t.pixel_to_map(w, 0.0),
            t.pixel_to_map(w, h),
            t.pixel_to_map(0.0, h),
        ]
    }

    /// Bytes held by the decoded-chunk cache now.
    pub fn cached_bytes(&self) -> usize {
        self.cache.bytes()
    }

    /// Frees every decoded chunk (for example when a mosaic moves away from this raster).
    pub fn release_cache(&self) {
        self.cache.clear();
    }

    /// The chunk grid: (chunk width, chunk height, chunks across, chunks down).
    fn grid(&self) -> (u32, u32, u32, u32) {
        match &self.source {
            Source::Tiff(px) => (px.chunk_w, px.chunk_h, px.across, px.down),
            Source::Whole { .. } => (self.width, self.height, 1, 1),
        }
    }

    fn unit(&self, u: u32) -> Result<Arc<RgbChunk>, RasterError> {
        if let Some(c) = self.cache.get(u) {
            return Ok(c);
        }
        let c = match &self.source {
            Source::Whole { max_bytes, .. } => decode_whole(&self.path, *max_bytes)?,
            Source::Tiff(px) => px.decode_unit(u).map_err(|p| p.at(&self.path))?,
        };
        let c = Arc::new(c);
        self.cache.insert(u, c.clone());
        Ok(c)
    }

    /// Reads a window of pixels, decoding (in parallel) only the chunks it touches.
    pub fn read_window(&self, win: PixelWindow) -> Result<RgbWindow, RasterError> {
        let (w, h) = (win.width as usize, win.height as usize);
        if u64::from(win.width) * u64::from(win.height) > MAX_WINDOW_PIXELS {
            return Err(RasterError::InvalidWindow {
                path: self.path.clone(),
                what: format!(
                    "{}×{} px is more than {MAX_WINDOW_PIXELS} pixels; read smaller windows",
                    win.width, win.height
                ),
            });
        }
        let mut rgb = vec![0u8; 3 * w * h];
        let mut valid = vec![0u8; w * h];
        let c0 = win.col.max(0);
        let r0 = win.row.max(0);
        let c1 = (win.col + i64::from(win.width)).min(i64::from(self.width));
        let r1 = (win.row + i64::from(win.height)).min(i64::from(self.height));
        if c0 < c1 && r0 < r1 {
            let (cw, ch, across, _) = self.grid();
            let chunk_bytes = 4 * cw as usize * ch as usize;
            let per_batch = (READ_BATCH_BYTES / chunk_bytes.max(1)).max(1);
            let (cw, ch) = (i64::from(cw), i64::from(ch));
            let mut units = Vec::new();
            for ur in r0 / ch..=(r1 - 1) / ch {
                for uc in c0 / cw..=(c1 - 1) / cw {
                    units.push((ur, uc, (ur * i64::from(across) + uc) as u32));
                }
            }
            for batch in units.chunks(per_batch) {
                let chunks: Vec<Arc<RgbChunk>> = batch
                    .par_iter()
                    .map(|&(_, _, u)| self.unit(u))
                    .collect::<Result<_, _>>()?;
                copy_chunks(
                    batch,
                    &chunks,
                    (cw, ch),
                    (c0, r0, c1, r1),
                    win,
                    &mut rgb,
                    &mut valid,
                );
            }
        }
        let bad = |_| RasterError::InvalidWindow {
            path: self.path.clone(),
            what: "buffer size mismatch".into(),
        };
        Ok(RgbWindow {
            rgb: RgbImage::from_raw(win.width, win.height, rgb)
                .ok_or(())
                .map_err(bad)?,
            valid: GrayImage::from_raw(win.width, win.height, valid)
                .ok_or(())
                .map_err(bad)?,
        })
    }

    /// Reads the whole raster (small rasters and tests).
    pub fn read_all(&self) -> Result<RgbWindow, RasterError> {
        self.read_window(PixelWindow::new(0, 0, self.width, self.height))
    }
}

/// Copies the part of each decoded chunk (at unit row, column) that lies in the
/// window's clipped area `(c0, r0, c1, r1)` into its output buffers.
fn copy_chunks(
    units: &[(i64, i64, u32)],
    chunks: &[Arc<RgbChunk>],
    (cw, ch): (i64, i64),
    (c0, r0, c1, r1): (i64, i64, i64, i64),
    win: PixelWindow,
    rgb: &mut [u8],
    valid: &mut [u8],
) {
    let w = win.width as usize;
    for (&(ur, uc, _), chunk) in units.iter().zip(chunks) {
        let (x0, y0) = (uc * cw, ur * ch);
        let xa = c0.max(x0);
        let xb = c1.min(x0 + chunk.width as i64);
        let ya = r0.max(y0);
        let yb = r1.min(y0 + chunk.height as i64);
        if xa >= xb {
            continue;
        }
        let n = (xb - xa) as usize;
        for y in ya..yb {
            let src = (y - y0) as usize * chunk.width + (xa - x0) as usize;
            let dst = (y - win.row) as usize * w + (xa - win.col) as usize;
            rgb[3 * dst..3 * (dst + n)].copy_from_slice(&chunk.rgb[3 * src..3 * (src + n)]);
            for (d, s) in valid[dst..dst + n]
                .iter_mut()
                .zip(&chunk.valid[src..src + n])
            {
                *d = if *s != 0 { VALID } else { 0 };
            }
        }
    }
}

/// The size of a PNG or JPEG from its header, refused if decoding it whole would
/// exceed `max_bytes`.
fn whole_dimensions(path: &Path, max_bytes: u64) -> Result<(u32, u32), RasterError> {
    let (w, h) = image::image_dimensions(path).map_err(|source| RasterError::Decode {
        path: path.to_path_buf(),
        source,
    })?;
    let need = u64::from(w) * u64::from(h) * 4;
    if need > max_bytes {
        return Err(RasterError::TooLarge {
            path: path.to_path_buf(),
            what: format!(
                "{w}×{h} px needs {} MiB decoded whole (limit {} MiB); convert it to a tiled \
                 GeoTIFF, which is read by parts",
                need >> 20,
                max_bytes >> 20
            ),
        });
    }
    Ok((w, h))
}

/// Decodes a PNG or JPEG whole (its size was checked by [`whole_dimensions`]).
fn decode_whole(path: &Path, max_bytes: u64) -> Result<RgbChunk, RasterError> {
    let decode_err = |source: image::ImageError| RasterError::Decode {
        path: path.to_path_buf(),
        source,
    };
    let mut reader = image::ImageReader::open(path)
        .map_err(|source| RasterError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| RasterError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    // The decoders' default 512 MiB allocation limit is replaced by ours, checked above.
    let mut limits = image::Limits::no_limits();
    limits.max_alloc = Some(max_bytes.saturating_mul(2));
    reader.limits(limits);
    let img = reader.decode().map_err(decode_err)?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    if img.color().has_alpha() {
        let rgba = img.to_rgba8().into_raw();
        let mut rgb = Vec::with_capacity(3 * width * height);
        let mut valid = Vec::with_capacity(width * height);
        for p in rgba.chunks_exact(4) {
            rgb.extend_from_slice(&p[..3]);
            valid.push(u8::from(p[3] != 0));
        }
        Ok(RgbChunk {
            width,
            height,
            rgb,
            valid,
        })
    } else {
        Ok(RgbChunk {
            width,
            height,
            rgb: img.to_rgb8().into_raw(),
            valid: vec![1; width * height],
        })
    }
}
