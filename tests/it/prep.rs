//! `embedmatch-prep` end to end: SIGKILLed mid-run and resumed it writes the same
//! region as an uninterrupted run; every bad input is a one-line error.

use crate::prep_common::*;
use embedmatch_core::field::{partial_path, EmfInfo, Region, MANIFEST_NAME};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const EXE: &str = crate::cli::PREP;
/// 8 m windows every metre in 64 m tiles: on the 128 m × 96 m raster, 121 × 89
/// cells in 2 × 2 tiles, bands of 32 rows (two per full tile).
pub const PREP_ARGS: [&str; 14] = [
    "--embedder",
    "test-colour",
    "--window-m",
    "8",
    "--stride-m",
    "1",
    "--gsd",
    "0.25",
    "--tile-m",
    "64",
    "--crs",
    "EPSG:32634",
    "--dtype",
    "f16",
];
// Long enough that a poll every 5 ms sees each kill point even when the test
// process is starved by parallel tests on two cores.
pub const BAND_DELAY_MS: &str = "400";

pub fn raster(dir: &Path) -> PathBuf {
    png_raster(dir, "map", (ORIGIN_X, ORIGIN_Y), (512, 384), 0.25, texture)
}

pub fn prep(input: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(EXE)
        .arg(input)
        .arg("--out")
        .arg(out)
        .args(PREP_ARGS)
        .args(extra)
        .output()
        .unwrap()
}

/// Starts a slowed-down prep and SIGKILLs it once `ready()` holds.
pub fn kill_when(input: &Path, out: &Path, extra: &[&str], ready: impl Fn() -> bool) {
    let mut cmd = Command::new(EXE);
    cmd.arg(input)
        .arg("--out")
        .arg(out)
        .args(PREP_ARGS)
        .args(extra)
        .args(["--band-delay-ms", BAND_DELAY_MS]);
    crate::cli::kill_when(cmd, "prep", ready);
}

/// When to kill a run, from the state of its output directory.
type KillPoint = Box<dyn Fn(&Path) -> bool>;

pub fn blocks_done(path: &Path) -> usize {
    EmfInfo::read(path).map(|i| i.blocks_done()).unwrap_or(0)
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn killed_mid_run_and_resumed_gives_the_same_region() {
    let dir = tempfile::tempdir().unwrap();
    let input = raster(dir.path());
    let reference = dir.path().join("reference");
    let full = prep(&input, &reference, &["--json"]);
    assert!(full.status.success(), "{}", stderr(&full));
    let summary: serde_json::Value = serde_json::from_slice(&full.stdout).unwrap();
    assert_eq!(summary["outcome"]["tiles"], 4);
    assert_eq!(summary["outcome"]["grid"]["rows"], 89);
    let first_tile = |out: &Path| out.join("tile_r000_c000.emf");
    // Kill points: inside the first tile (one band of two done), and between tiles
    // (one finished, the next under way).
    let trials: [(&str, KillPoint); 2] = [
        (
            "mid-tile",
            Box::new(move |out: &Path| blocks_done(&partial_path(&first_tile(out))) >= 2),
        ),
        (
            "between tiles",
            Box::new(move |out: &Path| {
                !tile_files(out).is_empty()
                    && partial_path(&out.join("tile_r000_c001.emf")).exists()
            }),
        ),
    ];
    for (name, ready) in trials {
        let out = dir.path().join(name.replace(' ', "-"));
        kill_when(&input, &out, &[], || ready(&out));
        assert!(
            !out.join(MANIFEST_NAME).exists(),
            "{name}: a killed run left a manifest"
        );
        assert!(
            Region::open(&out).is_err(),
            "{name}: a killed run opens as a region"
        );
        let refused = prep(&input, &out, &[]);
        assert!(!refused.status.success());
        assert!(
            stderr(&refused).contains("--resume"),
            "{}",
            stderr(&refused)
        );
        let resumed = prep(&input, &out, &["--resume", "--json"]);
        assert!(resumed.status.success(), "{name}: {}", stderr(&resumed));
        let s: serde_json::Value = serde_json::from_slice(&resumed.stdout).unwrap();
        assert_eq!(s["outcome"]["mode"], "resumed", "{name}");
        let written = s["outcome"]["cells_written"].as_u64().unwrap();
        assert!(
            written > 0 && written < 121 * 89,
            "{name}: resumed run wrote {written} cells"
        );
        assert_same_region(&reference, &out);
        Region::open(&out).unwrap().verify().unwrap();
    }
    let again = prep(&input, &reference, &["--resume"]);
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stdout).contains("already complete"));
}

