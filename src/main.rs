//! `embedmatch`: the command-line front end. Handlers parse, call the library, print.

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "embedmatch", version, about = "Align drone frames to a satellite map by window embeddings (Embed Match)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Robustness run of the optimisers on synthetic embedding fields.
    BenchSynth(cli::bench_synth::Args),
    /// Embed whole images (CLIP ViT-B/32 or EfficientNet-Lite0) and print the vectors.
    Embed(cli::embed::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::BenchSynth(args) => cli::bench_synth::run(args),
        Command::Embed(args) => cli::embed::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes, outermost first.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
