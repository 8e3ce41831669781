//! Sharded prep through the library: shards written in any order and finished
//! give the bytes of one process; a shard that disagrees with the plan is
//! refused, naming the difference; finishing an incomplete set names the
//! missing shards and writes nothing.

use crate::prep_common::*;
use embedmatch_core::field::{Region, StorageDtype, MANIFEST_NAME};
use embedmatch_core::geo::{Crs, Mosaic};
use embedmatch_online::prep::inputs::{fingerprint, open_mosaic};
use embedmatch_online::prep::shard::ShardManifest;
use embedmatch_online::prep::{
    finish_region, run_prep, PrepError, PrepJob, PrepSettings, RunMode, Shard,
};
use std::path::{Path, PathBuf};
use std::time::Duration;

const GSD: f64 = 0.25;

fn settings() -> PrepSettings {
    small_settings(24.0, StorageDtype::F16)
}

/// Two rasters with a gap between them, so that tiles carry unequal imagery.
struct Inputs {
    _dir: tempfile::TempDir,
    root: PathBuf,
    rasters: Vec<PathBuf>,
    mosaic: Mosaic,
}

fn inputs() -> Inputs {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let a = png_raster(
        &root,
        "west",
        (ORIGIN_X, ORIGIN_Y),
        (384, 288),
        GSD,
        texture,
    );
    let b = png_raster(
        &root,
        "east",
        (ORIGIN_X + 128.0, ORIGIN_Y - 16.0),
        (160, 224),
        GSD,
        |x, y| texture(x + 999, y + 77),
    );
    let rasters = vec![a, b];
    let mosaic = open_mosaic(&rasters, Some(Crs::parse(UTM34N).unwrap()), None).unwrap();
    Inputs {
        _dir: dir,
        root,
        rasters,
        mosaic,
    }
}

fn run(
    inputs: &Inputs,
    out: &Path,
    s: PrepSettings,
    shard: Option<Shard>,
    resume: bool,
) -> Result<embedmatch_online::prep::PrepOutcome, PrepError> {
    let e = QuadrantMeans::new();
    let job = PrepJob {
        mosaic: &inputs.mosaic,
        embedder: &e,
        settings: s,
        sources: fingerprint(&inputs.rasters).unwrap(),
        provenance: test_provenance(),
        out_dir: out.to_path_buf(),
        resume,
        shard,
        windows_per_call: None,
        band_delay: Duration::ZERO,
    };
    run_prep(&job, &|_| {})
}

fn shard(index: usize, count: usize) -> Option<Shard> {
    Some(Shard { index, count })
}

