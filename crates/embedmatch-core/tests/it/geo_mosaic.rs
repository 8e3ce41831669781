//! Mosaics rendered into a metric CRS: exact pixels where the grids align, holes
//! invalid, geographic sources resampled to where PROJ-grade conversion puts them,
//! and only the chunks a render needs are decoded.

use embedmatch_core::geo::raster::VALID;
use embedmatch_core::geo::{Crs, Mosaic, MosaicError, OpenOptions, Raster};
use embedmatch_core::geom::{Extent, Point};
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    crate::inputs::fixture("geotiff").join(name)
}

fn open(name: &str, opts: &OpenOptions) -> Raster {
    Raster::open(fixture(name), opts).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn source() -> image::RgbImage {
    image::open(fixture("source.png")).unwrap().to_rgb8()
}

/// strip_none.tif (UTM 34N, 430000..430035 E) and the same picture 50 m further
/// east (a PNG with a shifted world file), leaving a 15 m gap between them.
fn two_tiles_with_a_gap(dir: &tempfile::TempDir) -> Vec<Raster> {
    let png = dir.path().join("east.png");
    std::fs::copy(fixture("worldfile.png"), &png).unwrap();
    std::fs::write(
        dir.path().join("east.pgw"),
        "0.5\n0\n0\n-0.5\n430050.25\n5545999.75\n",
    )
    .unwrap();
    let utm = OpenOptions::with_crs(Crs::from_epsg(32634).unwrap());
    vec![
        open("strip_none.tif", &OpenOptions::default()),
        Raster::open(&png, &utm).unwrap(),
    ]
}

#[test]
fn aligned_render_reproduces_sources_and_leaves_the_gap_invalid() {
    let dir = tempfile::tempdir().unwrap();
    let m = Mosaic::new(two_tiles_with_a_gap(&dir), None).unwrap();
    assert_eq!(
        m.target_crs().epsg(),
        32634,
        "sources' own metric CRS is kept"
    );
    let e = m.extent();
    let near = |a: f64, b: f64| (a - b).abs() < 1e-6;
    assert!(near(e.min_x, 430000.0) && near(e.max_x, 430085.0), "{e:?}");
    assert!(
        near(e.min_y, 5545975.0) && near(e.max_y, 5546000.0),
        "{e:?}"
    );
    assert_eq!(m.footprints().len(), 2);
    assert!(near(m.footprints()[1].extent.min_x, 430050.0));
    assert!((m.finest_gsd_m() - 0.5).abs() < 1e-9);

    let img = m.render_extent(e, 0.5).unwrap();
    assert_eq!(img.rgb.dimensions(), (170, 50));
    let src = source();
    for (x, y, v) in img.valid.enumerate_pixels() {
        let in_west = x < 70;
        let in_east = x >= 100;
        assert_eq!(v.0[0] == VALID, in_west || in_east, "mask at ({x}, {y})");
        if in_west || in_east {
            let sx = if in_west { x } else { x - 100 };
            assert_eq!(img.rgb.get_pixel(x, y), src.get_pixel(sx, y), "({x}, {y})");
        } else {
            assert_eq!(img.rgb.get_pixel(x, y).0, [0, 0, 0]);
        }
    }
    let valid = img.valid_fraction();
    assert!((valid - 140.0 / 170.0).abs() < 1e-9, "{valid}");
}

#[test]
fn geographic_source_is_resampled_where_the_projection_puts_it() {
    let r = open("epsg4326.tif", &OpenOptions::default());
    let src = source();
    let (src_crs, t) = (r.crs().clone(), *r.transform());
    let m = Mosaic::new(vec![r], None).unwrap();
    assert_eq!(
        m.target_crs().epsg(),
        32634,
        "UTM zone of the centre (22.46° E)"
    );
    let gsd = 0.25;
    let img = m.render_extent(m.extent().shrunk(-5.0), gsd).unwrap();
    let (mut checked_in, mut checked_out) = (0, 0);
    for (x, y, v) in img.valid.enumerate_pixels() {
        let p = img.pixel_centre(x, y);
        let (lon, lat) = m.target_crs().convert_to(&src_crs, p.x, p.y).unwrap();
        let (u, w) = t.map_to_pixel(Point::new(lon, lat)).unwrap();
        // Away from the outline by a pixel, validity must follow the exact position.
        let inside = u > 1.0 && w > 1.0 && u < 69.0 && w < 49.0;
        let outside = u < -1.0 || w < -1.0 || u > 71.0 || w > 51.0;
        if inside {
            assert_eq!(v.0[0], VALID, "({x}, {y}) maps to source ({u:.2}, {w:.2})");
            let want = src.get_pixel(u as u32, w as u32).0;
            let got = img.rgb.get_pixel(x, y).0;
            // Bilinear against the nearest pixel: the ramps change by at most
            // 4 levels per pixel, the black rectangle's edges by more.
            let hole_edge = (4.0..16.0).contains(&u) && (4.0..11.0).contains(&w);
            if !hole_edge {
                for k in 0..3 {
                    assert!(
                        got[k].abs_diff(want[k]) <= 8,
                        "({x}, {y}): {got:?} vs {want:?}"
                    );
                }
            }
            checked_in += 1;
        } else if outside {
            assert_eq!(v.0[0], 0, "({x}, {y}) outside the source");
            checked_out += 1;
        }
    }
    assert!(
        checked_in > 20_000 && checked_out > 1_000,
        "{checked_in} {checked_out}"
    );
}

#[test]
fn a_small_render_decodes_only_the_tiles_it_needs() {
    let r = open("tiled_deflate.tif", &OpenOptions::default());
    let m = Mosaic::new(vec![r], None).unwrap();
    // 4 m × 4 m in the top-left corner: 8×8 source pixels, inside tile (0, 0).
    let img = m
        .render(Point::new(430000.0, 5546000.0), 16, 16, 0.25)
        .unwrap();
    assert_eq!(img.valid_fraction(), 1.0);
    let tile_bytes = 16 * 16 * 4;
    let cached = m.sources()[0].cached_bytes();
    assert!(cached > 0 && cached <= tile_bytes, "{cached} bytes decoded");
}

#[test]
fn bad_requests_and_targets_are_refused() {
    let r = || open("strip_none.tif", &OpenOptions::default());
    assert!(matches!(
        Mosaic::new(vec![r()], Some(Crs::wgs84())),
        Err(MosaicError::NotMetric(_))
    ));
    assert!(matches!(
        Mosaic::new(vec![r()], Some(Crs::from_epsg(3857).unwrap())),
        Err(MosaicError::NotMetric(_))
    ));
    assert!(matches!(Mosaic::new(vec![], None), Err(MosaicError::Empty)));
    let m = Mosaic::new(vec![r()], None).unwrap();
    assert!(m
        .render(Point::new(430000.0, 5546000.0), 0, 5, 0.5)
        .is_err());
    assert!(m
        .render(Point::new(430000.0, 5546000.0), 5, 5, -1.0)
        .is_err());
    let huge = Extent {
        min_x: 0.0,
        min_y: 0.0,
        max_x: 1e6,
        max_y: 1e6,
    };
    assert!(matches!(
        m.render_extent(huge, 0.01),
        Err(MosaicError::InvalidRequest(_))
    ));
    // A render that misses every source is all invalid, not an error.
    let far = m.render(Point::new(0.0, 0.0), 4, 4, 1.0).unwrap();
    assert_eq!(far.valid_fraction(), 0.0);
}

#[test]
fn coarse_render_averages_the_source_instead_of_aliasing() {
    let m = Mosaic::new(
        vec![open("tiled_deflate.tif", &OpenOptions::default())],
        None,
    )
    .unwrap();
    // 2 m pixels over 0.5 m source pixels: each output pixel is a 4×4 block's mean.
    let img = m
        .render(Point::new(430000.0, 5546000.0), 17, 12, 2.0)
        .unwrap();
    let src = source();
    for (x, y, p) in img.rgb.enumerate_pixels() {
        for k in 0..3 {
            let sum: u32 = (0..16)
                .map(|i| u32::from(src.get_pixel(4 * x + i % 4, 4 * y + i / 4).0[k]))
                .sum();
            let mean = (f64::from(sum) / 16.0).round() as u8;
            assert_eq!(p.0[k], mean, "({x}, {y}) channel {k}");
        }
    }
    assert_eq!(img.valid_fraction(), 1.0);
}
