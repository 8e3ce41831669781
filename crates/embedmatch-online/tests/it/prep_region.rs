//! Prep through the library with a test-defined embedder: every cell holds the
//! embedding of its own window, gaps and nodata become holes, tiles without imagery
//! are skipped, and an interrupted run resumes to the same bytes.

use crate::prep_common::*;
use embedmatch_core::field::{EmbeddingField, Region, StorageDtype};
use embedmatch_core::geo::{Crs, Mosaic};
use embedmatch_core::geom::Point;
use embedmatch_embed::{
    EmbedError, EmbedResult, Embedder, EmbedderIdentity, NorthUpImage, WindowSpec,
};
use embedmatch_online::prep::inputs::{fingerprint, open_mosaic};
use embedmatch_online::prep::{run_prep, PrepError, PrepJob, PrepOutcome, PrepSettings, RunMode};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

const GSD: f64 = 0.25;

fn settings() -> PrepSettings {
    small_settings(32.0, StorageDtype::F32)
}

fn job<'a>(
    mosaic: &'a Mosaic,
    embedder: &'a dyn Embedder,
    inputs: &[PathBuf],
    out: &Path,
    settings: PrepSettings,
    resume: bool,
) -> PrepJob<'a> {
    PrepJob {
        mosaic,
        embedder,
        settings,
        sources: fingerprint(inputs).unwrap(),
        provenance: test_provenance(),
        out_dir: out.to_path_buf(),
        resume,
        windows_per_call: None,
        shard: None,
        band_delay: Duration::ZERO,
    }
}

fn prep(inputs: &[PathBuf], out: &Path, s: PrepSettings) -> PrepOutcome {
    let mosaic = open_mosaic(inputs, Some(Crs::parse(UTM34N).unwrap()), None).unwrap();
    let e = QuadrantMeans::new();
    run_prep(&job(&mosaic, &e, inputs, out, s, false), &|_| {}).unwrap()
}

fn cell(region: &Region, r: usize, c: usize) -> Option<Vec<f32>> {
    let mut v = vec![0.0f32; region.dims()];
    region
        .accumulate_cell(r, c, &mut [(1.0, &mut v)])
        .then_some(v)
}

#[test]
fn every_cell_holds_the_embedding_of_its_own_window() {
    let dir = tempfile::tempdir().unwrap();
    let input = png_raster(
        dir.path(),
        "map",
        (ORIGIN_X, ORIGIN_Y),
        (384, 320),
        GSD,
        texture,
    );
    let out = dir.path().join("region");
    let outcome = prep(std::slice::from_ref(&input), &out, settings());
    assert_eq!(outcome.mode, RunMode::Fresh);
    let region = Region::open(&out).unwrap();
    let g = region.grid().clone();
    // 96 m × 80 m, 8 m windows every 2 m, centres on multiples of 2 m.
    assert_eq!((g.cols, g.rows), (45, 37));
    assert_eq!(
        g.cell_center(0, 0),
        Point::new(ORIGIN_X + 4.0, ORIGIN_Y - 4.0)
    );
    assert_eq!(g.crs, UTM34N);
    assert_eq!(outcome.coverage.as_ref().unwrap().present, g.cells());
    assert!(outcome.tiles >= 9 && outcome.skipped_tiles == 0);
    // Each cell against the window rendered and embedded on its own.
    let mosaic = open_mosaic(&[input], Some(Crs::parse(UTM34N).unwrap()), None).unwrap();
    let e = QuadrantMeans::new();
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    for _ in 0..40 {
        let (r, c) = (rng.random_range(0..g.rows), rng.random_range(0..g.cols));
        let p = g.cell_center(r, c);
        let img = mosaic
            .render(Point::new(p.x - 4.0, p.y + 4.0), 32, 32, GSD)
            .unwrap();
        let image = NorthUpImage {
            rgb: img.rgb,
            gsd_m: GSD,
            valid: Some(img.valid),
        };
        let spec = WindowSpec {
            side_m: 8.0,
            centres_m: vec![[4.0, 4.0]],
        };
        let want = e.embed_windows(&image, &spec).unwrap();
        let got = cell(&region, r, c).unwrap();
        let err = want
            .iter()
            .zip(&got)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 1e-6, "cell ({r}, {c}) differs by {err}");
        // A neighbour's vector differs, so the comparison can tell cells apart.
        let other = cell(&region, (r + 1) % g.rows, c).unwrap();
        assert!(other.iter().zip(&got).any(|(a, b)| (a - b).abs() > 1e-3));
    }
}

