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
    baselines_section(&mut s, r);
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

/// The baselines' rows beside each domain's own (only when some ran): the same
/// frames, the same disk, the baselines' own acceptance rules.
fn baselines_section(s: &mut String, r: &SuiteReport) {
    if r.domains.iter().all(|d| d.baselines.is_empty()) {
        return;
    }
    let _ = writeln!(
        s,
        "\n## Baselines on the same frames\n\nThe baselines see each frame rectified north-up with the same pose and search the same e_max disk; each accepts by its own rule. Domains without a `map_raster` have no baseline rows.\n\n| domain | method | ≤1 m | ≤2 m | ≤5 m | median m | accepted | precision ≤2 m | wrong priors accepted | median ms |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for d in r.domains.iter().filter(|d| !d.baselines.is_empty()) {
        for row in std::iter::once(&d.row).chain(&d.baselines) {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {}/{} | {:.1} |",
                d.name,
                row.method,
                pct(Some(row.within_1m)),
                pct(Some(row.within_2m)),
                pct(Some(row.within_5m)),
                metres(row.median_error_m),
                pct(Some(row.acceptance_rate)),
                pct(row.accepted_precision_2m),
                row.wrong_prior_accepted,
                row.wrong_prior_frames,
                row.median_latency_ms
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::metrics::MethodMetrics;
    use crate::suite::DomainResult;
    use embedmatch_core::align::AcceptRule;

    fn row(method: &str, within_1m: f64, median_latency_ms: f64) -> MethodMetrics {
        MethodMetrics {
            method: method.into(),
            frames: 20,
            wrong_prior_frames: 5,
            within_1m,
            within_2m: 0.9,
            within_5m: 1.0,
            median_error_m: Some(0.4),
            p95_error_m: None,
            acceptance_rate: 0.5,
            accepted_precision_2m: None,
            wrong_prior_accepted: 1,
            median_latency_ms,
            p95_latency_ms: 0.0,
        }
    }

    fn domain(name: &str, baselines: Vec<MethodMetrics>) -> DomainResult {
        DomainResult {
            name: name.into(),
            embedder: "effnet-lite0".into(),
            window_m: 8.0,
            frame_width_m: 64.0,
            row: row("embedmatch-search", 0.75, 50.0),
            rule: AcceptRule::default(),
            baselines,
            records: Vec::new(),
        }
    }

    #[test]
    fn baseline_rows_follow_each_domains_own_row_and_only_when_they_ran() {
        let suite = SuiteSpec {
            path: "suite.json".into(),
            domains: Vec::new(),
            baselines: None,
        };
        let report = |domains: Vec<DomainResult>| SuiteReport {
            run_rule_counts: vec![Counts::default(); domains.len()],
            domains,
            families: Vec::new(),
        };
        let without = markdown(&report(vec![domain("a", Vec::new())]), &suite);
        assert!(!without.contains("## Baselines"), "{without}");

        let md = markdown(
            &report(vec![
                domain(
                    "a",
                    vec![row("ncc", 0.25, 23.5), row("aliked_lightglue", 0.5, 812.0)],
                ),
                domain("b", Vec::new()),
            ]),
            &suite,
        );
        let section = md.split("## Baselines on the same frames").nth(1).unwrap();
        let rows: Vec<&str> = section.lines().filter(|l| l.starts_with("| a ")).collect();
        assert_eq!(rows.len(), 3, "{section}");
        assert!(
            rows[0].starts_with("| a | embedmatch-search | 75.0 % |"),
            "{}",
            rows[0]
        );
        assert!(rows[1].starts_with("| a | ncc | 25.0 % |"), "{}", rows[1]);
        assert!(
            rows[2].contains("| aliked_lightglue | 50.0 % |"),
            "{}",
            rows[2]
        );
        assert!(rows[2].ends_with("| – | 1/5 | 812.0 |"), "{}", rows[2]);
        assert!(!section.lines().any(|l| l.starts_with("| b ")), "{section}");
    }
}
