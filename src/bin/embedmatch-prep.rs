//! `embedmatch-prep`: embeds every window of georeferenced imagery into an
//! embedding-field region, once, before a flight.

use embedmatch_cli::commands::prep;
use std::process::ExitCode;

fn main() -> ExitCode {
    embedmatch_cli::main_with::<prep::Args>(prep::run)
}
