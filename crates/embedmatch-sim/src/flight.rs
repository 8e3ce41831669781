//! Simulated flights: a path over the usable part of a map, sampled every
//! `spacing_m` metres of arc, the pose the drone truly had at each image point and
//! the pose its sensors report (a compass with a bias and noise, a barometer with
//! a relative error), and the frames its camera would capture over a drone-season
//! raster.
//!
//! The reported pose is what alignment and odometry are given; the true pose is
//! what the frames are rendered from and what errors are measured against.

use embedmatch_core::camera::Supersample;
use embedmatch_core::camera::{
    render_frame, Camera, CameraError, Intrinsics, MapRaster, Pose, RenderedFrame,
};
use embedmatch_core::geo::{Mosaic, MosaicError};
use embedmatch_core::geom::{Extent, Point};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Distance between the east–west lines of a lawnmower pattern, as a share of the
/// frame's ground width: consecutive lines overlap by a fifth, as survey flights do.
pub const LAWNMOWER_LINE_SPACING_OF_FRAME: f64 = 0.8;
/// Largest heading change per 10 m of a smooth random path, degrees (σ).
pub const SMOOTH_TURN_SIGMA_DEG_PER_10M: f64 = 6.0;
/// Ground resolution the frame's footprint is cut from the raster at, relative to
/// the frame's own GSD: finer than the frame so the render can supersample.
pub const SOURCE_OVERSAMPLE: f64 = 2.0;

#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    #[error("invalid flight: {0}")]
    Invalid(String),
    #[error("drone raster: {0}")]
    Raster(#[from] MosaicError),
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
}

/// The shape of the flown path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PathShape {
    /// East–west survey lines joined at the ends, flown back when the area is used up.
    Lawnmower,
    /// A smooth random walk that turns back towards the centre near the edges.
    Smooth,
}

impl PathShape {
    pub const ALL: [PathShape; 2] = [PathShape::Lawnmower, PathShape::Smooth];

    /// The name a flight's settings and the command line use.
    pub fn name(self) -> &'static str {
        match self {
            PathShape::Lawnmower => "lawnmower",
            PathShape::Smooth => "smooth",
        }
    }
}

/// How the drone flies and how wrong its sensors are.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FlightSpec {
    pub shape: PathShape,
    pub length_m: f64,
    /// Arc length between image points.
    pub spacing_m: f64,
    pub altitude_m: f64,
    /// Lawnmower line spacing (metres).
    pub line_spacing_m: f64,
    /// Compass: a constant bias drawn once with this σ (degrees).
    pub heading_bias_deg: f64,
    /// Compass: per-frame noise σ on top of the bias (degrees).
    pub heading_jitter_deg: f64,
    /// Barometer: relative altitude error σ (a share of the altitude), one bias per
    /// flight plus per-frame noise of half that σ.
    pub altitude_noise: f64,
    /// Largest camera tilt (pitch and roll each uniform within ±), degrees. The
    /// gimbal reports it exactly.
    pub tilt_deg: f64,
    pub seed: u64,
}

/// Most frames a simulated flight may have: each is rendered, embedded and
/// aligned (tens of milliseconds), so this is hours of work, and the flight's
/// poses and records stay in memory.
pub const MAX_FLIGHT_FRAMES: usize = 200_000;

/// Closest lawnmower lines: frames tens of metres wide gain nothing from lines
/// closer than this, and the pattern's corner list grows with their number.
pub const MIN_LINE_SPACING_M: f64 = 1.0;

impl FlightSpec {
    pub fn validate(&self) -> Result<(), FlightError> {
        let bad = |s: String| Err(FlightError::Invalid(s));
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !positive(self.length_m) {
            return bad(format!("length must be positive, got {} m", self.length_m));
        }
        if !positive(self.spacing_m) {
            return bad(format!(
                "frame spacing must be positive, got {} m",
                self.spacing_m
            ));
        }
        if self.length_m < self.spacing_m {
            return bad(format!(
                "a {} m flight with frames every {} m has fewer than two frames",
                self.length_m, self.spacing_m
            ));
        }
        let frames = self.length_m / self.spacing_m;
        if frames > MAX_FLIGHT_FRAMES as f64 {
            return bad(format!(
                "a {} m flight with frames every {} m has {frames:.0} frames, more than {MAX_FLIGHT_FRAMES}",
                self.length_m, self.spacing_m
            ));
        }
        if !positive(self.altitude_m) {
            return bad(format!(
                "altitude must be positive, got {} m",
                self.altitude_m
            ));
        }
        if !(self.line_spacing_m.is_finite() && self.line_spacing_m >= MIN_LINE_SPACING_M) {
            return bad(format!(
                "line spacing must be at least {MIN_LINE_SPACING_M} m, got {} m",
                self.line_spacing_m
            ));
        }
        for (what, v) in [
            ("heading bias", self.heading_bias_deg),
            ("heading jitter", self.heading_jitter_deg),
        ] {
            if !nonneg(v) || v > 45.0 {
                return bad(format!("{what} must be 0–45°, got {v}"));
            }
        }
        if !nonneg(self.altitude_noise) || self.altitude_noise > 0.5 {
            return bad(format!(
                "altitude noise must be 0–0.5, got {}",
                self.altitude_noise
            ));
        }
        if !nonneg(self.tilt_deg) || self.tilt_deg > 30.0 {
            return bad(format!("tilt must be 0–30°, got {}", self.tilt_deg));
        }
        Ok(())
    }
}

