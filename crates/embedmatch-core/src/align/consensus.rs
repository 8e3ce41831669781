//! Window consensus: whether the frame's windows agree, one by one, on the fix.
//!
//! MEA averages the windows first and looks for a peak second, so a peak can be
//! made by a few windows that match well somewhere while the rest stay flat: a
//! wrong prior over repetitive ground gets a peak whose margin and z-score look
//! like a correct one's. At the true position of a frame that matches its map,
//! many windows peak there on their own; at a wrong one their own best positions
//! scatter. Counting them is the inlier count of feature matching, with the MEA
//! fix as the model, and it needs no extra MEA evaluation: the scan that
//! measures the surface already scores every window at every node (keeping the
//! scores costs 0.01–0.26 ms per frame, `cargo bench --bench latency`).

use crate::geom::Point;
use crate::mea::Mea;
use rayon::prelude::*;

/// Windows compete for their best node only among the scanned nodes this close
/// to the fix: the e_max the vote thresholds were calibrated with. Over a wider
/// disk (a tracking loop's e_max grows to 80 m) each window's true peak would
/// have more nodes to lose to, and the same fix would get fewer votes.
pub const VOTE_COMPETITION_RADIUS_M: f64 = 30.0;

/// Every window's cosine at every scanned node.
pub(crate) struct WindowScores {
    windows: usize,
    nodes: Vec<Point>,
    /// Row per node, column per window; NaN where the window was off coverage.
    cosines: Vec<f32>,
}

impl WindowScores {
    #[cfg(test)]
    fn new(windows: usize) -> Self {
        Self {
            windows,
            nodes: Vec::new(),
            cosines: Vec::new(),
        }
    }

    #[cfg(test)]
    fn record(&mut self, node: Point, per_window: &[f32]) {
        self.nodes.push(node);
        self.cosines.extend_from_slice(per_window);
    }

    /// Per window: whether its best node among those within
    /// [`VOTE_COMPETITION_RADIUS_M`] of `fix` lies within `radius` of it; `None`
    /// for a window never scored there.
    fn best_is_near(&self, fix: Point, radius: f64) -> Vec<Option<bool>> {
        let mut best: Vec<(f32, Option<bool>)> = vec![(f32::NEG_INFINITY, None); self.windows];
        for (k, p) in self.nodes.iter().enumerate() {
            let d = p.distance(fix);
            if d > VOTE_COMPETITION_RADIUS_M {
                continue;
            }
            let row = &self.cosines[k * self.windows..(k + 1) * self.windows];
            for (b, &c) in best.iter_mut().zip(row) {
                // NaN (window off coverage) never compares greater.
                if c > b.0 {
                    *b = (c, Some(d <= radius));
                }
            }
        }
        best.into_iter().map(|b| b.1).collect()
    }

    /// Share of windows whose best node among those within
    /// [`VOTE_COMPETITION_RADIUS_M`] of `fix` lies within `radius` of it (windows
    /// never scored there do not vote); `None` when no window was scored.
    pub(crate) fn votes(&self, fix: Point, radius: f64) -> Option<f64> {
        let (mut near, mut all) = (0usize, 0usize);
        for close in self.best_is_near(fix, radius).into_iter().flatten() {
            all += 1;
            near += usize::from(close);
        }
        (all > 0).then(|| near as f64 / all as f64)
    }
}

