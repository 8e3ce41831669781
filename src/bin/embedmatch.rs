//! `embedmatch`: the command-line front end. Handlers parse, call the library, print.

use clap::{Parser, Subcommand};
use embedmatch_cli::commands as cli;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "embedmatch",
    version,
    about = "Align drone frames to a satellite map by window embeddings (Embed Match)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Align a drone frame to an embedding field (one-shot, or --stream JSON lines).
    Align(cli::align::Args),
    /// Robustness run of the optimisers on synthetic embedding fields.
    BenchSynth(cli::bench_synth::Args),
    /// Describe an embedding field file or region; --verify checks every checksum.
    Inspect(cli::inspect::Args),
    /// Write a synthetic embedding field (or a tiled region) to disk.
    SynthField(cli::synth_field::Args),
    /// Synthetic data: procedural aerial scenes, camera frames at known poses.
    Synth(cli::synth_scene::SynthArgs),
    /// Import model weights into the project's safetensors format.
    Model(cli::model::Args),
    /// Embed whole images (CLIP ViT-B/32 or EfficientNet-Lite0) and print the vectors.
    Embed(cli::embed::Args),
    /// Simulated flight over a drone-season raster: odometry alone vs with Embed Match.
    Fly(cli::fly::Args),
    /// Accuracy on rendered frames with known truth, per method (and baselines).
    Eval(cli::eval::Args),
    /// `eval` over a list of appearance domains, with the acceptance rule chosen
    /// by leave-one-domain-out.
    EvalSuite(cli::eval_suite::Args),
    /// The paper's figures (PCA-RGB, MEA surfaces, frames, optimiser paths, SLAM error).
    Figures(cli::figures::Args),
}

fn main() -> ExitCode {
    embedmatch_cli::main_with::<Cli>(|cli| match cli.command {
        Command::Align(args) => cli::align::run(args),
        Command::BenchSynth(args) => cli::bench_synth::run(args),
        Command::Inspect(args) => cli::inspect::run(args),
        Command::SynthField(args) => cli::synth_field::run(args),
        Command::Synth(args) => cli::synth_scene::run(args),
        Command::Model(args) => cli::model::run(args),
        Command::Embed(args) => cli::embed::run(args),
        Command::Fly(args) => cli::fly::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::EvalSuite(args) => cli::eval_suite::run(args),
        Command::Figures(args) => cli::figures::run(args),
    })
}
