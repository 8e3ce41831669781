//! Evidence from the frames before: their MEA surfaces laid over this one's.
//!
//! One frame's surface often has its right peak only a little above the rest
//! (another season, a field edge seen once): its margin is too small for the
//! frame's rule, and a small margin also holds wrong peaks. But where the
//! frames are right, each of them has its peak at the same place on the
//! ground, once the odometry between them is taken out, while their wrong
//! peaks lie wherever each frame's look-alikes are. So the mean of the last
//! few surfaces, each shifted by the odometry from its frame to this one, keeps
//! the right peak at its height and lowers the rest: the margin of the mean
//! surface is evidence that no single frame gives. Unlike agreement between the
//! fixes themselves ([`super::sequence`]), it uses every frame's whole surface,
//! so a frame whose own maximum lay on a look-alike still adds its right hill.
//!
//! Over repeated texture (a grid of identical fields) every copy scores alike
//! in every frame, so the mean surface has as many equal peaks and its margin
//! stays small: a wrong copy is not made confident by being seen again.

use embedmatch_core::align::{AcceptRule, Confidence, Prior, Surface};
use embedmatch_core::geom::Point;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// The surfaces of this many image points Embed Match ran on, the current
/// one included, are laid over each other.
pub const DEFAULT_FRAMES: usize = 4;
/// At least this many surfaces, the current one included, for the mean to be
/// judged.
pub const DEFAULT_MIN_FRAMES: usize = 3;
/// A surface with more odometry σ than this (metres) between its frame and the
/// current one is left out: shifted by a step the odometry lost, its hill lands
/// anywhere.
/// A good step's σ is about 1.5 m on the simulated flights (compass and
/// barometer error bounds on a 20 m step), so the three frames before are
/// laid, and none across a lost step. The bar is on σ, not on frames: where
/// Embed Match runs only on every n-th image point (`match_every`), fewer
/// earlier surfaces pass it (at n ≥ 3 one, too few for [`DEFAULT_MIN_FRAMES`]).
pub const DEFAULT_MAX_BETWEEN_SIGMA_M: f64 = 6.0;
/// Bars on the mean surface: its margin over the best node outside the
/// exclusion radius and its z-score. Chosen on the 36 tuning flights (scenes
/// 51–53 and 61–63, docs/RESULTS.md), where of the fixes on the peak of a mean
/// of three or four surfaces the wrong ones (more than 5 m off) had margins of
/// at most 0.031, and none of the 65 fixes their frames refused that clear
/// 0.04 and z 2.5 was more than 5 m off (50 within 2 m; a run that logged the
/// mean surface without acting on it). Acting on them at any prediction σ
/// changed the flights, and one of the 192 it then took was 5.3 m off.
pub const DEFAULT_MIN_MARGIN: f64 = 0.04;
pub const DEFAULT_MIN_Z: f64 = 2.5;
/// The current frame's fix must lie this close to the mean surface's peak
/// (metres) to be taken on its evidence: the mean places the hill, the frame's
/// own refined peak places the drone on it.
pub const DEFAULT_MAX_OFFSET_M: f64 = 4.0;
/// σ (metres) of a fix accepted on the mean surface when it is fused: such
/// fixes lie farther from the truth than those a frame's rule accepts (on the
/// tuning flights a median of 1.1 m and a 95th percentile of 3.1 m against
/// 0.7 and 1.8 m), and fused with a confident fix's σ they pulled estimates
/// that were better than them away from the truth.
pub const DEFAULT_FIX_SIGMA_M: f64 = 2.0;

/// Only where the prediction's σ is at least this (metres), about four frames
/// after the last accepted fix, is a fix taken on the mean surface. Taken at
/// any σ, the 192 fixes it accepted on the tuning flights (median 1.1 m off, 95 %
/// within 3.1 m, where the frames' own accepted fixes have 0.7 and 1.8 m)
/// pulled good estimates off: 20 of 36 flights within the goal against 22,
/// and a mean RMSE of 1.40 m against 1.33 m. Where the prediction has drifted
/// for several frames the same fixes are worth more than they cost.
pub const DEFAULT_MIN_PREDICTION_SIGMA_M: f64 = 6.0;

/// When the mean of recent surfaces vouches for a fix the frame's own rule
/// refuses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StackRule {
    pub frames: usize,
    pub min_frames: usize,
    pub max_between_sigma_m: f64,
    pub min_margin: f64,
    pub min_z: f64,
    pub max_offset_m: f64,
    pub fix_sigma_m: f64,
    /// Only a prediction at least this uncertain (σ, metres) takes a fix on
    /// the mean surface's word ([`DEFAULT_MIN_PREDICTION_SIGMA_M`]).
    pub min_prediction_sigma_m: f64,
}

