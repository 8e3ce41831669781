//! Running the two binaries as a user would: the one helper every end-to-end test
//! uses to start a command, read what it printed, and kill a slowed-down run at a
//! chosen moment.

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

pub const EMBEDMATCH: &str = env!("CARGO_BIN_EXE_embedmatch");
pub const PREP: &str = env!("CARGO_BIN_EXE_embedmatch-prep");

/// How long a slowed-down child may take to reach its kill point.
const CHILD_TIMEOUT: Duration = Duration::from_secs(60);
const POLL: Duration = Duration::from_millis(5);

/// `exe` started in the repository root (where `cache/models` is).
pub fn command(exe: &str) -> Command {
    let mut c = Command::new(exe);
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// Runs `exe args…` in `cwd` to the end.
pub fn output_in<S: AsRef<OsStr>>(exe: &str, args: &[S], cwd: &Path) -> Output {
    Command::new(exe)
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap_or_else(|e| panic!("{exe} does not run: {e}"))
}

/// Runs `exe args…` in the repository root to the end.
pub fn output<S: AsRef<OsStr>>(exe: &str, args: &[S]) -> Output {
    output_in(exe, args, Path::new(env!("CARGO_MANIFEST_DIR")))
}

/// Runs `exe args…`: whether it succeeded, its stdout and its stderr.
pub fn run<S: AsRef<OsStr>>(exe: &str, args: &[S]) -> (bool, String, String) {
    let out = output(exe, args);
    (out.status.success(), text(&out.stdout), text(&out.stderr))
}

/// `embedmatch args…`: whether it succeeded, its stdout and its stderr.
pub fn embedmatch<S: AsRef<OsStr>>(args: &[S]) -> (bool, String, String) {
    run(EMBEDMATCH, args)
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Starts `cmd` (a run slowed down by its test-only delay option) and SIGKILLs
/// it once `ready()` holds; `what` names it in a failure.
pub fn kill_when(mut cmd: Command, what: &str, ready: impl Fn() -> bool) {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{what} does not start: {e}"));
    let start = Instant::now();
    while !ready() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "{what} finished before the kill point"
        );
        assert!(
            start.elapsed() < CHILD_TIMEOUT,
            "{what} never reached the kill point"
        );
        std::thread::sleep(POLL);
    }
    child.kill().unwrap(); // SIGKILL
    assert!(!child.wait().unwrap().success());
}
