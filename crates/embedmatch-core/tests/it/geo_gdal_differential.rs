//! GDAL as the reference: one picture written by `gdal_translate` in each common
//! creation-option variant (compression, predictor, tiles or strips, 1-row strips,
//! band interleave, bit depth, byte order, BigTIFF, COG with overviews, palettes,
//! alpha, internal and external masks, nodata, sparse blocks) is decoded by our
//! reader and by GDAL (`gdal_translate -of ENVI`, and `-b mask,1` for its
//! validity), and the two compared: exactly for lossless codecs, within the
//! difference between two JPEG or WebP decoders otherwise.

use embedmatch_core::geo::raster::VALID;
use embedmatch_core::geo::{OpenOptions, Raster};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Not multiples of the 16/32 px blocks below, so edge blocks are padded.
const W: usize = 131;
const H: usize = 97;
/// The black, transparent corner (x < 40, y < 20): it covers whole 16 px blocks,
/// so SPARSE_OK leaves them unwritten.
const HOLE_W: usize = 40;
const HOLE_H: usize = 20;
/// Our JPEG/WebP decoding against libjpeg's/libwebp's of the same file: mean and
/// worst channel difference.
const LOSSY_MEAN_TOL: f64 = 1.0;
const LOSSY_MAX_TOL: u8 = 12;
/// The reader's threshold for alpha through JPEG (opaque from 16).
const JPEG_ALPHA_OPAQUE_FROM: u8 = 16;

