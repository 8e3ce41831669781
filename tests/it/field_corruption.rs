//! Damaged files: every kind of damage gives one clear error, never a panic or a
//! wrong number; the CLI exits non-zero with a one-line message.

use crate::field_common::*;
use embedmatch_core::field::{
    partial_path, EmfInfo, FieldError, FieldWriter, MmapField, StorageDtype,
};
use proptest::prelude::*;
use std::path::{Path, PathBuf};

fn fixture(dir: &Path) -> PathBuf {
    write_field(
        &dir.join("good.emf"),
        &meta(grid(20, 7, 5), StorageDtype::F32, 4),
    )
}

fn damaged(dir: &Path, name: &str, edit: impl FnOnce(&mut Vec<u8>)) -> PathBuf {
    let mut bytes = std::fs::read(fixture_path(dir)).unwrap();
    edit(&mut bytes);
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn fixture_path(dir: &Path) -> PathBuf {
    let p = dir.join("good.emf");
    if !p.exists() {
        fixture(dir);
    }
    p
}

/// Runs `embedmatch inspect ARGS…`; returns (success, stdout, stderr).
fn inspect(args: &[&str]) -> (bool, String, String) {
    let mut all = vec!["inspect"];
    all.extend_from_slice(args);
    crate::cli::embedmatch(&all)
}

fn assert_one_line_cli_error(path: &Path, expect: &str) {
    let (ok, _, stderr) = inspect(&[path.to_str().unwrap()]);
    assert!(!ok, "{}: inspect must fail", path.display());
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "one line expected: {stderr}"
    );
    assert!(
        stderr.contains(expect),
        "{stderr:?} should mention {expect:?}"
    );
    assert!(
        stderr.contains(path.file_name().unwrap().to_str().unwrap()),
        "{stderr:?} names the file"
    );
}

#[test]
fn a_flipped_data_byte_is_found_by_verify_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = fixture_path(dir.path());
    let info = EmfInfo::read(&good).unwrap();
    let l = info.layout;
    // A byte in row 13: block 3 (rows 12..16).
    let at = (l.data_offset + 13 * l.row_bytes + 9) as usize;
    let bad = damaged(dir.path(), "flipped.emf", |b| b[at] ^= 0x01);
    // Opening stays O(1): it does not read the data, so it succeeds...
    let field = MmapField::open(&bad).unwrap();
    // ...and verification finds the block.
    match field.verify() {
        Err(FieldError::ChecksumMismatch {
            block,
            first_row,
            end_row,
            ..
        }) => {
            assert_eq!((block, first_row, end_row), (3, 12, 16));
        }
        other => panic!("expected a checksum mismatch, got {other:?}"),
    }
    MmapField::open(&good).unwrap().verify().unwrap();
    let (ok, stdout, _) = inspect(&[good.to_str().unwrap(), "--verify"]);
    assert!(ok && stdout.contains("checksums:   ok"), "{stdout}");
    let (ok, _, stderr) = inspect(&[bad.to_str().unwrap(), "--verify"]);
    assert!(!ok);
    assert!(stderr.contains("row block 3 (rows 12..16)"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
}

#[test]
fn damaged_headers_each_give_one_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let good = fixture_path(dir.path());
    let len = std::fs::metadata(&good).unwrap().len() as usize;
    let json_at = embedmatch_core::field::FIXED_HEADER_LEN + 10;
    let state_at = (EmfInfo::read(&good).unwrap().layout.index_offset + 8) as usize;

    type IsKind = fn(&FieldError) -> bool;
    let cases: Vec<(PathBuf, &str, IsKind)> = vec![
        (
            damaged(dir.path(), "reserved.emf", |b| b[61] = 1),
            "reserved",
            |e| matches!(e, FieldError::Corrupt { .. }),
        ),
        (
            damaged(dir.path(), "magic.emf", |b| b[1] = b'X'),
            "wrong magic",
            |e| matches!(e, FieldError::NotEmf { .. }),
        ),
        (
            damaged(dir.path(), "newer.emf", |b| {
                b[8..12].copy_from_slice(&2u32.to_le_bytes())
            }),
            "format version 2 is newer",
            |e| {
                matches!(
                    e,
                    FieldError::NewerVersion {
                        found: 2,
                        supported: 1,
                        ..
                    }
                )
            },
        ),
        (
            damaged(dir.path(), "json.emf", |b| b[json_at] ^= 0x20),
            "header checksum",
            |e| matches!(e, FieldError::Corrupt { .. }),
        ),
        (
            damaged(dir.path(), "offsets.emf", |b| b[26] ^= 0x01),
            "header checksum",
            |e| matches!(e, FieldError::Corrupt { .. }),
        ),
        (
            damaged(dir.path(), "truncated.emf", |b| b.truncate(len - 100)),
            "truncated",
            |e| matches!(e, FieldError::Truncated { .. }),
        ),
        (
            damaged(dir.path(), "stub.emf", |b| b.truncate(30)),
            "truncated",
            |e| matches!(e, FieldError::Truncated { .. }),
        ),
        (
            damaged(dir.path(), "empty.emf", |b| b.clear()),
            "wrong magic",
            |e| matches!(e, FieldError::NotEmf { .. }),
        ),
        (
            damaged(dir.path(), "longer.emf", |b| b.extend_from_slice(&[0; 8])),
            "trailing data",
            |e| matches!(e, FieldError::Corrupt { .. }),
        ),
        (
            damaged(dir.path(), "state.emf", move |b| b[state_at] = 0x55),
            "state word",
            |e| matches!(e, FieldError::Corrupt { .. }),
        ),
    ];
    for (path, expect, is_kind) in cases {
        match MmapField::open(&path) {
            Err(e) => assert!(is_kind(&e), "{}: unexpected error kind {e}", path.display()),
            Ok(_) => panic!("{} opened", path.display()),
        }
        assert_one_line_cli_error(&path, expect);
    }
    assert_one_line_cli_error(&dir.path().join("absent.emf"), "cannot open");
}

