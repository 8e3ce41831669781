//! PCA-RGB of embedding fields (paper Fig. 3): the three strongest principal
//! components of the vectors shown as red, green and blue. Two fields drawn with
//! one basis (fitted on both) get comparable colours, so the drone-season and
//! satellite fields of one place should look alike where their embeddings agree.

use super::render::{map_figure_size, render_png, OrDraw, Root};
use super::{VizError, FONT};
use embedmatch_core::field::EmbeddingField;
use embedmatch_core::geom::Extent;
use embedmatch_core::linalg::symmetric::power_iteration;
use plotters::prelude::*;
use rand::rngs::StdRng;
use rand::seq::index::sample;
use rand::SeedableRng;
use std::path::Path;

/// Vectors used to fit the basis at most (a random subset beyond): the
/// covariance of 20 000 vectors is as good as that of millions for three axes.
pub const MAX_FIT_VECTORS: usize = 20_000;
/// Power-iteration steps per component.
const POWER_ITERATIONS: usize = 200;
/// Colour scale from these percentiles of each component, so a few outliers do
/// not wash out the rest.
const LOW_PERCENTILE: f64 = 0.02;
const HIGH_PERCENTILE: f64 = 0.98;
/// Colour of cells without a vector.
const MISSING: [u8; 3] = [40, 40, 40];

/// Every cell's vector of a field, row-major, with which cells hold one.
#[derive(Clone, Debug)]
pub struct FieldVectors {
    pub rows: usize,
    pub cols: usize,
    pub dims: usize,
    pub data: Vec<f32>,
    pub valid: Vec<bool>,
    /// Map rectangle covered by the cells (cell edges, not centres).
    pub extent: Extent,
}

/// Reads every cell of a field.
pub fn field_vectors(field: &dyn EmbeddingField) -> FieldVectors {
    let g = field.grid();
    let d = g.dims;
    let mut data = vec![0.0f32; g.cells() * d];
    let mut valid = vec![false; g.cells()];
    for r in 0..g.rows {
        for c in 0..g.cols {
            let i = r * g.cols + c;
            let out = &mut data[i * d..(i + 1) * d];
            valid[i] = field.accumulate_cell(r, c, &mut [(1.0, out)]);
        }
    }
    let e = g.extent();
    let h = 0.5 * g.cell_m;
    FieldVectors {
        rows: g.rows,
        cols: g.cols,
        dims: d,
        data,
        valid,
        extent: Extent {
            min_x: e.min_x - h,
            min_y: e.min_y - h,
            max_x: e.max_x + h,
            max_y: e.max_y + h,
        },
    }
}

/// Three principal axes and the colour scale along each.
#[derive(Clone, Debug, PartialEq)]
pub struct PcaBasis {
    pub dims: usize,
    pub mean: Vec<f64>,
    pub axes: [Vec<f64>; 3],
    /// Share of the total variance along each axis.
    pub explained: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
}

