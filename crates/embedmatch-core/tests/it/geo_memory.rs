//! Memory of a window read whatever the chunk shape: a raster stored in 1-row
//! strips far wider than the window (GDAL's `BLOCKYSIZE=1`) is read in a child
//! process whose peak resident memory (VmHWM) is measured.

use embedmatch_core::geo::raster::READ_BATCH_BYTES;
use embedmatch_core::geo::{OpenOptions, PixelWindow, Raster};
use std::io::Write;
use std::path::Path;

/// 65 536 px wide, one row per strip: each strip decodes to 256 KiB (RGB plus the
/// validity byte), the window's 2 048 rows touch 512 MiB of strips.
const WIDTH: u32 = 1 << 16;
const HEIGHT: u32 = 2048;
const WINDOW: PixelWindow = PixelWindow {
    col: 1000,
    row: 0,
    width: 512,
    height: HEIGHT,
};
const CACHE_BYTES: usize = 16 << 20;
/// Allocator slack, thread stacks and per-thread decoding buffers above the bound.
const SLACK_BYTES: u64 = 24 << 20;
const CHILD_ENV: &str = "EMBEDMATCH_WIDE_STRIP_CHILD";

/// A classic little-endian RGB GeoTIFF of 1-row DEFLATE strips, all sharing one
/// compressed row (so the file is small).
fn write_wide_strip_tiff(path: &Path) {
    let row: Vec<u8> = (0..WIDTH as usize * 3).map(|i| (i % 251) as u8).collect();
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(&row).unwrap();
    let strip = z.finish().unwrap();
    let n = HEIGHT as usize;
    let mut f = Vec::new();
    f.extend(b"II*\0");
    f.extend(0u32.to_le_bytes()); // IFD offset, patched below
    let strip_at = f.len() as u32;
    f.extend(&strip);
    let offsets_at = f.len() as u32;
    for _ in 0..n {
        f.extend(strip_at.to_le_bytes());
    }
    let counts_at = f.len() as u32;
    for _ in 0..n {
        f.extend((strip.len() as u32).to_le_bytes());
    }
    let bits_at = f.len() as u32;
    f.extend([8u8, 0, 8, 0, 8, 0, 0, 0]);
    let scale_at = f.len() as u32;
    for v in [0.5f64, 0.5, 0.0] {
        f.extend(v.to_le_bytes());
    }
    let tie_at = f.len() as u32;
    for v in [0.0f64, 0.0, 0.0, 430000.0, 5546000.0, 0.0] {
        f.extend(v.to_le_bytes());
    }
    let keys_at = f.len() as u32;
    for v in [1u16, 1, 0, 2, 1024, 0, 1, 1, 3072, 0, 1, 32634] {
        f.extend(v.to_le_bytes());
    }
    let ifd_at = f.len() as u32;
    f[4..8].copy_from_slice(&ifd_at.to_le_bytes());
    // (tag, type, count, value or offset)
    let entries: [(u16, u16, u32, u32); 13] = [
        (256, 4, 1, WIDTH),
        (257, 4, 1, HEIGHT),
        (258, 3, 3, bits_at),
        (259, 3, 1, 8),
        (262, 3, 1, 2),
        (273, 4, n as u32, offsets_at),
        (277, 3, 1, 3),
        (278, 4, 1, 1),
        (279, 4, n as u32, counts_at),
        (284, 3, 1, 1),
        (33550, 12, 3, scale_at),
        (33922, 12, 6, tie_at),
        (34735, 3, 12, keys_at),
    ];
    f.extend((entries.len() as u16).to_le_bytes());
    for (tag, typ, count, value) in entries {
        f.extend(tag.to_le_bytes());
        f.extend(typ.to_le_bytes());
        f.extend(count.to_le_bytes());
        f.extend(value.to_le_bytes());
    }
    f.extend(0u32.to_le_bytes());
    std::fs::write(path, f).unwrap();
}

fn status_kib(field: &str) -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = s.lines().find(|l| l.starts_with(field)).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// The child half: opens the raster named in the environment, reads the window
/// and prints its resident memory before and its peak after.
#[test]
#[ignore = "the child half of a_window_over_1_row_strips_holds_bounded_memory, which runs it"]
fn wide_strip_window_read_child() {
    let path = std::env::var_os(CHILD_ENV).expect("run by the parent test");
    let opts = OpenOptions {
        cache_bytes: CACHE_BYTES,
        ..OpenOptions::default()
    };
    let r = Raster::open(&path, &opts).unwrap();
    let before = status_kib("VmRSS:");
    let w = r.read_window(WINDOW).unwrap();
    let after = status_kib("VmHWM:");
    // The pixels are the file's: column c of the shared row.
    let c = WINDOW.col as usize + 7;
    assert_eq!(w.rgb.get_pixel(7, 100).0[0], ((3 * c) % 251) as u8);
    println!("rss_before_kib {before} hwm_after_kib {after}");
}

#[test]
fn a_window_over_1_row_strips_holds_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wide.tif");
    write_wide_strip_tiff(&path);
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "geo_memory::wide_strip_window_read_child",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "child: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let nums: Vec<u64> = text
        .split_whitespace()
        .skip_while(|w| *w != "rss_before_kib")
        .filter_map(|w| w.parse().ok())
        .take(2)
        .collect();
    assert_eq!(nums.len(), 2, "child output: {text}");
    let grown = (nums[1].saturating_sub(nums[0])) * 1024;
    let window = 4 * u64::from(WINDOW.width) * u64::from(WINDOW.height);
    let touched = 4 * u64::from(WIDTH) * u64::from(HEIGHT);
    let bound = window + CACHE_BYTES as u64 + READ_BATCH_BYTES as u64 + SLACK_BYTES;
    println!(
        "window read over {} MiB of strips: peak grew {} MiB (bound {} MiB)",
        touched >> 20,
        grown >> 20,
        bound >> 20
    );
    assert!(
        grown <= bound,
        "peak memory grew {} MiB reading a {} MiB window, more than {} MiB",
        grown >> 20,
        window >> 20,
        bound >> 20
    );
}
