//! Global error of a trajectory against the truth, and how it grows with the
//! distance flown: the measure by which Embed Match is judged in SLAM.

use super::tum::TrajectoryError;
use embedmatch_core::geom::Point;
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrajectoryErrors {
    /// Distance between estimate and truth at every image point, metres.
    pub errors_m: Vec<f64>,
    /// Distance flown along the true path up to every image point, metres.
    pub distance_m: Vec<f64>,
    pub max_m: f64,
    pub final_m: f64,
    pub mean_m: f64,
    pub rmse_m: f64,
}

/// The errors inside one stretch of distance flown.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorBin {
    pub from_m: f64,
    pub to_m: f64,
    pub points: usize,
    pub max_m: f64,
    pub mean_m: f64,
}

impl TrajectoryErrors {
    pub fn new(truth: &[Point], estimate: &[Point]) -> Result<Self, TrajectoryError> {
        if truth.len() != estimate.len() {
            return Err(TrajectoryError::Invalid(format!(
                "{} true positions but {} estimates",
                truth.len(),
                estimate.len()
            )));
        }
        if truth.is_empty() {
            return Err(TrajectoryError::Invalid("empty trajectory".into()));
        }
        if let Some(i) =
            (0..truth.len()).find(|&i| !(truth[i].is_finite() && estimate[i].is_finite()))
        {
            return Err(TrajectoryError::Invalid(format!(
                "position {i} is not finite"
            )));
        }
        let errors_m: Vec<f64> = truth
            .iter()
            .zip(estimate)
            .map(|(t, e)| t.distance(*e))
            .collect();
        let mut distance_m = Vec::with_capacity(truth.len());
        let mut d = 0.0;
        for (i, p) in truth.iter().enumerate() {
            if i > 0 {
                d += p.distance(truth[i - 1]);
            }
            distance_m.push(d);
        }
        let n = errors_m.len() as f64;
        Ok(Self {
            max_m: errors_m.iter().copied().fold(0.0, f64::max),
            final_m: errors_m[errors_m.len() - 1],
            mean_m: errors_m.iter().sum::<f64>() / n,
            rmse_m: (errors_m.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            errors_m,
            distance_m,
        })
    }

    pub fn total_distance_m(&self) -> f64 {
        self.distance_m.last().copied().unwrap_or(0.0)
    }

    /// Largest error among image points flown between `from_m` and `to_m`.
    pub fn max_between(&self, from_m: f64, to_m: f64) -> Option<f64> {
        self.errors_m
            .iter()
            .zip(&self.distance_m)
            .filter(|(_, &d)| d >= from_m && d <= to_m)
            .map(|(&e, _)| e)
            .reduce(f64::max)
    }

    /// Errors in consecutive stretches of `bin_m` metres flown (empty stretches
    /// are left out).
    pub fn by_distance(&self, bin_m: f64) -> Vec<ErrorBin> {
        if !(bin_m.is_finite() && bin_m > 0.0) {
            return Vec::new();
        }
        let bins = (self.total_distance_m() / bin_m).floor() as usize + 1;
        (0..bins)
            .filter_map(|b| {
                let (from, to) = (b as f64 * bin_m, (b + 1) as f64 * bin_m);
                let inside: Vec<f64> = self
                    .errors_m
                    .iter()
                    .zip(&self.distance_m)
                    .filter(|(_, &d)| d >= from && d < to)
                    .map(|(&e, _)| e)
                    .collect();
                (!inside.is_empty()).then(|| ErrorBin {
                    from_m: from,
                    to_m: to,
                    points: inside.len(),
                    max_m: inside.iter().copied().fold(0.0, f64::max),
                    mean_m: inside.iter().sum::<f64>() / inside.len() as f64,
                })
            })
            .collect()
    }

    /// Least-squares slope of error against distance flown, metres of error per
    /// kilometre: near zero when the error is bounded, positive when it drifts.
    pub fn growth_m_per_km(&self) -> f64 {
        let n = self.errors_m.len() as f64;
        let md = self.distance_m.iter().sum::<f64>() / n;
        let me = self.errors_m.iter().sum::<f64>() / n;
        let (mut sde, mut sdd) = (0.0, 0.0);
        for (d, e) in self.distance_m.iter().zip(&self.errors_m) {
            sde += (d - md) * (e - me);
            sdd += (d - md) * (d - md);
        }
        if sdd > 0.0 {
            1000.0 * sde / sdd
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_drift_has_its_slope_and_a_constant_error_none() {
        let truth: Vec<Point> = (0..101).map(|i| Point::new(10.0 * i as f64, 0.0)).collect();
        let drift: Vec<Point> = truth
            .iter()
            .map(|p| *p + Point::new(0.0, 0.02 * p.x))
            .collect();
        let e = TrajectoryErrors::new(&truth, &drift).unwrap();
        assert!((e.total_distance_m() - 1000.0).abs() < 1e-9);
        assert!((e.growth_m_per_km() - 20.0).abs() < 1e-9);
        assert!((e.final_m - 20.0).abs() < 1e-9 && (e.max_m - 20.0).abs() < 1e-9);
        let bins = e.by_distance(250.0);
        assert_eq!(bins.len(), 5);
        assert!((bins[1].max_m - 0.02 * 490.0).abs() < 1e-9);
        let flat: Vec<Point> = truth.iter().map(|p| *p + Point::new(1.0, 0.0)).collect();
        let f = TrajectoryErrors::new(&truth, &flat).unwrap();
        assert!(f.growth_m_per_km().abs() < 1e-9 && (f.rmse_m - 1.0).abs() < 1e-12);
        assert!(TrajectoryErrors::new(&truth, &flat[1..]).is_err());
        assert!(TrajectoryErrors::new(&[], &[]).is_err());
    }
}
