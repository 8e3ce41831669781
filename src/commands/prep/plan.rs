//! `embedmatch-prep --plan-only`: what a run would write and cost, writing nothing.

use embedmatch_online::prep::{estimate_plan, PlanEstimate, PrepJob};

pub fn run(job: &PrepJob, shards: Option<usize>, json: bool) -> anyhow::Result<()> {
    let estimate = estimate_plan(job, shards, true)?;
    if json {
        let mut v = serde_json::to_value(&estimate)?;
        v["machine_hours"] = estimate.machine_hours().into();
        v["shard_hours"] = estimate.shard_hours().into();
        outln!("{}", serde_json::to_string(&v)?)?;
    } else {
        print_estimate(&estimate)?;
    }
    Ok(())
}

fn print_estimate(e: &PlanEstimate) -> anyhow::Result<()> {
    outln!("plan      {}", super::lattice(&e.grid, &e.grid.crs))?;
    outln!(
        "  tiles     {} to write, {} of the lattice skipped (no imagery)",
        e.tiles,
        e.skipped_tiles
    )?;
    outln!(
        "  imaged    about {:.0} of {} cells, {:.2} km²",
        e.imaged_cells,
        e.cells,
        e.imaged_km2
    )?;
    for (i, f) in e.field_bytes.iter().enumerate() {
        outln!(
            "  field     {:>5}  {:.2} GB{}",
            f.dtype.to_string(),
            f.bytes as f64 / 1e9,
            if i == 0 { "  (this run)" } else { "" }
        )?;
    }
    if let Some(m) = &e.measured {
        outln!(
            "  measured  {} windows in {:.2} s (render {:.2} s, embed {:.2} s): {:.0} windows/s on {} with {} threads",
            m.windows,
            m.render_seconds + m.embed_seconds,
            m.render_seconds,
            m.embed_seconds,
            m.windows_per_second,
            m.cpu.as_deref().unwrap_or("an unnamed CPU"),
            m.threads
        )?;
        if let Some(b) = m.peak_rss_bytes {
            outln!(
                "  memory    about {:.0} MB resident per process",
                b as f64 / 1e6
            )?;
        }
    }
    if let Some(h) = e.machine_hours() {
        outln!("  cost      {h:.2} machine-hours on machines like this one")?;
    }
    if let (Some(s), Some(h)) = (&e.shards, e.shard_hours()) {
        outln!(
            "  shards    {}: the largest has {} tiles, about {h:.2} h on one such machine each",
            s.count,
            s.largest_tiles
        )?;
    }
    Ok(())
}
