//! The appearance-domain suite (`embedmatch eval-suite SUITE.json`): `eval` over
//! a list of domains — seasons, sensors, dates, tilts, heights — with one table of
//! accuracy and acceptance per domain, and the acceptance rule chosen by
//! leave-one-domain-out ([`lodo`]).
//!
//! A domain is a field, the raster its frames are rendered from, and the
//! evaluation's settings (appearance change, tilt, altitude, priors). Every
//! domain draws wrong priors (truth beyond e_max) too. The fixes' confidence
//! measures are kept, so the suite can judge any rule on every domain without
//! aligning again.

pub mod lodo;
pub mod records;
mod spec;
mod table;

pub use spec::{DomainSettings, DomainSpec, SuiteSpec, FORMAT_NAME, FORMAT_VERSION};

use crate::eval::metrics::MethodMetrics;
use crate::eval::{evaluate_with_outcomes, EvalSpec};
use crate::world::{output_dir, write_output, Progress, RunError};
use embedmatch_core::align::AcceptRule;
use lodo::{leave_one_out, CountTable, Family, HeldOut};
use records::{Bars, Counts, FixRecord};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One domain's run.
#[derive(Clone, Debug, Serialize)]
pub struct DomainResult {
    pub name: String,
    pub embedder: String,
    pub window_m: f64,
    pub frame_width_m: f64,
    /// Accuracy and acceptance under the rule the run used.
    pub row: crate::eval::metrics::MethodMetrics,
    /// The rule the run used.
    pub rule: AcceptRule,
    /// The baselines' rows on the same frames (with `SuiteSpec::baselines` and
    /// the domain's `map_raster`; empty otherwise).
    pub baselines: Vec<MethodMetrics>,
    #[serde(skip)]
    pub records: Vec<FixRecord>,
}