#[test]
fn the_metadata_records_how_to_remake_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let input = raster(dir.path());
    let out = dir.path().join("r");
    let o = prep(&input, &out, &["--threads", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let region = Region::open(&out).unwrap();
    let tile = region.tiles().next().unwrap().1.unwrap();
    let meta = tile.metadata();
    let p = meta.provenance.as_ref().unwrap();
    assert_eq!(p.tool, "embedmatch-prep");
    assert_eq!(p.tool_version, env!("CARGO_PKG_VERSION"));
    let cmd = p.command.join(" ");
    for part in [
        "--embedder test-colour",
        "--window-m 8",
        "--stride-m 1",
        "--gsd 0.25",
        "--tile-m 64",
        "--dtype f16",
        "--crs EPSG:32634",
    ] {
        assert!(cmd.contains(part), "{cmd}");
    }
    assert!(
        !cmd.contains("--threads") && !cmd.contains("--out"),
        "{cmd}"
    );
    // The raster and its world file, by content.
    let hashes: Vec<&str> = meta.sources.iter().map(|s| s.sha256.as_str()).collect();
    assert_eq!(
        hashes,
        [
            embedmatch_online::prep::inputs::sha256_file(&input).unwrap(),
            embedmatch_online::prep::inputs::sha256_file(&input.with_extension("pgw")).unwrap()
        ]
    );
    assert_eq!(meta.embedder.name, "test-colour");
    assert_eq!(meta.grid.window_m, 8.0);
    assert_eq!(meta.grid.cell_m, 1.0);
    assert_eq!(meta.grid.crs, "EPSG:32634");
    assert_eq!(p.settings["gsd_m"], 0.25);
    // Running the recorded command (with another --out) remakes the same region.
    let again = dir.path().join("again");
    let o = Command::new(EXE)
        .args(&p.command[1..])
        .arg("--out")
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_region(&out, &again);
}

/// Runs prep with `args`, expects failure with a one-line error containing `needle`.
fn expect_error<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S], needle: &str) {
    let o = Command::new(EXE).args(args).output().unwrap();
    let err = stderr(&o);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err}");
}

#[test]
fn bad_inputs_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let input = raster(dir.path());
    let input = input.to_str().unwrap();
    let fixture = |n: &str| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/geotiff")
            .join(n)
            .display()
            .to_string()
    };
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let tc = ["--embedder", "test-colour", "--out", out];
    let with =
        |extra: &[&str]| -> Vec<String> { tc.iter().chain(extra).map(|s| s.to_string()).collect() };
    expect_error(&with(&[]), "no input rasters");
    expect_error(&with(&["/nonexistent/map.tif"]), "/nonexistent/map.tif");
    expect_error(&with(&[&fixture("not_an_image.tif")]), "not_an_image.tif");
    expect_error(&with(&[&fixture("no_georef.tif")]), "no georeferencing");
    expect_error(&with(&[input]), "no CRS");
    let geo = [input, "--crs", "EPSG:32634"];
    expect_error(
        &with(&[&geo[..], &["--stride-m", "20"]].concat()),
        "--stride-m",
    );
    expect_error(
        &with(&[&geo[..], &["--window-m", "-3"]].concat()),
        "--window-m",
    );
    expect_error(
        &with(&[&geo[..], &["--window-m", "1", "--stride-m", "1"]].concat()),
        "px",
    );
    expect_error(&with(&[&geo[..], &["--tile-m", "30"]].concat()), "--tile-m");
    expect_error(&with(&[&geo[..], &["--hfov", "90"]].concat()), "--altitude");
    expect_error(
        &with(&[&geo[..], &["--hfov", "90", "--altitude", "-5"]].concat()),
        "--altitude",
    );
    expect_error(&with(&[input, "--crs", "EPSG:1"]), "EPSG:1");
    expect_error(
        &with(&[&geo[..], &["--bf16"]].concat()),
        "--bf16 is for clip-vit-b32",
    );
    expect_error(
        &with(&[&geo[..], &["--window-m", "2000", "--stride-m", "4"]].concat()),
        "too little",
    );
    let missing = ["--weights", "/nonexistent/w.safetensors"];
    for (model, needle) in [
        ("effnet-lite0", "tools/fetch-weights.sh"),
        ("clip-vit-b32", "/nonexistent/w.safetensors"),
    ] {
        let args: Vec<&str> = [
            input,
            "--crs",
            "EPSG:32634",
            "--out",
            out,
            "--embedder",
            model,
        ]
        .into_iter()
        .chain(missing)
        .collect();
        expect_error(&args, needle);
    }
    assert!(!Path::new(out).exists(), "a refused run created its output");
    // An existing output: refused without --resume; with other settings, refused
    // naming the setting; a directory that is not a prep run is not resumed.
    let ok = Command::new(EXE).args(with(&geo)).output().unwrap();
    assert!(ok.status.success(), "{}", stderr(&ok));
    expect_error(&with(&geo), "--resume");
    expect_error(
        &with(&[&geo[..], &["--resume", "--stride-m", "2"]].concat()),
        "the stride (--stride-m) differs (was 4.0, now 2.0)",
    );
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "x").unwrap();
    let other = other.to_str().unwrap();
    expect_error(
        &[
            input,
            "--crs",
            "EPSG:32634",
            "--embedder",
            "test-colour",
            "--out",
            other,
            "--resume",
        ],
        "no prep run to resume",
    );
}
