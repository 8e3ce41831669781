//! A tiled, DEFLATE-compressed RGB GeoTIFF writer that takes the image one band of
//! tile rows at a time, so memory stays bounded by the width of the raster.
//!
//! The `tiff` crate's strip encoder compresses only whole images, so tiles are
//! compressed here (its public DEFLATE algorithm, horizontal predictor) and written
//! through its low-level directory encoder. The file appears under its final name
//! only when complete: it is written to `<name>.partial` and renamed.
//!
//! The reader ([`super::raster`]) reads what this writes; the procedural scenes of
//! `embedmatch-sim` are its caller.

use crate::geom::Point;
use rayon::prelude::*;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use tiff::encoder::compression::{CompressionAlgorithm, Deflate, DeflateLevel};
use tiff::encoder::{TiffEncoder, TiffKind, TiffKindBig, TiffKindStandard};
use tiff::tags::Tag;

/// Tile side in pixels (a multiple of 16, as TIFF requires).
pub const TILE_PX: u32 = 256;
/// Above this many raw bytes the file is written as BigTIFF (classic TIFF offsets
/// are 32-bit; compressed tiles of incompressible data can exceed the raw size a little).
const BIGTIFF_ABOVE_BYTES: u64 = 3_800_000_000;

/// GeoKey ids (GeoTIFF 1.0 §6.2) and values used here.
const GT_MODEL_TYPE_GEO_KEY: u16 = 1024;
const GT_RASTER_TYPE_GEO_KEY: u16 = 1025;
const PROJECTED_CS_TYPE_GEO_KEY: u16 = 3072;
const PROJ_LINEAR_UNITS_GEO_KEY: u16 = 3076;
const MODEL_TYPE_PROJECTED: u16 = 1;
const RASTER_PIXEL_IS_AREA: u16 = 1;
const LINEAR_UNIT_METRE: u16 = 9001;

#[derive(Debug, thiserror::Error)]
pub enum GeoTiffWriteError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: TIFF encoding failed: {source}")]
    Tiff {
        path: PathBuf,
        #[source]
        source: tiff::TiffError,
    },
    #[error("invalid raster: {0}")]
    Invalid(String),
    #[error("rendering band at row {row}: {message}")]
    Render { row: u32, message: String },
}

/// Fills a band of image rows: `(row0, rows, buffer)`; an `Err` aborts the write.
pub type BandFill<'a> = dyn FnMut(u32, u32, &mut [u8]) -> Result<(), String> + 'a;

/// Where the raster lies: a north-up grid of square pixels in a projected CRS.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeoRef {
    /// Map coordinates of the top-left corner of pixel (0, 0).
    pub top_left: Point,
    /// Pixel side in CRS units (metres).
    pub gsd_m: f64,
    /// EPSG code of the projected CRS (e.g. 32634, UTM zone 34N).
    pub epsg: u16,
}

