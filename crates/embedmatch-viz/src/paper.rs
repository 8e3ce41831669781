//! The paper's figures on a real field and drone raster (`embedmatch figures`).
//!
//! Fig. 3 PCA-RGB of the satellite field and of a drone-season field embedded
//! the same way; Fig. 4 the MEA surface of one frame on a 5×5 grid of 5 m cells
//! and on a 1 m grid; Fig. 5 the initial, aligned and actual frame over the map;
//! Fig. 6 the optimisers' paths over the MEA surface; Fig. 7 MEA per iteration;
//! and, from a `fly` output, global error against distance flown.

use crate::{
    field_vectors, ErrorSeries, FrameOutline, IterationSeries, MapImage, MeaSurface, OptimiserPath,
    PcaBasis, PcaPanel, SurfaceMarker, VizError,
};
use embedmatch_core::align::{self, AlignConfig, Method, Prior};
use embedmatch_core::camera::Pose;
use embedmatch_core::field::{copy_patch, EmbeddingField, Grid, InMemoryField};
use embedmatch_core::geo::{Crs, Mosaic, OpenOptions};
use embedmatch_core::geom::{Extent, Point};
use embedmatch_core::geom::{NorthUpImage, WindowSpec};
use embedmatch_core::mea::Mea;
use embedmatch_online::{AlignRequest, AlignerSettings, FrameInput, Lens};
use embedmatch_sim::flight::flight_rng;
use embedmatch_sim::world::{
    display_paths, output_dir, CameraSpec, RuleUse, RunError, SimWorld, WorldSpec,
};
use plotters::style::RGBColor;
use rand::Rng;
use std::path::{Path, PathBuf};

/// Side of the square both PCA panels show, metres.
pub const PCA_VIEW_M: f64 = 240.0;
/// Half-width of the fine MEA surface (Fig. 4b, 6), metres, and its step.
pub const FINE_HALF_M: f64 = 30.0;
pub const FINE_STEP_M: f64 = 1.0;
/// The paper's Fig. 4: 5×5 cells of 5 m.
pub const COARSE_HALF_M: f64 = 10.0;
pub const COARSE_STEP_M: f64 = 5.0;
/// The figure frame's initial error, as a share of the frame width.
pub const INITIAL_ERROR_OF_FRAME: f64 = 0.3;
/// Random poses tried for a figure frame whose fix is accepted.
pub const FIGURE_POSE_ATTEMPTS: usize = 30;
/// The error bound drawn on the SLAM figure, metres (the target of the flight).
pub const SLAM_BOUND_M: f64 = 3.0;

