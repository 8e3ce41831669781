//! Accuracy of alignment on frames with known truth: one outcome per (frame,
//! method) and the table row that summarises a method — the same metrics, by the
//! same definitions, as the classical baselines (`tools/baselines.py`) report, so
//! their rows can be merged into one table.
//!
//! A frame without an estimate counts as a miss in the success rates and as an
//! infinite error in the median and p95; precision is over every accepted fix,
//! wrong priors included; percentiles are nearest-rank.

use embedmatch_core::stats::percentile_of_sorted;
use serde::{Deserialize, Serialize};

/// Distances the success rates are reported at, metres.
pub const SUCCESS_RADII_M: [f64; 3] = [1.0, 2.0, 5.0];
/// Accepted fixes within this distance of the truth count as correct.
pub const PRECISION_RADIUS_M: f64 = 2.0;

/// One method's result on one frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Outcome {
    pub id: usize,
    pub method: String,
    pub x: Option<f64>,
    pub y: Option<f64>,
    pub error_m: Option<f64>,
    pub accepted: bool,
    pub latency_ms: f64,
    pub wrong_prior: bool,
    pub detail: serde_json::Value,
}

/// The table's row: what `tools/baselines.py` reports too.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodMetrics {
    pub method: String,
    pub frames: usize,
    pub wrong_prior_frames: usize,
    pub within_1m: f64,
    pub within_2m: f64,
    pub within_5m: f64,
    pub median_error_m: Option<f64>,
    pub p95_error_m: Option<f64>,
    pub acceptance_rate: f64,
    pub accepted_precision_2m: Option<f64>,
    pub wrong_prior_accepted: usize,
    pub median_latency_ms: f64,
    pub p95_latency_ms: f64,
}

/// Nearest-rank percentile (`p` in 0–1) of sorted values
/// ([`embedmatch_core::stats`]); `None` if there are none or it is infinite (the
/// failures reach it).
pub fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    percentile_of_sorted(sorted, p).filter(|v| v.is_finite())
}

/// The row of `method` over `outcomes` (other methods' outcomes are ignored).
pub fn metrics(method: &str, outcomes: &[Outcome]) -> MethodMetrics {
    let mine: Vec<&Outcome> = outcomes.iter().filter(|o| o.method == method).collect();
    let right: Vec<&Outcome> = mine.iter().copied().filter(|o| !o.wrong_prior).collect();
    let n = right.len().max(1) as f64;
    let mut errs: Vec<f64> = right
        .iter()
        .map(|o| o.error_m.unwrap_or(f64::INFINITY))
        .collect();
    errs.sort_by(f64::total_cmp);
    let within = |m: f64| errs.iter().filter(|&&e| e <= m).count() as f64 / n;
    let accepted: Vec<&&Outcome> = mine.iter().filter(|o| o.accepted).collect();
    let good = accepted
        .iter()
        .filter(|o| o.error_m.is_some_and(|e| e <= PRECISION_RADIUS_M))
        .count();
    let mut lat: Vec<f64> = mine.iter().map(|o| o.latency_ms).collect();
    lat.sort_by(f64::total_cmp);
    MethodMetrics {
        method: method.to_string(),
        frames: right.len(),
        wrong_prior_frames: mine.len() - right.len(),
        within_1m: within(SUCCESS_RADII_M[0]),
        within_2m: within(SUCCESS_RADII_M[1]),
        within_5m: within(SUCCESS_RADII_M[2]),
        median_error_m: percentile(&errs, 0.5),
        p95_error_m: percentile(&errs, 0.95),
        acceptance_rate: right.iter().filter(|o| o.accepted).count() as f64 / n,
        accepted_precision_2m: (!accepted.is_empty()).then(|| good as f64 / accepted.len() as f64),
        wrong_prior_accepted: mine.iter().filter(|o| o.wrong_prior && o.accepted).count(),
        median_latency_ms: percentile(&lat, 0.5).unwrap_or(f64::NAN),
        p95_latency_ms: percentile(&lat, 0.95).unwrap_or(f64::NAN),
    }
}

/// The rows as a markdown table; `embedder` names the embedmatch rows' model.
pub fn markdown_table(rows: &[MethodMetrics], embedder: &str) -> String {
    let pct = |v: f64| format!("{:.0} %", 100.0 * v);
    let m = |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or_else(|| "∞".into());
    let mut s = format!(
        "| method (embedmatch: {embedder}) | frames | ≤1 m | ≤2 m | ≤5 m | median m | p95 m | accepted | precision ≤2 m | wrong priors accepted | median ms |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {}/{} | {:.1} |\n",
            r.method,
            r.frames,
            pct(r.within_1m),
            pct(r.within_2m),
            pct(r.within_5m),
            m(r.median_error_m),
            m(r.p95_error_m),
            pct(r.acceptance_rate),
            r.accepted_precision_2m
                .map(pct)
                .unwrap_or_else(|| "–".into()),
            r.wrong_prior_accepted,
            r.wrong_prior_frames,
            r.median_latency_ms
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(method: &str, error_m: Option<f64>, accepted: bool, wrong_prior: bool) -> Outcome {
        Outcome {
            id: 0,
            method: method.into(),
            x: error_m.map(|_| 0.0),
            y: error_m.map(|_| 0.0),
            error_m,
            accepted,
            latency_ms: 10.0,
            wrong_prior,
            detail: serde_json::Value::Null,
        }
    }

    #[test]
    fn percentiles_are_nearest_rank_and_infinite_when_failures_reach_them() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.5), Some(2.0));
        assert_eq!(percentile(&v, 0.95), Some(4.0));
        assert_eq!(percentile(&[1.0, f64::INFINITY], 0.95), None);
        assert_eq!(percentile(&[], 0.5), None);
    }

    #[test]
    fn failures_count_as_misses_and_precision_includes_wrong_priors() {
        let o = vec![
            outcome("m", Some(0.5), true, false),
            outcome("m", Some(1.5), true, false),
            outcome("m", Some(4.0), false, false),
            outcome("m", None, false, false),
            // A wrong prior accepted far from the truth.
            outcome("m", Some(40.0), true, true),
            outcome("other", Some(0.1), true, false),
        ];
        let r = metrics("m", &o);
        assert_eq!((r.frames, r.wrong_prior_frames), (4, 1));
        assert_eq!((r.within_1m, r.within_2m, r.within_5m), (0.25, 0.5, 0.75));
        assert_eq!(r.median_error_m, Some(1.5));
        assert_eq!(r.p95_error_m, None, "the failure is the p95 frame");
        assert_eq!(r.acceptance_rate, 0.5);
        assert_eq!(r.accepted_precision_2m, Some(2.0 / 3.0));
        assert_eq!(r.wrong_prior_accepted, 1);
        let t = markdown_table(&[r], "x");
        assert_eq!(t.lines().count(), 3);
        assert!(
            t.contains("| m | 4 | 25 % | 50 % | 75 % | 1.50 | ∞ | 50 % | 67 % | 1/1 |"),
            "{t}"
        );
    }
}
