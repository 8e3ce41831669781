//! `embedmatch align`: one frame to a fix, or a JSON-lines stream of them.

use super::sim::apply_align_rule_file;
use anyhow::{bail, Context, Result};
use embedmatch_core::align::Method;
use embedmatch_core::camera::exif::PhotoMetadata;
use embedmatch_core::geo::LatLon;
use embedmatch_core::geom::Point;
use embedmatch_embed::clip::ComputeDtype;
use embedmatch_online::mavlink::session::{DEFAULT_HORIZ_SIGMA_M, DEFAULT_VERT_SIGMA_M};
use embedmatch_online::mavlink::{
    run_mavlink_stream, CameraMount, Identity, Link, LocalMessage, SessionSettings,
};
use embedmatch_online::{
    stream::run_stream, Aligner, AlignerSettings, EmbedderOptions, FixReport, FrameInput, Lens,
    PriorInput, RefineSpec, RequestParts, DEFAULT_EMAX_M,
};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    /// Embedding field: a region directory or an .emf file.
    #[arg(long)]
    field: PathBuf,
    /// The camera frame (JPEG, PNG, TIFF). Not with --stream.
    #[arg(long, required_unless_present = "stream", conflicts_with = "stream")]
    frame: Option<PathBuf>,
    /// Position prior, WGS84 degrees.
    #[arg(long, requires = "prior_lon", conflicts_with_all = ["prior_x", "prior_y"])]
    prior_lat: Option<f64>,
    #[arg(long, requires = "prior_lat")]
    prior_lon: Option<f64>,
    /// Position prior in the field's map CRS, metres.
    #[arg(long, requires = "prior_y")]
    prior_x: Option<f64>,
    #[arg(long, requires = "prior_x")]
    prior_y: Option<f64>,
    /// Take what is not given (prior, altitude, heading, pitch, roll, focal length)
    /// from the photo's EXIF GPS and DJI XMP tags.
    #[arg(long)]
    from_exif: bool,
    /// Altitude above ground, metres.
    #[arg(long)]
    altitude: Option<f64>,
    /// Horizontal field of view, degrees.
    #[arg(long, conflicts_with = "focal_px")]
    hfov: Option<f64>,
    /// Focal length in pixels of the frame as given.
    #[arg(long)]
    focal_px: Option<f64>,
    /// Image-top direction, degrees clockwise from north (default 0).
    #[arg(long)]
    heading: Option<f64>,
    /// Tilt from nadir towards the image top, degrees (default 0).
    #[arg(long)]
    pitch: Option<f64>,
    /// Tilt from nadir towards the image right, degrees (default 0).
    #[arg(long)]
    roll: Option<f64>,
    /// Radius around the prior the truth is assumed within, metres.
    #[arg(long, default_value_t = DEFAULT_EMAX_M)]
    emax_m: f64,
    #[arg(long, value_parser = crate::choice::parser::<Method>(), default_value = "search")]
    method: Method,
    /// Also search heading over ± this many degrees.
    #[arg(long)]
    refine_heading: Option<f64>,
    /// Also search altitude scale over 1 ± this fraction.
    #[arg(long)]
    refine_scale: Option<f64>,
    /// Print the fix as one JSON object.
    #[arg(long)]
    json: bool,
    /// JSON lines on stdin, one fix or error line per request on stdout; the
    /// options above are defaults for every request.
    #[arg(long)]
    stream: bool,
    /// Weights file of the field's embedder (default: its file under cache/models).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Season projection file of a field prepared through one (default: the file
    /// named by the hash the field records, under cache/models/projections).
    #[arg(long)]
    projection: Option<PathBuf>,
    /// Acceptance rule file measured for this field's embedder and window
    /// (`tools/calibrate_rule.py --write-rule`); default: the built-in rule.
    #[arg(long)]
    accept_rule: Option<PathBuf>,
    /// CLIP fields: embed the frame in bf16 on AMX tiles (CPUs with AMX-BF16;
    /// about twice as fast, vectors within ~1e-3 of f32).
    #[arg(long)]
    bf16: bool,
    /// With --stream: send accepted fixes to the vehicle over MAVLink 2 and read
    /// its attitude and position: udpout:HOST:PORT, udpin:HOST:PORT or
    /// serial:DEVICE:BAUD (docs/MAVLINK.md).
    #[arg(long, value_name = "ENDPOINT")]
    mavlink: Option<String>,
    /// MAVLink system id: the vehicle's (a companion shares it).
    #[arg(long, requires = "mavlink", default_value_t = Identity::default().system_id)]
    mavlink_system_id: u8,
    /// MAVLink component id of this component (default MAV_COMP_ID_ONBOARD_COMPUTER).
    #[arg(long, requires = "mavlink", default_value_t = Identity::default().component_id)]
    mavlink_component_id: u8,
    /// Also send each fix as VISION_POSITION_ESTIMATE (local NED from the first fix).
    #[arg(long, requires = "mavlink")]
    mavlink_vision: bool,
    /// Also send each fix as ODOMETRY (local NED from the first fix, covariance
    /// from the σ), instead of VISION_POSITION_ESTIMATE.
    #[arg(long, requires = "mavlink", conflicts_with = "mavlink_vision")]
    mavlink_odometry: bool,
    /// How the camera is mounted: which of the vehicle's angles are the camera's.
    #[arg(long, requires = "mavlink", value_parser = crate::choice::parser::<CameraMount>(), default_value = "body")]
    mavlink_camera: CameraMount,
    /// GPS instance the fixes are sent as (GPS_INPUT gps_id).
    #[arg(long, requires = "mavlink", default_value_t = 0)]
    gps_id: u8,
    /// 1σ horizontal accuracy sent with each accepted fix, metres.
    #[arg(long, requires = "mavlink", default_value_t = DEFAULT_HORIZ_SIGMA_M)]
    fix_sigma_m: f64,
    /// 1σ of the altitude sent (the vehicle's own, echoed), metres.
    #[arg(long, requires = "mavlink", default_value_t = DEFAULT_VERT_SIGMA_M)]
    alt_sigma_m: f64,
}

