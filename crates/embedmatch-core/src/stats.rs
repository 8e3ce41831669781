//! Order statistics, with one convention everywhere: the nearest-rank percentile.
//!
//! The p-th percentile of n sorted values is the value of rank ⌈p·n⌉ (1-based,
//! at least 1): always one of the values, never an interpolation, so a reported
//! p95 latency or error is one a frame actually had. The median is the 50th
//! percentile; for an even count that is the lower of the two middle values.

/// Nearest-rank percentile (`p` in 0–1) of values sorted ascending; `None` when
/// there are none.
pub fn percentile_of_sorted(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = (p * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// Nearest-rank percentile of unsorted values (NaN sorts last); `None` when empty.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    percentile_of_sorted(&sorted(values), p)
}

/// The nearest-rank median (the lower middle value of an even count); NaN when
/// there are no values.
pub fn median(values: &[f64]) -> f64 {
    percentile(values, 0.5).unwrap_or(f64::NAN)
}

/// The values sorted ascending by `f64::total_cmp` (a positive NaN last).
pub fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_picks_a_value_of_the_set() {
        let v = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(percentile(&v, 0.2), Some(1.0));
        assert_eq!(percentile(&v, 0.21), Some(2.0));
        assert_eq!(percentile(&v, 0.95), Some(5.0));
        assert_eq!(percentile(&v, 1.0), Some(5.0));
        assert_eq!(percentile(&[], 0.5), None);
    }

    #[test]
    fn the_median_of_an_even_count_is_the_lower_middle() {
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.0);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[7.0]), 7.0);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn infinities_and_nan_sort_to_the_top() {
        let v = [f64::NAN, 1.0, f64::INFINITY, 0.5];
        assert_eq!(percentile(&v, 0.5), Some(1.0));
        assert_eq!(percentile(&v, 0.75), Some(f64::INFINITY));
    }
}
