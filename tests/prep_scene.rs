//! End to end on a procedural two-season scene: prep the summer map, align frames
//! cut at known truth with the dense search, report the success rate. The cheap
//! colour-statistics embedder runs here (fast, no weights); the real models run in
//! `benches/prep.rs`.

mod prep_common;

use embedmatch::prep::{ColourStatsEmbedder, PrepSettings};
use embedmatch::synth::scene::{Domain, Scene, SceneSpec};
use prep_common::scene_align::{prep_and_align, write_scene, EMAX_M, SUCCESS_M};

const SCENE_M: f64 = 320.0;
const GSD_M: f64 = 0.25;
const FRAMES: usize = 24;

#[test]
fn frames_cut_from_a_scene_align_on_its_prepped_field() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::generate(SceneSpec::square(SCENE_M, GSD_M, 11)).unwrap();
    let summer = dir.path().join("summer.tif");
    write_scene(&scene, Domain::Summer, &summer);
    let embedder = ColourStatsEmbedder::new();
    let settings = PrepSettings {
        tile_m: 128.0,
        ..PrepSettings::new(GSD_M)
    };
    let mut rates = Vec::new();
    for (k, domain) in [Domain::Summer, Domain::Autumn].into_iter().enumerate() {
        let run = prep_and_align(
            &scene,
            &summer,
            &dir.path().join(format!("field{k}")),
            &embedder,
            settings.clone(),
            None,
            domain,
            FRAMES,
            5,
        );
        let mut errors = run.errors_m.clone();
        errors.sort_by(f64::total_cmp);
        println!(
            "scene {SCENE_M} m, test-colour embedder, {} frames vs summer field: {}/{} within {SUCCESS_M} m of the truth ({:.0} %), median error {:.2} m (prior ≤ {:.0} m off, e_max {EMAX_M} m)",
            domain.name(),
            run.successes,
            run.frames,
            100.0 * run.success_rate(),
            errors[errors.len() / 2],
            0.6 * EMAX_M
        );
        assert_eq!(run.prep.coverage.present, run.prep.coverage.cells);
        rates.push(run.success_rate());
    }
    // Same season: the frame's windows are the map's own pixels, so only a wrong
    // placement of cells or offsets could miss.
    assert!(rates[0] >= 0.9, "same-season success {:.2}", rates[0]);
}
