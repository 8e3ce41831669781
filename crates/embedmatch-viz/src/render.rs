//! Shared plumbing: the embedded font, drawing into memory, writing the PNG,
//! filling a chart's plotting area pixel by pixel, and a colour bar.

use super::colour::Colormap;
use super::{VizError, FONT};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::ReverseCoordTranslate;
use plotters::prelude::*;
use std::io::Write;
use std::path::Path;
use std::sync::OnceLock;

static FONT_BYTES: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// Registers the embedded font under every generic family name, once.
fn ensure_font() -> Result<(), VizError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = REGISTERED.get_or_init(|| {
        ["sans-serif", "serif", "monospace"].iter().all(|name| {
            plotters::style::register_font(name, FontStyle::Normal, FONT_BYTES).is_ok()
                && plotters::style::register_font(name, FontStyle::Bold, FONT_BYTES).is_ok()
        })
    });
    if *ok {
        Ok(())
    } else {
        Err(VizError::Font)
    }
}

pub(crate) type Root<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
pub(crate) type Chart2d<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Maps any drawing error into ours.
/// Finishes a line chart's mesh in the figures' house style (faint major grid
/// lines, no minor ones, the figure fonts) and draws it.
pub(crate) fn draw_faint_grid<X, Y, XT, YT, DB>(
    mesh: &mut plotters::chart::MeshStyle<'_, '_, X, Y, DB>,
) -> Result<(), VizError>
where
    X: plotters::coord::ranged1d::Ranged<ValueType = XT>
        + plotters::coord::ranged1d::ValueFormatter<XT>,
    Y: plotters::coord::ranged1d::Ranged<ValueType = YT>
        + plotters::coord::ranged1d::ValueFormatter<YT>,
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    mesh.light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.12))
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()
        .or_draw()
}

pub(crate) trait OrDraw<T> {
    fn or_draw(self) -> Result<T, VizError>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> OrDraw<T> for Result<T, E> {
    fn or_draw(self) -> Result<T, VizError> {
        self.map_err(|e| VizError::Draw(Box::new(e)))
    }
}

/// Smallest and largest figure side, pixels.
pub(crate) const MIN_SIDE_PX: u32 = 200;
pub(crate) const MAX_SIDE_PX: u32 = 8000;

/// Draws with `draw` on a white `width × height` canvas and writes it to `path`
/// as PNG, complete or not at all.
pub(crate) fn render_png<F>(path: &Path, width: u32, height: u32, draw: F) -> Result<(), VizError>
where
    F: FnOnce(&Root) -> Result<(), VizError>,
{
    if !(MIN_SIDE_PX..=MAX_SIDE_PX).contains(&width)
        || !(MIN_SIDE_PX..=MAX_SIDE_PX).contains(&height)
    {
        return Err(VizError::Invalid(format!(
            "figure size {width}×{height} px is outside {MIN_SIDE_PX}–{MAX_SIDE_PX} px"
        )));
    }
    ensure_font()?;
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).or_draw()?;
        draw(&root)?;
        root.present().or_draw()?;
    }
    let name = path.display().to_string();
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image_rgb(&buf, width, height)
        .map_err(|source| VizError::Encode {
            path: name.clone(),
            source,
        })?;
    write_atomically(path, &png)
}

trait WriteRgb {
    fn write_image_rgb(self, buf: &[u8], w: u32, h: u32) -> image::ImageResult<()>;
}

