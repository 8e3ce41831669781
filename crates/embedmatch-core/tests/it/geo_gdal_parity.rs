//! Layouts where a plain reading of the TIFF tags differs from what GDAL shows
//! (fixtures made by `tools/make_geotiff_fixtures.sh`): external masks, sparse
//! files, 8-bit colour tables, GDAL's colour interpretation, RGBA through JPEG.

use crate::geotiff_fixtures::{
    fixture, in_hole, open, source, HOLE_COLS, HOLE_ROWS, JPEG_VS_GDAL_MAX_TOL,
    JPEG_VS_GDAL_MEAN_TOL,
};
use embedmatch_core::geo::raster::VALID;
use embedmatch_core::geo::{OpenOptions, Raster};

/// The all-zero blocks of `sparse_tiled.tif` that GDAL never wrote (cols, rows).
const SPARSE_COLS: std::ops::Range<u32> = 0..32;
const SPARSE_ROWS: std::ops::Range<u32> = 0..16;
/// Alpha through JPEG counts as opaque from this value (the reader's rule).
const JPEG_ALPHA_OPAQUE_FROM: u8 = 16;

/// Pixels whose validity is not `want(x, y)`.
fn mask_mismatches(valid: &image::GrayImage, want: impl Fn(u32, u32) -> bool) -> usize {
    valid
        .enumerate_pixels()
        .filter(|(x, y, v)| (v.0[0] == VALID) != want(*x, *y))
        .count()
}

#[test]
fn an_external_msk_mask_makes_its_zeros_invalid() {
    let r = open("external_mask.tif");
    let got = r.read_all().unwrap();
    assert_eq!(got.rgb, source());
    let masked = got.valid.pixels().filter(|v| v.0[0] != VALID).count();
    assert_eq!(
        masked,
        HOLE_COLS.len() * HOLE_ROWS.len(),
        "pixels masked by external_mask.tif.msk"
    );
    assert_eq!(mask_mismatches(&got.valid, |x, y| !in_hole(x, y)), 0);
    assert!(
        r.description().contains("external mask"),
        "{}",
        r.description()
    );
}

#[test]
fn an_external_mask_of_another_size_is_refused_at_open() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("a.tif");
    std::fs::copy(fixture("external_mask.tif"), &img).unwrap();
    // Any other TIFF as the mask: grey8_lzw is 70×50 too, so use a smaller one.
    std::fs::copy(
        fixture("truncated_header.tif"),
        dir.path().join("a.tif.msk"),
    )
    .unwrap();
    let e = Raster::open(&img, &OpenOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("a.tif.msk") && e.contains("mask"), "{e}");
    assert!(!e.contains('\n'), "{e}");
}

#[test]
fn unwritten_blocks_of_a_sparse_file_read_as_zero_data() {
    let r = open("sparse_tiled.tif");
    let got = r.read_all().unwrap();
    assert_eq!(
        mask_mismatches(&got.valid, |_, _| true),
        0,
        "a sparse file without nodata has no holes"
    );
    let gdal = image::open(fixture("sparse_tiled.gdal.png"))
        .unwrap()
        .to_rgb8();
    assert_eq!(got.rgb, gdal, "pixels as GDAL reads them");
    for (x, y, p) in got.rgb.enumerate_pixels() {
        if SPARSE_COLS.contains(&x) && SPARSE_ROWS.contains(&y) {
            assert_eq!(p.0, [0, 0, 0], "({x}, {y})");
        }
    }
}

#[test]
fn a_colour_table_of_8_bit_values_is_read_as_such() {
    let want = open("palette_deflate.tif").read_all().unwrap().rgb;
    let got = open("palette_8bit_colormap.tif").read_all().unwrap().rgb;
    let black = got.pixels().filter(|p| p.0 == [0, 0, 0]).count();
    assert_eq!(got, want, "{black} of {} pixels black", got.len() / 3);
}

#[test]
fn minisblack_bands_that_gdal_calls_red_green_blue_are_rgb() {
    let r = open("minisblack_rgb.tif");
    assert_eq!(r.read_all().unwrap().rgb, source(), "{}", r.description());
}

#[test]
fn rgba_through_jpeg_decodes_as_gdal_does() {
    let r = open("rgba_jpeg_tiled.tif");
    let got = r
        .read_all()
        .unwrap_or_else(|e| panic!("{}: {e}", r.description()));
    let gdal = image::open(fixture("rgba_jpeg_tiled.gdal.png"))
        .unwrap()
        .to_rgba8();
    let (mut sum, mut max, mut n, mut holes) = (0u64, 0u8, 0u64, 0usize);
    for (x, y, p) in got.rgb.enumerate_pixels() {
        let g = gdal.get_pixel(x, y).0;
        for (a, b) in p.0.iter().zip(&g) {
            let d = a.abs_diff(*b);
            sum += u64::from(d);
            max = max.max(d);
            n += 1;
        }
        // Alpha through JPEG is lossy too (GDAL reads 1 to 8 inside the hole, where
        // it was 0): compared away from the threshold, where decoders may differ.
        let v = got.valid.get_pixel(x, y).0[0] == VALID;
        if g[3].abs_diff(JPEG_ALPHA_OPAQUE_FROM) > JPEG_VS_GDAL_MAX_TOL {
            assert_eq!(
                v,
                g[3] >= JPEG_ALPHA_OPAQUE_FROM,
                "({x}, {y}), GDAL alpha {}",
                g[3]
            );
        }
        holes += usize::from(!v);
    }
    assert_eq!(
        holes,
        HOLE_COLS.len() * HOLE_ROWS.len(),
        "transparent pixels"
    );
    let mean = sum as f64 / n as f64;
    assert!(
        mean < JPEG_VS_GDAL_MEAN_TOL && max <= JPEG_VS_GDAL_MAX_TOL,
        "vs GDAL's decoding: mean {mean:.3}, max {max}"
    );
}
