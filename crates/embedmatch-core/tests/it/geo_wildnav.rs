//! The real wildnav basemap (12 PNG tiles + world files, EPSG:4326, tiles 07/09/10
//! missing) as one mosaic in UTM. Skipped with one line when the data is absent.

use embedmatch_core::geo::raster::VALID;
use embedmatch_core::geo::{Crs, LatLon, Mosaic, OpenOptions};
use std::path::PathBuf;

/// Metres kept clear of each tile's edge when probing it (tiles overlap by a few px).
const EDGE_MARGIN_M: f64 = 4.0;
const RENDER_GSD_M: f64 = 2.0;
const PRESENT: [u32; 12] = [0, 1, 2, 3, 4, 5, 6, 8, 11, 12, 13, 14];
const MISSING: [u32; 3] = [7, 9, 10];

fn data_dir() -> PathBuf {
    let d = crate::inputs::wildnav_dir();
    assert!(d.join("map.csv").is_file(), "{}: no map.csv", d.display());
    d
}

/// Shoelace area of a closed outline.
fn polygon_area(p: &[embedmatch_core::geom::Point]) -> f64 {
    let n = p.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    0.5 * twice.abs()
}

#[test]
#[cfg_attr(
    not(has_wildnav),
    ignore = "needs the WildNav tiles (../shared/data/wildnav-tiles)"
)]
fn wildnav_mosaic_in_utm_has_invalid_holes_where_tiles_are_missing() {
    let dir = data_dir();
    let paths: Vec<PathBuf> = PRESENT
        .iter()
        .map(|n| dir.join(format!("sat_map_{n:02}.png")))
        .collect();
    let opts = OpenOptions::with_crs(Crs::wgs84());
    let m = Mosaic::open(&paths, &opts, None).unwrap();
    assert_eq!(m.target_crs().epsg(), 32634);
    assert_eq!(m.footprints().len(), 12);
    let e = m.extent();
    println!(
        "{} tiles, extent in {}: {:.1} m × {:.1} m, finest GSD {:.3} m",
        m.footprints().len(),
        m.target_crs(),
        e.width(),
        e.height(),
        m.finest_gsd_m()
    );
    // About 600 m × 870 m (the data's README).
    assert!((550.0..650.0).contains(&e.width()) && (820.0..920.0).contains(&e.height()));
    let t0 = std::time::Instant::now();
    let img = m.render_extent(e, RENDER_GSD_M).unwrap();
    println!(
        "rendered {}×{} px at {RENDER_GSD_M} m in {:.2} s, valid {:.3}",
        img.rgb.width(),
        img.rgb.height(),
        t0.elapsed().as_secs_f64(),
        img.valid_fraction()
    );
    let utm = m.target_crs().clone();
    let probe = |lat: f64, lon: f64| -> Option<bool> {
        let (x, y) = utm.wgs84_to_xy(LatLon::new(lat, lon)).unwrap();
        let col = ((x - img.top_left.x) / img.gsd_m).floor();
        let row = ((img.top_left.y - y) / img.gsd_m).floor();
        if col < 0.0
            || row < 0.0
            || col >= f64::from(img.rgb.width())
            || row >= f64::from(img.rgb.height())
        {
            return None;
        }
        Some(img.valid.get_pixel(col as u32, row as u32).0[0] == VALID)
    };
    let margin_lat = EDGE_MARGIN_M / 111_320.0;
    let margin_lon = margin_lat / 60.4f64.to_radians().cos();
    let (mut hole_probes, mut data_probes) = (0, 0);
    for (n, [lat0, lon0, lat1, lon1]) in crate::inputs::wildnav_tile_boxes(&dir) {
        let missing = MISSING.contains(&n);
        let mut valid = 0;
        let mut total = 0;
        for i in 0..20 {
            for j in 0..20 {
                let lat =
                    lat1 + margin_lat + (lat0 - lat1 - 2.0 * margin_lat) * f64::from(i) / 19.0;
                let lon =
                    lon0 + margin_lon + (lon1 - lon0 - 2.0 * margin_lon) * f64::from(j) / 19.0;
                if let Some(v) = probe(lat, lon) {
                    total += 1;
                    valid += usize::from(v);
                }
            }
        }
        assert_eq!(total, 400, "tile {n:02} lies inside the mosaic extent");
        if missing {
            assert_eq!(
                valid, 0,
                "missing tile {n:02}: {valid} of {total} probes valid"
            );
            hole_probes += total;
        } else {
            assert_eq!(
                valid, total,
                "tile {n:02}: only {valid} of {total} probes valid"
            );
            data_probes += total;
        }
    }
    println!(
        "{hole_probes} probes in the 3 holes all invalid, {data_probes} in the 12 tiles all valid"
    );
    // The valid share of the render is the tiles' area (their outlines, slightly
    // rotated in UTM by meridian convergence) over the extent's, to within the few
    // pixels by which neighbouring tiles overlap or miss each other.
    let tiles_area: f64 = m
        .footprints()
        .iter()
        .map(|f| polygon_area(&f.outline))
        .sum();
    let expected = tiles_area / (e.width() * e.height());
    let f = img.valid_fraction();
    println!("valid fraction {f:.4}, tile area / extent area {expected:.4}");
    assert!(
        (f - expected).abs() < 0.01,
        "valid fraction {f}, expected {expected}"
    );
}
