//! Random walks that trace roads and rivers: a heading that meanders, turns
//! towards an aim at a bounded rate, and stops at the scene edge, at a condition or
//! on meeting another road.

use super::super::noise::fbm;
use super::super::shapes::segment_distance;
use super::{Builder, EDGE_MARGIN_M};
use embedmatch_core::geom::Point;
use std::f64::consts::{PI, TAU};

/// Step of the random walks that trace roads and rivers, metres.
const WALK_STEP_M: f64 = 6.0;

/// `a` brought into [−π, π).
fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// How a random walk (road, river) steers.
pub(super) struct Walk {
    pub(super) start: Point,
    pub(super) heading: f64,
    pub(super) aim: Option<Point>,
    pub(super) max_len: f64,
    /// Amplitude (radians) and wavelength (metres) of the meander.
    pub(super) wiggle: (f64, f64),
    pub(super) seed: u64,
    /// Join the first other road closer than this (after a short run), if set.
    pub(super) join_within: Option<f64>,
}

impl Builder {
    /// The points of a walk, simplified; `stop` ends it early at a point.
    pub(super) fn walk(&self, spec: &Walk, stop: &dyn Fn(&Builder, Point) -> bool) -> Vec<Point> {
        let mut pts = vec![spec.start];
        let mut p = spec.start;
        let mut heading = spec.heading;
        let mut s = 0.0;
        while s < spec.max_len {
            let base = match spec.aim {
                Some(t) => {
                    let want = (t - p).angle();
                    // Turn towards the aim at a bounded rate: smooth curves, no kinks.
                    heading + wrap_angle(want - heading).clamp(-0.06, 0.06)
                }
                None => heading,
            };
            heading = base;
            let wig = spec.wiggle.0 * fbm(spec.seed, s, 0.5, spec.wiggle.1, 2);
            let step_dir = heading + wig;
            p = p + Point::from_angle(step_dir) * WALK_STEP_M;
            s += WALK_STEP_M;
            pts.push(p);
            if !self.inside(p, EDGE_MARGIN_M) || stop(self, p) {
                break;
            }
            if let Some(t) = spec.aim {
                if t.distance(p) < WALK_STEP_M {
                    break;
                }
            }
            if let Some(j) = spec.join_within {
                if s > 40.0 {
                    if let Some((_, _, q)) = self.segs.nearest(p, j, None) {
                        pts.push(q);
                        break;
                    }
                }
            }
        }
        simplify(&pts)
    }
}

/// Drops collinear points of a walk (keeps the shape within a few centimetres).
fn simplify(pts: &[Point]) -> Vec<Point> {
    if pts.len() <= 2 {
        return pts.to_vec();
    }
    let mut out = vec![pts[0]];
    for i in 1..pts.len() - 1 {
        let a = *out.last().unwrap_or(&pts[0]);
        let (d, _) = segment_distance(pts[i].into(), a.into(), pts[i + 1].into());
        if d > 0.03 {
            out.push(pts[i]);
        }
    }
    out.push(pts[pts.len() - 1]);
    out
}
