//! Writing what a command prints, with the write's errors kept.
//!
//! `println!` panics when stdout fails (a full disk, a reader that went away), and
//! a panic is exit 101 with a backtrace hint instead of one line. Every line a
//! command prints goes through [`write_line`] instead, and `main_with` turns a
//! failed write into its exit: a closed pipe is quiet ([`EXIT_BROKEN_PIPE`]), any
//! other failure is `error: stdout: cannot write: …` and exit 1.

use std::io::Write;

/// Exit status after the reader of stdout went away (EPIPE): 128 + SIGPIPE, what a
/// shell reports for a tool the signal killed (`cat`, `grep` under `head`). It is
/// not 0 because the output was not all delivered; a pipeline whose reader stops
/// early on purpose (`| head`) reports it only under `set -o pipefail`, as with
/// those tools.
pub const EXIT_BROKEN_PIPE: u8 = 141;

/// A write to stdout that failed.
#[derive(Debug, thiserror::Error)]
#[error("stdout: cannot write: {0}")]
pub struct StdoutError(#[source] pub std::io::Error);

/// Writes one line to stdout and flushes it, so that a failure is this line's.
pub fn write_line(args: std::fmt::Arguments<'_>) -> Result<(), StdoutError> {
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush())
        .map_err(StdoutError)
}

/// Whether `e` is, or was caused by, a write into a pipe nobody reads any more.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Whether this process started with stdout closed (`>&-`). The Rust runtime
/// puts `/dev/null` (opened read-write) on a closed standard descriptor before
/// `main`, so everything printed would vanish while the command reports success;
/// a shell's `>/dev/null` opens it write-only, which this does not flag. Some
/// launchers (Python's `subprocess.DEVNULL`) also open it read-write, so only a
/// command whose whole product is stdout (the alignment stream) refuses on it.
#[cfg(target_os = "linux")]
pub fn started_with_stdout_closed() -> bool {
    use std::os::unix::fs::{FileTypeExt, MetadataExt};
    const DEV_NULL_RDEV: u64 = (1 << 8) | 3; // major 1, minor 3
                                             // SAFETY: fcntl(F_GETFL) only reads the descriptor's flags.
    let flags = unsafe { libc::fcntl(libc::STDOUT_FILENO, libc::F_GETFL) };
    if flags < 0 || flags & libc::O_ACCMODE != libc::O_RDWR {
        return false;
    }
    std::fs::metadata("/proc/self/fd/1")
        .is_ok_and(|m| m.file_type().is_char_device() && m.rdev() == DEV_NULL_RDEV)
}

#[cfg(not(target_os = "linux"))]
pub fn started_with_stdout_closed() -> bool {
    false
}
