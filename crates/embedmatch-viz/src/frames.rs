//! Frame outlines over the map (paper Fig. 5): where a frame was thought to be
//! (initial), where Embed Match put it (aligned) and where it truly was (actual).

use super::render::{map_figure_size, render_png, OrDraw, Root};
use super::{VizError, FONT};
use embedmatch_core::geom::{Extent, Point};
use plotters::prelude::*;
use std::path::Path;

/// Width of the plotting area of a map figure, pixels.
const MAP_PLOT_PX: u32 = 800;

/// A north-up RGB raster and the map rectangle it covers (pixel edges).
#[derive(Clone, Copy, Debug)]
pub struct MapImage<'a> {
    pub image: &'a image::RgbImage,
    pub extent: Extent,
}

impl MapImage<'_> {
    fn validate(&self) -> Result<(), VizError> {
        let e = self.extent;
        let finite = [e.min_x, e.min_y, e.max_x, e.max_y]
            .iter()
            .all(|v| v.is_finite());
        if !finite || e.width() <= 0.0 || e.height() <= 0.0 {
            return Err(VizError::Invalid(
                "map extent must be a finite, non-empty rectangle".into(),
            ));
        }
        if self.image.width() == 0 || self.image.height() == 0 {
            return Err(VizError::Invalid("map image is empty".into()));
        }
        Ok(())
    }

    /// The pixel covering `(x, y)`, if inside.
    fn pixel(&self, x: f64, y: f64) -> Option<RGBColor> {
        super::render::image_pixel_at(self.image, self.extent, x, y)
    }
}

/// A frame's footprint on the ground.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOutline {
    pub label: String,
    /// Corners in order around the footprint, map metres.
    pub corners: Vec<Point>,
    pub colour: RGBColor,
    /// Drawn dashed, so that an outline lying on another stays visible.
    pub dashed: bool,
}

impl FrameOutline {
    /// A square frame of `side_m` centred at `centre`, turned by `heading_rad`
    /// (clockwise from north, as a compass heading).
    pub fn square(
        label: &str,
        centre: Point,
        side_m: f64,
        heading_rad: f64,
        colour: RGBColor,
    ) -> Self {
        let (s, c) = heading_rad.sin_cos();
        let h = side_m / 2.0;
        let corners = [(-h, h), (h, h), (h, -h), (-h, -h)]
            .iter()
            .map(|&(x, y)| centre + Point::new(c * x + s * y, -s * x + c * y))
            .collect();
        Self {
            label: label.to_string(),
            corners,
            colour,
            dashed: false,
        }
    }

    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }

    fn centre(&self) -> Point {
        let n = self.corners.len().max(1) as f64;
        self.corners.iter().fold(Point::default(), |a, p| a + *p) * (1.0 / n)
    }
}

/// The map (cropped to `view`, or whole) with the frames' outlines and centres,
/// drawn in order (put a dashed outline after the one it may cover).
pub fn plot_frame_outlines(
    path: &Path,
    map: &MapImage,
    view: Option<Extent>,
    title: &str,
    frames: &[FrameOutline],
) -> Result<(), VizError> {
    map.validate()?;
    if frames.is_empty() {
        return Err(VizError::Invalid("no frames to outline".into()));
    }
    for f in frames {
        if f.corners.len() < 3 || f.corners.iter().any(|p| !p.is_finite()) {
            return Err(VizError::Invalid(format!(
                "frame {:?} needs at least 3 finite corners",
                f.label
            )));
        }
    }
    let v = view.unwrap_or(map.extent);
    if v.is_empty() || v.width() <= 0.0 || v.height() <= 0.0 {
        return Err(VizError::Invalid(
            "view must be a non-empty rectangle".into(),
        ));
    }
    let (w, h) = map_figure_size(v.width(), v.height(), MAP_PLOT_PX, 110, 130);
    render_png(path, w, h, |root: &Root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 24))
            .margin(14)
            .x_label_area_size(55)
            .y_label_area_size(80)
            .build_cartesian_2d(v.min_x..v.max_x, v.min_y..v.max_y)
            .or_draw()?;
        super::render::fill_plot_area(root, &chart, |x, y| {
            map.pixel(x, y).or(Some(RGBColor(230, 230, 230)))
        })?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("east (m)")
            .y_desc("north (m)")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .draw()
            .or_draw()?;
        for f in frames {
            let colour = f.colour;
            let mut ring: Vec<(f64, f64)> = f.corners.iter().map(|p| (p.x, p.y)).collect();
            ring.push(ring[0]);
            // A dark halo under each outline keeps it visible on bright ground.
            let halo = BLACK.mix(0.6).stroke_width(6);
            let line = colour.stroke_width(3);
            let legend = if f.dashed {
                // No halo: the outline underneath shows through the gaps.
                chart
                    .draw_series(DashedLineSeries::new(ring, 12, 8, line))
                    .or_draw()?
            } else {
                chart
                    .draw_series(std::iter::once(PathElement::new(ring.clone(), halo)))
                    .or_draw()?;
                chart
                    .draw_series(std::iter::once(PathElement::new(ring, line)))
                    .or_draw()?
            };
            // Legend sample: two segments, with a gap between them when dashed.
            let (end, start) = if f.dashed { (8, 14) } else { (11, 11) };
            legend.label(f.label.clone()).legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (end, 0)], colour.stroke_width(3))
                    + PathElement::new(vec![(start, 0), (22, 0)], colour.stroke_width(3))
            });
            let c = f.centre();
            chart
                .draw_series(std::iter::once(Cross::new(
                    (c.x, c.y),
                    8,
                    colour.stroke_width(3),
                )))
                .or_draw()?;
        }
        super::render::legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}