/// Fraction of the window of side `w` centred at `(x, y)` inside the rectangle.
fn overlap(x: f64, y: f64, w: f64, rect: [f64; 4]) -> f64 {
    let [x0, y0, x1, y1] = rect;
    let dx = ((x + w / 2.0).min(x1) - (x - w / 2.0).max(x0)).max(0.0);
    let dy = ((y + w / 2.0).min(y1) - (y - w / 2.0).max(y0)).max(0.0);
    dx * dy / (w * w)
}

#[test]
fn gaps_between_rasters_are_holes_and_tiles_without_imagery_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    // Two 64 m squares with 192 m of nothing between them, diagonally.
    let a = png_raster(
        dir.path(),
        "a",
        (ORIGIN_X, ORIGIN_Y),
        (256, 256),
        GSD,
        texture,
    );
    let b = png_raster(
        dir.path(),
        "b",
        (ORIGIN_X + 256.0, ORIGIN_Y - 192.0),
        (256, 256),
        GSD,
        |x, y| texture(y, x),
    );
    let out = dir.path().join("region");
    let outcome = prep(&[a, b], &out, settings());
    assert!(outcome.skipped_tiles > 0, "{outcome:?}");
    let region = Region::open(&out).unwrap();
    let g = region.grid().clone();
    let rects = [
        [ORIGIN_X, ORIGIN_Y - 64.0, ORIGIN_X + 64.0, ORIGIN_Y],
        [
            ORIGIN_X + 256.0,
            ORIGIN_Y - 256.0,
            ORIGIN_X + 320.0,
            ORIGIN_Y - 192.0,
        ],
    ];
    let mut present = 0;
    for r in 0..g.rows {
        for c in 0..g.cols {
            let p = g.cell_center(r, c);
            let cover: f64 = rects.iter().map(|&q| overlap(p.x, p.y, 8.0, q)).sum();
            let expected = cover >= settings().min_window_coverage;
            assert_eq!(
                cell(&region, r, c).is_some(),
                expected,
                "cell ({r}, {c}) at {p:?}, window coverage {cover}"
            );
            present += usize::from(expected);
        }
    }
    assert_eq!(outcome.coverage.as_ref().unwrap().present, present);
    assert_eq!(outcome.coverage.as_ref().unwrap().cells, g.cells());
    // The gap is one hole reaching the lattice edge on both sides.
    let big = &outcome.coverage.as_ref().unwrap().holes[0];
    assert!(big.touches_edge && big.cells > g.cells() / 2, "{big:?}");
    assert_eq!(
        region.manifest().tiles.len() + outcome.skipped_tiles,
        g.rows.div_ceil(16) * g.cols.div_ceil(16)
    );
}

#[test]
fn nodata_of_a_geotiff_fixture_becomes_holes() {
    let fixture = crate::inputs::fixture("geotiff/nodata_deflate.tif");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("region");
    let s = PrepSettings {
        window_m: 4.0,
        stride_m: 1.0,
        context_m: 0.0,
        tile_m: 8.0,
        ..PrepSettings::new(0.5)
    };
    let mosaic = open_mosaic(std::slice::from_ref(&fixture), None, None).unwrap();
    let e = QuadrantMeans::new();
    let outcome = run_prep(
        &job(
            &mosaic,
            &e,
            std::slice::from_ref(&fixture),
            &out,
            s.clone(),
            false,
        ),
        &|_| {},
    )
    .unwrap();
    let region = Region::open(&out).unwrap();
    let g = region.grid().clone();
    // 35 m × 25 m from (430000, 5546000): 4 m windows every metre.
    assert_eq!((g.cols, g.rows), (32, 22));
    assert_eq!(g.cell_center(0, 0), Point::new(430_002.0, 5_545_998.0));
    assert_eq!(g.crs, "EPSG:32634");
    assert_eq!(outcome.tiles, 12);
    // The nodata rectangle: pixels 5..15 × 5..10 of 0.5 m.
    let hole = [430_002.5, 5_546_000.0 - 5.0, 430_007.5, 5_546_000.0 - 2.5];
    let mut holes = 0;
    for r in 0..g.rows {
        for c in 0..g.cols {
            let p = g.cell_center(r, c);
            let expected = 1.0 - overlap(p.x, p.y, 4.0, hole) >= s.min_window_coverage;
            assert_eq!(cell(&region, r, c).is_some(), expected, "cell ({r}, {c})");
            holes += usize::from(!expected);
        }
    }
    assert!(holes > 0);
    assert_eq!(
        outcome.coverage.as_ref().unwrap().cells - outcome.coverage.as_ref().unwrap().present,
        holes
    );
    region.verify().unwrap();
    // The metadata records the input's hash and the settings.
    let tile = region.tiles().next().unwrap().1.unwrap();
    let meta = tile.metadata();
    assert_eq!(meta.sources.len(), 1);
    assert_eq!(
        meta.sources[0].sha256,
        embedmatch_online::prep::inputs::sha256_file(&fixture).unwrap()
    );
    let settings = &meta.provenance.as_ref().unwrap().settings;
    assert_eq!(settings["gsd_m"], 0.5);
    assert_eq!(settings["stride_m"], 1.0);
}

