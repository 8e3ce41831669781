//! Every figure renders to a PNG of sensible size with content in it: not blank,
//! not one colour, and with text (dark pixels in the title band), which proves
//! the embedded font is used. Set EMBEDMATCH_FIGURES_DIR to keep the PNGs.

use embedmatch_core::align::{self, AlignConfig, Method, Prior};
use embedmatch_core::field::Grid;
use embedmatch_core::geom::{Extent, Point};
use embedmatch_core::mea::{square_layout, Mea};
use embedmatch_sim::{FrameNoise, FrameSynth, RandomField};
use embedmatch_viz as viz;
use embedmatch_viz::{
    field_vectors, ErrorSeries, FrameOutline, IterationSeries, MapImage, MeaSurface, OptimiserPath,
    PcaBasis, PcaPanel, SurfaceMarker,
};
use image::RgbImage;
use plotters::style::RGBColor;
use rand::rngs::StdRng;
use rand::SeedableRng;
use std::path::{Path, PathBuf};

/// Least share of non-white pixels: rasters fill their plot, line charts do not.
const RASTER: f64 = 0.4;
const LINE_CHART: f64 = 0.02;

struct Out {
    _tmp: Option<tempfile::TempDir>,
    dir: PathBuf,
}

fn out_dir() -> Out {
    match std::env::var_os("EMBEDMATCH_FIGURES_DIR") {
        Some(d) => {
            std::fs::create_dir_all(&d).unwrap();
            Out {
                _tmp: None,
                dir: d.into(),
            }
        }
        None => {
            let t = tempfile::tempdir().unwrap();
            let dir = t.path().to_path_buf();
            Out { _tmp: Some(t), dir }
        }
    }
}

/// Checks a figure and returns (width, height).
fn check_png(path: &Path, min_w: u32, min_h: u32, min_drawn: f64) -> (u32, u32) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let (w, h) = img.dimensions();
    assert!(w >= min_w && h >= min_h, "{}: {w}×{h}", path.display());
    let n = (w * h) as f64;
    let non_white = img
        .pixels()
        .filter(|p| p.0.iter().any(|&c| c < 245))
        .count() as f64
        / n;
    let luma: Vec<f64> = img
        .pixels()
        .map(|p| (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0)
        .collect();
    let mean = luma.iter().sum::<f64>() / n;
    let var = luma.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n;
    // Title text: dark pixels in the top band.
    let band = (h / 14).max(20);
    let dark_in_title = (0..band)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100))
        .count();
    println!(
        "{}: {w}×{h}, non-white {:.0} %, luma std {:.0}, dark title pixels {dark_in_title}",
        path.file_name().unwrap().to_string_lossy(),
        100.0 * non_white,
        var.sqrt()
    );
    assert!(
        non_white > min_drawn,
        "{}: only {:.1} % drawn",
        path.display(),
        100.0 * non_white
    );
    assert!(var.sqrt() > 20.0, "{}: flat image", path.display());
    assert!(
        dark_in_title > 100,
        "{}: no title text drawn",
        path.display()
    );
    (w, h)
}

fn world() -> (RandomField, embedmatch_core::field::InMemoryField) {
    let model = RandomField::new(32, 8.0, 3).unwrap();
    let grid = Grid::local(Point::new(0.0, 240.0), 4.0, 16.0, [61, 61], 32);
    let field = model.rasterize(grid).unwrap();
    (model, field)
}

