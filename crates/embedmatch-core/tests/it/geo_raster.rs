//! GeoTIFF and world-file fixtures (made by `tools/make_geotiff_fixtures.sh` with
//! GDAL, committed): every layout decodes to the source pixels, georeferencing and
//! EPSG codes are read as GDAL wrote them, and bad files give clear errors.

use crate::geotiff_fixtures::{
    fixture, in_hole, open, source, JPEG_VS_GDAL_MAX_TOL, JPEG_VS_GDAL_MEAN_TOL,
};
use embedmatch_core::geo::raster::VALID;
use embedmatch_core::geo::{Crs, OpenOptions, PixelWindow, Raster, RasterError};

const W: u32 = 70;
const H: u32 = 50;
/// JPEG at quality 90 against the original: mean channel error. (The worst error is
/// large at the black rectangle's edges, where chroma is subsampled, so only the
/// comparison with libjpeg's decoding bounds it.)
const JPEG_MEAN_TOL: f64 = 3.0;

/// (mean, max) absolute channel difference.
fn diff(a: &image::RgbImage, b: &image::RgbImage) -> (f64, u8) {
    assert_eq!(a.dimensions(), b.dimensions());
    let mut sum = 0u64;
    let mut max = 0u8;
    for (p, q) in a.as_raw().iter().zip(b.as_raw()) {
        let d = p.abs_diff(*q);
        sum += u64::from(d);
        max = max.max(d);
    }
    (sum as f64 / a.as_raw().len() as f64, max)
}

const LOSSLESS_RGB: &[&str] = &[
    "strip_none.tif",
    "strip_deflate.tif",
    "strip_lzw.tif",
    "strip_packbits.tif",
    "strip_zstd.tif",
    "strip_planar_deflate.tif",
    "tiled_none.tif",
    "tiled_deflate.tif",
    "tiled_lzw_pred.tif",
    "tiled_zstd.tif",
    "tiled_planar_lzw.tif",
    "tiled_planar_zstd.tif",
    "bigtiff_tiled_deflate.tif",
    "bigtiff_strip_none.tif",
    "bigendian_tiled_lzw.tif",
    "rgb16_deflate.tif",
    "rgb16_bigendian_planar_tiled.tif",
    "pixel_is_point.tif",
    "strip_lzma.tif",
    "tiled_lzma_pred.tif",
    "tiled_webp_lossless.tif",
];

#[test]
fn lossless_layouts_decode_to_the_source_pixels() {
    let want = source();
    for name in LOSSLESS_RGB {
        let r = open(name);
        assert_eq!((r.width(), r.height()), (W, H), "{name}");
        let got = r.read_all().unwrap();
        assert_eq!(got.rgb, want, "{name} ({}) pixels differ", r.description());
        assert!(got.valid.pixels().all(|p| p.0[0] == VALID), "{name}");
        println!("{name}: {}", r.description());
    }
}

#[test]
fn jpeg_layouts_decode_within_jpeg_tolerance() {
    let want = source();
    for name in [
        "jpeg_ycbcr_tiled",
        "jpeg_ycbcr_strip",
        "jpeg_rgb_tiled",
        "bigtiff_jpeg_ycbcr",
    ] {
        let r = open(&format!("{name}.tif"));
        let got = r.read_all().unwrap().rgb;
        let (mean, max) = diff(&got, &want);
        assert!(
            mean < JPEG_MEAN_TOL,
            "{name} vs source: mean {mean:.2}, max {max}"
        );
        let gdal = image::open(fixture(&format!("{name}.gdal.png")))
            .unwrap()
            .to_rgb8();
        let (gmean, gmax) = diff(&got, &gdal);
        assert!(
            gmean < JPEG_VS_GDAL_MEAN_TOL && gmax <= JPEG_VS_GDAL_MAX_TOL,
            "{name} vs GDAL's decoding: mean {gmean:.2}, max {gmax}"
        );
        println!(
            "{name}: {} — vs source mean {mean:.2} max {max}; vs GDAL mean {gmean:.3} max {gmax}",
            r.description()
        );
    }
}

#[test]
fn grey_images_replicate_the_band() {
    let want = source();
    for name in ["grey8_lzw.tif", "grey16_tiled_zstd.tif"] {
        let got = open(name).read_all().unwrap().rgb;
        for (x, y, p) in got.enumerate_pixels() {
            let r = want.get_pixel(x, y).0[0];
            assert_eq!(p.0, [r, r, r], "{name} at ({x}, {y})");
        }
    }
}

#[test]
fn palette_image_maps_through_its_colour_table() {
    let want = source();
    let got = open("palette_deflate.tif").read_all().unwrap().rgb;
    for (x, y, p) in got.enumerate_pixels() {
        let i = want.get_pixel(x, y).0[0];
        assert_eq!(
            p.0,
            [i, 255 - i, ((u32::from(i) * 7) % 256) as u8],
            "({x}, {y})"
        );
    }
}

