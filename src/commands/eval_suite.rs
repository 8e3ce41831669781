//! `embedmatch eval-suite SUITE.json`: `eval` over appearance domains and the
//! leave-one-domain-out choice of the acceptance rule
//! ([`embedmatch_sim::suite`]).

use super::sim::cli_error;
use anyhow::Result;
use embedmatch_sim::eval::Baselines;
use embedmatch_sim::suite::{run_suite, SuiteSpec};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// The suite file: domains (field, drone raster, settings) and shared defaults.
    pub suite: PathBuf,
    /// Output directory: suite.md, suite.json, rule.json and one eval folder per domain.
    #[arg(long)]
    pub out: PathBuf,
    /// Also run tools/baselines.py on every domain that names its `map_raster`
    /// (OpenCV: `tools/setup-baselines.sh`; the learned peers where
    /// `tools/setup-peers.sh` has run).
    #[arg(long)]
    pub baselines: bool,
}

pub fn run(args: Args) -> Result<()> {
    let mut suite = SuiteSpec::read(&args.suite).map_err(cli_error)?;
    if args.baselines {
        suite.baselines = Some(Baselines {
            script: Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/baselines.py"),
            python: super::eval::baselines_python(),
        });
    }
    let n = suite.domains.len();
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:30} {pos}/{len} alignments ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut current = String::new();
    let mut k = 0;
    let report = run_suite(&suite, &args.out, &mut |name, p| {
        if name != current {
            current = name.to_string();
            k += 1;
            bar.set_message(format!("domain {k}/{n} {name}"));
            bar.set_length(p.total as u64);
        }
        bar.set_position(p.done as u64);
    })
    .map_err(cli_error)?;
    bar.finish_and_clear();
    let md = std::fs::read_to_string(args.out.join("suite.md"))?;
    outln!("{md}")?;
    outln!(
        "wrote {} ({} domains)",
        args.out.join("suite.json").display(),
        report.domains.len()
    )?;
    Ok(())
}
