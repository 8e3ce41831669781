//! Altitude (scale) refinement without re-embedding.
//!
//! A barometric altitude off by ε rectifies the frame at 1 + ε times its true
//! ground scale about the nadir, so every window lands ε·d too far from the nadir
//! (d its distance). The MEA peak then settles where the windows' mean
//! displacement vanishes: ε times the windows' centroid offset from the nadir away
//! from the truth. Tilted frames image mostly one side of the nadir (20° of tilt at
//! 100 m puts the centroid ~35 m away), so 5 % of altitude error becomes ~1.8 m of
//! position error however well the windows match.
//!
//! The windows' vectors barely change with a few percent of scale, but their
//! positions do, so a scale hypothesis needs no new embedding: scale the offsets
//! about the nadir, re-maximise MEA locally, keep the best (scale, position). The
//! window content keeps the rectified scale; the caller may re-rectify once at the
//! winner.

use super::search::refine;
use super::TraceStep;
use crate::field::EmbeddingField;
use crate::geom::Point;
use crate::mea::{Mea, WindowSet};

/// Spacing of the scale hypotheses: 1 % of altitude is 0.35 m at a 35 m centroid
/// offset, below the position accuracy the refinement aims at.
pub const DEFAULT_SCALE_STEP: f64 = 0.01;

/// The best scale hypothesis.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaleFix {
    /// Factor on the offsets (and so on the reported altitude).
    pub scale: f64,
    pub position: Point,
    pub score: f64,
    /// MEA evaluations spent over all hypotheses.
    pub evaluations: usize,
}

/// Scales `set` over `1 ± half` in steps of `step`, re-maximising MEA from
/// `start` under each scale (sub-cell refinement: a local maximum near `start`, not
/// a new search), and returns the best. `None` when no hypothesis can be scored.
pub fn refine_scale(
    field: &dyn EmbeddingField,
    set: &WindowSet,
    start: Point,
    half: f64,
    step: f64,
    refine_levels: usize,
) -> Option<ScaleFix> {
    if !(half.is_finite() && half > 0.0 && step.is_finite() && step > 0.0) {
        return None;
    }
    let n = (half / step).floor() as i64;
    let mut best: Option<ScaleFix> = None;
    let mut evaluations = 0;
    for k in -n..=n {
        let scale = 1.0 + k as f64 * step;
        let scaled = set.scaled(scale);
        let mea = Mea::new(field, &scaled);
        let Some(start_score) = mea.score(start).map(|m| m.score) else {
            evaluations += mea.evaluations();
            continue;
        };
        let mut trace = vec![TraceStep {
            position: start,
            score: Some(start_score),
        }];
        refine(&mea, start, start_score, refine_levels, &mut trace);
        evaluations += mea.evaluations();
        let Some((position, score)) = super::confidence::best_of(&trace) else {
            continue;
        };
        // Ties keep the hypothesis closest to the reported altitude.
        let better = match &best {
            None => true,
            Some(b) => {
                score > b.score || (score == b.score && (scale - 1.0).abs() < (b.scale - 1.0).abs())
            }
        };
        if better {
            best = Some(ScaleFix {
                scale,
                position,
                score,
                evaluations: 0,
            });
        }
    }
    best.map(|b| ScaleFix { evaluations, ..b })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::RandomField;
    use crate::field::{Grid, InMemoryField};

    const CELL_M: f64 = 4.0;

    fn world(seed: u64) -> (RandomField, InMemoryField) {
        let world = RandomField::new(64, 12.0, seed).unwrap();
        let n = 51;
        let grid = Grid::local(
            Point::new(0.0, (n - 1) as f64 * CELL_M),
            CELL_M,
            16.0,
            [n, n],
            64,
        );
        let field = world.rasterize(grid).unwrap();
        (world, field)
    }

    /// Windows of a frame whose nadir is at `truth`, laid over one side of it like
    /// a tilted camera's, with the world's vectors at their true ground positions;
    /// the offsets are stored `reported_scale` times too long.
    fn tilted_frame(world: &RandomField, truth: Point, reported_scale: f64) -> WindowSet {
        let mut set = WindowSet::new(world.dims());
        let mut buf = vec![0f32; world.dims()];
        for j in 0..9 {
            for i in 0..9 {
                let ground = Point::new(-16.0 + 4.0 * i as f64, 12.0 + 4.0 * j as f64);
                world.eval(truth + ground, &mut buf);
                set.push(ground * reported_scale, &buf).unwrap();
            }
        }
        set
    }

    fn unscaled_fix(field: &InMemoryField, set: &WindowSet, from: Point) -> Point {
        let mea = Mea::new(field, set);
        let s0 = mea.score(from).unwrap().score;
        let mut trace = vec![TraceStep {
            position: from,
            score: Some(s0),
        }];
        refine(&mea, from, s0, 4, &mut trace);
        super::super::confidence::best_of(&trace).unwrap().0
    }

    #[test]
    fn recovers_the_altitude_error_of_a_tilted_frame_and_the_position_with_it() {
        let (world, field) = world(7);
        let truth = Point::new(100.3, 90.7);
        // Reported 5 % high: offsets 5 % long, so the true factor is 1/1.05.
        let set = tilted_frame(&world, truth, 1.05);
        let unscaled = unscaled_fix(&field, &set, truth);
        let fix = refine_scale(&field, &set, unscaled, 0.08, DEFAULT_SCALE_STEP, 4).unwrap();
        assert!(
            (fix.scale - 1.0 / 1.05).abs() <= 0.011,
            "scale {} for a true factor {}",
            fix.scale,
            1.0 / 1.05
        );
        let before = unscaled.distance(truth);
        let after = fix.position.distance(truth);
        assert!(
            before > 1.0,
            "the unscaled fix should carry the bias: {before} m"
        );
        assert!(
            after < 0.4 * before,
            "refined {after} m vs unscaled {before} m"
        );
    }

    #[test]
    fn a_frame_at_the_right_scale_keeps_it() {
        let (world, field) = world(3);
        let truth = Point::new(96.0, 104.0);
        let set = tilted_frame(&world, truth, 1.0);
        let start = unscaled_fix(&field, &set, truth);
        let fix = refine_scale(&field, &set, start, 0.05, DEFAULT_SCALE_STEP, 4).unwrap();
        assert!((fix.scale - 1.0).abs() <= 0.011, "scale {}", fix.scale);
        assert!(
            fix.position.distance(truth) < 0.5,
            "{} m",
            fix.position.distance(truth)
        );
        assert!(fix.evaluations > 0);
    }
}
