//! The paper's embedder in flight: a field prepared with CLIP ViT-B/32 is aligned
//! against by `embedmatch align`, which loads the model the field records. No
//! pretrained CLIP weights exist here, so the weights are random (the plumbing,
//! the identity checks and the rectification scale are what is tested; random
//! features do not localise).

use embedmatch_embed::clip::random_weights::write_random_weights;
use embedmatch_embed::clip::ClipVisionShape;
use embedmatch_online::{Aligner, AlignerSettings, EmbedderOptions};

use crate::cli::{output_in as run, text};

#[test]
fn a_clip_field_is_aligned_against_with_the_model_it_records() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = |p: &str| d.join(p).display().to_string();
    let weights = d.join("clip.safetensors");
    write_random_weights(&weights, &ClipVisionShape::VIT_B32, 1).unwrap();
    let em = crate::cli::EMBEDMATCH;
    let o = run(
        em,
        &[
            "synth",
            "scene",
            "--out",
            &s("scene"),
            "--size-m",
            "120",
            "--seed",
            "4",
        ],
        d,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let prep = |out: &str, extra: &[&str]| {
        let (raster, weights, out) = (s("scene/summer.tif"), s("clip.safetensors"), s(out));
        let mut a = vec![
            raster.as_str(),
            "--embedder",
            "clip-vit-b32",
            "--weights",
            &weights,
            "--stride-m",
            "8",
            "--out",
            &out,
        ];
        a.extend(extra);
        run(crate::cli::PREP, &a, d)
    };
    let o = prep("field", &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let o = run(
        em,
        &[
            "synth",
            "frame",
            "--raster",
            &s("scene/summer.tif"),
            "--x",
            "430060",
            "--y",
            "5550940",
            "--frame-px",
            "256",
            "--altitude",
            "60",
            "--hfov",
            "36.87",
            "--out",
            &s("frame.png"),
        ],
        d,
    );
    assert!(o.status.success(), "{}", text(&o.stderr));

    // The frame is rectified at the GSD the prep rendered the map's windows at.
    let aligner = Aligner::open(
        &d.join("field"),
        &EmbedderOptions {
            weights: Some(weights.clone()),
            ..Default::default()
        },
        AlignerSettings::default(),
    )
    .unwrap();
    assert_eq!(aligner.embedder().identity().name, "clip-vit-b32");
    assert_eq!(aligner.rectify_gsd_m(), Some(0.25));
    drop(aligner);

    let align = |extra: &[&str]| {
        let mut a = vec![
            "align",
            "--field",
            "field",
            "--frame",
            "frame.png",
            "--prior-x",
            "430066",
            "--prior-y",
            "5550936",
            "--altitude",
            "60",
            "--hfov",
            "36.87",
            "--emax-m",
            "15",
            "--json",
        ];
        a.extend(extra);
        run(em, &a, d)
    };
    let o = align(&["--weights", "clip.safetensors"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(text(&o.stdout).trim()).unwrap();
    let (x, y) = (v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap());
    assert!((x - 430066.0).hypot(y - 5550936.0) <= 15.0, "{v}");
    assert!(v["confidence"]["votes"].as_f64().is_some(), "{v}");
    assert!(v["timings_ms"]["embed"].as_f64().unwrap() > 0.0, "{v}");

    // In bf16 on AMX tiles the frame's vectors agree with f32 to ~1e-3, so the
    // same field accepts them; without AMX-BF16 the option is refused.
    let o = align(&["--weights", "clip.safetensors", "--bf16"]);
    if embedmatch_embed::amx::available() {
        assert!(o.status.success(), "{}", text(&o.stderr));
        let b: serde_json::Value = serde_json::from_str(text(&o.stdout).trim()).unwrap();
        let (s32, s16) = (v["score"].as_f64().unwrap(), b["score"].as_f64().unwrap());
        assert!((s32 - s16).abs() < 1e-2, "f32 {s32} vs bf16 {s16}");
    } else {
        assert!(!o.status.success());
        assert!(text(&o.stderr).contains("AMX-BF16"), "{}", text(&o.stderr));
    }

    // A field prepared in bf16 records it, so that a resume must agree.
    let o = prep("field-bf16", &["--bf16"]);
    if embedmatch_embed::amx::available() {
        assert!(o.status.success(), "{}", text(&o.stderr));
        let region = embedmatch_core::field::Region::open(&d.join("field-bf16")).unwrap();
        let tile = region.tiles().next().unwrap().1.unwrap();
        let p = tile.metadata().provenance.clone().unwrap();
        assert_eq!(p.settings["compute"], "bf16");
        assert!(p.command.iter().any(|a| a == "--bf16"), "{:?}", p.command);
    } else {
        assert!(!o.status.success());
        assert!(text(&o.stderr).contains("AMX-BF16"), "{}", text(&o.stderr));
    }

    // Other weights (one value changed) are another model: refused.
    let mut other = std::fs::read(&weights).unwrap();
    let last = other.len() - 1;
    other[last] ^= 0x01;
    std::fs::write(d.join("other.safetensors"), other).unwrap();
    let o = align(&["--weights", "other.safetensors"]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("weights SHA-256 differs"), "{err}");

    // Without --weights the default file is looked for, and its absence says how
    // to get it.
    let o = align(&[]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("clip-vit-base-patch32.safetensors not found") && err.contains("--weights"),
        "{err}"
    );
}
