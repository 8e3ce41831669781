//! `embedmatch synth frame`: what a camera at a known pose would capture over a
//! georeferenced raster, written as an image. It gives `embedmatch align` a frame
//! whose truth is known, from any map, without a drone.

use super::sim::{display_paths, raster_options, CameraArgs};
use anyhow::{bail, Context, Result};
use embedmatch_core::camera::Pose;
use embedmatch_core::geo::{LatLon, Mosaic};
use embedmatch_core::geom::Point;
use embedmatch_sim::flight::FrameRenderer;
use std::io::Cursor;
use std::path::PathBuf;

/// Share of the frame's pixels that must show the raster: a real camera frame
/// has no blank corners, and `align` would take black ones for ground.
pub const MIN_FRAME_ON_RASTER: f64 = 0.99;

#[derive(clap::Args)]
pub struct FrameArgs {
    /// Raster(s) to photograph: GeoTIFFs, or images with a world file (then give --crs).
    #[arg(long, required = true, num_args = 1..)]
    pub raster: Vec<PathBuf>,
    /// CRS of world-file rasters (e.g. EPSG:4326).
    #[arg(long)]
    pub crs: Option<String>,
    /// Camera position in metres, in the CRS the frame is rendered in (the one
    /// `embedmatch-prep` gives its field): the rasters' own when they share a
    /// ground-metric one (UTM, CS92, LAEA), else (geographic or Web Mercator
    /// EPSG:3857 rasters, or several CRSs) the WGS84 UTM zone of their centre.
    #[arg(long, allow_negative_numbers = true, requires = "y", conflicts_with_all = ["lat", "lon"])]
    pub x: Option<f64>,
    #[arg(long, allow_negative_numbers = true, requires = "x")]
    pub y: Option<f64>,
    /// Camera position, WGS84 degrees (default: the raster's centre).
    #[arg(long, allow_negative_numbers = true, requires = "lon")]
    pub lat: Option<f64>,
    #[arg(long, allow_negative_numbers = true, requires = "lat")]
    pub lon: Option<f64>,
    #[command(flatten)]
    pub camera: CameraArgs,
    /// Image-top direction, degrees clockwise from north.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub heading: f64,
    /// Tilt from nadir towards the image top, degrees.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub pitch: f64,
    /// Tilt from nadir towards the image right, degrees.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub roll: f64,
    /// Output image; PNG or JPEG by its extension.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(a: FrameArgs) -> Result<()> {
    let format = image::ImageFormat::from_path(&a.out)
        .ok()
        .filter(|f| matches!(f, image::ImageFormat::Png | image::ImageFormat::Jpeg))
        .with_context(|| format!("--out {}: give a .png or .jpg name", a.out.display()))?;
    for (name, v) in [
        ("--heading", a.heading),
        ("--pitch", a.pitch),
        ("--roll", a.roll),
    ] {
        if !v.is_finite() {
            bail!(
                "{name} must be a number of degrees, got {}",
                embedmatch_core::numfmt::Shown(v)
            );
        }
    }
    let opts = raster_options(a.crs.as_deref())?;
    let mosaic = Mosaic::open(&a.raster, &opts, None)
        .with_context(|| format!("raster {}", display_paths(&a.raster)))?;
    let crs = mosaic.target_crs().clone();
    let position = match (a.x, a.y, a.lat, a.lon) {
        (Some(x), Some(y), _, _) => Point::new(x, y),
        (_, _, Some(lat), Some(lon)) => {
            let (x, y) = crs
                .wgs84_to_xy(LatLon { lat, lon })
                .with_context(|| format!("--lat {lat} --lon {lon}"))?;
            Point::new(x, y)
        }
        _ => mosaic.extent().center(),
    };
    if !position.is_finite() {
        bail!(
            "the camera position ({}, {}) is not finite",
            position.x,
            position.y
        );
    }
    let pose = Pose {
        position,
        altitude_m: a.camera.altitude,
        heading_deg: a.heading,
        pitch_deg: a.pitch,
        roll_deg: a.roll,
    };
    let renderer = FrameRenderer::new(mosaic, a.camera.intrinsics()?);
    let frame = renderer.render(pose).context("rendering the frame")?;
    let on_raster = frame.valid_fraction();
    if on_raster < MIN_FRAME_ON_RASTER {
        bail!(
            "the frame at ({:.1}, {:.1}) {} shows the raster in only {:.0} % of its pixels \
             (at least {:.0} % needed): move it inside the raster or lower --altitude",
            position.x,
            position.y,
            crs,
            100.0 * on_raster,
            100.0 * MIN_FRAME_ON_RASTER
        );
    }
    let mut bytes = Vec::new();
    frame
        .rgb
        .write_to(&mut Cursor::new(&mut bytes), format)
        .context("encoding the frame")?;
    embedmatch_core::fsutil::write_atomically(&a.out, &bytes)
        .with_context(|| format!("writing {}", a.out.display()))?;
    let lat_lon = crs
        .xy_to_wgs84(position.x, position.y)
        .map(|l| format!(" = {:.7}, {:.7}", l.lat, l.lon))
        .unwrap_or_default();
    outln!(
        "{}: {}×{} px from ({:.2}, {:.2}) {}{lat_lon}; altitude {} m, hfov {}°, heading {}°, pitch {}°, roll {}°",
        a.out.display(),
        frame.rgb.width(),
        frame.rgb.height(),
        position.x,
        position.y,
        crs,
        a.camera.altitude,
        a.camera.hfov,
        a.heading,
        a.pitch,
        a.roll
    )?;
    Ok(())
}