/// One image point of a simulated flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightPose {
    /// Arc length flown to this point, metres.
    pub distance_m: f64,
    pub truth: Pose,
    /// What the drone's sensors say: heading and altitude with their errors,
    /// attitude exact, position unknown (the caller's prior).
    pub reported: Pose,
}

/// Points along the path every `spacing_m` of arc, with the direction of travel
/// (degrees clockwise from north), until `length_m` is flown.
pub fn plan_path(
    area: Extent,
    spec: &FlightSpec,
    rng: &mut StdRng,
) -> Result<Vec<(Point, f64)>, FlightError> {
    if area.is_empty() || area.width() < spec.spacing_m || area.height() < spec.spacing_m {
        return Err(FlightError::Invalid(format!(
            "the area the camera footprint fits in is {:.0} m × {:.0} m: too small for frames every {} m \
             (lower the altitude or use a larger map)",
            area.width().max(0.0),
            area.height().max(0.0),
            spec.spacing_m
        )));
    }
    let n = (spec.length_m / spec.spacing_m).floor() as usize + 1;
    Ok(match spec.shape {
        PathShape::Lawnmower => {
            sample_polyline(&lawnmower(area, spec.line_spacing_m), spec.spacing_m, n)
        }
        PathShape::Smooth => smooth_walk(area, spec.spacing_m, n, rng),
    })
}

/// Line spacing that spreads the lines a flight of `length_m` can fly evenly
/// over the area (never closer than `min_spacing_m`).
pub fn lawnmower_spacing_to_cover(area: Extent, length_m: f64, min_spacing_m: f64) -> f64 {
    let lines = (length_m / area.width().max(1.0)).floor().max(1.0);
    if lines <= 1.0 {
        return area.height().max(min_spacing_m);
    }
    (area.height() / (lines - 1.0)).max(min_spacing_m)
}

/// The lawnmower's vertices: lines from the top down, alternating direction, then
/// the same way back up (so the path can be sampled for any length).
fn lawnmower(area: Extent, line_spacing_m: f64) -> Vec<Point> {
    let lines = ((area.height() / line_spacing_m).floor() as usize + 1).max(1);
    let mut pts = Vec::with_capacity(2 * lines);
    for k in 0..lines {
        let y = area.max_y - k as f64 * line_spacing_m;
        let (a, b) = if k % 2 == 0 {
            (area.min_x, area.max_x)
        } else {
            (area.max_x, area.min_x)
        };
        pts.push(Point::new(a, y));
        pts.push(Point::new(b, y));
    }
    let back: Vec<Point> = pts.iter().rev().skip(1).copied().collect();
    pts.extend(back);
    pts
}

/// `n` points every `step` of arc along the closed-loop polyline `pts` (restarting
/// from its first vertex when its end is reached).
fn sample_polyline(pts: &[Point], step: f64, n: usize) -> Vec<(Point, f64)> {
    let mut out = Vec::with_capacity(n);
    let (mut seg, mut along) = (0usize, 0.0f64);
    let segs = pts.len().saturating_sub(1).max(1);
    let heading = |d: Point| d.x.atan2(d.y).to_degrees().rem_euclid(360.0);
    while out.len() < n {
        let (a, b) = (pts[seg % segs], pts[seg % segs + 1]);
        let len = a.distance(b);
        if along > len || len == 0.0 {
            along -= len;
            seg += 1;
            continue;
        }
        let d = (b - a) * (1.0 / len);
        out.push((a + d * along, heading(d)));
        along += step;
    }
    out
}

