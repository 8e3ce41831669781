//! A season projection learned from two co-registered fields travels with the
//! field it was prepared through: alignment loads it by the hash the field
//! records, refuses another file or a missing one, and aligns autumn frames on the
//! projected summer field. Uses the dense EfficientNet-Lite0 embedder (skipped
//! with one printed line when its weights are absent).

use crate::online_common::*;
use embedmatch_core::field::place_pairs;
use embedmatch_embed::projection::{ProjectedEmbedder, Projection};
use embedmatch_embed::Embedder;
use embedmatch_online::{Aligner, AlignerSettings, EmbedderOptions, LoadedField, OnlineError};
use embedmatch_sim::scene::Domain;

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn a_projection_learned_from_two_seasons_aligns_autumn_frames_on_the_projected_field() {
    let effnet = load_effnet();
    let dir = tempfile::tempdir().unwrap();
    // Learn on one scene…
    let train = SceneFixture::new(31);
    let region = |fx: &SceneFixture, domain, name: &str, e: &dyn Embedder| {
        fx.prep_region(
            domain,
            e,
            &dir.path().join(name),
            |_, _| true,
            WINDOW_M,
            CELL_M,
            FIELD_GSD_M,
        )
    };
    let a = LoadedField::open(&region(&train, Domain::Summer, "train_summer", &effnet)).unwrap();
    let b = LoadedField::open(&region(&train, Domain::Autumn, "train_autumn", &effnet)).unwrap();
    let pairs = place_pairs(a.field(), b.field()).unwrap();
    assert!(pairs.len() > 5000, "{} pairs", pairs.len());
    let projection = Projection::learn(
        effnet.identity().clone(),
        &pairs,
        16,
        0.01,
        vec!["scene 31".into()],
    )
    .unwrap();
    let path = dir.path().join("season.json");
    let sha = projection.save(&path).unwrap();

    // …prepare another scene's summer map through it and fly its autumn.
    let fx = SceneFixture::new(5);
    let weights = weights_path();
    let projected =
        ProjectedEmbedder::new(Box::new(load_effnet()), projection.clone(), &sha).unwrap();
    assert_eq!(projected.identity().dims, 16);
    let field_dir = region(&fx, Domain::Summer, "projected", &projected);
    let options = EmbedderOptions {
        weights: weights.clone(),
        projection: Some(path.clone()),
        ..Default::default()
    };
    let aligner = Aligner::open(&field_dir, &options, AlignerSettings::default()).unwrap();
    let mut errors = Vec::new();
    for case in cases(&fx, 6, 17, 20.0, 0.0, 0.3 * FRAME_WIDTH_M) {
        let fix = aligner
            .align_frame(&fx.frame(case.truth), &request(&case, 30.0))
            .unwrap();
        errors.push(fix.fix.position.distance(case.truth.position));
    }
    errors.sort_by(f64::total_cmp);
    println!("autumn frames on the projected summer field: errors {errors:.2?} m");
    // Measured here: every fix on the true MEA hill (the e_max disk is 30 m).
    assert!(
        errors[errors.len() / 2] <= 3.0,
        "median {:.2} m",
        errors[errors.len() / 2]
    );
    assert!(errors[errors.len() - 1] <= 8.0, "{errors:?}");

    // Another projection file in its place is refused by hash…
    let other = Projection::learn(effnet.identity().clone(), &pairs, 8, 0.01, vec![]).unwrap();
    let other_path = dir.path().join("other.json");
    other.save(&other_path).unwrap();
    let wrong = EmbedderOptions {
        weights: weights.clone(),
        projection: Some(other_path),
        ..Default::default()
    };
    match Aligner::open(&field_dir, &wrong, AlignerSettings::default()) {
        Err(OnlineError::EmbedderMismatch { what, .. }) => assert_eq!(what, "season projection"),
        Err(e) => panic!("unexpected error: {e}"),
        Ok(_) => panic!("another projection was accepted"),
    }
    // …and a missing one is named, with the way out.
    let missing = EmbedderOptions {
        weights: weights.clone(),
        projection: Some(dir.path().join("gone.json")),
        ..Default::default()
    };
    let e = Aligner::open(&field_dir, &missing, AlignerSettings::default())
        .err()
        .expect("a missing projection file was not noticed")
        .to_string();
    assert!(e.contains("gone.json") && e.contains("--projection"), "{e}");
    // A projection given for a field prepared without one is a mistake, not ignored.
    let plain = region(&fx, Domain::Summer, "plain", &load_effnet());
    let e = Aligner::open(&plain, &options, AlignerSettings::default())
        .err()
        .expect("a projection for a plain field was ignored")
        .to_string();
    assert!(e.contains("prepared without a season projection"), "{e}");
    // A projection learned for another embedder configuration cannot wrap this one.
    let mut foreign = projection;
    foreign.embedder.preprocessing.push_str(" (other)");
    let e = ProjectedEmbedder::new(Box::new(effnet), foreign, &sha)
        .err()
        .expect("a projection for another embedder was accepted")
        .to_string();
    assert!(e.contains("projection learned for"), "{e}");
}
