//! Line charts: MEA per optimiser iteration (paper Fig. 7) and global error
//! against distance flown, odometry alone against Embed Match (the SLAM figure).

use super::render::{draw_faint_grid, render_png, OrDraw, Root};
use super::{VizError, FONT};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

const FIGURE_PX: (u32, u32) = (1000, 620);
/// Series colours, distinguishable in print and for common colour blindness.
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
];

/// MEA after each iteration of one optimiser.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationSeries {
    pub label: String,
    /// MEA at iteration 0 (the start), 1, 2, …; `None` where not available.
    pub mea: Vec<Option<f64>>,
}

/// Global error of one trajectory along the flight.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorSeries {
    pub label: String,
    pub distance_m: Vec<f64>,
    pub error_m: Vec<f64>,
    /// Distances at which a fix was accepted, marked on the line.
    pub fixes_at_m: Vec<f64>,
}

impl ErrorSeries {
    /// The flight figure's two lines: odometry alone, and odometry with the
    /// accepted fixes marked, over the same distances.
    pub fn flight_pair(
        distance_m: Vec<f64>,
        odometry_m: Vec<f64>,
        embed_match_m: Vec<f64>,
        fixes_at_m: Vec<f64>,
    ) -> [ErrorSeries; 2] {
        [
            ErrorSeries {
                label: "odometry alone".into(),
                distance_m: distance_m.clone(),
                error_m: odometry_m,
                fixes_at_m: vec![],
            },
            ErrorSeries {
                label: "odometry + Embed Match".into(),
                distance_m,
                error_m: embed_match_m,
                fixes_at_m,
            },
        ]
    }
}

pub fn plot_mea_per_iteration(
    path: &Path,
    title: &str,
    series: &[IterationSeries],
) -> Result<(), VizError> {
    let values: Vec<f64> = series
        .iter()
        .flat_map(|s| s.mea.iter().flatten().copied())
        .collect();
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return Err(VizError::Invalid(
            "MEA per iteration needs at least one finite value and no others".into(),
        ));
    }
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.08).max(1e-3);
    let iters = series.iter().map(|s| s.mea.len()).max().unwrap_or(1).max(2) - 1;
    render_png(path, FIGURE_PX.0, FIGURE_PX.1, |root: &Root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 24))
            .margin(16)
            .x_label_area_size(55)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..iters as f64, (lo - pad)..(hi + pad))
            .or_draw()?;
        draw_faint_grid(
            chart
                .configure_mesh()
                .x_desc("iteration")
                .y_desc("MEA")
                .x_labels(iters.min(20) + 1)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .y_label_formatter(&|y| format!("{y:.3}")),
        )?;
        for (k, s) in series.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            let pts: Vec<(f64, f64)> = s
                .mea
                .iter()
                .enumerate()
                .filter_map(|(i, v)| v.map(|v| (i as f64, v)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(3)))
                .or_draw()?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], colour.stroke_width(3))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .or_draw()?;
        }
        super::render::legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}

