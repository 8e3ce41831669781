//! Hostile or failing surroundings, from the outside: stdout that fails (a closed
//! pipe, a full disk, closed from the start), regions whose manifests or tiles lie.
//! Each gets one line (or, for a reader that went away, silence), a non-zero exit
//! and no panic.

use crate::cli::{command, text, EMBEDMATCH};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};

/// A synthetic region of many small tiles, so that `inspect` prints a lot.
fn synth_region(dir: &Path) -> PathBuf {
    let out = dir.join("reg");
    let o = command(EMBEDMATCH)
        .args(["synth-field", "--out"])
        .arg(&out)
        .args(["--size-m", "2000", "2000", "--cell-m", "10", "--dims", "4"])
        .args(["--corr-m", "50", "--seed", "1", "--tile-m", "100"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    out
}

fn inspect_with_stdout(region: &Path, stdout: Stdio) -> Output {
    command(EMBEDMATCH)
        .arg("inspect")
        .arg(region)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

/// A reader that went away: no panic (it was exit 101 with a backtrace), no
/// error line, exit 141 as for a tool SIGPIPE killed.
#[test]
fn a_closed_pipe_on_stdout_ends_quietly_with_141() {
    let dir = tempfile::tempdir().unwrap();
    let region = synth_region(dir.path());
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = inspect_with_stdout(&region, writer.into());
    assert_eq!(o.status.code(), Some(141), "{}", text(&o.stderr));
    assert_eq!(text(&o.stderr), "");
}

/// A full disk under stdout is one error line and exit 1, not a panic.
#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_under_stdout_is_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let region = synth_region(dir.path());
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = inspect_with_stdout(&region, full.into());
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert_eq!(
        stderr,
        "error: stdout: cannot write: No space left on device (os error 28)\n"
    );
}

/// Stdout closed from the start (`>&-`): the runtime hands the process
/// `/dev/null`, so the stream used to answer into nothing, exit 0 and report
/// fixes nobody got. It is refused before the field is even opened.
#[cfg(target_os = "linux")]
#[test]
fn a_stream_with_stdout_closed_from_the_start_is_refused() {
    use std::os::unix::process::CommandExt;
    let stream = |close_stdout: bool| {
        let mut cmd = command(EMBEDMATCH);
        cmd.args(["align", "--stream", "--field", "/nonexistent/region"])
            .stdin(Stdio::null())
            .stderr(Stdio::piped());
        if close_stdout {
            // SAFETY: close(2) is async-signal-safe, as pre_exec requires.
            unsafe {
                cmd.pre_exec(|| {
                    libc::close(libc::STDOUT_FILENO);
                    Ok(())
                });
            }
        }
        cmd.output().unwrap()
    };
    let o = stream(true);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        text(&o.stderr),
        "error: --stream: stdout is closed: the stream's responses would reach no one\n"
    );
    // With stdout open the same command gets as far as the field.
    let o = stream(false);
    assert!(
        text(&o.stderr).contains("/nonexistent/region"),
        "{}",
        text(&o.stderr)
    );
}

/// A manifest whose tile name carries terminal escapes (OSC title, CSI clear)
/// and a NUL: refused at manifest read, and the error line holds no raw control
/// byte (the name used to reach the terminal as it was).
#[test]
fn a_tile_name_with_terminal_escapes_is_refused_and_printed_escaped() {
    let dir = tempfile::tempdir().unwrap();
    let region = synth_region(dir.path());
    let manifest = region.join("region.json");
    let json = std::fs::read_to_string(&manifest).unwrap();
    let hostile = "\u{1b}]0;pwned\u{7}\u{1b}[2J\u{0}tile.emf";
    let json_name = serde_json::to_string(hostile).unwrap();
    let json = json.replacen("\"tile_r000_c000.emf\"", &json_name, 1);
    std::fs::write(&manifest, json).unwrap();
    let o = inspect_with_stdout(&region, Stdio::piped());
    assert_eq!(o.status.code(), Some(1));
    assert!(
        !o.stderr.iter().any(|b| b.is_ascii_control() && *b != b'\n'),
        "raw control bytes in {:?}",
        text(&o.stderr)
    );
    let stderr = text(&o.stderr);
    assert!(stderr.contains("control character"), "{stderr}");
    assert!(stderr.contains("\\u{1b}]0;pwned"), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
}

/// `embedmatch-prep` whose stdout is a full disk: the region is written and
/// complete (region.json last, every tile verified), and the summary that could
/// not be printed is one error line and exit 1 — it used to panic with exit 101
/// after a complete run.
#[cfg(target_os = "linux")]
#[test]
fn prep_with_stdout_on_a_full_disk_leaves_a_complete_region_and_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("region");
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = command(crate::cli::PREP)
        .arg(crate::inputs::fixture("geotiff/epsg32734.tif"))
        .args(["--embedder", "test-colour", "--out"])
        .arg(&out)
        .stdout(full)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert_eq!(
        stderr,
        "error: stdout: cannot write: No space left on device (os error 28)\n"
    );
    let verify = command(EMBEDMATCH)
        .args(["inspect", "--verify"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(verify.status.success(), "{}", text(&verify.stderr));
    assert!(out.join("region.json").is_file());
}

/// A FIFO named as prep's raster is refused before anything opens it for
/// reading (which would block until a writer came), with one line naming it,
/// and no output directory is made.
#[cfg(unix)]
#[test]
fn prep_refuses_a_fifo_as_its_raster_without_blocking_or_writing() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("map.tif");
    crate::inputs::make_fifo(&fifo);
    let out = dir.path().join("region");
    let started = std::time::Instant::now();
    let o = command(crate::cli::PREP)
        .arg(&fifo)
        .args(["--embedder", "test-colour", "--out"])
        .arg(&out)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("{}", fifo.display()))
            && stderr.contains("not a regular file (a FIFO)"),
        "{stderr}"
    );
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        !out.exists(),
        "an output directory was made for a refused input"
    );
    assert!(started.elapsed() < std::time::Duration::from_secs(60));
}