/// A family's leave-one-domain-out result and its rule chosen on every domain.
#[derive(Clone, Debug, Serialize)]
pub struct FamilyResult {
    pub family: Family,
    pub held_out: Vec<HeldOut>,
    /// Chosen on all domains.
    pub all_domains: Option<Bars>,
    /// That rule's counts per domain.
    pub all_domains_counts: Vec<Counts>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SuiteReport {
    pub domains: Vec<DomainResult>,
    /// The built-in rule's counts per domain (the rule the runs used).
    pub run_rule_counts: Vec<Counts>,
    pub families: Vec<FamilyResult>,
}

/// Runs every domain (each into `out/<domain>/`), then the leave-one-out
/// calibration; writes `suite.md`, `suite.json` and, where every domain has one
/// embedder and window, `rule.json` (the relative family's rule chosen on all
/// domains, as an `--accept-rule` file).
pub fn run_suite(
    suite: &SuiteSpec,
    out: &Path,
    progress: &mut dyn FnMut(&str, Progress),
) -> Result<SuiteReport, RunError> {
    output_dir(out)?;
    let mut domains = Vec::new();
    for d in &suite.domains {
        let mut spec: EvalSpec = d.eval_spec(out.join(&d.slug));
        if let (Some(tool), Some(maps)) = (&suite.baselines, &d.settings.map_raster) {
            spec.baselines = Some(tool.clone());
            spec.map_raster = maps.clone();
        }
        let run = match finished_run(d, &spec) {
            Some(run) => run,
            None => {
                let run = evaluate_with_outcomes(&spec, &mut |p| progress(&d.name, p))
                    .map_err(|e| RunError::step(format!("domain {:?}", d.name), e))?;
                // Written last: a domain folder with this file holds a finished run.
                write_output(&spec.out, DOMAIN_FILE, marker(d, &spec).as_bytes())?;
                run
            }
        };
        let records: Vec<FixRecord> = run.outcomes.iter().map(FixRecord::from_outcome).collect();
        let method = run
            .outcomes
            .first()
            .map(|o| o.method.clone())
            .unwrap_or_default();
        let row = crate::eval::metrics::metrics(&method, &run.outcomes);
        let baselines = if spec.baselines.is_some() {
            run.rows
                .iter()
                .filter(|r| r.method != method)
                .cloned()
                .collect()
        } else {
            Vec::new()
        };
        domains.push(DomainResult {
            name: d.name.clone(),
            embedder: run.embedder.clone(),
            window_m: run.window_m,
            frame_width_m: spec.camera.frame_width_m(),
            row,
            rule: run.rule,
            baselines,
            records,
        });
    }
    let report = calibrate(domains);
    let md = table::markdown(&report, suite);
    write_output(out, "suite.md", md.as_bytes())?;
    write_output(
        out,
        "suite.json",
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    if let Some(rule) = rule_file(&report) {
        write_output(out, "rule.json", rule.as_bytes())?;
    }
    Ok(report)
}

/// Marks a domain's finished run, with the settings it ran under.
const DOMAIN_FILE: &str = "domain.txt";

/// The run of an earlier suite over the same domain with the same settings, so
/// that a suite stopped by one domain's error, or extended by a domain, does not
/// align the others again.
fn finished_run(d: &DomainSpec, spec: &EvalSpec) -> Option<crate::eval::EvalRun> {
    let found = std::fs::read_to_string(spec.out.join(DOMAIN_FILE)).ok()?;
    if found != marker(d, spec) {
        return None;
    }
    let text = std::fs::read_to_string(spec.out.join("eval.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let outcomes: Vec<crate::eval::metrics::Outcome> =
        serde_json::from_value(v.get("per_frame")?.clone()).ok()?;
    let rule = serde_json::from_value(v.get("accept_rule")?.clone()).ok()?;
    let embedder = v.get("embedder")?.as_str()?.to_string();
    let window_m = v.get("window_m")?.as_f64()?;
    let table = std::fs::read_to_string(spec.out.join("table.md")).ok()?;
    let rows = serde_json::from_value(v.get("methods")?.clone()).ok()?;
    Some(crate::eval::EvalRun {
        table,
        outcomes,
        rule,
        embedder,
        window_m,
        rows,
    })
}

/// What a finished domain run was run with: its settings, and whether the
/// baselines ran beside it.
fn marker(d: &DomainSpec, spec: &EvalSpec) -> String {
    format!("{d:?} baselines: {}", spec.baselines.is_some())
}

/// The calibration over finished domain runs.
pub fn calibrate(domains: Vec<DomainResult>) -> SuiteReport {
    let refs: Vec<&[FixRecord]> = domains.iter().map(|d| d.records.as_slice()).collect();
    let names: Vec<String> = domains.iter().map(|d| d.name.clone()).collect();
    let run_rule_counts = domains
        .iter()
        .map(|d| Counts::of(&Bars::of_rule(&d.rule), &d.records))
        .collect();
    let families = [Family::Relative, Family::Absolute]
        .into_iter()
        .map(|family| {
            let table = CountTable::new(family.candidates(), &refs);
            let held_out = leave_one_out(&table, &names);
            let all: Vec<usize> = (0..names.len()).collect();
            let chosen = table.choose(&all);
            FamilyResult {
                family,
                held_out,
                all_domains: chosen.map(|c| table.candidates[c]),
                all_domains_counts: chosen.map(|c| table.counts[c].clone()).unwrap_or_default(),
            }
        })
        .collect();
    SuiteReport {
        domains,
        run_rule_counts,
        families,
    }
}

/// The relative family's all-domain rule as a rule file, when the domains share
/// one embedder and window.
fn rule_file(report: &SuiteReport) -> Option<String> {
    let first = report.domains.first()?;
    let same = report
        .domains
        .iter()
        .all(|d| d.embedder == first.embedder && (d.window_m - first.window_m).abs() < 1e-6);
    let bars = report
        .families
        .iter()
        .find(|f| f.family == Family::Relative)?
        .all_domains?;
    if !same || !first.window_m.is_finite() {
        return None;
    }
    let doc = serde_json::json!({
        "format": embedmatch_online::rule_file::FORMAT_NAME,
        "version": embedmatch_online::rule_file::FORMAT_VERSION,
        "embedder": first.embedder,
        "window_m": first.window_m,
        "align": bars,
        "measured": format!(
            "embedmatch eval-suite over {} domains ({}): the rule on votes, prominence and z with the most accepted fixes within 2 m at >= 99 % precision and no wrong prior on every domain",
            report.domains.len(),
            report.domains.iter().map(|d| d.name.as_str()).collect::<Vec<_>>().join(", ")
        ),
    });
    serde_json::to_string_pretty(&doc).ok()
}

/// Where a path in the suite file points: relative paths are relative to the
/// file's folder.
pub(crate) fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}