/// Fails every call after the first `ok_calls`, like a crash in the middle of a run.
struct FailingAfter<'a> {
    inner: &'a dyn Embedder,
    ok_calls: usize,
    calls: AtomicUsize,
}

impl Embedder for FailingAfter<'_> {
    fn identity(&self) -> &EmbedderIdentity {
        self.inner.identity()
    }

    fn embed_windows(&self, image: &NorthUpImage, windows: &WindowSpec) -> EmbedResult<Vec<f32>> {
        if self.calls.fetch_add(1, Ordering::SeqCst) >= self.ok_calls {
            return Err(EmbedError::Model("simulated failure".into()));
        }
        self.inner.embed_windows(image, windows)
    }
}

#[test]
fn an_interrupted_run_resumes_to_the_same_bytes_and_refuses_other_settings() {
    let dir = tempfile::tempdir().unwrap();
    let input = png_raster(
        dir.path(),
        "map",
        (ORIGIN_X, ORIGIN_Y),
        (512, 384),
        GSD,
        texture,
    );
    let inputs = [input];
    let crs = Some(Crs::parse(UTM34N).unwrap());
    let mosaic = open_mosaic(&inputs, crs, None).unwrap();
    let good = QuadrantMeans::new();
    let reference = dir.path().join("reference");
    let s = PrepSettings {
        stride_m: 1.0,
        tile_m: 96.0,
        ..settings()
    };
    let full = run_prep(
        &job(&mosaic, &good, &inputs, &reference, s.clone(), false),
        &|_| {},
    )
    .unwrap();
    // Two tiles of two bands: interrupted inside the first tile, between the
    // tiles, and inside the second.
    assert_eq!((full.tiles, full.grid.rows), (2, 89));
    for ok_calls in [1, 2, 3] {
        let out = dir.path().join(format!("interrupted{ok_calls}"));
        let failing = FailingAfter {
            inner: &good,
            ok_calls,
            calls: AtomicUsize::new(0),
        };
        let err = run_prep(
            &job(&mosaic, &failing, &inputs, &out, s.clone(), false),
            &|_| {},
        )
        .unwrap_err();
        assert!(matches!(err, PrepError::Embed { .. }), "{err}");
        assert!(!out.join("region.json").exists());
        // Without --resume the directory is refused.
        let again = run_prep(
            &job(&mosaic, &good, &inputs, &out, s.clone(), false),
            &|_| {},
        );
        assert!(matches!(again, Err(PrepError::OutputExists { .. })));
        // Other settings are refused, naming the setting.
        let other = PrepSettings {
            window_m: 10.0,
            ..s.clone()
        };
        let refused = run_prep(&job(&mosaic, &good, &inputs, &out, other, true), &|_| {})
            .unwrap_err()
            .to_string();
        assert!(refused.contains("window (--window-m)"), "{refused}");
        let resumed = run_prep(
            &job(&mosaic, &good, &inputs, &out, s.clone(), true),
            &|_| {},
        )
        .unwrap();
        assert_eq!(resumed.mode, RunMode::Resumed);
        assert!(resumed.cells_written < full.cells_written);
        assert_same_region(&reference, &out);
    }
    let done = run_prep(&job(&mosaic, &good, &inputs, &reference, s, true), &|_| {}).unwrap();
    assert_eq!(done.mode, RunMode::AlreadyComplete);
    assert_eq!(done.cells_written, 0);
}
