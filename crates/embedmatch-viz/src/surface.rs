//! The MEA surface around a point (paper Fig. 4) and an optimiser's path over it
//! (paper Fig. 6).

use super::colour::{text_on, viridis, Viridis};
use super::render::{colour_bar, fill_plot_area, map_figure_size, render_png, OrDraw, Root};
use super::{VizError, FONT};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::Mea;
use plotters::prelude::*;
use std::path::Path;

/// Most grid points a surface may have per side (a 1 m grid over ±250 m).
pub const MAX_SURFACE_SIDE: usize = 501;
/// Grids up to this many cells per side get each cell's value written in it.
const ANNOTATE_MAX_SIDE: usize = 9;
/// Width of the plotting area of a surface figure, pixels.
const SURFACE_PLOT_PX: u32 = 640;

/// MEA on a square grid of positions centred on a point.
#[derive(Clone, Debug, PartialEq)]
pub struct MeaSurface {
    pub centre: Point,
    pub step_m: f64,
    /// Cells from the centre to the edge: the grid is (2n + 1)².
    pub half_cells: usize,
    /// Row-major from the north-west corner; `None` where MEA is not available.
    pub values: Vec<Option<f64>>,
}

impl MeaSurface {
    /// Evaluates `score` on a grid of `step_m` cells reaching `half_width_m` from
    /// `centre` on each side (Fig. 4: 5 m cells, 10 m half width → 5×5).
    pub fn from_fn<F>(
        centre: Point,
        half_width_m: f64,
        step_m: f64,
        score: F,
    ) -> Result<Self, VizError>
    where
        F: Fn(Point) -> Option<f64>,
    {
        if !centre.is_finite() {
            return Err(VizError::Invalid("surface centre is not finite".into()));
        }
        if !(step_m.is_finite() && step_m > 0.0) {
            return Err(VizError::Invalid(
                "surface step must be a positive number of metres".into(),
            ));
        }
        if !(half_width_m.is_finite() && half_width_m >= 0.0) {
            return Err(VizError::Invalid(
                "surface half width must be a non-negative number of metres".into(),
            ));
        }
        let half_cells = (half_width_m / step_m + 1e-9).floor() as usize;
        if 2 * half_cells + 1 > MAX_SURFACE_SIDE {
            return Err(VizError::Invalid(format!(
                "surface of {} points per side is more than {MAX_SURFACE_SIDE}",
                2 * half_cells + 1
            )));
        }
        let n = 2 * half_cells + 1;
        let mut values = Vec::with_capacity(n * n);
        for r in 0..n {
            for c in 0..n {
                let p = centre
                    + Point::new(
                        (c as f64 - half_cells as f64) * step_m,
                        (half_cells as f64 - r as f64) * step_m,
                    );
                values.push(score(p).filter(|v| v.is_finite()));
            }
        }
        Ok(Self {
            centre,
            step_m,
            half_cells,
            values,
        })
    }

    /// MEA of a frame around `centre`.
    pub fn compute(
        mea: &Mea,
        centre: Point,
        half_width_m: f64,
        step_m: f64,
    ) -> Result<Self, VizError> {
        Self::from_fn(centre, half_width_m, step_m, |p| {
            mea.score(p).map(|s| s.score)
        })
    }

    pub fn side(&self) -> usize {
        2 * self.half_cells + 1
    }

    pub fn half_width_m(&self) -> f64 {
        self.half_cells as f64 * self.step_m
    }

    /// Position of grid point (row, col).
    pub fn position(&self, row: usize, col: usize) -> Point {
        let h = self.half_cells as f64;
        self.centre
            + Point::new(
                (col as f64 - h) * self.step_m,
                (h - row as f64) * self.step_m,
            )
    }

    /// Value of the grid cell containing `p`, if any.
    pub fn value_at(&self, p: Point) -> Option<f64> {
        let h = self.half_cells as f64;
        let col = ((p.x - self.centre.x) / self.step_m + h).round();
        let row = (h - (p.y - self.centre.y) / self.step_m).round();
        let n = self.side() as f64;
        if col < 0.0 || row < 0.0 || col >= n || row >= n {
            return None;
        }
        self.values[row as usize * self.side() + col as usize]
    }

    /// Best grid point and its value.
    pub fn max(&self) -> Option<(Point, f64)> {
        let n = self.side();
        self.values
            .iter()
            .enumerate()
            .filter_map(|(i, v)| v.map(|v| (i, v)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, v)| (self.position(i / n, i % n), v))
    }

    fn range(&self) -> Option<(f64, f64)> {
        let mut it = self.values.iter().flatten();
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), &v| (lo.min(v), hi.max(v))))
    }
}

/// A labelled point drawn over a surface (the truth, a start, a fix).
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceMarker {
    pub label: String,
    pub position: Point,
    pub colour: RGBColor,
}

/// An optimiser's trace over a surface.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimiserPath {
    pub label: String,
    pub positions: Vec<Point>,
    pub colour: RGBColor,
}

