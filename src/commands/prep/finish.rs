//! `embedmatch-prep --finish DIR`: completes a region written by shards.

use embedmatch_online::prep::{finish_region, FinishEvent, FinishOutcome};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::Path;

pub fn run(dir: &Path, json: bool) -> anyhow::Result<()> {
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {bytes}/{total_bytes} checked  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let events = |e: FinishEvent| match e {
        FinishEvent::Started { total_bytes } => bar.set_length(total_bytes),
        FinishEvent::Checked { bytes } => bar.inc(bytes),
    };
    let outcome = finish_region(dir, &events).inspect_err(|_| bar.abandon())?;
    bar.finish_and_clear();
    if json {
        outln!("{}", serde_json::to_string(&outcome)?)?;
    } else {
        print_summary(&outcome)?;
    }
    Ok(())
}

fn print_summary(o: &FinishOutcome) -> anyhow::Result<()> {
    let state = if o.already_complete {
        "already complete"
    } else {
        "finished"
    };
    outln!("region {} {state}", o.dir.display())?;
    outln!(
        "  shards    {} checked: {} tiles, {:.1} MB matching their SHA-256 in {:.1} s",
        o.shards,
        o.tiles,
        o.bytes_checked as f64 / 1e6,
        o.seconds
    )?;
    outln!("  lattice   {}", super::lattice(&o.grid, &o.grid.crs))?;
    super::print_coverage(&o.coverage)
}
