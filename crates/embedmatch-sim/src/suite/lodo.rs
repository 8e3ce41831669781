//! Choosing an acceptance rule by leave-one-domain-out.
//!
//! A rule's bars are fitted on some appearance domains; what matters is how it
//! does on a domain it was not fitted on. For each domain in turn the rule is
//! chosen on all the others and measured on that one. The choice: among the
//! candidates that keep every calibration domain at ≥ [`MIN_PRECISION`]
//! precision and accept no wrong prior there, the one with the most accepted
//! correct fixes pooled over the calibration domains.

use super::records::{Bars, Counts, FixRecord};
use serde::Serialize;

/// The precision a rule must keep on every calibration domain.
pub const MIN_PRECISION: f64 = 0.99;

/// Which measures a family of candidate rules may set bars on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// Votes, prominence and z: measures that do not move when the whole MEA
    /// surface is scaled or shifted, as a change of season or sensor does.
    Relative,
    /// Votes and the MEA at the fix (the family of the rules calibrated on one
    /// procedural season).
    Absolute,
}

impl Family {
    pub fn name(&self) -> &'static str {
        match self {
            Family::Relative => "votes, prominence, z",
            Family::Absolute => "votes, MEA at the fix",
        }
    }

    /// The candidate rules of the family.
    pub fn candidates(&self) -> Vec<Bars> {
        let steps = |lo: f64, hi: f64, step: f64| -> Vec<Option<f64>> {
            let n = ((hi - lo) / step).round() as usize;
            std::iter::once(None)
                .chain((0..=n).map(|k| Some(round6(lo + step * k as f64))))
                .collect()
        };
        let votes = steps(0.10, 0.90, 0.02);
        let mut out = Vec::new();
        match self {
            Family::Relative => {
                for &v in &votes {
                    for p in steps(0.05, 0.80, 0.025) {
                        for z in steps(2.0, 8.0, 0.25) {
                            out.push(Bars {
                                min_votes: v,
                                min_prominence: p,
                                min_z: z,
                                ..Bars::default()
                            });
                        }
                    }
                }
            }
            Family::Absolute => {
                for &v in &votes {
                    for peak in steps(0.30, 0.95, 0.01) {
                        out.push(Bars {
                            min_votes: v,
                            min_peak: peak,
                            ..Bars::default()
                        });
                    }
                }
            }
        }
        out
    }
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// Every candidate's counts on every domain: `counts[c][d]`.
pub struct CountTable {
    pub candidates: Vec<Bars>,
    pub counts: Vec<Vec<Counts>>,
}

impl CountTable {
    pub fn new(candidates: Vec<Bars>, domains: &[&[FixRecord]]) -> CountTable {
        use rayon::prelude::*;
        let counts = candidates
            .par_iter()
            .map(|b| domains.iter().map(|r| Counts::of(b, r)).collect())
            .collect();
        CountTable { candidates, counts }
    }

    /// The candidate chosen on the domains `calibrate` names: `None` when no
    /// candidate keeps them all at the precision bar (or all accept nothing).
    pub fn choose(&self, calibrate: &[usize]) -> Option<usize> {
        let mut best: Option<(usize, usize, usize)> = None; // (index, accepted good, bars set)
        for (i, row) in self.counts.iter().enumerate() {
            let feasible = calibrate.iter().all(|&d| {
                let c = &row[d];
                c.wrong_accepted == 0 && c.precision().is_none_or(|p| p >= MIN_PRECISION)
            });
            if !feasible {
                continue;
            }
            let good: usize = calibrate.iter().map(|&d| row[d].accepted_good).sum();
            if good == 0 {
                continue;
            }
            let bars = bar_count(&self.candidates[i]);
            let better = match best {
                None => true,
                // More accepted correct fixes; then fewer bars; then the first
                // (the loosest, by the candidates' order).
                Some((_, g, b)) => good > g || (good == g && bars < b),
            };
            if better {
                best = Some((i, good, bars));
            }
        }
        best.map(|b| b.0)
    }
}

fn bar_count(b: &Bars) -> usize {
    [
        b.min_votes,
        b.min_prominence,
        b.min_z,
        b.min_margin,
        b.min_peak,
    ]
    .iter()
    .filter(|v| v.is_some())
    .count()
}

/// One held-out domain: the rule chosen without it, and that rule's counts on it.
#[derive(Clone, Debug, Serialize)]
pub struct HeldOut {
    pub domain: String,
    pub rule: Option<Bars>,
    pub counts: Option<Counts>,
}

/// Leave-one-domain-out over `names` (parallel to the table's domains).
pub fn leave_one_out(table: &CountTable, names: &[String]) -> Vec<HeldOut> {
    (0..names.len())
        .map(|held| {
            let others: Vec<usize> = (0..names.len()).filter(|&d| d != held).collect();
            let chosen = table.choose(&others);
            HeldOut {
                domain: names[held].clone(),
                rule: chosen.map(|c| table.candidates[c]),
                counts: chosen.map(|c| table.counts[c][held]),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fixes whose votes separate right from wrong at 0.4 in every domain, while
    /// the MEA at the fix sits at another level in each domain.
    fn domain(level: f64, n: usize) -> Vec<FixRecord> {
        (0..n)
            .map(|k| {
                let right = k % 4 != 0;
                FixRecord {
                    error_m: Some(if right { 0.5 } else { 9.0 }),
                    wrong_prior: k % 8 == 0,
                    eligible: true,
                    peak: level + if right { 0.05 } else { 0.0 },
                    margin: 0.05,
                    z: 4.0,
                    prominence: if right { 0.4 } else { 0.2 },
                    votes: Some(if right { 0.5 } else { 0.3 }),
                }
            })
            .collect()
    }

    #[test]
    fn a_rule_on_invariant_measures_transfers_where_an_absolute_level_does_not() {
        let ds = [domain(0.7, 40), domain(0.5, 40), domain(0.3, 40)];
        let refs: Vec<&[FixRecord]> = ds.iter().map(|d| d.as_slice()).collect();
        let names: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let relative = CountTable::new(Family::Relative.candidates(), &refs);
        for h in leave_one_out(&relative, &names) {
            let c = h.counts.expect("a rule was found");
            assert_eq!(c.precision(), Some(1.0), "{h:?}");
            assert_eq!(c.recall(), Some(1.0), "{h:?}");
        }
        // An MEA bar fitted on the other two cannot know the held-out level:
        // with votes absent from this toy family's choice it must refuse or err.
        let peak_only: Vec<Bars> = Family::Absolute
            .candidates()
            .into_iter()
            .filter(|b| b.min_votes.is_none())
            .collect();
        let absolute = CountTable::new(peak_only, &refs);
        let held = leave_one_out(&absolute, &names);
        let c = held[2].counts.expect("chosen on a and b");
        assert!(c.recall().unwrap_or(0.0) < 0.5, "{:?}", held[2]);
    }

    #[test]
    fn no_rule_is_chosen_when_none_keeps_precision() {
        let mut d = domain(0.5, 16);
        for r in &mut d {
            r.votes = Some(0.5);
            r.prominence = 0.4;
            r.peak = 0.5;
        }
        let table = CountTable::new(Family::Relative.candidates(), &[d.as_slice()]);
        assert_eq!(table.choose(&[0]), None);
    }
}
