//! `embedmatch figures`: the paper's figures on a real field and drone raster
//! ([`embedmatch_viz::paper`]).

use super::sim::{cli_error, SimArgs};
use anyhow::Result;
use embedmatch_viz::paper::{draw, FigureSpec, FiguresError};
use std::path::PathBuf;

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    #[command(flatten)]
    pub sim: SimArgs,
    /// Satellite raster the field was made from (the Fig. 5 background; without it
    /// the field's PCA-RGB is drawn instead).
    #[arg(long, num_args = 1..)]
    pub map_raster: Vec<PathBuf>,
    /// An `embedmatch fly` output directory: draws global error vs distance.
    #[arg(long)]
    pub flight: Option<PathBuf>,
    /// Picks the figure frame's pose.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let spec = FigureSpec {
        world: args.sim.world.spec(),
        camera: args.sim.camera.spec(),
        map_raster: args.map_raster,
        flight: args.flight,
        seed: args.seed,
        out: args.out,
    };
    let written = draw(&spec).map_err(|e| match e {
        FiguresError::Run(e) => cli_error(e),
        other => anyhow::Error::new(other),
    })?;
    for p in &written {
        outln!("wrote {}", p.display())?;
    }
    Ok(())
}