/// Global error against distance flown. With `log_y` the error axis is
/// logarithmic, so a bounded error of decimetres and a drift of tens of metres
/// are both readable; `bound_m` draws a dashed horizontal line (the target).
pub fn plot_error_vs_distance(
    path: &Path,
    title: &str,
    series: &[ErrorSeries],
    bound_m: Option<f64>,
    log_y: bool,
) -> Result<(), VizError> {
    if series.is_empty() {
        return Err(VizError::Invalid("no trajectories to plot".into()));
    }
    for s in series {
        if s.distance_m.len() != s.error_m.len() || s.distance_m.is_empty() {
            return Err(VizError::Invalid(format!(
                "trajectory {:?}: {} distances for {} errors",
                s.label,
                s.distance_m.len(),
                s.error_m.len()
            )));
        }
        if s.distance_m
            .iter()
            .chain(&s.error_m)
            .any(|v| !v.is_finite() || *v < 0.0)
        {
            return Err(VizError::Invalid(format!(
                "trajectory {:?} has a negative or non-finite value",
                s.label
            )));
        }
    }
    let max_d = series
        .iter()
        .flat_map(|s| s.distance_m.iter().copied())
        .fold(0.0, f64::max)
        .max(1.0);
    let max_e = series
        .iter()
        .flat_map(|s| s.error_m.iter().copied())
        .chain(bound_m)
        .fold(0.0, f64::max)
        .max(1e-3);
    let km = max_d >= 2000.0;
    let (scale, unit) = if km { (1e-3, "km") } else { (1.0, "m") };
    render_png(path, FIGURE_PX.0, FIGURE_PX.1, |root: &Root| {
        let x_range = 0.0..max_d * scale;
        if log_y {
            let min_e = series
                .iter()
                .flat_map(|s| s.error_m.iter().copied())
                .filter(|&e| e > 0.0)
                .fold(max_e, f64::min);
            // Just under a power of ten: plotters starts its ticks at the first
            // power of ten above the range start, and 0.1 rounds above itself.
            let lo = 10f64.powf((min_e.max(1e-3)).log10().floor()) * 0.999;
            let hi = 10f64.powf(max_e.log10().ceil()).max(lo * 10.0);
            let mut chart = ChartBuilder::on(root)
                .caption(title, (FONT, 24))
                .margin(16)
                .x_label_area_size(55)
                .y_label_area_size(80)
                .build_cartesian_2d(x_range, (lo..hi).log_scale())
                .or_draw()?;
            draw_faint_grid(
                chart
                    .configure_mesh()
                    .x_desc(format!("distance flown ({unit})"))
                    .y_desc("global error (m, log scale)")
                    .y_labels(20)
                    .y_label_formatter(&|v| log_label(*v)),
            )?;
            draw_error_series(&mut chart, series, bound_m, max_d * scale, scale, &|e| {
                e.max(lo)
            })
        } else {
            let mut chart = ChartBuilder::on(root)
                .caption(title, (FONT, 24))
                .margin(16)
                .x_label_area_size(55)
                .y_label_area_size(80)
                .build_cartesian_2d(x_range, 0.0..max_e * 1.08)
                .or_draw()?;
            draw_faint_grid(
                chart
                    .configure_mesh()
                    .x_desc(format!("distance flown ({unit})"))
                    .y_desc("global error (m)"),
            )?;
            draw_error_series(&mut chart, series, bound_m, max_d * scale, scale, &|e| e)
        }
    })
}

/// The error lines, fix markers, target line and legend, on any y axis.
fn draw_error_series<'a, 'b, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[ErrorSeries],
    bound_m: Option<f64>,
    x_max: f64,
    scale: f64,
    clamp: &dyn Fn(f64) -> f64,
) -> Result<(), VizError>
where
    Y: Ranged<ValueType = f64>,
    'b: 'a,
{
    for (k, s) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, f64)> = s
            .distance_m
            .iter()
            .zip(&s.error_m)
            .map(|(&d, &e)| (d * scale, clamp(e)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(3)))
            .or_draw()?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], colour.stroke_width(3))
            });
        let fixes: Vec<(f64, f64)> = s
            .fixes_at_m
            .iter()
            .filter_map(|&d| {
                let i = s.distance_m.iter().position(|&x| (x - d).abs() < 1e-6)?;
                Some((d * scale, clamp(s.error_m[i])))
            })
            .collect();
        chart
            .draw_series(fixes.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .or_draw()?;
    }
    if let Some(b) = bound_m {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, clamp(b)), (x_max, clamp(b))],
                10,
                6,
                BLACK.stroke_width(2),
            ))
            .or_draw()?
            .label(format!("target {b} m"))
            .legend(|(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (8, 0)], BLACK.stroke_width(2))
                    + PathElement::new(vec![(14, 0), (22, 0)], BLACK.stroke_width(2))
            });
    }
    super::render::legend(chart, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

/// A log-axis tick: only 1, 2 and 5 times a power of ten are labelled, so the
/// labels stay sparse and exact.
fn log_label(v: f64) -> String {
    if v.is_nan() || v <= 0.0 {
        return String::new();
    }
    let p = (v.log10() + 1e-9).floor();
    let m = v / 10f64.powf(p);
    let near = |k: f64| (m - k).abs() < 1e-6 * k;
    if !(near(1.0) || near(2.0) || near(5.0)) {
        return String::new();
    }
    let decimals = if p < 0.0 { (-p) as usize } else { 0 };
    format!("{v:.decimals$}")
}
