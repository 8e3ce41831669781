//! Heading and scale refinement: an IMU heading and a barometric altitude are off
//! by a few degrees and percent, which rotates and scales the rectified frame
//! against the map. Each heading hypothesis re-rectifies and re-embeds the frame
//! (cheap with a dense embedder): rotation changes what a CNN sees. Scale
//! hypotheses only scale the windows' offsets about the nadir
//! ([`embedmatch_core::align::scale`]): a few percent of scale moves the windows but hardly
//! changes their vectors. The hypothesis with the highest MEA wins.

use super::OnlineError;

/// Largest heading half-range accepted: beyond it the heading is not "refined"
/// but unknown, and rotation-invariant search would be the tool.
pub const MAX_REFINE_HEADING_DEG: f64 = 45.0;
/// Largest relative altitude (scale) half-range accepted.
pub const MAX_REFINE_SCALE: f64 = 0.3;
/// Heading hypotheses per side of the centre before the parabolic step (scale
/// has its own 1 % steps, [`embedmatch_core::align::scale`]):
/// the range is sampled at −δ, −δ/2, 0, δ/2, δ.
pub const STEPS_PER_SIDE: usize = 2;

/// Which refinements to run and over what half-range.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefineSpec {
    /// Search heading over ±this many degrees.
    pub heading_deg: Option<f64>,
    /// Search altitude scale over 1 ± this fraction.
    pub scale: Option<f64>,
}

impl RefineSpec {
    pub fn is_active(&self) -> bool {
        self.heading_deg.is_some() || self.scale.is_some()
    }

    pub fn validate(&self) -> Result<(), OnlineError> {
        if let Some(d) = self.heading_deg {
            if !(d.is_finite() && d > 0.0 && d <= MAX_REFINE_HEADING_DEG) {
                return Err(OnlineError::InvalidRequest(format!(
                    "heading refinement range must be in (0°, {MAX_REFINE_HEADING_DEG}°], got {}°",
                    embedmatch_core::numfmt::Shown(d)
                )));
            }
        }
        if let Some(s) = self.scale {
            if !(s.is_finite() && s > 0.0 && s <= MAX_REFINE_SCALE) {
                return Err(OnlineError::InvalidRequest(format!(
                    "scale refinement range must be in (0, {MAX_REFINE_SCALE}], got {}",
                    embedmatch_core::numfmt::Shown(s)
                )));
            }
        }
        Ok(())
    }
}

/// Maximises `eval` over `[centre − half, centre + half]`: a 5-point scan, then the
/// vertex of the parabola through the best interior point and its neighbours.
/// `eval` returns `None` where a hypothesis cannot be scored; `known` is the score
/// already measured at `centre`. Returns the best argument and score.
pub(super) fn search_axis(
    centre: f64,
    half: f64,
    known: f64,
    mut eval: impl FnMut(f64) -> Result<Option<f64>, OnlineError>,
) -> Result<(f64, f64), OnlineError> {
    let step = half / STEPS_PER_SIDE as f64;
    let n = STEPS_PER_SIDE as i64;
    let mut samples: Vec<(f64, Option<f64>)> = Vec::new();
    for k in -n..=n {
        let x = centre + k as f64 * step;
        let s = if k == 0 { Some(known) } else { eval(x)? };
        samples.push((x, s));
    }
    let (mut best_x, mut best_s) = (centre, known);
    let mut best_i = n as usize;
    for (i, &(x, s)) in samples.iter().enumerate() {
        if let Some(s) = s.filter(|&s| s > best_s) {
            (best_x, best_s, best_i) = (x, s, i);
        }
    }
    if best_i > 0 && best_i + 1 < samples.len() {
        if let (Some(a), Some(b)) = (samples[best_i - 1].1, samples[best_i + 1].1) {
            let curvature = a - 2.0 * best_s + b;
            if curvature < 0.0 {
                let dx = (0.5 * (a - b) / curvature).clamp(-0.5, 0.5) * step;
                if dx.abs() > 1e-3 * step {
                    if let Some(s) = eval(best_x + dx)?.filter(|&s| s > best_s) {
                        (best_x, best_s) = (best_x + dx, s);
                    }
                }
            }
        }
    }
    Ok((best_x, best_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_search_finds_the_peak_of_a_smooth_curve() {
        let f = |x: f64| 1.0 - (x - 3.3).powi(2) / 100.0;
        let mut calls = 0;
        let (x, s) = search_axis(0.0, 8.0, f(0.0), |x| {
            calls += 1;
            Ok(Some(f(x)))
        })
        .unwrap();
        assert!((x - 3.3).abs() < 0.05, "{x}");
        assert!((s - 1.0).abs() < 1e-4);
        assert_eq!(calls, 5, "four scan points and one vertex");
    }

    #[test]
    fn unavailable_hypotheses_are_skipped() {
        let (x, _) = search_axis(0.0, 2.0, 0.5, |x| Ok((x < 0.0).then_some(0.9))).unwrap();
        assert!(x < 0.0);
        let spec = RefineSpec {
            heading_deg: Some(90.0),
            scale: None,
        };
        assert!(spec.validate().is_err());
        let spec = RefineSpec {
            heading_deg: None,
            scale: Some(f64::NAN),
        };
        assert!(spec.validate().is_err());
    }
}