impl Default for StackRule {
    fn default() -> Self {
        Self {
            frames: DEFAULT_FRAMES,
            min_frames: DEFAULT_MIN_FRAMES,
            max_between_sigma_m: DEFAULT_MAX_BETWEEN_SIGMA_M,
            min_margin: DEFAULT_MIN_MARGIN,
            min_z: DEFAULT_MIN_Z,
            max_offset_m: DEFAULT_MAX_OFFSET_M,
            fix_sigma_m: DEFAULT_FIX_SIGMA_M,
            min_prediction_sigma_m: DEFAULT_MIN_PREDICTION_SIGMA_M,
        }
    }
}

impl StackRule {
    pub fn validate(&self) -> Result<(), String> {
        if self.min_frames < 2 || self.frames < self.min_frames {
            return Err(format!(
                "stack rule: at least {} surfaces of {} (need 2 ≤ min_frames ≤ frames)",
                self.min_frames, self.frames
            ));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.max_between_sigma_m)
            || !positive(self.max_offset_m)
            || !positive(self.fix_sigma_m)
        {
            return Err(
                "stack rule: the σ between frames, the offset and the fix σ must be positive"
                    .into(),
            );
        }
        if !(self.min_margin.is_finite() && self.min_z.is_finite()) {
            return Err("stack rule: the margin and z bars must be numbers".into());
        }
        if !(self.min_prediction_sigma_m.is_finite() && self.min_prediction_sigma_m >= 0.0) {
            return Err("stack rule: the prediction's σ bar must be a non-negative number".into());
        }
        Ok(())
    }

    /// Whether the mean surface's `peak` vouches for a fix at `fix` made from a
    /// prediction of σ `prediction_sigma_m`: the mean is clear, the fix lies
    /// on its hill, and the prediction has drifted enough to need it.
    pub fn vouches_for(&self, peak: &StackedPeak, fix: Point, prediction_sigma_m: f64) -> bool {
        peak.accepted
            && prediction_sigma_m >= self.min_prediction_sigma_m
            && peak.position.distance(fix) <= self.max_offset_m
    }

    /// The bars the mean surface is judged by, as a frame's rule.
    fn accept_rule(&self) -> AcceptRule {
        AcceptRule {
            min_margin: self.min_margin,
            min_z: self.min_z,
            ..AcceptRule::default()
        }
    }
}

/// The mean surface's peak and how it was judged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StackedPeak {
    /// Surfaces in the mean, the current one included.
    pub frames: usize,
    /// The best node of the mean surface.
    pub position: Point,
    pub margin: f64,
    pub z: f64,
    /// The rule's bars were cleared, enough surfaces were laid, and the peak
    /// has scanned nodes on every side (not on the rim of the disk, nor of the
    /// ground all the surfaces cover).
    pub accepted: bool,
}

#[derive(Clone, Debug)]
struct Entry {
    index: usize,
    /// Where the loop's own chain of (bias-corrected) steps stood at the
    /// frame: the difference between two entries is the odometry between them.
    chain: Point,
    odometry_sigma_m: f64,
    surface: Surface,
}

/// The recent surfaces.
#[derive(Clone, Debug, Default)]
pub struct SurfaceStack {
    entries: VecDeque<Entry>,
}

impl SurfaceStack {
    /// Lays the surfaces of the last points (within `span` image points) over
    /// `surface`, the current one (image point `index`, scanned around
    /// `prior`), judges their mean, and keeps `surface` for the next points.
    /// `None` where no earlier surface could be laid.
    #[allow(clippy::too_many_arguments)]
    pub fn add(
        &mut self,
        rule: &StackRule,
        span: usize,
        index: usize,
        chain: Point,
        odometry_sigma_m: f64,
        surface: Surface,
        prior: Prior,
    ) -> Option<StackedPeak> {
        while self
            .entries
            .front()
            .is_some_and(|e| e.index + span <= index)
        {
            self.entries.pop_front();
        }
        let laid: Vec<(&Surface, Point)> = self
            .entries
            .iter()
            .filter(|e| (odometry_sigma_m - e.odometry_sigma_m).abs() <= rule.max_between_sigma_m)
            .map(|e| (&e.surface, chain - e.chain))
            .collect();
        let peak = (!laid.is_empty()).then(|| judge_mean(rule, &surface, &laid, prior));
        if self.entries.len() + 1 >= rule.frames {
            self.entries.pop_front();
        }
        self.entries.push_back(Entry {
            index,
            chain,
            odometry_sigma_m,
            surface,
        });
        peak.flatten()
    }
}