fn gdal(tool: &str, args: &[&str]) {
    let o = Command::new(tool)
        .args(args)
        .env("GDAL_PAM_ENABLED", "NO")
        .output()
        .unwrap_or_else(|e| panic!("{tool}: {e}"));
    assert!(
        o.status.success(),
        "{tool} {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The picture: smooth ramps with a mild texture (kind to JPEG, but not flat),
/// no channel 0 outside the hole (so a nodata of 0 masks only the hole), and an
/// alpha band that is 0 in the hole. Written as RGBA (alpha marked) and RGB.
fn make_sources(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let mut bands = vec![vec![0u8; W * H]; 4];
    for y in 0..H {
        for x in 0..W {
            let i = y * W + x;
            if x < HOLE_W && y < HOLE_H {
                continue; // black and transparent
            }
            let t = ((x * 7 + y * 13) % 17) as f64;
            let r = 20.0 + 1.5 * x as f64 + t;
            let g = 30.0 + 2.0 * y as f64 + 0.5 * t;
            let b = 128.0 + 60.0 * (x as f64 / 9.0).sin() * (y as f64 / 7.0).cos();
            bands[0][i] = r.min(250.0) as u8;
            bands[1][i] = g.min(250.0) as u8;
            bands[2][i] = b as u8;
            bands[3][i] = 255;
        }
    }
    let raw = dir.join("src.raw");
    std::fs::write(&raw, bands.concat()).unwrap();
    std::fs::write(
        dir.join("src.hdr"),
        format!(
            "ENVI\nsamples = {W}\nlines = {H}\nbands = 4\nheader offset = 0\n\
             file type = ENVI Standard\ndata type = 1\ninterleave = bsq\nbyte order = 0\n"
        ),
    )
    .unwrap();
    let rgba = dir.join("rgba.tif");
    let ullr = ["430000", "5546000", "430065.5", "5545951.5"];
    let mut args = vec!["-q", "-a_srs", "EPSG:32634", "-a_ullr"];
    args.extend(ullr);
    args.extend(["-colorinterp", "red,green,blue,alpha", s(&raw), s(&rgba)]);
    gdal("gdal_translate", &args);
    let rgb = dir.join("rgb.tif");
    gdal(
        "gdal_translate",
        &["-q", "-b", "1", "-b", "2", "-b", "3", s(&rgba), s(&rgb)],
    );
    // A palette image: band 1 through a 256-entry table.
    let entries: String = (0..256)
        .map(|i| {
            format!(
                "<Entry c1=\"{}\" c2=\"{}\" c3=\"{}\" c4=\"255\"/>",
                i,
                255 - i,
                (i * 7) % 256
            )
        })
        .collect();
    let vrt = dir.join("palette.vrt");
    std::fs::write(
        &vrt,
        format!(
            "<VRTDataset rasterXSize=\"{W}\" rasterYSize=\"{H}\"><SRS>EPSG:32634</SRS>\
             <GeoTransform>430000, 0.5, 0, 5546000, 0, -0.5</GeoTransform>\
             <VRTRasterBand dataType=\"Byte\" band=\"1\"><ColorInterp>Palette</ColorInterp>\
             <ColorTable>{entries}</ColorTable><SimpleSource><SourceFilename \
             relativeToVRT=\"0\">{}</SourceFilename><SourceBand>1</SourceBand></SimpleSource>\
             </VRTRasterBand></VRTDataset>",
            s(&rgb)
        ),
    )
    .unwrap();
    (rgb, rgba, vrt)
}

#[derive(Clone, Copy, PartialEq)]
enum Src {
    Rgb,
    Rgba,
    Palette,
}

#[derive(Clone, Copy, PartialEq)]
enum Codec {
    Lossless,
    /// JPEG or WebP: within the decoders' difference.
    Lossy,
    /// JPEG with alpha: lossy, and the alpha compared away from the threshold.
    LossyAlpha,
}

struct Variant {
    name: &'static str,
    src: Src,
    codec: Codec,
    args: &'static [&'static str],
}

const fn v(name: &'static str, src: Src, codec: Codec, args: &'static [&'static str]) -> Variant {
    Variant {
        name,
        src,
        codec,
        args,
    }
}

use Codec::{Lossless, Lossy, LossyAlpha};
use Src::{Palette, Rgb, Rgba};

const TILED: &str = "TILED=YES";
#[rustfmt::skip]
const VARIANTS: &[Variant] = &[
    v("strip_none", Rgb, Lossless, &["-co", "COMPRESS=NONE", "-co", "INTERLEAVE=PIXEL"]),
    v("tiled_none", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16"]),
    v("strip_deflate", Rgb, Lossless, &["-co", "COMPRESS=DEFLATE"]),
    v("strip_deflate_pred2", Rgb, Lossless, &["-co", "COMPRESS=DEFLATE", "-co", "PREDICTOR=2", "-co", "BLOCKYSIZE=16"]),
    v("tiled_deflate", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=32", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=DEFLATE"]),
    v("strip_lzw", Rgb, Lossless, &["-co", "COMPRESS=LZW", "-co", "BLOCKYSIZE=7"]),
    v("tiled_lzw_pred2", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=LZW", "-co", "PREDICTOR=2"]),
    v("strip_packbits", Rgb, Lossless, &["-co", "COMPRESS=PACKBITS"]),
    v("tiled_packbits", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=PACKBITS"]),
    v("strip_zstd", Rgb, Lossless, &["-co", "COMPRESS=ZSTD"]),
    v("tiled_zstd_pred2", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=ZSTD", "-co", "PREDICTOR=2"]),
    v("strip_lzma", Rgb, Lossless, &["-co", "COMPRESS=LZMA"]),
    v("tiled_lzma_pred2", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=LZMA", "-co", "PREDICTOR=2"]),
    v("tiled_webp_lossless", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=32", "-co", "BLOCKYSIZE=32", "-co", "COMPRESS=WEBP", "-co", "WEBP_LOSSLESS=TRUE"]),
    v("strip_webp_lossless", Rgb, Lossless, &["-co", "COMPRESS=WEBP", "-co", "WEBP_LOSSLESS=TRUE", "-co", "BLOCKYSIZE=32"]),
    v("tiled_webp_lossy", Rgb, Lossy, &["-co", TILED, "-co", "BLOCKXSIZE=32", "-co", "BLOCKYSIZE=32", "-co", "COMPRESS=WEBP", "-co", "WEBP_LEVEL=90"]),
    v("tiled_jpeg_ycbcr", Rgb, Lossy, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=JPEG", "-co", "PHOTOMETRIC=YCBCR", "-co", "JPEG_QUALITY=90"]),
    v("strip_jpeg_ycbcr", Rgb, Lossy, &["-co", "COMPRESS=JPEG", "-co", "PHOTOMETRIC=YCBCR", "-co", "BLOCKYSIZE=16", "-co", "JPEG_QUALITY=90"]),
    v("tiled_jpeg_rgb", Rgb, Lossy, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=JPEG", "-co", "JPEG_QUALITY=90"]),
    v("strip_1row_deflate", Rgb, Lossless, &["-co", "COMPRESS=DEFLATE", "-co", "BLOCKYSIZE=1"]),
    v("strip_band_lzw", Rgb, Lossless, &["-co", "COMPRESS=LZW", "-co", "INTERLEAVE=BAND", "-co", "BLOCKYSIZE=16"]),
    v("tiled_band_zstd_pred2", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=ZSTD", "-co", "PREDICTOR=2", "-co", "INTERLEAVE=BAND"]),
    v("tiled_band_jpeg", Rgb, Lossy, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=JPEG", "-co", "INTERLEAVE=BAND", "-co", "JPEG_QUALITY=90"]),
    v("bigtiff_tiled_deflate", Rgb, Lossless, &["-co", "BIGTIFF=YES", "-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=DEFLATE"]),
    v("bigendian_tiled_lzw_pred2", Rgb, Lossless, &["-co", "ENDIANNESS=BIG", "-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=LZW", "-co", "PREDICTOR=2"]),
    v("rgb16_deflate_pred2", Rgb, Lossless, &["-ot", "UInt16", "-scale", "0", "255", "0", "65535", "-co", "COMPRESS=DEFLATE", "-co", "PREDICTOR=2"]),
    v("rgb16_bigendian_band_tiled", Rgb, Lossless, &["-ot", "UInt16", "-scale", "0", "255", "0", "65535", "-co", "ENDIANNESS=BIG", "-co", "INTERLEAVE=BAND", "-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=ZSTD"]),
    v("grey8_lzw", Rgb, Lossless, &["-b", "1", "-co", "COMPRESS=LZW"]),
    v("grey16_tiled_lzma", Rgb, Lossless, &["-b", "2", "-ot", "UInt16", "-scale", "0", "255", "0", "65535", "-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=LZMA"]),
    v("minisblack_rgb", Rgb, Lossless, &["-co", "PHOTOMETRIC=MINISBLACK", "-co", "COMPRESS=DEFLATE"]),
    v("cog_deflate", Rgb, Lossless, &["-of", "COG", "-co", "COMPRESS=DEFLATE", "-co", "BLOCKSIZE=32", "-co", "OVERVIEWS=AUTO"]),
    v("cog_jpeg", Rgb, Lossy, &["-of", "COG", "-co", "COMPRESS=JPEG", "-co", "BLOCKSIZE=32", "-co", "QUALITY=90"]),
    v("cog_webp", Rgb, Lossy, &["-of", "COG", "-co", "COMPRESS=WEBP", "-co", "BLOCKSIZE=32", "-co", "QUALITY=90"]),
    v("sparse_tiled", Rgb, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "SPARSE_OK=TRUE", "-co", "COMPRESS=DEFLATE"]),
    v("nodata_deflate", Rgb, Lossless, &["-a_nodata", "0", "-co", "COMPRESS=DEFLATE"]),
    v("sparse_nodata", Rgb, Lossless, &["-a_nodata", "0", "-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "SPARSE_OK=TRUE"]),
    v("palette_deflate", Palette, Lossless, &["-co", "COMPRESS=DEFLATE"]),
    v("palette_tiled_lzw", Palette, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=LZW"]),
    v("rgba_strip_deflate", Rgba, Lossless, &["-co", "COMPRESS=DEFLATE"]),
    v("rgba_tiled_band_lzw", Rgba, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "INTERLEAVE=BAND", "-co", "COMPRESS=LZW"]),
    v("rgba_webp_lossless", Rgba, Lossless, &["-co", TILED, "-co", "BLOCKXSIZE=32", "-co", "BLOCKYSIZE=32", "-co", "COMPRESS=WEBP", "-co", "WEBP_LOSSLESS=TRUE"]),
    v("rgba_webp_lossy", Rgba, Lossy, &["-co", TILED, "-co", "BLOCKXSIZE=32", "-co", "BLOCKYSIZE=32", "-co", "COMPRESS=WEBP", "-co", "WEBP_LEVEL=90"]),
    v("grey_alpha_deflate", Rgba, Lossless, &["-b", "1", "-b", "4", "-co", "COMPRESS=DEFLATE"]),
    v("rgba_jpeg", Rgba, LossyAlpha, &["-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=JPEG", "-co", "JPEG_QUALITY=90"]),
    v("internal_mask_deflate", Rgba, Lossless, &["--config", "GDAL_TIFF_INTERNAL_MASK", "YES", "-b", "1", "-b", "2", "-b", "3", "-mask", "4", "-co", "COMPRESS=DEFLATE", "-co", "BLOCKYSIZE=16"]),
    v("internal_mask_jpeg_ycbcr", Rgba, Lossy, &["--config", "GDAL_TIFF_INTERNAL_MASK", "YES", "-b", "1", "-b", "2", "-b", "3", "-mask", "4", "-co", TILED, "-co", "BLOCKXSIZE=16", "-co", "BLOCKYSIZE=16", "-co", "COMPRESS=JPEG", "-co", "PHOTOMETRIC=YCBCR", "-co", "JPEG_QUALITY=90"]),
    v("external_mask_lzw", Rgba, Lossless, &["--config", "GDAL_TIFF_INTERNAL_MASK", "NO", "-b", "1", "-b", "2", "-b", "3", "-mask", "4", "-co", "COMPRESS=LZW"]),
];

/// A raw band-sequential 8-bit file GDAL wrote: `bands` planes of W×H.
fn read_bsq(path: &Path, bands: usize) -> Vec<Vec<u8>> {
    let raw = std::fs::read(path).unwrap();
    assert_eq!(raw.len(), W * H * bands, "{}", path.display());
    raw.chunks_exact(W * H).map(<[u8]>::to_vec).collect()
}

/// What GDAL shows: RGB per pixel (grey replicated, palettes expanded, 16-bit
/// scaled to 8) and its mask band (0 = masked).
fn gdal_reading(
    file: &Path,
    dir: &Path,
    bands: usize,
    palette: bool,
    sixteen: bool,
) -> (Vec<[u8; 3]>, Vec<u8>) {
    let rgb_raw = dir.join("ref.raw");
    // Band-sequential whatever the source's interleave (gdal_translate would
    // carry a pixel-interleaved source's layout over).
    let mut args = vec!["-q", "-of", "ENVI", "-co", "INTERLEAVE=BSQ"];
    if palette {
        args.extend(["-expand", "rgb"]);
    }
    if sixteen {
        args.extend(["-ot", "Byte", "-scale", "0", "65535", "0", "255"]);
    }
    let colour: &[&str] = match bands {
        1 => &["-b", "1"],
        _ => &["-b", "1", "-b", "2", "-b", "3"],
    };
    if !palette {
        args.extend(colour);
    }
    args.extend([s(file), s(&rgb_raw)]);
    gdal("gdal_translate", &args);
    let planes = read_bsq(&rgb_raw, if bands == 1 && !palette { 1 } else { 3 });
    let rgb = (0..W * H)
        .map(|i| {
            let c = |k: usize| planes[k.min(planes.len() - 1)][i];
            [c(0), c(1), c(2)]
        })
        .collect();
    let mask_raw = dir.join("mask.raw");
    gdal(
        "gdal_translate",
        &["-q", "-of", "ENVI", "-b", "mask,1", s(file), s(&mask_raw)],
    );
    let mask = read_bsq(&mask_raw, 1).remove(0);
    (rgb, mask)
}

#[test]
#[cfg_attr(
    not(has_gdal),
    ignore = "needs gdal_translate (gdal-bin; tools/setup-gdal.sh)"
)]
fn every_gdal_layout_decodes_as_gdal_decodes_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (rgb, rgba, palette) = make_sources(dir);
    let mut failures = Vec::new();
    for var in VARIANTS {
        let src = match var.src {
            Rgb => &rgb,
            Rgba => &rgba,
            Palette => &palette,
        };
        let file = dir.join(format!("{}.tif", var.name));
        let mut args = vec!["-q"];
        if !var.args.contains(&"-of") {
            args.extend(["-of", "GTiff"]);
        }
        args.extend(var.args);
        args.extend([s(src), s(&file)]);
        gdal("gdal_translate", &args);
        let grey = var.args.windows(2).filter(|w| w[0] == "-b").count() <= 2
            && var.args.contains(&"-b")
            && !var.args.contains(&"-mask");
        let sixteen = var.args.contains(&"UInt16");
        let (want_rgb, want_mask) = gdal_reading(
            &file,
            dir,
            if grey { 1 } else { 3 },
            var.src == Palette,
            sixteen,
        );
        let r = match Raster::open(&file, &OpenOptions::default()) {
            Ok(r) => r,
            Err(e) => {
                failures.push(format!("{}: {e}", var.name));
                continue;
            }
        };
        let got = match r.read_all() {
            Ok(g) => g,
            Err(e) => {
                failures.push(format!("{}: {e}", var.name));
                continue;
            }
        };
        let (mut sum, mut max, mut mask_off) = (0u64, 0u8, 0usize);
        for (i, want) in want_rgb.iter().enumerate() {
            let (x, y) = ((i % W) as u32, (i / W) as u32);
            let p = got.rgb.get_pixel(x, y).0;
            for (a, b) in p.iter().zip(want) {
                let d = a.abs_diff(*b);
                sum += u64::from(d);
                max = max.max(d);
            }
            let ours = got.valid.get_pixel(x, y).0[0] == VALID;
            let m = want_mask[i];
            let theirs = match var.codec {
                LossyAlpha if m.abs_diff(JPEG_ALPHA_OPAQUE_FROM) <= LOSSY_MAX_TOL => ours,
                LossyAlpha => m >= JPEG_ALPHA_OPAQUE_FROM,
                _ => m != 0,
            };
            mask_off += usize::from(ours != theirs);
        }
        let mean = sum as f64 / (3 * W * H) as f64;
        let pixels_ok = match var.codec {
            Lossless => max == 0,
            Lossy | LossyAlpha => mean < LOSSY_MEAN_TOL && max <= LOSSY_MAX_TOL,
        };
        println!(
            "{:28} {:60} mean {mean:.3} max {max:3} mask mismatches {mask_off}",
            var.name,
            r.description()
        );
        if !pixels_ok || mask_off != 0 {
            failures.push(format!(
                "{} ({}): pixels mean {mean:.3} max {max}, {mask_off} mask mismatches",
                var.name,
                r.description()
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} variants differ from GDAL:\n{}",
        failures.len(),
        VARIANTS.len(),
        failures.join("\n")
    );
}

#[test]
#[cfg_attr(
    not(has_gdal),
    ignore = "needs gdal_translate (gdal-bin; tools/setup-gdal.sh)"
)]
fn compressions_still_unsupported_are_refused_at_open_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (rgb, _, _) = make_sources(dir);
    for compress in ["LERC", "LERC_DEFLATE", "LERC_ZSTD"] {
        let file = dir.join(format!("{compress}.tif"));
        let co = format!("COMPRESS={compress}");
        gdal("gdal_translate", &["-q", "-co", &co, s(&rgb), s(&file)]);
        let e = Raster::open(&file, &OpenOptions::default())
            .map(|r| r.description().to_string())
            .expect_err(compress)
            .to_string();
        assert!(
            e.contains("unsupported: LERC compression") && !e.contains('\n'),
            "{compress}: {e}"
        );
    }
}