/// MEA at each of `points` (those with a score), and every window's cosine there.
/// Nodes are scored in parallel; the result is in the order of `points`. A node
/// without a score keeps an all-NaN row, so it never wins a window's vote.
pub(crate) fn scan_with_windows(mea: &Mea, points: &[Point]) -> (Vec<(Point, f64)>, WindowScores) {
    let n = mea.windows().len();
    let mut cosines = vec![0.0f32; points.len() * n];
    let scores: Vec<Option<f64>> = cosines
        .par_chunks_mut(n.max(1))
        .zip(points.par_iter())
        .map(|(row, &p)| {
            let s = mea.score_windows(p, row).map(|s| s.score);
            if s.is_none() {
                row.fill(f32::NAN);
            }
            s
        })
        .collect();
    let samples = points
        .iter()
        .zip(&scores)
        .filter_map(|(&p, s)| s.map(|s| (p, s)))
        .collect();
    let windows = WindowScores {
        windows: n,
        nodes: points.to_vec(),
        cosines,
    };
    (samples, windows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_that_peak_at_the_fix_vote_for_it() {
        let mut v = WindowScores::new(4);
        // Node 0 at the origin is best for windows 0–2; node 1, 20 m east, for
        // window 3; a NaN never wins.
        v.record(Point::new(0.0, 0.0), &[0.9, 0.8, 0.7, 0.1]);
        v.record(Point::new(20.0, 0.0), &[0.2, 0.3, f32::NAN, 0.6]);
        assert_eq!(v.votes(Point::new(1.0, 1.0), 4.0), Some(0.75));
        assert_eq!(v.votes(Point::new(19.0, 0.0), 4.0), Some(0.25));
        assert_eq!(v.votes(Point::new(10.0, 0.0), 4.0), Some(0.0));
    }

    #[test]
    fn only_nodes_near_the_fix_compete() {
        let mut v = WindowScores::new(2);
        v.record(Point::new(0.0, 0.0), &[0.5, 0.5]);
        // Better for both windows, but beyond the competition radius.
        v.record(
            Point::new(VOTE_COMPETITION_RADIUS_M + 5.0, 0.0),
            &[0.9, 0.9],
        );
        assert_eq!(v.votes(Point::new(0.0, 0.0), 4.0), Some(1.0));
    }

    /// A frame whose windows see the world at `truth` through noise of relative
    /// strength `noise`, aligned from `prior`: the fix's votes.
    fn votes_of_frame(seed: u64, truth: Point, prior: Point, noise: f32) -> Option<f64> {
        use crate::align::{align, AlignConfig, Method, Prior};
        use crate::field::Grid;
        use crate::field::RandomField;
        use crate::mea::WindowSet;
        use rand::{rngs::StdRng, Rng, SeedableRng};
        use rand_distr::StandardNormal;

        let world = RandomField::new(32, 10.0, seed).unwrap();
        let n = 61;
        let field = world
            .rasterize(Grid::local(
                Point::new(0.0, (n - 1) as f64 * 4.0),
                4.0,
                8.0,
                [n, n],
                32,
            ))
            .unwrap();
        let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed);
        let mut set = WindowSet::new(32);
        let mut v = vec![0f32; 32];
        for j in 0..13 {
            for i in 0..13 {
                let off = Point::new(-24.0 + 4.0 * i as f64, -24.0 + 4.0 * j as f64);
                world.eval(truth + off, &mut v);
                // Unit vector of 32 components: each is ~0.18, so noise 0.18 is
                // as strong as the signal.
                for x in v.iter_mut() {
                    *x += noise * rng.sample::<f32, _>(StandardNormal);
                }
                set.push(off, &v).unwrap();
            }
        }
        let mea = Mea::new(&field, &set);
        let prior = Prior {
            position: prior,
            emax_m: 30.0,
        };
        let fix = align(&mea, Method::Search, Some(prior), &AlignConfig::default()).unwrap();
        fix.confidence.votes
    }

    #[test]
    fn a_wrong_prior_gets_few_votes_and_a_right_one_many() {
        let truth = Point::new(121.3, 118.9);
        for seed in 1..=4 {
            let right = votes_of_frame(seed, truth, truth + Point::new(9.0, -6.0), 0.25).unwrap();
            // The truth is 45 m away: every position in the 30 m disk is wrong.
            let wrong = votes_of_frame(seed, truth, truth + Point::new(45.0, 0.0), 0.25).unwrap();
            assert!(right > 0.5, "seed {seed}: right prior, votes {right:.2}");
            assert!(wrong < 0.2, "seed {seed}: wrong prior, votes {wrong:.2}");
        }
    }

    #[test]
    fn windows_never_scored_do_not_vote() {
        let mut v = WindowScores::new(3);
        v.record(Point::new(0.0, 0.0), &[0.5, f32::NAN, f32::NAN]);
        assert_eq!(v.votes(Point::new(0.0, 0.0), 1.0), Some(1.0));
        assert_eq!(WindowScores::new(2).votes(Point::new(0.0, 0.0), 1.0), None);
    }
}