#[test]
fn alpha_and_nodata_become_invalid_pixels() {
    let want = source();
    for name in [
        "rgba_deflate.tif",
        "rgba_tiled_planar.tif",
        "nodata_deflate.tif",
    ] {
        let r = open(name);
        let got = r.read_all().unwrap();
        assert_eq!(got.rgb, want, "{name}");
        for (x, y, v) in got.valid.enumerate_pixels() {
            let expect = if in_hole(x, y) { 0 } else { VALID };
            assert_eq!(v.0[0], expect, "{name} mask at ({x}, {y})");
        }
    }
    assert_eq!(open("nodata_deflate.tif").nodata(), Some(0.0));
}

#[test]
fn gdal_internal_masks_become_invalid_pixels() {
    let want = source();
    for name in ["strip_internal_mask.tif", "jpeg_ycbcr_internal_mask.tif"] {
        let r = open(name);
        let got = r.read_all().unwrap();
        let (mean, _) = diff(&got.rgb, &want);
        let lossless = !name.starts_with("jpeg");
        assert!(
            if lossless {
                mean == 0.0
            } else {
                mean < JPEG_MEAN_TOL
            },
            "{name}: {mean}"
        );
        for (x, y, v) in got.valid.enumerate_pixels() {
            let expect = if in_hole(x, y) { 0 } else { VALID };
            assert_eq!(v.0[0], expect, "{name} mask at ({x}, {y})");
        }
    }
}

#[test]
fn windows_straddling_the_edge_are_invalid_outside() {
    let want = source();
    for name in ["tiled_deflate.tif", "strip_lzw.tif", "tiled_planar_lzw.tif"] {
        let r = open(name);
        let win = r.read_window(PixelWindow::new(60, -3, 20, 10)).unwrap();
        for (x, y, v) in win.valid.enumerate_pixels() {
            let (sx, sy) = (60 + i64::from(x), -3 + i64::from(y));
            let inside = (0..i64::from(W)).contains(&sx) && (0..i64::from(H)).contains(&sy);
            assert_eq!(v.0[0] == VALID, inside, "{name} ({sx}, {sy})");
            if inside {
                assert_eq!(
                    win.rgb.get_pixel(x, y),
                    want.get_pixel(sx as u32, sy as u32),
                    "{name}"
                );
            }
        }
        let far = r.read_window(PixelWindow::new(-100, -100, 5, 5)).unwrap();
        assert!(far.valid.pixels().all(|p| p.0[0] == 0));
    }
}

#[test]
fn chunk_cache_stays_within_its_budget() {
    let opts = OpenOptions {
        cache_bytes: 4 * 16 * 16 * 4,
        ..OpenOptions::default()
    };
    let r = Raster::open(fixture("tiled_deflate.tif"), &opts).unwrap();
    let want = source();
    for row in (0..H).step_by(8) {
        for col in (0..W).step_by(8) {
            let win = r
                .read_window(PixelWindow::new(i64::from(col), i64::from(row), 8, 8))
                .unwrap();
            for (x, y, p) in win.rgb.enumerate_pixels() {
                let (sx, sy) = (col + x, row + y);
                if sx < W && sy < H {
                    assert_eq!(p, want.get_pixel(sx, sy));
                }
            }
            assert!(r.cached_bytes() <= opts.cache_bytes, "{}", r.cached_bytes());
        }
    }
}

#[test]
fn georeferencing_and_epsg_are_read() {
    let near = |a: f64, b: f64| (a - b).abs() < 1e-6;
    for (name, epsg, x0, y0, px) in [
        ("strip_none.tif", 32634, 430000.0, 5546000.0, 0.5),
        ("bigtiff_tiled_deflate.tif", 32634, 430000.0, 5546000.0, 0.5),
        ("pixel_is_point.tif", 32634, 430000.0, 5546000.0, 0.5),
        ("epsg2180.tif", 2180, 566000.0, 244000.0, 0.5),
        ("epsg3035.tif", 3035, 5000000.0, 3000000.0, 0.5),
        ("epsg32734.tif", 32734, 260000.0, 6240000.0, 0.5),
        ("epsg4326.tif", 4326, 22.46, 60.404, 0.0007 / 70.0),
    ] {
        let r = open(name);
        assert_eq!(r.crs().epsg(), epsg, "{name}");
        let t = r.transform();
        let tl = t.pixel_to_map(0.0, 0.0);
        assert!(near(tl.x, x0) && near(tl.y, y0), "{name}: top-left {tl:?}");
        assert!(t.is_north_up(), "{name}");
        let (sx, _) = t.pixel_size();
        assert!((sx - px).abs() < 1e-9, "{name}: pixel {sx}");
    }
    let r = open("model_transformation.tif");
    let c = r.transform().coeffs;
    let want = [430000.0, 0.5, 0.1, 5546000.0, 0.05, -0.5];
    for (a, b) in c.iter().zip(want) {
        assert!(near(*a, b), "ModelTransformation {c:?}");
    }
}