#[test]
fn every_figure_renders_with_content_and_text() {
    let out = out_dir();
    let (model, field) = world();
    let truth = Point::new(120.0, 120.0);
    let noise = FrameNoise {
        noise_deg: 45.0,
        dropout: 0.1,
        shift: 0.2,
    };
    let synth = FrameSynth::new(32, square_layout(64.0, 16.0, 4.0).unwrap(), noise, 3).unwrap();
    let mut rng = StdRng::seed_from_u64(3);
    let frame = synth
        .frame(
            |p, o: &mut [f32]| {
                model.eval(p, o);
                true
            },
            truth,
            &mut rng,
        )
        .unwrap();
    let mea = Mea::new(&field, &frame);

    // Fig. 3: PCA-RGB of the map field and of a "drone" field (noisy copy).
    let map_vectors = field_vectors(&field);
    let mut drone = map_vectors.clone();
    let mut r = StdRng::seed_from_u64(8);
    for v in drone.data.iter_mut() {
        *v += 0.05
            * rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, &mut r) as f32;
    }
    let basis = PcaBasis::fit(&[&map_vectors, &drone]).unwrap();
    assert!(basis.explained[0] >= basis.explained[1] && basis.explained[1] >= basis.explained[2]);
    let (a, b) = (
        basis.image(&map_vectors).unwrap(),
        basis.image(&drone).unwrap(),
    );
    let fig3 = out.dir.join("fig3_pca_rgb.png");
    viz::plot_pca_panels(
        &fig3,
        "PCA-RGB of embedding fields (synthetic, 32-d)",
        &[
            PcaPanel {
                title: "satellite field",
                image: &a,
                extent: map_vectors.extent,
            },
            PcaPanel {
                title: "drone field",
                image: &b,
                extent: drone.extent,
            },
        ],
    )
    .unwrap();
    check_png(&fig3, 800, 400, RASTER);

    // Fig. 4: the MEA surface on 5×5 cells of 5 m, and on a 1 m grid.
    let coarse = MeaSurface::compute(&mea, truth, 10.0, 5.0).unwrap();
    assert_eq!(coarse.side(), 5);
    assert_eq!(coarse.max().unwrap().0, truth, "MEA peaks at the truth");
    let truth_marker = SurfaceMarker {
        label: "truth".into(),
        position: truth,
        colour: RGBColor(255, 40, 40),
    };
    let fig4 = out.dir.join("fig4_mea_5x5.png");
    viz::plot_mea_surface(
        &fig4,
        &coarse,
        "MEA on a 5×5 grid of 5 m cells",
        std::slice::from_ref(&truth_marker),
    )
    .unwrap();
    check_png(&fig4, 600, 500, RASTER);
    let fine = MeaSurface::compute(&mea, truth, 30.0, 1.0).unwrap();
    let fig4b = out.dir.join("fig4_mea_fine.png");
    viz::plot_mea_surface(
        &fig4b,
        &fine,
        "MEA on a 1 m grid",
        std::slice::from_ref(&truth_marker),
    )
    .unwrap();
    check_png(&fig4b, 600, 500, RASTER);

    // Fig. 6 and 7: optimiser paths over the surface, MEA per iteration.
    let start = truth + Point::new(-14.0, 11.0);
    let prior = Prior {
        position: start,
        emax_m: 24.0,
    };
    let cfg = AlignConfig::default();
    let paper = align::align(&mea, Method::Paper, Some(prior), &cfg).unwrap();
    let adam = align::align(&mea, Method::Adam, Some(prior), &cfg).unwrap();
    let paths = [
        OptimiserPath {
            label: "paper".into(),
            positions: paper.trace.iter().map(|t| t.position).collect(),
            colour: RGBColor(255, 255, 255),
        },
        OptimiserPath {
            label: "adam".into(),
            positions: adam.trace.iter().map(|t| t.position).collect(),
            colour: RGBColor(255, 120, 0),
        },
    ];
    let fig6 = out.dir.join("fig6_optimiser_path.png");
    viz::plot_optimiser_path(
        &fig6,
        &fine,
        "Optimiser paths over the MEA surface",
        &paths,
        &[truth_marker],
    )
    .unwrap();
    check_png(&fig6, 600, 500, RASTER);
    let fig7 = out.dir.join("fig7_mea_per_iteration.png");
    viz::plot_mea_per_iteration(
        &fig7,
        "MEA per iteration",
        &[
            IterationSeries {
                label: "paper".into(),
                mea: paper.trace.iter().map(|t| t.score).collect(),
            },
            IterationSeries {
                label: "adam".into(),
                mea: adam.trace.iter().map(|t| t.score).collect(),
            },
        ],
    )
    .unwrap();
    check_png(&fig7, 800, 500, LINE_CHART);

    // Fig. 5: frames over a map image (the field's first components as colours).
    let map = basis.image(&map_vectors).unwrap();
    let big = image::imageops::resize(&map, 488, 488, image::imageops::FilterType::Triangle);
    let map_img = MapImage {
        image: &big,
        extent: map_vectors.extent,
    };
    let frames = [
        FrameOutline::square("initial", start, 64.0, 0.0, RGBColor(255, 60, 60)),
        FrameOutline::square("actual", truth, 64.0, 0.0, RGBColor(60, 230, 60)),
        FrameOutline::square("aligned", paper.position, 64.0, 0.0, RGBColor(30, 110, 255)).dashed(),
    ];
    let view = Extent {
        min_x: 40.0,
        min_y: 50.0,
        max_x: 200.0,
        max_y: 200.0,
    };
    let fig5 = out.dir.join("fig5_frames.png");
    viz::plot_frame_outlines(
        &fig5,
        &map_img,
        Some(view),
        "Initial, aligned and actual frame",
        &frames,
    )
    .unwrap();
    check_png(&fig5, 700, 600, RASTER);

    // The SLAM figure: global error against distance flown.
    let d: Vec<f64> = (0..150).map(|i| 20.0 * i as f64).collect();
    let vo: Vec<f64> = d
        .iter()
        .map(|x| 0.025 * x + 0.5 * (x / 90.0).sin().abs())
        .collect();
    let em: Vec<f64> = d
        .iter()
        .map(|x| 0.2 + 0.15 * (x / 37.0).sin().abs())
        .collect();
    let fixes = d.iter().step_by(3).copied().collect();
    let series = ErrorSeries::flight_pair(d.clone(), vo, em, fixes);
    for (name, log) in [
        ("slam_error_log.png", true),
        ("slam_error_linear.png", false),
    ] {
        let p = out.dir.join(name);
        viz::plot_error_vs_distance(
            &p,
            "Global error vs distance flown",
            &series,
            Some(3.0),
            log,
        )
        .unwrap();
        check_png(&p, 800, 500, LINE_CHART);
    }
}