impl<W: Write> WriteRgb for image::codecs::png::PngEncoder<W> {
    fn write_image_rgb(self, buf: &[u8], w: u32, h: u32) -> image::ImageResult<()> {
        use image::ImageEncoder;
        self.write_image(buf, w, h, image::ExtendedColorType::Rgb8)
    }
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), VizError> {
    if path.file_name().is_none() {
        return Err(VizError::Invalid(format!(
            "{}: not a file path",
            path.display()
        )));
    }
    embedmatch_core::fsutil::write_atomically(path, bytes).map_err(|source| VizError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Colours every pixel of the chart's plotting area by its chart coordinates;
/// `None` leaves the pixel as it is.
pub(crate) fn fill_plot_area<F>(root: &Root, chart: &Chart2d, colour: F) -> Result<(), VizError>
where
    F: Fn(f64, f64) -> Option<RGBColor>,
{
    let area = chart.plotting_area();
    let (xr, yr) = area.get_pixel_range();
    let (ox, oy) = (root.get_base_pixel().0, root.get_base_pixel().1);
    for py in yr.clone() {
        for px in xr.clone() {
            if let Some((x, y)) = area.as_coord_spec().reverse_translate((px, py)) {
                if let Some(c) = colour(x, y) {
                    root.draw_pixel((px - ox, py - oy), &c).or_draw()?;
                }
            }
        }
    }
    Ok(())
}

/// Draws the chart's legend in the figures' one style at `position`.
pub(crate) fn legend<'a, 'b: 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    position: SeriesLabelPosition,
) -> Result<(), VizError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FONT, 17))
        .position(position)
        .draw()
        .or_draw()
}

/// The pixel of `image`, spread over `extent`, under map point (x, y); `None`
/// outside the image.
pub(crate) fn image_pixel_at(
    image: &image::RgbImage,
    extent: embedmatch_core::geom::Extent,
    x: f64,
    y: f64,
) -> Option<RGBColor> {
    let (w, h) = image.dimensions();
    let c = ((x - extent.min_x) / extent.width() * w as f64).floor();
    let r = ((extent.max_y - y) / extent.height() * h as f64).floor();
    if c < 0.0 || r < 0.0 || c >= w as f64 || r >= h as f64 {
        return None;
    }
    let p = image.get_pixel(c as u32, r as u32);
    Some(RGBColor(p[0], p[1], p[2]))
}

/// A vertical colour bar for values `lo..hi`, labelled `label`, in `area`.
pub(crate) fn colour_bar(
    area: &Root,
    lo: f64,
    hi: f64,
    label: &str,
    cmap: &dyn Colormap,
) -> Result<(), VizError> {
    let hi = if hi > lo { hi } else { lo + 1e-9 };
    let mut chart = ChartBuilder::on(area)
        .margin_top(60)
        .margin_bottom(70)
        .margin_right(10)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .or_draw()?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .disable_y_mesh()
        .y_desc(label)
        .y_labels(8)
        .y_label_formatter(&|v| format!("{v:.3}"))
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()
        .or_draw()?;
    let n = 200;
    chart
        .draw_series((0..n).map(|i| {
            let a = lo + (hi - lo) * i as f64 / n as f64;
            let b = lo + (hi - lo) * (i + 1) as f64 / n as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                cmap.at((i as f64 + 0.5) / n as f64).filled(),
            )
        }))
        .or_draw()?;
    Ok(())
}

/// Figure size for a map-like chart of `extent_w × extent_h` metres, so that a
/// metre is as long across as up: `plot_w` pixels wide plus fixed decorations.
pub(crate) fn map_figure_size(
    extent_w: f64,
    extent_h: f64,
    plot_w: u32,
    extra_w: u32,
    extra_h: u32,
) -> (u32, u32) {
    let ratio = (extent_h / extent_w).clamp(0.2, 5.0);
    let plot_h = (plot_w as f64 * ratio).round() as u32;
    let (mut w, mut h) = (plot_w, plot_h);
    // Keep the longer side within bounds by scaling both.
    let longest = w.max(h);
    if longest > 1400 {
        w = w * 1400 / longest;
        h = h * 1400 / longest;
    }
    (
        (w + extra_w).clamp(MIN_SIDE_PX, MAX_SIDE_PX),
        (h + extra_h).clamp(MIN_SIDE_PX, MAX_SIDE_PX),
    )
}