/// A random walk whose heading drifts smoothly and turns towards the centre of the
/// area when the next step would leave it.
fn smooth_walk(area: Extent, step: f64, n: usize, rng: &mut StdRng) -> Vec<(Point, f64)> {
    let turn = Normal::new(0.0, SMOOTH_TURN_SIGMA_DEG_PER_10M * (step / 10.0).sqrt())
        .expect("a positive constant σ");
    let mut p = area.center();
    let mut h: f64 = rng.random_range(0.0..360.0);
    let mut rate = 0.0f64;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push((p, h.rem_euclid(360.0)));
        rate = 0.8 * rate + turn.sample(rng);
        h += rate;
        let mut next = p + Point::new(h.to_radians().sin(), h.to_radians().cos()) * step;
        if !area.contains(next) {
            let c = area.center() - p;
            h = c.x.atan2(c.y).to_degrees();
            rate = 0.0;
            next = p + Point::new(h.to_radians().sin(), h.to_radians().cos()) * step;
        }
        p = next;
    }
    out
}

/// True and reported poses along the path.
pub fn flight_poses(path: &[(Point, f64)], spec: &FlightSpec, rng: &mut StdRng) -> Vec<FlightPose> {
    let gauss = |s: f64| Normal::new(0.0, s.max(0.0)).expect("a non-negative σ");
    let heading = gauss(spec.heading_jitter_deg);
    let heading_bias = gauss(spec.heading_bias_deg).sample(rng);
    let altitude_bias = gauss(spec.altitude_noise).sample(rng);
    let altitude = gauss(0.5 * spec.altitude_noise);
    let mut distance = 0.0;
    let mut out = Vec::with_capacity(path.len());
    for (i, &(p, h)) in path.iter().enumerate() {
        if i > 0 {
            distance += p.distance(path[i - 1].0);
        }
        let truth = Pose {
            position: p,
            altitude_m: spec.altitude_m,
            heading_deg: h,
            pitch_deg: random_tilt(spec.tilt_deg, rng),
            roll_deg: random_tilt(spec.tilt_deg, rng),
        };
        let reported = Pose {
            altitude_m: spec.altitude_m * (1.0 + altitude_bias + altitude.sample(rng)),
            heading_deg: (h + heading_bias + heading.sample(rng)).rem_euclid(360.0),
            ..truth
        };
        out.push(FlightPose {
            distance_m: distance,
            truth,
            reported,
        });
    }
    out
}

/// A pitch or roll uniform within ±`max_deg` (exactly 0 when `max_deg` is 0).
pub fn random_tilt(max_deg: f64, rng: &mut StdRng) -> f64 {
    if max_deg > 0.0 {
        rng.random_range(-max_deg..=max_deg)
    } else {
        0.0
    }
}

/// Renders what the camera captures over a drone-season raster, cutting only the
/// footprint's neighbourhood out of the mosaic for each frame (the raster may be
/// far larger than memory).
pub struct FrameRenderer {
    mosaic: Mosaic,
    intrinsics: Intrinsics,
}

impl FrameRenderer {
    pub fn new(mosaic: Mosaic, intrinsics: Intrinsics) -> Self {
        Self { mosaic, intrinsics }
    }