/// The MEA surface as a heatmap in metres from its centre, with a colour bar,
/// optional markers and, on small grids, each cell's value.
pub fn plot_mea_surface(
    path: &Path,
    surface: &MeaSurface,
    title: &str,
    markers: &[SurfaceMarker],
) -> Result<(), VizError> {
    draw_surface(path, surface, title, markers, &[])
}

/// The MEA surface with one or more optimiser paths over it (start ▲, end ●).
pub fn plot_optimiser_path(
    path: &Path,
    surface: &MeaSurface,
    title: &str,
    paths: &[OptimiserPath],
    markers: &[SurfaceMarker],
) -> Result<(), VizError> {
    if paths.iter().any(|p| p.positions.is_empty()) {
        return Err(VizError::Invalid(
            "an optimiser path has no positions".into(),
        ));
    }
    draw_surface(path, surface, title, markers, paths)
}

fn draw_surface(
    path: &Path,
    s: &MeaSurface,
    title: &str,
    markers: &[SurfaceMarker],
    paths: &[OptimiserPath],
) -> Result<(), VizError> {
    let n = s.side();
    if s.values.len() != n * n {
        return Err(VizError::Invalid(format!(
            "surface holds {} values for a {n}×{n} grid",
            s.values.len()
        )));
    }
    let (lo, hi) = s
        .range()
        .ok_or_else(|| VizError::Invalid("MEA is not available anywhere on the surface".into()))?;
    let span = if hi > lo { hi - lo } else { 1.0 };
    let norm = |v: f64| (v - lo) / span;
    let half = s.half_width_m() + 0.5 * s.step_m;
    let (w, h) = map_figure_size(1.0, 1.0, SURFACE_PLOT_PX, 260, 150);
    let colour_bar_px = 150;
    render_png(path, w, h, |root: &Root| {
        let (main, bar) = root.split_horizontally(w - colour_bar_px);
        let mut chart = ChartBuilder::on(&main)
            .caption(title, (FONT, 24))
            .margin(12)
            .x_label_area_size(55)
            .y_label_area_size(70)
            .build_cartesian_2d(-half..half, -half..half)
            .or_draw()?;
        let to_local = |p: Point| (p.x - s.centre.x, p.y - s.centre.y);
        let cell = |x: f64, y: f64| {
            s.value_at(s.centre + Point::new(x, y))
                .map(|v| viridis(norm(v)))
                .or(Some(RGBColor(200, 200, 200)))
        };
        fill_plot_area(root, &chart, cell)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(format!(
                "east of ({:.0}, {:.0}) (m)",
                s.centre.x, s.centre.y
            ))
            .y_desc("north (m)")
            .x_label_formatter(&|v| axis_label(*v))
            .y_label_formatter(&|v| axis_label(*v))
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .draw()
            .or_draw()?;
        if n <= ANNOTATE_MAX_SIDE {
            for r in 0..n {
                for c in 0..n {
                    let Some(v) = s.values[r * n + c] else {
                        continue;
                    };
                    let (x, y) = to_local(s.position(r, c));
                    // Below the cell centre, where markers (the truth) are drawn.
                    let y = y - 0.3 * s.step_m;
                    let ink = text_on(viridis(norm(v)));
                    let style = TextStyle::from((FONT, 17).into_font()).color(&ink).pos(
                        plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Center,
                        ),
                    );
                    chart
                        .draw_series(std::iter::once(Text::new(format!("{v:.3}"), (x, y), style)))
                        .or_draw()?;
                }
            }
        }
        for p in paths {
            let pts: Vec<(f64, f64)> = p.positions.iter().map(|q| to_local(*q)).collect();
            let colour = p.colour;
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(3)))
                .or_draw()?
                .label(p.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
                });
            chart
                .draw_series(pts.iter().map(|&q| Circle::new(q, 3, colour.filled())))
                .or_draw()?;
            chart
                .draw_series(std::iter::once(TriangleMarker::new(
                    pts[0],
                    9,
                    colour.filled(),
                )))
                .or_draw()?;
            chart
                .draw_series(std::iter::once(Circle::new(
                    pts[pts.len() - 1],
                    8,
                    BLACK.stroke_width(2),
                )))
                .or_draw()?;
        }
        for m in markers {
            let colour = m.colour;
            chart
                .draw_series(std::iter::once(Cross::new(
                    to_local(m.position),
                    9,
                    colour.stroke_width(3),
                )))
                .or_draw()?
                .label(m.label.clone())
                .legend(move |(x, y)| Cross::new((x + 10, y), 6, colour.stroke_width(3)));
        }
        if !markers.is_empty() || !paths.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 16))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .or_draw()?;
        }
        colour_bar(&bar, lo, hi, "MEA", &Viridis)
    })
}

/// Metres on a surface axis: whole metres unless the axis is finer than that.
fn axis_label(v: f64) -> String {
    if (v - v.round()).abs() < 1e-6 {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}