impl PcaBasis {
    /// Fits the basis on the valid vectors of all `sets` together.
    pub fn fit(sets: &[&FieldVectors]) -> Result<Self, VizError> {
        let dims = sets.first().map(|s| s.dims).unwrap_or(0);
        if dims < 3 {
            return Err(VizError::Invalid(format!(
                "PCA-RGB needs at least 3-d vectors, got {dims}"
            )));
        }
        if let Some(s) = sets.iter().find(|s| s.dims != dims) {
            return Err(VizError::Invalid(format!(
                "fields hold {dims}-d and {}-d vectors; one basis cannot show both",
                s.dims
            )));
        }
        for s in sets {
            check_shape(s)?;
        }
        let mut all: Vec<&[f32]> = Vec::new();
        for s in sets {
            for (i, v) in s.data.chunks_exact(dims).enumerate() {
                if s.valid[i] && v.iter().all(|x| x.is_finite()) {
                    all.push(v);
                }
            }
        }
        if all.len() < 3 {
            return Err(VizError::Invalid(
                "fewer than 3 valid vectors to fit PCA on".into(),
            ));
        }
        let chosen: Vec<&[f32]> = if all.len() > MAX_FIT_VECTORS {
            let mut rng = StdRng::seed_from_u64(0x9ca);
            sample(&mut rng, all.len(), MAX_FIT_VECTORS)
                .iter()
                .map(|i| all[i])
                .collect()
        } else {
            all
        };
        let n = chosen.len() as f64;
        let mut mean = vec![0.0f64; dims];
        for v in &chosen {
            for (m, &x) in mean.iter_mut().zip(v.iter()) {
                *m += x as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut cov = vec![0.0f64; dims * dims];
        let mut centred = vec![0.0f64; dims];
        for v in &chosen {
            for k in 0..dims {
                centred[k] = v[k] as f64 - mean[k];
            }
            for a in 0..dims {
                let ca = centred[a];
                let row = &mut cov[a * dims..(a + 1) * dims];
                for (b, cell) in row.iter_mut().enumerate().skip(a) {
                    *cell += ca * centred[b];
                }
            }
        }
        for a in 0..dims {
            for b in a..dims {
                let v = cov[a * dims + b] / n;
                cov[a * dims + b] = v;
                cov[b * dims + a] = v;
            }
        }
        let total: f64 = (0..dims).map(|k| cov[k * dims + k]).sum();
        let mut axes: [Vec<f64>; 3] = Default::default();
        let mut explained = [0.0; 3];
        for k in 0..3 {
            let (axis, lambda) = power_iteration(&cov, dims, k as u64, POWER_ITERATIONS);
            // Deflate so the next iteration finds the next axis.
            for a in 0..dims {
                for b in 0..dims {
                    cov[a * dims + b] -= lambda * axis[a] * axis[b];
                }
            }
            explained[k] = if total > 0.0 { lambda / total } else { 0.0 };
            axes[k] = axis;
        }
        let mut basis = Self {
            dims,
            mean,
            axes,
            explained,
            lo: [0.0; 3],
            hi: [1.0; 3],
        };
        for k in 0..3 {
            let mut proj: Vec<f64> = chosen.iter().map(|v| basis.component(v, k)).collect();
            proj.sort_by(f64::total_cmp);
            let at =
                |q: f64| proj[((q * (proj.len() - 1) as f64).round() as usize).min(proj.len() - 1)];
            basis.lo[k] = at(LOW_PERCENTILE);
            basis.hi[k] = at(HIGH_PERCENTILE).max(basis.lo[k] + 1e-12);
        }
        Ok(basis)
    }

    fn component(&self, v: &[f32], k: usize) -> f64 {
        v.iter()
            .zip(&self.mean)
            .zip(&self.axes[k])
            .map(|((&x, m), a)| (x as f64 - m) * a)
            .sum()
    }

    /// One pixel per cell, north row first.
    pub fn image(&self, f: &FieldVectors) -> Result<image::RgbImage, VizError> {
        check_shape(f)?;
        if f.dims != self.dims {
            return Err(VizError::Invalid(format!(
                "basis is {}-d, the field {}-d",
                self.dims, f.dims
            )));
        }
        let (w, h) = (u32::try_from(f.cols), u32::try_from(f.rows));
        let (Ok(w), Ok(h)) = (w, h) else {
            return Err(VizError::Invalid("field too large for an image".into()));
        };
        Ok(image::RgbImage::from_fn(w, h, |c, r| {
            let i = r as usize * f.cols + c as usize;
            let v = &f.data[i * f.dims..(i + 1) * f.dims];
            if !f.valid[i] || v.iter().any(|x| !x.is_finite()) {
                return image::Rgb(MISSING);
            }
            image::Rgb([0, 1, 2].map(|k| {
                let t = (self.component(v, k) - self.lo[k]) / (self.hi[k] - self.lo[k]);
                (t.clamp(0.0, 1.0) * 255.0).round() as u8
            }))
        }))
    }
}

fn check_shape(f: &FieldVectors) -> Result<(), VizError> {
    let cells = f.rows * f.cols;
    if cells == 0 || f.valid.len() != cells || f.data.len() != cells * f.dims {
        return Err(VizError::Invalid(format!(
            "field vectors: {} values and {} flags for {}×{} cells of {} dims",
            f.data.len(),
            f.valid.len(),
            f.rows,
            f.cols,
            f.dims
        )));
    }
    Ok(())
}

/// One panel of a PCA-RGB figure.
#[derive(Clone, Copy, Debug)]
pub struct PcaPanel<'a> {
    pub title: &'a str,
    pub image: &'a image::RgbImage,
    pub extent: Extent,
}

/// Panels side by side, each with map axes in metres.
pub fn plot_pca_panels(path: &Path, title: &str, panels: &[PcaPanel]) -> Result<(), VizError> {
    if panels.is_empty() {
        return Err(VizError::Invalid("no PCA panels to draw".into()));
    }
    for p in panels {
        let e = p.extent;
        if !(e.width() > 0.0 && e.height() > 0.0) || p.image.width() == 0 || p.image.height() == 0 {
            return Err(VizError::Invalid(format!("panel {:?} is empty", p.title)));
        }
    }
    let e0 = panels[0].extent;
    let panel_plot = (1200 / panels.len() as u32).clamp(300, 700);
    let (pw, ph) = map_figure_size(e0.width(), e0.height(), panel_plot, 110, 90);
    let (w, h) = (pw * panels.len() as u32, ph + 50);
    render_png(path, w, h, |root: &Root| {
        let root_t = root.titled(title, (FONT, 26)).or_draw()?;
        let areas = root_t.split_evenly((1, panels.len()));
        for (p, area) in panels.iter().zip(&areas) {
            let e = p.extent;
            let mut chart = ChartBuilder::on(area)
                .caption(p.title, (FONT, 20))
                .margin(10)
                .x_label_area_size(50)
                .y_label_area_size(75)
                .build_cartesian_2d(e.min_x..e.max_x, e.min_y..e.max_y)
                .or_draw()?;
            super::render::fill_plot_area(root, &chart, |x, y| {
                super::render::image_pixel_at(p.image, e, x, y)
            })?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("east (m)")
                .y_desc("north (m)")
                .x_labels(6)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .y_label_formatter(&|y| format!("{y:.0}"))
                .label_style((FONT, 15))
                .axis_desc_style((FONT, 17))
                .draw()
                .or_draw()?;
        }
        Ok(())
    })
}
