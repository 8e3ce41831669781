//! Hostile inputs to fields and regions: files planted in an output directory,
//! damaged or non-finite vectors with valid checksums, grids that lie about their
//! CRS or position, tile names that carry terminal escapes.

use crate::field_common::*;
use embedmatch_core::field::{
    write_region, EmbeddingField, EmfInfo, FieldError, FieldMetadata, MmapField, Region,
    StorageDtype, MANIFEST_NAME,
};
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

/// Sets component `k` of cell (row, col) of an f16 `.emf` file to `bits` and,
/// when `fix_crc`, recomputes its row block's checksum as an editor would.
fn edit_f16_cell(path: &Path, row: usize, col: usize, k: usize, bits: u16, fix_crc: bool) -> usize {
    let info = EmfInfo::read(path).unwrap();
    let l = info.layout;
    let mut bytes = std::fs::read(path).unwrap();
    let at =
        (l.data_offset + row as u64 * l.row_bytes + col as u64 * l.cell_bytes) as usize + 2 * k;
    bytes[at..at + 2].copy_from_slice(&bits.to_le_bytes());
    let block = row / l.block_rows as usize;
    if fix_crc {
        let range = l.block_byte_range(block as u64);
        let data = &bytes[l.data_offset as usize..];
        let crc = crc32fast::hash(&data[range]);
        let c = l.crc_offset(block as u64) as usize;
        bytes[c..c + 4].copy_from_slice(&crc.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
    block
}

fn write_small_field(dir: &Path) -> std::path::PathBuf {
    write_field(
        &dir.join("f.emf"),
        &meta(grid(12, 10, 8), StorageDtype::F16, 4),
    )
}

/// Samples every lattice node; counts the nodes with coverage.
fn covered_nodes(f: &MmapField) -> usize {
    let g = f.grid().clone();
    let mut out = vec![0.0f32; g.dims];
    (0..g.rows)
        .flat_map(|r| (0..g.cols).map(move |c| (r, c)))
        .filter(|&(r, c)| f.sample(g.cell_center(r, c), &mut out).is_ok())
        .count()
}

/// One NaN component in one cell, its block's checksum fixed: the file opens (the
/// check is lazy), the whole block reads as holes, and the damage is reported
/// naming the file and the block. It used to be sampled as data.
#[test]
fn a_non_finite_component_with_a_fixed_checksum_is_damage() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_small_field(dir.path());
    let block = edit_f16_cell(&path, 5, 3, 2, 0x7e00, true);
    assert_eq!(block, 1);
    let f = MmapField::open(&path).unwrap();
    assert!(f.damage().is_ok(), "nothing read yet");
    assert_eq!(
        covered_nodes(&f),
        12 * 10 - 4 * 10,
        "block 1 (rows 4..8) is out"
    );
    let e = f.damage().unwrap_err();
    assert!(
        matches!(
            e,
            FieldError::NonFiniteBlock {
                block: 1,
                first_row: 4,
                end_row: 8,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains(&path.display().to_string()), "{e}");
    // `inspect --verify` checks the same.
    assert!(matches!(
        f.verify(),
        Err(FieldError::NonFiniteBlock { block: 1, .. })
    ));
}

/// A flipped data byte (checksum not fixed) is found on first read, not only by
/// an explicit verify.
#[test]
fn a_flipped_data_byte_is_found_on_first_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_small_field(dir.path());
    edit_f16_cell(&path, 10, 9, 7, 0x3c01, false);
    let f = MmapField::open(&path).unwrap();
    let g = f.grid().clone();
    let mut out = vec![0.0f32; g.dims];
    assert!(f.sample(g.cell_center(10, 9), &mut out).is_err());
    assert!(f.sample(g.cell_center(1, 1), &mut out).is_ok());
    let e = f.damage().unwrap_err();
    assert!(
        matches!(
            e,
            FieldError::ChecksumMismatch {
                block: 2,
                first_row: 8,
                end_row: 12,
                ..
            }
        ),
        "{e}"
    );
}

/// Replaces `from` by `to` (same length) in the metadata JSON of an `.emf` file
/// and recomputes the header checksum, as an editor would.
fn rewrite_metadata(path: &Path, from: &str, to: &str) {
    assert_eq!(from.len(), to.len());
    let mut bytes = std::fs::read(path).unwrap();
    let json_len = u64::from_le_bytes(bytes[16..24].try_into().unwrap()) as usize;
    let json = std::str::from_utf8(&bytes[64..64 + json_len])
        .unwrap()
        .to_string();
    assert!(json.contains(from), "{json}");
    let json = json.replacen(from, to, 1);
    bytes[64..64 + json_len].copy_from_slice(json.as_bytes());
    let mut h = crc32fast::Hasher::new();
    h.update(&bytes[..56]);
    h.update(json.as_bytes());
    let crc = h.finalize();
    bytes[56..60].copy_from_slice(&crc.to_le_bytes());
    std::fs::write(path, bytes).unwrap();
}

/// A field that claims a geographic CRS for its metre coordinates, or an origin
/// no map has, is refused at open with one error naming the file (it used to
/// align and print a latitude of 5 550 899°).
#[test]
fn a_geographic_crs_or_an_absurd_origin_is_refused_at_open() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = grid(12, 10, 8);
    g.crs = "EPSG:32634".into();
    let m = meta(g, StorageDtype::F16, 4);
    let geographic = write_field(&dir.path().join("geo.emf"), &m);
    MmapField::open(&geographic).unwrap();
    rewrite_metadata(&geographic, "\"EPSG:32634\"", "\"EPSG:4326 \"");
    let e = MmapField::open(&geographic)
        .err()
        .expect("EPSG:4326 refused");
    assert!(matches!(e, FieldError::InvalidMetadata { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.starts_with(&geographic.display().to_string()),
        "{text}"
    );
    assert!(text.contains("geographic"), "{text}");

    let far = write_field(&dir.path().join("far.emf"), &m);
    rewrite_metadata(&far, "\"origin_x\": 1000.0", "\"origin_x\": 1.0e12");
    let e = MmapField::open(&far).err().expect("origin 1e12 refused");
    let text = e.to_string();
    assert!(text.contains("grid origin (1e12, 5000)"), "{text}");
}
