//! The bodies of the fuzz targets: each feeds outside bytes to one parser through
//! the public API, as a user's file or request would reach it, and touches what
//! the parser returns. A panic, an abort or an unbounded allocation is a finding;
//! an error is the expected outcome for almost every input.
//!
//! This file holds the targets of `embedmatch-core`'s parsers; harness_models.rs
//! those of the weights importers and the stream (they need the `models`
//! feature of the fuzz crate, which builds candle). Shared by the fuzz targets
//! (`fuzz_targets/*.rs`) and by the replay tests of the saved corpora and crash
//! inputs (`crates/embedmatch-core/tests/it/fuzz_replay.rs` for these,
//! `tests/it/fuzz_replay.rs` for the others), which include the files by path.
#![allow(dead_code)]

use std::path::PathBuf;

/// The largest window read from a fuzzed raster (pixels per side).
const MAX_READ_SIDE: u32 = 256;

/// Quiets the panic message of panics the code under test catches itself (the
/// codecs run third-party decoders under `catch_unwind`); a panic that escapes
/// is still a crash (the fuzzer aborts, the replay test fails).
pub fn init() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| std::panic::set_hook(Box::new(|_| {})));
}

/// A scratch directory of this process and thread.
pub fn scratch() -> PathBuf {
    let d = std::env::temp_dir()
        .join(format!(
            "embedmatch-fuzz-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ))
        .to_string_lossy()
        .replace(['(', ')'], "");
    let d = PathBuf::from(d);
    std::fs::create_dir_all(&d).expect("scratch directory");
    d
}

pub fn write(name: &str, data: &[u8]) -> PathBuf {
    let p = scratch().join(name);
    std::fs::write(&p, data).expect("scratch file");
    p
}

/// GeoTIFF (any codec): open, describe, read the first and the last window.
pub fn tiff(data: &[u8]) {
    use embedmatch_core::geo::{OpenOptions, PixelWindow, Raster};
    let p = write("in.tif", data);
    let opts = OpenOptions {
        cache_bytes: 8 << 20,
        ..OpenOptions::default()
    };
    let Ok(r) = Raster::open(&p, &opts) else {
        return;
    };
    let _ = r.description().len();
    let (w, h) = (r.width().min(MAX_READ_SIDE), r.height().min(MAX_READ_SIDE));
    let _ = r.read_window(PixelWindow::new(0, 0, w, h));
    let (x, y) = (i64::from(r.width() - w), i64::from(r.height() - h));
    let _ = r.read_window(PixelWindow::new(x, y, w, h));
}

/// An `.emf` tile: header, metadata JSON, index; then every cell is read (each
/// row block's CRC and finite check run on first use) and the file verified.
pub fn emf(data: &[u8]) {
    use embedmatch_core::field::{open_field, verify_file};
    let p = write("tile.emf", data);
    let _ = verify_file(&p);
    let Ok(f) = open_field(&p) else {
        return;
    };
    let g = f.grid().clone();
    let dims = f.dims();
    let mut out = vec![0f32; dims];
    for row in 0..g.rows.min(64) {
        for col in 0..g.cols.min(64) {
            let mut terms = [(1.0f32, &mut out[..])];
            let _ = f.accumulate_cell(row, col, &mut terms);
        }
    }
    let _ = f.damage();
}

/// The seed region's tiles (made by tools/fuzz.sh), found
/// from the package being built: the fuzz crate or the repository root.
fn region_seed_dir() -> Option<PathBuf> {
    let base = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    [base.join("seeds/region"), base.join("fuzz/seeds/region")]
        .into_iter()
        .find(|d| d.is_dir())
}

/// A region manifest (`region.json`) beside the seed region's valid tiles.
pub fn region(data: &[u8]) {
    use embedmatch_core::field::Region;
    let dir = scratch().join("region");
    if !dir.is_dir() {
        std::fs::create_dir_all(&dir).expect("region directory");
        for tile in region_seed_dir()
            .map(|d| d.read_dir().expect("seed tiles"))
            .into_iter()
            .flatten()
        {
            let tile = tile.expect("seed tile").path();
            if tile.extension().is_some_and(|e| e == "emf") {
                std::fs::copy(&tile, dir.join(tile.file_name().expect("name"))).expect("seed tile");
            }
        }
    }
    std::fs::write(dir.join("region.json"), data).expect("manifest");
    if let Ok(r) = Region::open(&dir) {
        let _ = r.verify();
    }
}

/// EXIF/XMP metadata of a photo (JPEG, TIFF, PNG bytes).
pub fn exif(data: &[u8]) {
    use embedmatch_core::camera::exif::PhotoMetadata;
    if let Ok(m) = PhotoMetadata::parse(data, "fuzz") {
        let _ = (m.heading_deg(), m.pitch_from_nadir_deg(), m.roll_deg());
        let _ = m.focal_px(4000);
    }
}