#[test]
fn a_partial_file_renamed_to_look_complete_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.emf");
    let writer = FieldWriter::create(&path, meta(grid(8, 4, 2), StorageDtype::F32, 2)).unwrap();
    writer.write_row(0, &[0.5; 8]).unwrap();
    writer.write_row(1, &[0.5; 8]).unwrap();
    drop(writer);
    // inspect describes a partial file, and says it is partial.
    let (ok, stdout, _) = inspect(&[partial_path(&path).to_str().unwrap(), "--json"]);
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["complete"], false);
    assert_eq!(
        (v["blocks_done"].as_u64(), v["blocks_total"].as_u64()),
        (Some(1), Some(4))
    );
    let (ok, _, stderr) = inspect(&[partial_path(&path).to_str().unwrap(), "--verify"]);
    assert!(!ok && stderr.contains("incomplete"), "{stderr}");
    let renamed = dir.path().join("looks_complete.emf");
    std::fs::rename(partial_path(&path), &renamed).unwrap();
    assert!(matches!(
        MmapField::open(&renamed),
        Err(FieldError::Incomplete {
            done: 1,
            total: 4,
            ..
        })
    ));
    assert_one_line_cli_error(&renamed, "incomplete: 1 of 4 row blocks");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]
    /// Any single flipped byte anywhere in the file is caught: by opening (header,
    /// metadata, padding, index) or by verification (data, checksums).
    #[test]
    fn any_flipped_byte_is_caught(pos in 0.0f64..1.0, bit in 0u8..8) {
        let dir = tempfile::tempdir().unwrap();
        let good = fixture(dir.path());
        let mut bytes = std::fs::read(&good).unwrap();
        let at = ((bytes.len() - 1) as f64 * pos) as usize;
        bytes[at] ^= 1 << bit;
        std::fs::write(&good, &bytes).unwrap();
        let caught = match MmapField::open(&good) {
            Err(_) => true,
            Ok(f) => f.verify().is_err(),
        };
        prop_assert!(caught, "flip at byte {} bit {} went unnoticed", at, bit);
    }
}