#[test]
fn world_files_georeference_png_jpeg_and_plain_tiff() {
    let crs = Crs::from_epsg(32634).unwrap();
    let opts = OpenOptions::with_crs(crs);
    let want = source();
    for name in [
        "worldfile.png",
        "worldfile.jpg",
        "worldfile_plain.tif",
        "worldfile_rgba.png",
    ] {
        let r = Raster::open(fixture(name), &opts).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(r.crs().epsg(), 32634);
        let tl = r.transform().pixel_to_map(0.0, 0.0);
        assert!(
            (tl.x - 430000.0).abs() < 1e-6 && (tl.y - 5546000.0).abs() < 1e-6,
            "{name}: {tl:?}"
        );
        let got = r.read_all().unwrap();
        let (mean, max) = diff(&got.rgb, &want);
        if name.ends_with(".jpg") {
            assert!(mean < JPEG_MEAN_TOL, "{name}: mean {mean}, max {max}");
        } else {
            assert_eq!(max, 0, "{name}");
        }
        let holes = got.valid.pixels().filter(|p| p.0[0] == 0).count();
        let want_holes = if name == "worldfile_rgba.png" { 50 } else { 0 };
        assert_eq!(holes, want_holes, "{name}");
    }
    // Without a CRS, a world-file raster is refused with a message naming the file.
    let e = Raster::open(fixture("worldfile.png"), &OpenOptions::default()).unwrap_err();
    assert!(matches!(e, RasterError::NoCrs { .. }), "{e}");
    assert!(
        e.to_string().contains("worldfile.png") && e.to_string().contains("--crs"),
        "{e}"
    );
}

#[test]
fn an_explicit_world_file_is_used() {
    let opts = OpenOptions {
        crs: Some(Crs::from_epsg(32634).unwrap()),
        world_file: Some(fixture("worldfile.pgw")),
        ..OpenOptions::default()
    };
    let r = Raster::open(fixture("no_georef.tif"), &opts).unwrap();
    let tl = r.transform().pixel_to_map(0.0, 0.0);
    assert!((tl.x - 430000.0).abs() < 1e-6);
}

#[test]
fn a_given_crs_overrides_or_completes_the_file() {
    let opts = OpenOptions::with_crs(Crs::from_epsg(2180).unwrap());
    let r = Raster::open(fixture("unsupported_user_crs.tif"), &opts).unwrap();
    assert_eq!(r.crs().epsg(), 2180);
    let r = Raster::open(fixture("strip_none.tif"), &opts).unwrap();
    assert_eq!(r.crs().epsg(), 2180);
}

fn open_err(name: &str) -> RasterError {
    match Raster::open(fixture(name), &OpenOptions::default()) {
        Ok(r) => match r.read_all() {
            Ok(_) => panic!("{name} opened and decoded, expected an error"),
            Err(e) => e,
        },
        Err(e) => e,
    }
}

/// EPSG:27700 (British National Grid) is not built in; the registry knows it.
#[test]
fn a_crs_outside_the_built_in_list_opens_through_the_registry() {
    let r = open("unsupported_epsg27700.tif");
    let crs = r.crs();
    assert_eq!(crs.epsg(), 27700);
    assert!(crs.is_ground_metric());
}

#[test]
fn malformed_and_unsupported_files_give_clear_errors() {
    for (name, expect) in [
        ("no_georef.tif", "no georeferencing"),
        ("truncated.tif", "past the end"),
        ("truncated_header.tif", "malformed"),
        ("not_an_image.tif", "not a TIFF, PNG or JPEG"),
        ("bad_strip_offsets.tif", "past the end"),
        ("bad_zero_width.tif", "image size"),
        ("unsupported_float32.tif", "floating-point"),
        ("unsupported_1bit.tif", "1-bit"),
        ("unsupported_cmyk.tif", "photometric interpretation 5"),
        ("unsupported_user_crs.tif", "user-defined CRS"),
        ("unsupported_gcps.tif", "ground control points"),
        ("does_not_exist.tif", "cannot read"),
    ] {
        let e = open_err(name).to_string();
        assert!(
            e.contains(name),
            "{name}: error does not name the file: {e}"
        );
        assert!(e.contains(expect), "{name}: expected {expect:?} in: {e}");
        assert!(!e.contains('\n'), "{name}: not one line: {e}");
        println!("{e}");
    }
}