impl Args {
    fn parts(&self) -> RequestParts {
        let prior = match (self.prior_lat, self.prior_lon, self.prior_x, self.prior_y) {
            (Some(lat), Some(lon), _, _) => Some(PriorInput::LatLon(LatLon::new(lat, lon))),
            (_, _, Some(x), Some(y)) => Some(PriorInput::MapXy(Point::new(x, y))),
            _ => None,
        };
        let lens = self
            .hfov
            .map(Lens::HfovDeg)
            .or(self.focal_px.map(Lens::FocalPx));
        RequestParts {
            prior,
            altitude_m: self.altitude,
            lens,
            heading_deg: self.heading,
            pitch_deg: self.pitch,
            roll_deg: self.roll,
            emax_m: Some(self.emax_m),
            method: Some(self.method),
            refine: RefineSpec {
                heading_deg: self.refine_heading,
                scale: self.refine_scale,
            },
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    let start = Instant::now();
    let mut parts = args.parts();
    parts.validate_given()?;
    let options = EmbedderOptions {
        weights: args.weights.clone(),
        projection: args.projection.clone(),
        clip_dtype: if args.bf16 {
            ComputeDtype::Bf16
        } else {
            ComputeDtype::F32
        },
        ..Default::default()
    };
    if args.mavlink.is_some() && !args.stream {
        bail!("--mavlink sends the fixes of a stream: give --stream too");
    }
    if args.stream {
        if crate::stdout::started_with_stdout_closed() {
            bail!("--stream: stdout is closed: the stream's responses would reach no one");
        }
        // A bad endpoint fails here, before the model is loaded.
        let link = match &args.mavlink {
            Some(endpoint) => Some(open_link(&args, endpoint)?),
            None => None,
        };
        let mut aligner = Aligner::open(&args.field, &options, AlignerSettings::default())
            .with_context(|| format!("field {}", args.field.display()))?;
        if let Some(rule) = &args.accept_rule {
            apply_align_rule_file(&mut aligner, rule)?;
        }
        eprintln!(
            "ready: field {} ({}), embedder {}, loaded in {:.0} ms",
            args.field.display(),
            aligner.field().crs_name(),
            aligner.embedder().identity().name,
            aligner.load_ms()
        );
        let stdin = std::io::stdin();
        let stdout = std::io::stdout();
        if let Some(link) = &link {
            let settings = SessionSettings {
                horiz_sigma_m: args.fix_sigma_m,
                vert_sigma_m: args.alt_sigma_m,
                gps_id: args.gps_id,
                local: if args.mavlink_odometry {
                    Some(LocalMessage::Odometry)
                } else if args.mavlink_vision {
                    Some(LocalMessage::VisionPositionEstimate)
                } else {
                    None
                },
                mount: args.mavlink_camera,
            };
            let summary = run_mavlink_stream(
                &aligner,
                stdin.lock(),
                stdout.lock(),
                &parts,
                link,
                &settings,
            )?;
            let c = link.counts();
            eprintln!(
                "stream ended: {} requests, {} fixes, {} errors; MAVLink: {} fixes sent, {} not sent, {} heartbeats; received {} messages ({} used, {} refused), {} unreadable, {} dropped",
                summary.stream.requests,
                summary.stream.fixes,
                summary.stream.errors,
                summary.sent,
                summary.unsent,
                c.heartbeats_sent,
                c.received,
                c.used,
                c.refused,
                c.unreadable,
                c.dropped
            );
            return Ok(());
        }
        let summary = run_stream(&aligner, stdin.lock(), stdout.lock(), &parts)?;
        eprintln!(
            "stream ended: {} requests, {} fixes, {} errors",
            summary.requests, summary.fixes, summary.errors
        );
        return Ok(());
    }
    let Some(frame_path) = &args.frame else {
        bail!("--frame is required without --stream");
    };
    if !args.from_exif && parts.prior.is_none() {
        bail!("give a prior: --prior-lat/--prior-lon, --prior-x/--prior-y, or --from-exif");
    }
    let frame = FrameInput::read(frame_path)?;
    if args.from_exif {
        let meta = PhotoMetadata::read(frame_path)?;
        parts.fill_from_photo(&meta, frame.rgb.width());
    }
    let request = parts.build()?;
    let decoded_ms = start.elapsed().as_secs_f64() * 1e3;
    let mut aligner = Aligner::open(&args.field, &options, AlignerSettings::default())
        .with_context(|| format!("field {}", args.field.display()))?;
    if let Some(rule) = &args.accept_rule {
        apply_align_rule_file(&mut aligner, rule)?;
    }
    let fix = aligner
        .align_frame(&frame, &request)
        .with_context(|| format!("frame {}", frame_path.display()))?
        .with_load_ms(decoded_ms + aligner.load_ms());
    let report = FixReport::new(&fix, aligner.field().crs_name());
    if args.json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        print_text(&report, &fix)?;
    }
    Ok(())
}

/// Checks the MAVLink options and opens the link.
fn open_link(args: &Args, endpoint: &str) -> Result<Link> {
    for (name, v) in [
        ("--fix-sigma-m", args.fix_sigma_m),
        ("--alt-sigma-m", args.alt_sigma_m),
    ] {
        if !(v.is_finite() && v > 0.0 && v <= MAX_SIGMA_M) {
            bail!("{name} must be a positive number of metres up to {MAX_SIGMA_M}, got {v}");
        }
    }
    let identity = Identity {
        system_id: args.mavlink_system_id,
        component_id: args.mavlink_component_id,
    };
    let link = Link::open(endpoint, identity)?;
    eprintln!(
        "MAVLink: {endpoint} as system {} component {}",
        identity.system_id, identity.component_id
    );
    Ok(link)
}

/// Larger accuracies than this are not a fix worth sending.
const MAX_SIGMA_M: f64 = 1000.0;

fn print_text(r: &FixReport, fix: &embedmatch_online::OnlineFix) -> anyhow::Result<()> {
    match (r.lat, r.lon) {
        (Some(lat), Some(lon)) => outln!(
            "fix: {lat:.7}, {lon:.7}  ({:.2}, {:.2} {})",
            r.x,
            r.y,
            r.crs
        )?,
        _ => outln!("fix: ({:.2}, {:.2} {})", r.x, r.y, r.crs)?,
    }
    let verdict = if r.confidence.accepted {
        "accepted".to_string()
    } else {
        format!("NOT accepted: {}", r.confidence.refused.join("; "))
    };
    outln!(
        "moved {:.2} m from the prior; MEA {:.4}; margin {:.4}, z {:.2}{}; {verdict}",
        fix.fix.position.distance(fix.prior_xy),
        r.score,
        r.confidence.margin,
        r.confidence.z,
        r.confidence.votes.map_or(String::new(), |v| format!(
            ", window votes {:.0} %",
            100.0 * v
        ))
    )?;
    if let Some(h) = r.heading_deg {
        outln!("heading {h:.2}°")?;
    }
    if let Some(s) = r.scale {
        outln!("altitude scale {s:.4}")?;
    }
    let t = &r.timings_ms;
    outln!(
        "{} windows, {} MEA evaluations; ms: load {:.1}, rectify {:.1}, embed {:.1}, align {:.2}, total {:.1}",
        fix.windows, r.evaluations, t.load, t.rectify, t.embed, t.align, t.total
    )?;
    Ok(())
}