    pub fn mosaic(&self) -> &Mosaic {
        &self.mosaic
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The frame the camera at `pose` captures.
    pub fn render(&self, pose: Pose) -> Result<RenderedFrame, FlightError> {
        let camera = Camera::new(self.intrinsics, pose)?;
        let footprint = camera.footprint();
        let mut ext = Extent {
            min_x: f64::INFINITY,
            max_x: f64::NEG_INFINITY,
            min_y: f64::INFINITY,
            max_y: f64::NEG_INFINITY,
        };
        for p in &footprint {
            ext.min_x = ext.min_x.min(p.x);
            ext.max_x = ext.max_x.max(p.x);
            ext.min_y = ext.min_y.min(p.y);
            ext.max_y = ext.max_y.max(p.y);
        }
        if footprint.is_empty() || ext.is_empty() {
            return Err(FlightError::Invalid(
                "the camera footprint does not meet the ground".into(),
            ));
        }
        let gsd =
            (camera.gsd_at_principal_point_m() / SOURCE_OVERSAMPLE).max(self.mosaic.finest_gsd_m());
        let img = self.mosaic.render_extent(ext.shrunk(-2.0 * gsd), gsd)?;
        let raster = MapRaster::new(img.rgb, img.top_left, img.gsd_m)?;
        let mut frame = render_frame(&raster, &camera, Supersample::Auto)?;
        // Pixels over the mosaic's holes are not valid either.
        let hole = |x: f64, y: f64| {
            let px = raster.map_to_pixel(Point::new(x, y));
            let (c, r) = (px[0].floor(), px[1].floor());
            c < 0.0
                || r < 0.0
                || c >= f64::from(img.valid.width())
                || r >= f64::from(img.valid.height())
                || img.valid.get_pixel(c as u32, r as u32).0[0] == 0
        };
        let (w, h) = frame.valid.dimensions();
        for y in 0..h {
            for x in 0..w {
                if frame.valid.get_pixel(x, y).0[0] == 0 {
                    continue;
                }
                let g = camera.pixel_to_ground([f64::from(x) + 0.5, f64::from(y) + 0.5]);
                if g.is_none_or(|g| hole(g.x, g.y)) {
                    frame.valid.put_pixel(x, y, image::Luma([0]));
                }
            }
        }
        Ok(frame)
    }
}

/// A seeded generator for a flight, so paths and noise repeat run to run.
pub fn flight_rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed ^ 0x5eed_f117)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(shape: PathShape) -> FlightSpec {
        FlightSpec {
            shape,
            length_m: 3000.0,
            spacing_m: 20.0,
            altitude_m: 100.0,
            line_spacing_m: 50.0,
            heading_bias_deg: 2.0,
            heading_jitter_deg: 0.5,
            altitude_noise: 0.03,
            tilt_deg: 5.0,
            seed: 1,
        }
    }

    fn area() -> Extent {
        Extent {
            min_x: 0.0,
            max_x: 400.0,
            min_y: 0.0,
            max_y: 300.0,
        }
    }

    #[test]
    fn paths_stay_inside_the_area_and_keep_the_spacing() {
        for shape in [PathShape::Lawnmower, PathShape::Smooth] {
            let s = spec(shape);
            let path = plan_path(area(), &s, &mut flight_rng(3)).unwrap();
            assert_eq!(path.len(), 151);
            let grown = area().shrunk(-1e-6);
            assert!(path.iter().all(|(p, _)| grown.contains(*p)), "{shape:?}");
            for w in path.windows(2) {
                let d = w[0].0.distance(w[1].0);
                // At a lawnmower corner the chord is shorter than the arc.
                assert!(
                    d <= s.spacing_m + 1e-9 && d > 0.5 * s.spacing_m,
                    "{shape:?}: {d}"
                );
            }
        }
    }

    #[test]
    fn lawnmower_headings_follow_the_lines() {
        let path = plan_path(area(), &spec(PathShape::Lawnmower), &mut flight_rng(0)).unwrap();
        assert!(
            (path[1].1 - 90.0).abs() < 1e-9,
            "first line flies east: {}",
            path[1].1
        );
        let west = path
            .iter()
            .filter(|(_, h)| (h - 270.0).abs() < 1e-9)
            .count();
        assert!(west > 30, "{west} west-bound points");
    }

    #[test]
    fn reported_poses_carry_the_configured_errors() {
        let s = spec(PathShape::Smooth);
        let mut rng = flight_rng(9);
        let path = plan_path(area(), &s, &mut rng).unwrap();
        let poses = flight_poses(&path, &s, &mut rng);
        let dh: Vec<f64> = poses
            .iter()
            .map(|p| ((p.reported.heading_deg - p.truth.heading_deg + 540.0) % 360.0) - 180.0)
            .collect();
        let mean = dh.iter().sum::<f64>() / dh.len() as f64;
        let sd = (dh.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / dh.len() as f64).sqrt();
        assert!((sd - 0.5).abs() < 0.15, "per-frame heading noise σ {sd}");
        assert!(poses.iter().all(|p| p.truth.pitch_deg.abs() <= 5.0));
        assert!(poses
            .iter()
            .all(|p| (p.reported.altitude_m / 100.0 - 1.0).abs() < 0.2));
        assert!((poses.last().unwrap().distance_m - 3000.0).abs() < 25.0);
    }

    #[test]
    fn nonsense_flights_are_refused() {
        let mut s = spec(PathShape::Lawnmower);
        s.length_m = 10.0;
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("fewer than two"));
        let mut s = spec(PathShape::Lawnmower);
        s.altitude_m = -1.0;
        assert!(s.validate().is_err());
        // A length in the wrong unit is not a billion frames held in memory.
        let mut s = spec(PathShape::Smooth);
        s.length_m = 1e9;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("more than 200000"), "{e}");
        let mut s = spec(PathShape::Lawnmower);
        s.line_spacing_m = 1e-9;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("at least 1 m"), "{e}");
        let tiny = Extent {
            min_x: 0.0,
            max_x: 5.0,
            min_y: 0.0,
            max_y: 5.0,
        };
        let e = plan_path(tiny, &spec(PathShape::Lawnmower), &mut flight_rng(0)).unwrap_err();
        assert!(e.to_string().contains("too small"), "{e}");
    }
}
