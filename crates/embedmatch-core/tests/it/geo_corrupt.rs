//! Randomly corrupted fixtures must give an error or pixels, never a panic.

use embedmatch_core::geo::{OpenOptions, Raster};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

const CASES_PER_FILE: u64 = 150;
const MAX_FLIPS: usize = 8;

fn fixture(name: &str) -> PathBuf {
    crate::inputs::fixture("geotiff").join(name)
}

#[test]
fn corrupted_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let (mut opened, mut decoded) = (0, 0);
    let files = [
        "tiled_deflate.tif",
        "strip_lzw.tif",
        "tiled_planar_zstd.tif",
        "jpeg_ycbcr_tiled.tif",
        "bigtiff_tiled_deflate.tif",
        "rgb16_bigendian_planar_tiled.tif",
        "palette_deflate.tif",
        "jpeg_ycbcr_internal_mask.tif",
    ];
    for name in files {
        let clean = std::fs::read(fixture(name)).unwrap();
        for seed in 0..CASES_PER_FILE {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let mut bytes = clean.clone();
            for _ in 0..rng.random_range(1..=MAX_FLIPS) {
                // Half the flips hit the header and directories, where tags live.
                let limit = if rng.random_bool(0.5) {
                    512.min(bytes.len())
                } else {
                    bytes.len()
                };
                let i = rng.random_range(0..limit);
                bytes[i] = rng.random();
            }
            if rng.random_bool(0.2) {
                let keep = rng.random_range(0..bytes.len());
                bytes.truncate(keep);
            }
            let path = dir.path().join(format!("c{seed}.tif"));
            std::fs::write(&path, &bytes).unwrap();
            let result = std::panic::catch_unwind(|| {
                let r = Raster::open(&path, &OpenOptions::default())?;
                r.read_all().map(|_| ())
            });
            match result {
                Err(_) => panic!("{name} corrupted with seed {seed} panicked"),
                Ok(Ok(())) => {
                    opened += 1;
                    decoded += 1;
                }
                Ok(Err(e)) => {
                    let msg = e.to_string();
                    assert!(msg.contains(&format!("c{seed}.tif")), "{msg}");
                    assert!(!msg.contains('\n'), "{msg}");
                }
            }
        }
    }
    println!(
        "{} corrupted files: {decoded} still decoded, {} gave errors, none panicked",
        files.len() as u64 * CASES_PER_FILE,
        files.len() as u64 * CASES_PER_FILE - opened
    );
}

/// A raster named as a FIFO (or a device) is refused before anything blocks on
/// it: the open used to wait forever for a writer, and prep with it.
#[cfg(unix)]
#[test]
fn a_fifo_or_device_as_a_raster_is_refused_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("map.tif");
    crate::inputs::make_fifo(&fifo);
    let refused = |path: &std::path::Path| match Raster::open(path, &OpenOptions::default()) {
        Ok(_) => panic!("{} opened", path.display()),
        Err(e) => e.to_string(),
    };
    let e = refused(&fifo);
    assert!(e.contains("not a regular file (a FIFO)"), "{e}");
    let e = refused(std::path::Path::new("/dev/zero"));
    assert!(e.contains("not a regular file (a character device)"), "{e}");
}

/// A TIFF whose ExtraSamples lists more samples than a pixel has (found by the
/// `tiff` fuzz target, kept in fuzz/regressions/tiff/): the alpha position
/// underflowed and panicked; it is refused as malformed, naming the tag.
#[test]
fn more_extra_samples_than_samples_is_refused_as_malformed() {
    let path = crate::inputs::repo_root()
        .join("fuzz/regressions/tiff/crash-71884e0d4d131cc03f94568957d32113b7f077de");
    let e = Raster::open(&path, &OpenOptions::default()).expect_err("a malformed TIFF opened");
    assert!(e.to_string().contains("ExtraSamples lists"), "{e}");
}
