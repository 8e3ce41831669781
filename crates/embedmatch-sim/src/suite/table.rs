//! The suite's markdown: per domain, accuracy and the built-in rule's
//! acceptance; then each rule family's leave-one-domain-out result.

use super::lodo::MIN_PRECISION;
use super::records::{Bars, Counts, Verdict};
use super::{SuiteReport, SuiteSpec};
use std::fmt::Write;

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.1} %", 100.0 * v))
}

fn metres(v: Option<f64>) -> String {
    v.map_or_else(|| "∞".into(), |v| format!("{v:.2}"))
}

fn counts_cells(c: &Counts) -> String {
    format!(
        "{} | {} ({}/{}) | {} ({}/{}) | {}/{}",
        pct(Some(c.accepted_share())),
        pct(c.precision()),
        c.accepted_good,
        c.accepted,
        pct(c.recall()),
        c.accepted_good,
        c.good,
        c.wrong_accepted,
        c.wrong_priors
    )
}

pub(super) fn markdown(r: &SuiteReport, suite: &SuiteSpec) -> String {
    let mut s = String::new();
    let embedders: Vec<&str> = {
        let mut v: Vec<&str> = r.domains.iter().map(|d| d.embedder.as_str()).collect();
        v.dedup();
        v
    };
    let _ = writeln!(
        s,
        "# Appearance-domain suite\n\n{} domains from {}; embedder {}. Precision: accepted fixes within 2 m over every accepted fix (wrong priors included); recall: accepted share of the correct-prior fixes within 2 m.\n",
        r.domains.len(),
        suite.path.display(),
        embedders.join(", ")
    );
    let _ = writeln!(
        s,
        "## Accuracy, and the rule the runs used\n\n| domain | frame m | frames | ≤1 m | ≤2 m | ≤5 m | median m | accepted | precision | recall | wrong priors accepted | rule |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for (d, c) in r.domains.iter().zip(&r.run_rule_counts) {
        let row = &d.row;
        let _ = writeln!(
            s,
            "| {} | {:.0} | {} | {} | {} | {} | {} | {} | {} |",
            d.name,
            d.frame_width_m,
            row.frames,
            pct(Some(row.within_1m)),
            pct(Some(row.within_2m)),
            pct(Some(row.within_5m)),
            metres(row.median_error_m),
            counts_cells(c),
            Bars::of_rule(&d.rule).describe()
        );
    }
    for f in &r.families {
        let _ = writeln!(
            s,
            "\n## Leave one domain out: rules on {}\n\nFor each domain, the rule chosen on all the others (≥ {:.0} % precision and no wrong prior accepted on each, the most accepted fixes within 2 m pooled), measured on that domain.\n\n| held-out domain | rule chosen without it | accepted | precision | recall | wrong priors accepted |\n|---|---|---|---|---|---|",
            f.family.name(),
            100.0 * MIN_PRECISION
        );
        for h in &f.held_out {
            match (&h.rule, &h.counts) {
                (Some(b), Some(c)) => {
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} |",
                        h.domain,
                        b.describe(),
                        counts_cells(c)
                    );
                }
                _ => {
                    let _ = writeln!(
                        s,
                        "| {} | none keeps the others at the bar | – | – | – | – |",
                        h.domain
                    );
                }
            }
        }
        match &f.all_domains {
            Some(b) => {
                let mut pooled = Counts::default();
                f.all_domains_counts.iter().for_each(|c| pooled.add(c));
                let _ = writeln!(
                    s,
                    "\nChosen on every domain: **{}** — pooled {}.",
                    b.describe(),
                    counts_cells(&pooled).replace(" | ", "; ")
                );
            }
            None => {
                let _ = writeln!(s, "\nNo rule of this family keeps every domain at the bar.");
            }
        }
    }
    s
}