/// Why the figures could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum FiguresError {
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Viz(#[from] VizError),
    #[error(transparent)]
    Align(#[from] embedmatch_core::align::AlignError),
    #[error(transparent)]
    Field(#[from] embedmatch_core::field::FieldError),
    #[error(transparent)]
    Embed(#[from] embedmatch_embed::EmbedError),
    #[error(transparent)]
    Online(#[from] embedmatch_online::OnlineError),
    #[error(transparent)]
    Mosaic(#[from] embedmatch_core::geo::MosaicError),
    #[error(transparent)]
    Raster(#[from] embedmatch_core::geo::RasterError),
}

/// The inputs and the output of the figures.
#[derive(Clone, Debug, PartialEq)]
pub struct FigureSpec {
    pub world: WorldSpec,
    pub camera: CameraSpec,
    /// Satellite raster the field was made from (the Fig. 5 background; without it
    /// the field's PCA-RGB is drawn instead).
    pub map_raster: Vec<PathBuf>,
    /// An `embedmatch fly` output directory: draws global error vs distance.
    pub flight: Option<PathBuf>,
    /// Picks the figure frame's pose.
    pub seed: u64,
    pub out: PathBuf,
}

/// Draws every figure into `spec.out`; returns the files written.
pub fn draw(spec: &FigureSpec) -> Result<Vec<PathBuf>, FiguresError> {
    output_dir(&spec.out)?;
    if let Some(f) = &spec.flight {
        if !f.join("flight.csv").is_file() {
            return Err(RunError::Inputs(format!(
                "--flight {}: no flight.csv (give an `embedmatch fly` output directory)",
                f.display()
            ))
            .into());
        }
    }
    let mut world = spec.world.open(&spec.camera, AlignerSettings::default())?;
    world.use_rule(RuleUse::Align)?;
    let area = world.usable_area(spec.camera.altitude_m, 0.0)?;
    let mut rng = flight_rng(spec.seed);
    let width_m = spec.camera.frame_width_m();
    let emax = 1.5 * INITIAL_ERROR_OF_FRAME * width_m;
    // The paper's figures show a frame that aligns: the first of the seed's
    // random poses whose fix is accepted (or the last one tried).
    let mut chosen = None;
    for attempt in 0..FIGURE_POSE_ATTEMPTS {
        let truth = Point::new(
            rng.random_range(area.min_x..=area.max_x),
            rng.random_range(area.min_y..=area.max_y),
        );
        let heading = rng.random_range(0.0..360.0);
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let start =
            truth + Point::new(angle.cos(), angle.sin()) * (INITIAL_ERROR_OF_FRAME * width_m);
        let pose = Pose::nadir(truth, spec.camera.altitude_m, heading);
        let frame = world
            .renderer
            .render(pose)
            .map_err(|e| RunError::step("rendering the figure frame", e))?;
        let input = FrameInput {
            rgb: frame.rgb,
            valid: Some(frame.valid),
        };
        let req = AlignRequest::at_pose(
            Lens::HfovDeg(spec.camera.hfov_deg),
            start,
            &pose,
            emax,
            Method::Search,
        );
        let accepted = world
            .aligner
            .align_frame(&input, &req)
            .is_ok_and(|f| f.fix.confidence.accepted);
        if accepted || attempt + 1 == FIGURE_POSE_ATTEMPTS {
            chosen = Some((truth, heading, start, input, req));
            break;
        }
    }
    let Some((truth, heading, start, input, req)) = chosen else {
        return Err(RunError::Inputs("no figure frame could be rendered".into()).into());
    };
    let windows = world.aligner.frame_windows(&input, &req)?;
    let field = world.aligner.field().field();
    let mea = Mea::new(field, &windows);
    let mut written = Vec::new();
    let embedder = world.aligner.embedder().identity().name.clone();

    // Fig. 3: PCA-RGB of the satellite field and a drone-season field.
    let view = square_view(truth, PCA_VIEW_M, field.grid().extent());
    let sat = sub_field(field, view)?;
    let drone = embed_drone_field(&world, sat.grid().clone())?;
    let (sat_v, drone_v) = (field_vectors(&sat), field_vectors(&drone));
    let basis = PcaBasis::fit(&[&sat_v, &drone_v])?;
    let (sat_img, drone_img) = (basis.image(&sat_v)?, basis.image(&drone_v)?);
    let p = spec.out.join("fig3_pca_rgb.png");
    crate::plot_pca_panels(
        &p,
        &format!("PCA-RGB of the embedding fields ({embedder}, one basis for both)"),
        &[
            PcaPanel {
                title: "satellite map",
                image: &sat_img,
                extent: sat_v.extent,
            },
            PcaPanel {
                title: "drone season",
                image: &drone_img,
                extent: drone_v.extent,
            },
        ],
    )?;
    written.push(p);

    // Fig. 4: MEA around the truth.
    let truth_marker = SurfaceMarker {
        label: "truth".into(),
        position: truth,
        colour: RGBColor(255, 40, 40),
    };
    let coarse = MeaSurface::compute(&mea, truth, COARSE_HALF_M, COARSE_STEP_M)?;
    let p = spec.out.join("fig4_mea_5x5.png");
    crate::plot_mea_surface(
        &p,
        &coarse,
        "MEA on a 5×5 grid of 5 m cells around the truth",
        std::slice::from_ref(&truth_marker),
    )?;
    written.push(p);
    let fine = MeaSurface::compute(&mea, truth, FINE_HALF_M, FINE_STEP_M)?;
    let p = spec.out.join("fig4_mea_fine.png");
    crate::plot_mea_surface(
        &p,
        &fine,
        "MEA on a 1 m grid around the truth",
        std::slice::from_ref(&truth_marker),
    )?;
    written.push(p);

    // Fig. 6 and 7: the optimisers from the same prior.
    let prior = Prior {
        position: start,
        emax_m: emax,
    };
    let cfg = AlignConfig::default();
    let mut paths = Vec::new();
    let mut series = Vec::new();
    let mut aligned = start;
    for (m, colour) in [
        (Method::Paper, RGBColor(255, 255, 255)),
        (Method::Adam, RGBColor(255, 120, 0)),
        (Method::Search, RGBColor(0, 200, 255)),
    ] {
        let fix = align::align(&mea, m, Some(prior), &cfg)?;
        let label = format!("{m:?}").to_lowercase();
        if m == Method::Search {
            aligned = fix.position;
        }
        paths.push(OptimiserPath {
            label: label.clone(),
            positions: fix.trace.iter().map(|t| t.position).collect(),
            colour,
        });
        if m != Method::Search {
            series.push(IterationSeries {
                label,
                mea: fix.trace.iter().map(|t| t.score).collect(),
            });
        }
    }
    let wide = MeaSurface::compute(&mea, truth, FINE_HALF_M.max(emax + 4.0), FINE_STEP_M)?;
    let p = spec.out.join("fig6_optimiser_path.png");
    crate::plot_optimiser_path(
        &p,
        &wide,
        "Optimiser paths over the MEA surface",
        &paths,
        &[truth_marker],
    )?;
    written.push(p);
    let p = spec.out.join("fig7_mea_per_iteration.png");
    crate::plot_mea_per_iteration(
        &p,
        "MEA per iteration (paper's gradient ascent, Adam)",
        &series,
    )?;
    written.push(p);

    // Fig. 5: initial, aligned and actual frame over the map.
    let around = square_view(truth, 3.0 * width_m, field.grid().extent());
    let background = match map_background(spec, world.crs.as_ref(), around)? {
        Some(img) => img,
        None => image::imageops::resize(&sat_img, 600, 600, image::imageops::FilterType::Nearest),
    };
    let bg_extent = if spec.map_raster.is_empty() {
        sat_v.extent
    } else {
        around
    };
    let h = heading.to_radians();
    let frames = [
        FrameOutline::square("initial", start, width_m, h, RGBColor(255, 60, 60)),
        FrameOutline::square("actual", truth, width_m, h, RGBColor(60, 230, 60)),
        FrameOutline::square("aligned", aligned, width_m, h, RGBColor(30, 110, 255)).dashed(),
    ];
    let p = spec.out.join("fig5_frames.png");
    crate::plot_frame_outlines(
        &p,
        &MapImage {
            image: &background,
            extent: bg_extent,
        },
        Some(around),
        &format!(
            "Initial, aligned and actual frame (aligned {:.2} m from the truth)",
            aligned.distance(truth)
        ),
        &frames,
    )?;
    written.push(p);

    if let Some(dir) = &spec.flight {
        written.extend(slam_figures(dir, &spec.out)?);
    }
    Ok(written)
}

/// A square of `side` around `centre`, moved inside `bounds` where it can be.
fn square_view(centre: Point, side: f64, bounds: Extent) -> Extent {
    let h = side / 2.0;
    let cx = centre
        .x
        .clamp(bounds.min_x + h, (bounds.max_x - h).max(bounds.min_x + h));
    let cy = centre
        .y
        .clamp(bounds.min_y + h, (bounds.max_y - h).max(bounds.min_y + h));
    Extent {
        min_x: cx - h,
        max_x: cx + h,
        min_y: cy - h,
        max_y: cy + h,
    }
}

/// The field's nodes inside `view`, as an in-memory field.
fn sub_field(field: &dyn EmbeddingField, view: Extent) -> Result<InMemoryField, FiguresError> {
    copy_patch(field, view)
        .ok_or_else(|| RunError::Inputs("the figure view holds no field cells".into()).into())
}

/// The drone raster embedded on `grid` with the field's own embedder.
fn embed_drone_field(world: &SimWorld, grid: Grid) -> Result<InMemoryField, FiguresError> {
    let embedder = world.aligner.embedder();
    let gsd = world
        .aligner
        .rectify_gsd_m()
        .unwrap_or_else(|| world.renderer.mosaic().finest_gsd_m());
    let half = grid.window_m / 2.0;
    let top_left = Point::new(grid.origin_x - half, grid.origin_y + half);
    let w = ((grid.cols - 1) as f64 * grid.cell_m + grid.window_m) / gsd;
    let h = ((grid.rows - 1) as f64 * grid.cell_m + grid.window_m) / gsd;
    let img = world
        .renderer
        .mosaic()
        .render(top_left, w.ceil() as u32, h.ceil() as u32, gsd)?;
    let mut centres = Vec::with_capacity(grid.cells());
    for r in 0..grid.rows {
        for c in 0..grid.cols {
            centres.push([half + c as f64 * grid.cell_m, half + r as f64 * grid.cell_m]);
        }
    }
    let image = NorthUpImage {
        rgb: img.rgb,
        gsd_m: gsd,
        valid: Some(img.valid),
    };
    let data = embedder.embed_windows(
        &image,
        &WindowSpec {
            side_m: grid.window_m,
            centres_m: centres,
        },
    )?;
    Ok(InMemoryField::new(grid, data)?)
}

/// The satellite raster over `view`, if one was given.
fn map_background(
    spec: &FigureSpec,
    crs: Option<&Crs>,
    view: Extent,
) -> Result<Option<image::RgbImage>, FiguresError> {
    if spec.map_raster.is_empty() {
        return Ok(None);
    }
    let mosaic =
        Mosaic::open(&spec.map_raster, &OpenOptions::default(), crs.cloned()).map_err(|e| {
            RunError::step(format!("map raster {}", display_paths(&spec.map_raster)), e)
        })?;
    let gsd = view.width() / 800.0;
    Ok(Some(mosaic.render_extent(view, gsd)?.rgb))
}

/// Global error vs distance flown, from a `fly` output's flight.csv (log and
/// linear error axes).
fn slam_figures(dir: &Path, out: &Path) -> Result<Vec<PathBuf>, FiguresError> {
    let path = dir.join("flight.csv");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| RunError::step(format!("reading {}", path.display()), e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| RunError::Inputs("flight.csv is empty".into()))?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| RunError::Inputs(format!("{}: no {name} column", path.display())))
    };
    let (cd, cv, ce, ca) = (
        col("distance_m")?,
        col("vo_error_m")?,
        col("em_error_m")?,
        col("accepted")?,
    );
    let (mut d, mut vo, mut em, mut fixes) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let num = |c: usize| -> Result<f64, RunError> {
            f.get(c).and_then(|v| v.parse::<f64>().ok()).ok_or_else(|| {
                RunError::Inputs(format!(
                    "{} line {}: column {} is not a number",
                    path.display(),
                    i + 2,
                    header[c]
                ))
            })
        };
        d.push(num(cd)?);
        vo.push(num(cv)?);
        em.push(num(ce)?);
        if f.get(ca) == Some(&"1") {
            fixes.push(num(cd)?);
        }
    }
    if d.len() < 2 {
        return Err(
            RunError::Inputs(format!("{}: fewer than two image points", path.display())).into(),
        );
    }
    let series = ErrorSeries::flight_pair(d, vo, em, fixes);
    let mut written = Vec::new();
    for (name, log) in [
        ("slam_error_log.png", true),
        ("slam_error_linear.png", false),
    ] {
        let p = out.join(name);
        crate::plot_error_vs_distance(
            &p,
            "Global error vs distance flown",
            &series,
            Some(SLAM_BOUND_M),
            log,
        )?;
        written.push(p);
    }
    Ok(written)
}
