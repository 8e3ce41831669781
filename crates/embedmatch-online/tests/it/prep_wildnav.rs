//! Prep of the whole real wildnav basemap (12 PNG tiles with EPSG:4326 world files;
//! tiles 07, 09 and 10 missing) into one region in UTM 34N: extent, tiles and the
//! holes where the missing tiles would be. Skipped with one line when the data is
//! absent. The core test uses the cheap colour-statistics embedder (prep's geometry
//! and coverage, not embedding quality); the ignored one runs EfficientNet-Lite0 at
//! its working GSD.

use embedmatch_core::field::{EmbeddingField, Provenance, Region};
use embedmatch_core::geo::{Crs, LatLon};
use embedmatch_embed::Embedder;
use embedmatch_online::prep::inputs::{fingerprint, open_mosaic};
use embedmatch_online::prep::{
    load_embedder, run_prep, ColourStatsEmbedder, EmbedderKind, PrepJob, PrepSettings,
};
use std::path::PathBuf;
use std::time::Duration;

const PRESENT: [u32; 12] = [0, 1, 2, 3, 4, 5, 6, 8, 11, 12, 13, 14];
const MISSING: [u32; 3] = [7, 9, 10];
/// Tiles abut with overlaps and gaps of a few pixels: windows this close to a tile
/// edge are not classified.
const EDGE_MARGIN_M: f64 = 4.0;
/// Render GSD: coarser than the tiles' 0.14 m, to keep the test quick.
const GSD_M: f64 = 0.5;
const METRES_PER_DEGREE_LAT: f64 = 111_320.0;

fn data_dir() -> PathBuf {
    let d = crate::inputs::wildnav_dir();
    assert!(d.join("map.csv").is_file(), "{}: no map.csv", d.display());
    d
}

/// Whether the whole window (side `w`) centred at UTM `(x, y)` lies inside the tile
/// box shrunk by [`EDGE_MARGIN_M`].
fn window_inside(utm: &Crs, x: f64, y: f64, w: f64, b: [f64; 4]) -> bool {
    let dlat = EDGE_MARGIN_M / METRES_PER_DEGREE_LAT;
    let dlon = dlat / b[0].to_radians().cos();
    [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)]
        .iter()
        .all(|(sx, sy)| {
            let ll = utm.xy_to_wgs84(x + sx * w / 2.0, y + sy * w / 2.0).unwrap();
            ll.lat < b[0] - dlat
                && ll.lat > b[2] + dlat
                && ll.lon > b[1] + dlon
                && ll.lon < b[3] - dlon
        })
}

#[test]
#[cfg_attr(
    not(has_wildnav),
    ignore = "needs the WildNav tiles (../shared/data/wildnav-tiles)"
)]
fn wildnav_mosaic_preps_into_one_region_with_holes_at_the_missing_tiles() {
    let settings = PrepSettings {
        tile_m: 128.0,
        ..PrepSettings::new(GSD_M)
    };
    prep_wildnav("test-colour", &ColourStatsEmbedder::new(), settings);
}

#[test]
#[ignore = "EfficientNet on CPU over 0.5 km²: minutes"]
fn wildnav_mosaic_preps_with_effnet() {
    let weights = crate::inputs::effnet_weights();
    let loaded = load_embedder(EmbedderKind::EffnetLite0, Some(&weights), None, false).unwrap();
    let settings = PrepSettings {
        context_m: loaded.profile.context_m,
        tile_m: 256.0,
        ..PrepSettings::new(loaded.profile.gsd_m)
    };
    prep_wildnav("effnet-lite0", loaded.embedder.as_ref(), settings);
}