/// The mean of `current` and the `laid` surfaces (each shifted by the odometry
/// from its frame to now), on the nodes they all cover, and its peak.
fn judge_mean(
    rule: &StackRule,
    current: &Surface,
    laid: &[(&Surface, Point)],
    prior: Prior,
) -> Option<StackedPeak> {
    let n = laid.len() + 1;
    let mean: Vec<(Point, f64)> = current
        .samples()
        .filter_map(|(p, v)| {
            laid.iter()
                .map(|(s, shift)| s.at(p - *shift))
                .sum::<Option<f64>>()
                .map(|rest| (p, (v + rest) / n as f64))
        })
        .collect();
    let &(position, peak) = mean.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    let cell = current.cell_m();
    let covered = |d: Point| {
        mean.iter()
            .any(|(q, _)| q.distance(position + d) < 0.25 * cell)
    };
    let inside = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
        .iter()
        .all(|&(dx, dy)| covered(Point::new(dx * cell, dy * cell)));
    let c = Confidence::assess(
        position,
        peak,
        &mean,
        None,
        Some(prior),
        current.window_m(),
        cell,
        &rule.accept_rule(),
    );
    Some(StackedPeak {
        frames: n,
        position,
        margin: c.margin,
        z: c.z,
        accepted: c.accepted && inside && n >= rule.min_frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disk of radius 32 m on a 4 m lattice around `centre`, with a hill at
    /// `right` of height `h` and one at `wrong` of height `w` over 0.3.
    fn surface(centre: Point, right: Point, h: f64, wrong: Point, w: f64) -> Surface {
        let mut v = Vec::new();
        for r in -8..=8 {
            for c in -8..=8 {
                let p = Point::new(4.0 * c as f64, 4.0 * r as f64) + centre;
                if (p - centre).norm() <= 32.0 {
                    let hill = |q: Point, a: f64| a * (-(p - q).norm().powi(2) / 32.0).exp();
                    v.push((p, 0.3 + hill(right, h) + hill(wrong, w)));
                }
            }
        }
        Surface::from_samples(&v, 4.0, 8.0).unwrap()
    }

    fn prior(at: Point) -> Prior {
        Prior {
            position: at,
            emax_m: 32.0,
        }
    }

    /// Four frames 20 m apart: each has its right hill barely above a wrong one
    /// that lies elsewhere in every frame. One frame alone is ambiguous; the
    /// mean of the four, shifted by the odometry, is not.
    #[test]
    fn right_hills_add_up_and_scattered_wrong_ones_do_not() {
        let rule = StackRule::default();
        let mut stack = SurfaceStack::default();
        let truth = |k: usize| Point::new(20.0 * k as f64, 0.0);
        let wrong = [(16.0, 12.0), (-12.0, -16.0), (20.0, -8.0), (-8.0, 20.0)];
        let mut last = None;
        for (k, w) in wrong.iter().enumerate() {
            let t = truth(k);
            let s = surface(t, t, 0.1, t + Point::new(w.0, w.1), 0.09);
            last = stack.add(&rule, 4, k, t, 0.5 * k as f64, s, prior(t));
        }
        let peak = last.expect("three earlier surfaces");
        assert_eq!(peak.frames, 4);
        assert!(peak.position.distance(truth(3)) < 0.5, "{peak:?}");
        assert!(peak.margin > 0.05 && peak.accepted, "{peak:?}");
    }

    /// Repeated texture: every frame sees the same two equal hills (a grid of
    /// identical fields), so the mean has two equal hills and is refused.
    #[test]
    fn a_look_alike_seen_in_every_frame_stays_ambiguous() {
        let rule = StackRule::default();
        let mut stack = SurfaceStack::default();
        let mut last = None;
        for k in 0..4 {
            let t = Point::new(20.0 * k as f64, 0.0);
            let s = surface(t, t, 0.1, t + Point::new(20.0, 0.0), 0.1);
            last = stack.add(&rule, 4, k, t, 0.5 * k as f64, s, prior(t));
        }
        let peak = last.unwrap();
        assert!(peak.margin < 0.01 && !peak.accepted, "{peak:?}");
    }

    /// A surface across a step the odometry lost (its σ beyond the bar) is not
    /// laid, and too few surfaces are not judged as enough.
    #[test]
    fn surfaces_across_a_lost_step_are_left_out() {
        let rule = StackRule::default();
        let mut stack = SurfaceStack::default();
        let mut last = None;
        for (k, sigma) in [0.0, 10.0, 10.5].into_iter().enumerate() {
            let t = Point::new(20.0 * k as f64, 0.0);
            let s = surface(t, t, 0.3, t + Point::new(20.0, 0.0), 0.0);
            last = stack.add(&rule, 4, k, t, sigma, s, prior(t));
        }
        let peak = last.unwrap();
        assert_eq!(peak.frames, 2);
        assert!(peak.margin > 0.1 && !peak.accepted, "{peak:?}");
    }
}
