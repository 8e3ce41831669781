//! Hostile inputs to fields and regions: files planted in an output directory,
//! damaged or non-finite vectors with valid checksums, grids that lie about their
//! CRS or position, tile names that carry terminal escapes.

use crate::field_common::*;
use embedmatch_core::field::{write_region, FieldMetadata, Region, StorageDtype, MANIFEST_NAME};
use std::path::Path;

fn small_region_meta() -> FieldMetadata {
    meta(grid(12, 10, 8), StorageDtype::F16, 4)
}

fn write_small_region(
    dir: &Path,
    meta: &FieldMetadata,
) -> Result<(), embedmatch_core::field::FieldError> {
    write_region(
        dir,
        meta,
        6,
        |_, _| true,
        |r, c, out| {
            cell_vector(r, c, out);
            true
        },
        &|_| {},
    )
    .map(|_| ())
}

/// An interrupted region write whose directory gained a `region.json.partial`
/// symlink: finishing the write must not write through the link (outside the
/// directory), and must not leave `region.json` a link.
#[cfg(unix)]
#[test]
fn a_planted_manifest_link_is_refused_not_followed() {
    let outside = tempfile::tempdir().unwrap();
    let target = outside.path().join("precious.txt");
    std::fs::write(&target, b"keep me").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let region = dir.path().join("region");
    let meta = small_region_meta();
    write_small_region(&region, &meta).unwrap();
    // The write "was interrupted" before its manifest.
    std::fs::remove_file(region.join(MANIFEST_NAME)).unwrap();
    let link = region.join(format!("{MANIFEST_NAME}.partial"));
    std::os::unix::fs::symlink(&target, &link).unwrap();

    let err = write_small_region(&region, &meta).expect_err("a planted link");
    let text = err.to_string();
    assert!(text.contains("region.json.partial"), "{text}");
    assert!(text.contains("symbolic link"), "{text}");
    assert_eq!(std::fs::read(&target).unwrap(), b"keep me");
    assert!(std::fs::symlink_metadata(region.join(MANIFEST_NAME)).is_err());
    // With the link gone, the same write finishes and its manifest is a plain file.
    std::fs::remove_file(&link).unwrap();
    write_small_region(&region, &meta).unwrap();
    let m = std::fs::symlink_metadata(region.join(MANIFEST_NAME)).unwrap();
    assert!(m.file_type().is_file());
    Region::open(&region).unwrap();
}