#[test]
fn bad_figure_input_is_refused_and_writes_nothing() {
    let out = out_dir();
    let p = out.dir.join("bad.png");
    assert!(MeaSurface::from_fn(Point::default(), 10.0, 0.0, |_| Some(0.0)).is_err());
    let empty = MeaSurface::from_fn(Point::default(), 10.0, 5.0, |_| None).unwrap();
    let e = viz::plot_mea_surface(&p, &empty, "x", &[]).unwrap_err();
    assert!(e.to_string().contains("not available"), "{e}");
    let series = [ErrorSeries {
        label: "a".into(),
        distance_m: vec![0.0, 1.0],
        error_m: vec![0.0],
        fixes_at_m: vec![],
    }];
    assert!(viz::plot_error_vs_distance(&p, "x", &series, None, true).is_err());
    assert!(viz::plot_mea_per_iteration(
        &p,
        "x",
        &[IterationSeries {
            label: "a".into(),
            mea: vec![None]
        }]
    )
    .is_err());
    let img = RgbImage::new(10, 10);
    let map = MapImage {
        image: &img,
        extent: Extent {
            min_x: 0.0,
            min_y: 0.0,
            max_x: 10.0,
            max_y: 10.0,
        },
    };
    assert!(viz::plot_frame_outlines(&p, &map, None, "x", &[]).is_err());
    assert!(!p.exists());
    // An unwritable destination is an I/O error naming the path.
    let surface = MeaSurface::from_fn(Point::default(), 10.0, 5.0, |p| Some(p.x)).unwrap();
    let e =
        viz::plot_mea_surface(Path::new("/nonexistent-dir/x.png"), &surface, "x", &[]).unwrap_err();
    assert!(e.to_string().starts_with("/nonexistent-dir/x.png"), "{e}");
}
