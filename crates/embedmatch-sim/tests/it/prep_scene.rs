//! End to end on a procedural two-season scene: prep the summer map, align frames
//! cut at known truth from each season with the dense search, report the success
//! rate. The cheap colour-statistics embedder runs in the core suite (fast, no
//! weights); EfficientNet-Lite0 runs in an ignored test (`--ignored`), skipped with
//! one line when its weights are absent.

use crate::scene_align::{align_frames, prep_scene, write_scene, EMAX_M, SUCCESS_M};
use embedmatch_embed::Embedder;
use embedmatch_online::prep::{load_embedder, ColourStatsEmbedder, EmbedderKind, PrepSettings};
use embedmatch_sim::scene::{Domain, Scene, SceneSpec};
use std::path::Path;

const SCENE_M: f64 = 320.0;
const GSD_M: f64 = 0.25;
const FRAMES: usize = 24;

/// Success rate of summer and autumn frames against the summer field.
fn run_both_seasons(
    name: &str,
    embedder: &dyn Embedder,
    settings: PrepSettings,
    dir: &Path,
) -> [f64; 2] {
    let scene = Scene::generate(SceneSpec::square(SCENE_M, GSD_M, 11)).unwrap();
    let summer = dir.join("summer.tif");
    write_scene(&scene, Domain::Summer, &summer);
    let (prep, region) = prep_scene(&summer, &dir.join("field"), embedder, &settings);
    let coverage = prep.coverage.as_ref().unwrap();
    assert_eq!(coverage.present, coverage.cells);
    println!(
        "scene {SCENE_M} m at {GSD_M} m/px, {name}: prepped {} windows at {:.0} windows/s",
        prep.windows_embedded,
        prep.windows_per_second()
    );
    let mut rates = [0.0; 2];
    for (k, domain) in [Domain::Summer, Domain::Autumn].into_iter().enumerate() {
        let run = align_frames(&scene, &region, embedder, &settings, domain, FRAMES, 5);
        let mut errors = run.errors_m.clone();
        errors.sort_by(f64::total_cmp);
        println!(
            "scene {SCENE_M} m at {GSD_M} m/px, {name}: {} frames vs the summer field: {}/{} within {SUCCESS_M} m ({:.0} %), median error {:.2} m (prior ≤ {:.0} m off, search over e_max {EMAX_M} m)",
            domain.name(),
            run.successes,
            run.frames,
            100.0 * run.success_rate(),
            errors[errors.len() / 2],
            0.6 * EMAX_M,
        );
        rates[k] = run.success_rate();
    }
    rates
}

fn settings() -> PrepSettings {
    PrepSettings {
        tile_m: 128.0,
        ..PrepSettings::new(GSD_M)
    }
}

#[test]
fn frames_cut_from_a_scene_align_on_its_prepped_field() {
    let dir = tempfile::tempdir().unwrap();
    let rates = run_both_seasons(
        "test-colour",
        &ColourStatsEmbedder::new(),
        settings(),
        dir.path(),
    );
    // Same season: the frame's windows are the map's own pixels, so only a wrong
    // placement of cells or offsets could miss.
    assert!(rates[0] >= 0.9, "same-season success {:.2}", rates[0]);
}

#[test]
#[ignore = "EfficientNet on CPU: about a minute"]
fn effnet_frames_from_the_other_season_align_on_the_summer_field() {
    let weights = crate::inputs::effnet_weights();
    let loaded = load_embedder(
        EmbedderKind::EffnetLite0,
        Some(&weights),
        Some(GSD_M),
        false,
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let s = PrepSettings {
        context_m: loaded.profile.context_m,
        ..settings()
    };
    let rates = run_both_seasons("effnet-lite0", loaded.embedder.as_ref(), s, dir.path());
    assert!(rates[0] >= 0.9, "same-season success {:.2}", rates[0]);
}