fn listing(dir: &Path) -> Vec<(String, u64)> {
    let mut v: Vec<(String, u64)> = walk(dir)
        .into_iter()
        .map(|p| {
            let len = std::fs::metadata(&p).unwrap().len();
            (p.strip_prefix(dir).unwrap().display().to_string(), len)
        })
        .collect();
    v.sort();
    v
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn shards_in_any_order_then_finish_give_the_bytes_of_one_process() {
    let inputs = inputs();
    let reference = inputs.root.join("whole");
    let whole = run(&inputs, &reference, settings(), None, false).unwrap();
    assert!(whole.tiles >= 12, "{} tiles", whole.tiles);
    for (count, order) in [(3, vec![2, 0, 1]), (5, vec![4, 1, 3, 0, 2]), (1, vec![0])] {
        let out = inputs.root.join(format!("sharded-{count}"));
        let mut tiles = 0;
        for (step, &k) in order.iter().enumerate() {
            let o = run(&inputs, &out, settings(), shard(k, count), false).unwrap();
            assert_eq!(o.mode, RunMode::Fresh);
            assert!(o.coverage.is_none());
            tiles += o.tiles;
            if step + 1 < order.len() {
                assert!(!out.join(MANIFEST_NAME).exists());
                assert!(Region::open(&out).is_err(), "a part opens as a region");
            }
        }
        assert_eq!(tiles, whole.tiles, "{count} shards");
        let finished = finish_region(&out, &|_| {}).unwrap();
        assert!(!finished.already_complete);
        assert_eq!(finished.tiles, whole.tiles);
        assert_same_region(&reference, &out);
        let c = whole.coverage.as_ref().unwrap();
        assert_eq!(finished.coverage.present, c.present);
        // Finishing again checks again and changes nothing.
        let again = finish_region(&out, &|_| {}).unwrap();
        assert!(again.already_complete);
        assert_same_region(&reference, &out);
    }
}

#[test]
fn shards_are_balanced_by_imaged_area_not_by_tile_count() {
    let inputs = inputs();
    let out = inputs.root.join("balanced");
    let count = 4;
    let mut cells = Vec::new();
    for k in 0..count {
        let o = run(&inputs, &out, settings(), shard(k, count), false).unwrap();
        cells.push(o.windows_embedded);
    }
    let total: usize = cells.iter().sum();
    let share = total as f64 / count as f64;
    // One tile of 12 × 12 cells is the most a contiguous cut can be off by.
    for (k, &c) in cells.iter().enumerate() {
        assert!(
            (c as f64 - share).abs() <= 144.0,
            "shard {k}: {c} windows, share {share:.0} ({cells:?})"
        );
    }
    finish_region(&out, &|_| {}).unwrap();
}

#[test]
fn finish_names_the_missing_shards_and_writes_nothing() {
    let inputs = inputs();
    let out = inputs.root.join("incomplete");
    for k in [0, 2] {
        run(&inputs, &out, settings(), shard(k, 4), false).unwrap();
    }
    let before = listing(&out);
    let e = finish_region(&out, &|_| {}).unwrap_err();
    let text = e.to_string();
    assert!(
        matches!(&e, PrepError::ShardsUnfinished { missing, count: 4, .. } if missing == &[1, 3]),
        "{text}"
    );
    assert!(text.contains("2 of 4 shards not finished (1, 3)"), "{text}");
    assert_eq!(listing(&out), before, "finish wrote something");
    assert!(!out.join(MANIFEST_NAME).exists());
}

#[test]
fn a_shard_with_other_settings_or_another_count_is_refused() {
    let inputs = inputs();
    let out = inputs.root.join("mixed");
    run(&inputs, &out, settings(), shard(0, 2), false).unwrap();
    let other = PrepSettings {
        stride_m: 4.0,
        ..settings()
    };
    let refusals = [
        (run(&inputs, &out, other, shard(1, 2), false), "the stride"),
        (
            run(&inputs, &out, settings(), shard(1, 3), false),
            "the shard count",
        ),
        (
            run(
                &inputs,
                &out,
                PrepSettings {
                    dtype: StorageDtype::F32,
                    ..settings()
                },
                shard(1, 2),
                false,
            ),
            "the storage dtype",
        ),
        (
            run(&inputs, &out, settings(), None, true),
            "the shard count",
        ),
    ];
    for (result, named) in refusals {
        let e = result.unwrap_err();
        assert!(matches!(e, PrepError::ResumeMismatch { .. }), "{e}");
        assert!(e.to_string().contains(named), "{named}: {e}");
    }
    // The shard that agrees still joins.
    let o = run(&inputs, &out, settings(), shard(1, 2), false).unwrap();
    assert_eq!(o.mode, RunMode::Fresh);
    finish_region(&out, &|_| {}).unwrap();
}

#[test]
fn a_shard_run_again_needs_resume_and_then_only_checks() {
    let inputs = inputs();
    let out = inputs.root.join("again");
    run(&inputs, &out, settings(), shard(1, 2), false).unwrap();
    let e = run(&inputs, &out, settings(), shard(1, 2), false).unwrap_err();
    assert!(
        matches!(e, PrepError::ShardBegun { finished: true, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("--resume"), "{e}");
    let o = run(&inputs, &out, settings(), shard(1, 2), true).unwrap();
    assert_eq!(o.mode, RunMode::AlreadyComplete);
    assert_eq!(o.cells_written, 0);
    // A shard that never ran starts fresh with --resume too (what a scheduler
    // that always passes it needs).
    let o = run(&inputs, &out, settings(), shard(0, 2), true).unwrap();
    assert_eq!(o.mode, RunMode::Fresh);
}

#[test]
fn a_tile_changed_after_its_shard_finished_stops_finish() {
    let inputs = inputs();
    let out = inputs.root.join("tampered");
    for k in 0..2 {
        run(&inputs, &out, settings(), shard(k, 2), false).unwrap();
    }
    let m = ShardManifest::read(&out, Shard { index: 1, count: 2 })
        .unwrap()
        .unwrap();
    let victim = out.join(&m.tiles[0].file);
    let mut bytes = std::fs::read(&victim).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&victim, bytes).unwrap();
    let e = finish_region(&out, &|_| {}).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, PrepError::ShardDisagrees { .. }), "{text}");
    assert!(
        text.contains("shard 1/2") && text.contains(&m.tiles[0].file),
        "{text}"
    );
    assert!(!out.join(MANIFEST_NAME).exists());
}
