//! The command line of embedmatch: both binaries (`embedmatch`, `embedmatch-prep`)
//! parse their arguments here, call the libraries, and print. Errors become one
//! line at this edge ([`error_line`]); nothing a library user needs lives here.

/// `println!` that returns the write's error instead of panicking (see [`stdout`]).
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::stdout::write_line(format_args!($($arg)*))
    };
}

pub mod choice;
pub mod commands;
pub mod error_line;
pub mod stdout;

use clap::Parser;
use std::process::ExitCode;

/// The `main` of both binaries: parses `P`, runs it, and turns the outcome into an
/// exit code. Help and version go to stdout as clap prints them; a usage error is
/// clap's first line (exit 2); a failure is `error: ` and the error's one line
/// (exit 1, or 75 where trying again later can succeed); a reader of stdout that went away ends it quietly (exit 141, see
/// [`stdout::EXIT_BROKEN_PIPE`]).
pub fn main_with<P: Parser>(run: impl FnOnce(P) -> anyhow::Result<()>) -> ExitCode {
    let parsed = match P::try_parse() {
        Ok(parsed) => parsed,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            let text = e.to_string();
            eprintln!(
                "{}",
                text.lines().next().unwrap_or("error: invalid arguments")
            );
            return ExitCode::from(2);
        }
    };
    match run(parsed) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if stdout::is_broken_pipe(&e) => ExitCode::from(stdout::EXIT_BROKEN_PIPE),
        Err(e) => {
            eprintln!("error: {}", error_line::one_line(&e));
            ExitCode::from(error_line::exit_status(&e))
        }
    }
}