fn prep_wildnav(name: &str, embedder: &dyn Embedder, settings: PrepSettings) {
    let dir = data_dir();
    let inputs: Vec<PathBuf> = PRESENT
        .iter()
        .map(|n| dir.join(format!("sat_map_{n:02}.png")))
        .collect();
    let mosaic = open_mosaic(&inputs, Some(Crs::wgs84()), None).unwrap();
    assert_eq!(mosaic.target_crs().epsg(), 32634, "UTM zone of the centre");
    let out = tempfile::tempdir().unwrap();
    let job = PrepJob {
        mosaic: &mosaic,
        embedder,
        settings: settings.clone(),
        sources: fingerprint(&inputs).unwrap(),
        provenance: Provenance {
            tool: "prep-wildnav-test".into(),
            tool_version: "0".into(),
            command: vec![],
            settings: serde_json::Map::new(),
        },
        out_dir: out.path().join("wildnav"),
        resume: false,
        windows_per_call: None,
        shard: None,
        band_delay: Duration::ZERO,
    };
    let outcome = run_prep(&job, &|_| {}).unwrap();
    let region = Region::open(&job.out_dir).unwrap();
    let g = region.grid().clone();
    let e = g.extent();
    let c = outcome.coverage.as_ref().unwrap();
    println!(
        "wildnav, {name} at {} m/px: {} inputs ({} files hashed) → lattice {}×{} cells of {} m in {}, cell-centre extent {:.0} m × {:.0} m",
        settings.gsd_m,
        inputs.len(),
        job.sources.len(),
        g.rows,
        g.cols,
        g.cell_m,
        g.crs,
        e.width(),
        e.height()
    );
    println!(
        "wildnav: {} tiles written, {} skipped; {} of {} cells present ({:.1} %); {:.1} s, {:.0} windows/s, peak RSS {:.0} MB",
        outcome.tiles,
        outcome.skipped_tiles,
        c.present,
        c.cells,
        100.0 * c.present_fraction(),
        outcome.seconds,
        outcome.windows_per_second(),
        outcome.peak_rss_bytes.unwrap_or(0) as f64 / 1e6
    );
    for h in &c.holes {
        println!(
            "wildnav: hole of {} cells ({:.0} m²){}",
            h.cells,
            h.area_m2,
            if h.touches_edge {
                ", at the lattice edge"
            } else {
                ""
            }
        );
    }
    // About 600 m × 870 m (the data's README), windows kept inside.
    let m = mosaic.extent();
    assert!((550.0..650.0).contains(&m.width()) && (820.0..920.0).contains(&m.height()));
    assert!(e.min_x - 8.0 >= m.min_x && e.max_x + 8.0 <= m.max_x);
    assert!(e.min_y - 8.0 >= m.min_y && e.max_y + 8.0 <= m.max_y);
    let tile_cells = settings.tile_cells();
    assert_eq!(
        outcome.tiles + outcome.skipped_tiles,
        embedmatch_core::field::tile_spans(g.rows, tile_cells).len()
            * embedmatch_core::field::tile_spans(g.cols, tile_cells).len()
    );
    // Every window inside a present tile is embedded; every window inside a
    // missing tile is a hole.
    let utm = mosaic.target_crs().clone();
    let boxes = crate::inputs::wildnav_tile_boxes(&dir);
    let mut probe = vec![0.0f32; g.dims];
    let (mut inside_present, mut inside_missing) = (0usize, 0usize);
    for r in 0..g.rows {
        for col in 0..g.cols {
            let p = g.cell_center(r, col);
            let Some(&(n, _)) = boxes
                .iter()
                .find(|(_, b)| window_inside(&utm, p.x, p.y, g.window_m, *b))
            else {
                continue;
            };
            let present = region.accumulate_cell(r, col, &mut [(1.0, &mut probe)]);
            if MISSING.contains(&n) {
                assert!(
                    !present,
                    "cell ({r}, {col}) inside missing tile {n:02} has data"
                );
                inside_missing += 1;
            } else {
                assert!(present, "cell ({r}, {col}) inside tile {n:02} has no data");
                inside_present += 1;
            }
        }
    }
    println!("wildnav: {inside_present} cells checked inside present tiles, {inside_missing} inside missing ones");
    assert!(inside_present > 12 * 1000 && inside_missing > 3 * 1000);
    // The missing tiles (about 3 × 200 m × 173 m, in one L) are the largest hole.
    let missing_area: f64 = MISSING
        .iter()
        .map(|n| {
            let b = boxes.iter().find(|(k, _)| k == n).unwrap().1;
            let (x0, y0) = utm.wgs84_to_xy(LatLon::new(b[0], b[1])).unwrap();
            let (x1, y1) = utm.wgs84_to_xy(LatLon::new(b[2], b[3])).unwrap();
            (x1 - x0).abs() * (y1 - y0).abs()
        })
        .sum();
    let largest = c.holes.first().unwrap();
    assert!(
        largest.area_m2 > 0.9 * missing_area,
        "largest hole {:.0} m², missing tiles {missing_area:.0} m²",
        largest.area_m2
    );
    assert!(c.present_fraction() > 0.6 && c.present_fraction() < 0.85);
}