/// Writes a `width × height` RGB GeoTIFF to `path`. `fill(row0, rows, buf)` must
/// fill `buf` (`rows × width × 3` bytes) with image rows `row0 .. row0 + rows`; it is
/// called once per band of [`TILE_PX`] rows, top to bottom.
pub fn write_rgb_geotiff(
    path: &Path,
    width: u32,
    height: u32,
    georef: &GeoRef,
    fill: &mut BandFill<'_>,
) -> Result<(), GeoTiffWriteError> {
    if width == 0 || height == 0 {
        return Err(GeoTiffWriteError::Invalid(format!(
            "size {width}×{height} has no pixels"
        )));
    }
    if !(georef.gsd_m.is_finite() && georef.gsd_m > 0.0 && georef.top_left.is_finite()) {
        return Err(GeoTiffWriteError::Invalid(format!(
            "georeferencing must be finite with a positive pixel size, got {georef:?}"
        )));
    }
    let partial = partial_path(path);
    let io_err = |source| GeoTiffWriteError::Io {
        path: partial.clone(),
        source,
    };
    let file = File::create(&partial).map_err(io_err)?;
    let mut out = BufWriter::new(file);
    let raw = u64::from(width) * u64::from(height) * 3;
    let tiff_err = |source| GeoTiffWriteError::Tiff {
        path: partial.clone(),
        source,
    };
    let result = if raw > BIGTIFF_ABOVE_BYTES {
        TiffEncoder::new_big(&mut out)
            .map_err(tiff_err)
            .and_then(|enc| {
                write_tiles::<_, TiffKindBig>(enc, &partial, width, height, georef, fill)
            })
    } else {
        TiffEncoder::new(&mut out)
            .map_err(tiff_err)
            .and_then(|enc| {
                write_tiles::<_, TiffKindStandard>(enc, &partial, width, height, georef, fill)
            })
    };
    let finished = result.and_then(|()| {
        out.flush().map_err(io_err)?;
        out.get_ref().sync_all().map_err(io_err)
    });
    drop(out);
    match finished {
        Ok(()) => std::fs::rename(&partial, path).map_err(|source| GeoTiffWriteError::Io {
            path: path.to_path_buf(),
            source,
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            Err(e)
        }
    }
}

/// `scene.tif` → `scene.tif.partial`.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

fn write_tiles<W: Write + Seek, K: TiffKind>(
    mut enc: TiffEncoder<W, K>,
    path: &Path,
    width: u32,
    height: u32,
    georef: &GeoRef,
    fill: &mut BandFill<'_>,
) -> Result<(), GeoTiffWriteError> {
    let terr = |source| GeoTiffWriteError::Tiff {
        path: path.to_path_buf(),
        source,
    };
    let tiles_x = width.div_ceil(TILE_PX);
    let tiles_y = height.div_ceil(TILE_PX);
    let mut dir = enc.image_directory().map_err(terr)?;
    let mut offsets: Vec<K::OffsetType> = Vec::with_capacity((tiles_x * tiles_y) as usize);
    let mut counts: Vec<K::OffsetType> = Vec::with_capacity((tiles_x * tiles_y) as usize);
    let w = width as usize;
    let mut band = vec![0u8; w * TILE_PX as usize * 3];
    for ty in 0..tiles_y {
        let row0 = ty * TILE_PX;
        let rows = TILE_PX.min(height - row0);
        let buf = &mut band[..w * rows as usize * 3];
        fill(row0, rows, buf)
            .map_err(|message| GeoTiffWriteError::Render { row: row0, message })?;
        let compressed: Vec<Vec<u8>> = (0..tiles_x)
            .into_par_iter()
            .map(|tx| compress_tile(buf, w, rows as usize, tx as usize))
            .collect::<Result<_, _>>()
            .map_err(|source| GeoTiffWriteError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        for tile in &compressed {
            let off = dir.write_data(tile.as_slice()).map_err(terr)?;
            offsets.push(K::convert_offset(off).map_err(terr)?);
            counts.push(K::convert_offset(tile.len() as u64).map_err(terr)?);
        }
    }
    dir.write_tag(Tag::ImageWidth, width).map_err(terr)?;
    dir.write_tag(Tag::ImageLength, height).map_err(terr)?;
    dir.write_tag(Tag::BitsPerSample, &[8u16, 8, 8][..])
        .map_err(terr)?;
    dir.write_tag(
        Tag::Compression,
        tiff::tags::CompressionMethod::Deflate.to_u16(),
    )
    .map_err(terr)?;
    dir.write_tag(
        Tag::PhotometricInterpretation,
        tiff::tags::PhotometricInterpretation::RGB.to_u16(),
    )
    .map_err(terr)?;
    dir.write_tag(Tag::SamplesPerPixel, 3u16).map_err(terr)?;
    dir.write_tag(Tag::PlanarConfiguration, 1u16)
        .map_err(terr)?;
    dir.write_tag(Tag::Predictor, tiff::tags::Predictor::Horizontal.to_u16())
        .map_err(terr)?;
    dir.write_tag(Tag::SampleFormat, &[1u16, 1, 1][..])
        .map_err(terr)?;
    dir.write_tag(Tag::TileWidth, TILE_PX).map_err(terr)?;
    dir.write_tag(Tag::TileLength, TILE_PX).map_err(terr)?;
    dir.write_tag(Tag::TileOffsets, K::convert_slice(&offsets))
        .map_err(terr)?;
    dir.write_tag(Tag::TileByteCounts, K::convert_slice(&counts))
        .map_err(terr)?;
    dir.write_tag(
        Tag::ModelPixelScaleTag,
        &[georef.gsd_m, georef.gsd_m, 0.0][..],
    )
    .map_err(terr)?;
    dir.write_tag(
        Tag::ModelTiepointTag,
        &[0.0, 0.0, 0.0, georef.top_left.x, georef.top_left.y, 0.0][..],
    )
    .map_err(terr)?;
    let keys: [u16; 20] = [
        1,
        1,
        0,
        4, // directory version, key revision 1.0, 4 keys
        GT_MODEL_TYPE_GEO_KEY,
        0,
        1,
        MODEL_TYPE_PROJECTED,
        GT_RASTER_TYPE_GEO_KEY,
        0,
        1,
        RASTER_PIXEL_IS_AREA,
        PROJECTED_CS_TYPE_GEO_KEY,
        0,
        1,
        georef.epsg,
        PROJ_LINEAR_UNITS_GEO_KEY,
        0,
        1,
        LINEAR_UNIT_METRE,
    ];
    dir.write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
        .map_err(terr)?;
    dir.write_tag(Tag::Software, "embedmatch synth scene")
        .map_err(terr)?;
    dir.finish().map_err(terr)?;
    Ok(())
}

/// One tile of a band: padded to full tile size, horizontally differenced, deflated.
fn compress_tile(band: &[u8], width: usize, rows: usize, tx: usize) -> std::io::Result<Vec<u8>> {
    let t = TILE_PX as usize;
    let mut tile = vec![0u8; t * t * 3];
    let x0 = tx * t;
    let cols = t.min(width - x0);
    for r in 0..rows {
        let src = &band[(r * width + x0) * 3..(r * width + x0 + cols) * 3];
        let dst = &mut tile[r * t * 3..r * t * 3 + cols * 3];
        dst.copy_from_slice(src);
    }
    // Horizontal predictor (TIFF 6.0 §14): each sample minus the same channel of
    // the pixel to its left, right to left so that sources are still original.
    for row in tile.chunks_exact_mut(t * 3) {
        for i in (3..row.len()).rev() {
            row[i] = row[i].wrapping_sub(row[i - 3]);
        }
    }
    let mut out = Vec::with_capacity(tile.len() / 3);
    Deflate::with_level(DeflateLevel::Fast).write_to(&mut out, &tile)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_tiles_decode_to_the_same_pixels_with_geotags() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tif");
        let (w, h) = (300u32, 270u32);
        let px = |x: u32, y: u32| {
            [
                (x % 251) as u8,
                (y % 241) as u8,
                ((x * 7 + y * 3) % 256) as u8,
            ]
        };
        let georef = GeoRef {
            top_left: Point::new(430_000.0, 5_551_000.0),
            gsd_m: 0.25,
            epsg: 32634,
        };
        write_rgb_geotiff(&path, w, h, &georef, &mut |row0, rows, buf| {
            for r in 0..rows {
                for x in 0..w {
                    let i = ((r * w + x) * 3) as usize;
                    buf[i..i + 3].copy_from_slice(&px(x, row0 + r));
                }
            }
            Ok(())
        })
        .unwrap();
        assert!(!partial_path(&path).exists());
        let mut dec = tiff::decoder::Decoder::new(File::open(&path).unwrap()).unwrap();
        assert_eq!(dec.dimensions().unwrap(), (w, h));
        let img = match dec.read_image().unwrap() {
            tiff::decoder::DecodingResult::U8(v) => v,
            _ => panic!("not 8-bit"),
        };
        for (y, x) in [(0, 0), (255, 255), (256, 256), (269, 299), (100, 280)] {
            let i = ((y * w + x) * 3) as usize;
            assert_eq!(&img[i..i + 3], &px(x, y), "pixel ({x}, {y})");
        }
        let scale = dec.get_tag_f64_vec(Tag::ModelPixelScaleTag).unwrap();
        assert_eq!(scale, vec![0.25, 0.25, 0.0]);
        let keys = dec.get_tag_u16_vec(Tag::GeoKeyDirectoryTag).unwrap();
        assert!(keys.chunks(4).any(|k| k == [3072, 0, 1, 32634]));
    }

    #[test]
    fn a_failed_render_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tif");
        let georef = GeoRef {
            top_left: Point::new(0.0, 0.0),
            gsd_m: 1.0,
            epsg: 32634,
        };
        let r = write_rgb_geotiff(&path, 600, 600, &georef, &mut |row0, _, _| {
            if row0 > 0 {
                Err("boom".into())
            } else {
                Ok(())
            }
        });
        assert!(
            matches!(r, Err(GeoTiffWriteError::Render { row: 256, .. })),
            "{r:?}"
        );
        assert!(!path.exists() && !partial_path(&path).exists());
    }
}
