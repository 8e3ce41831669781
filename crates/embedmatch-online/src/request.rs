//! What one alignment needs: the frame, the lens, the pose prior.

use super::refine::RefineSpec;
use super::OnlineError;
use embedmatch_core::align::{Method, MAX_EMAX_M};
use embedmatch_core::camera::exif::PhotoMetadata;
use embedmatch_core::camera::{Intrinsics, Pose};
use embedmatch_core::geo::{Crs, LatLon};
use embedmatch_core::geom::Point;
use embedmatch_core::numfmt::Shown;
use image::{GrayImage, RgbImage};
use std::path::Path;

/// Most pixels a frame may have: 2²⁷ (134 Mpx), above the largest aerial camera
/// sensors (about 100 Mpx). A raw frame's size is checked against it before a
/// byte is read.
pub const MAX_FRAME_PIXELS: u64 = 1 << 27;
/// Largest encoded frame file read: an uncompressed RGB frame of
/// [`MAX_FRAME_PIXELS`] plus room for its headers and metadata.
pub const MAX_FRAME_FILE_BYTES: u64 = 3 * MAX_FRAME_PIXELS + (16 << 20);
/// Largest heading accepted, degrees either way: a heading is an angle on the
/// compass, so anything beyond one turn is a unit or parsing error upstream.
pub const MAX_HEADING_DEG: f64 = 360.0;
/// Largest pitch or roll accepted, degrees: past 90° the camera looks up.
pub const MAX_TILT_INPUT_DEG: f64 = 90.0;

/// A decoded camera frame; `valid` marks pixels holding image data (all when
/// `None`).
#[derive(Clone, Debug)]
pub struct FrameInput {
    pub rgb: RgbImage,
    pub valid: Option<GrayImage>,
}

impl FrameInput {
    pub fn new(rgb: RgbImage) -> Self {
        Self { rgb, valid: None }
    }

    /// Decodes an encoded image file (JPEG, PNG, TIFF).
    pub fn read(path: &Path) -> Result<FrameInput, OnlineError> {
        let bytes = read_frame_file(path)?;
        Self::decode(&bytes, &path.display().to_string())
    }

    /// Decodes encoded image bytes; `name` says where they came from in errors.
    pub fn decode(bytes: &[u8], name: &str) -> Result<FrameInput, OnlineError> {
        let img = image::load_from_memory(bytes).map_err(|source| OnlineError::FrameImage {
            source_name: name.to_string(),
            source,
        })?;
        let rgb = img.to_rgb8();
        if rgb.width() == 0 || rgb.height() == 0 {
            return Err(OnlineError::Frame {
                source_name: name.to_string(),
                what: "the image has no pixels".into(),
            });
        }
        Ok(FrameInput::new(rgb))
    }

    /// Raw interleaved RGB8 pixels, row-major, as a camera driver hands them over.
    pub fn from_raw_rgb(
        width: u32,
        height: u32,
        bytes: Vec<u8>,
        name: &str,
    ) -> Result<FrameInput, OnlineError> {
        check_raw_frame_size(width, height, name)?;
        let need = u64::from(width) * u64::from(height) * 3;
        if bytes.len() as u64 != need {
            return Err(OnlineError::Frame {
                source_name: name.to_string(),
                what: format!(
                    "{} bytes of raw RGB, a {width}×{height} frame needs {need}",
                    bytes.len()
                ),
            });
        }
        let rgb = RgbImage::from_raw(width, height, bytes).ok_or_else(|| OnlineError::Frame {
            source_name: name.to_string(),
            what: "raw RGB buffer does not match its size".into(),
        })?;
        Ok(FrameInput::new(rgb))
    }
}

/// Reads an encoded frame file a user or a request named: a regular file of at
/// most [`MAX_FRAME_FILE_BYTES`] (a FIFO would block, a device never end).
pub fn read_frame_file(path: &Path) -> Result<Vec<u8>, OnlineError> {
    embedmatch_core::fsutil::read_regular_capped(path, MAX_FRAME_FILE_BYTES).map_err(|source| {
        OnlineError::FrameRead {
            source_name: path.display().to_string(),
            source,
        }
    })
}

/// Refuses a raw frame size with no pixels or more than [`MAX_FRAME_PIXELS`],
/// before its bytes are read or allocated.
pub fn check_raw_frame_size(width: u32, height: u32, name: &str) -> Result<(), OnlineError> {
    let pixels = u64::from(width) * u64::from(height);
    if pixels == 0 || pixels > MAX_FRAME_PIXELS {
        return Err(OnlineError::Frame {
            source_name: name.to_string(),
            what: format!(
                "a raw frame of {width}×{height} pixels: it must have 1 to {MAX_FRAME_PIXELS} pixels"
            ),
        });
    }
    Ok(())
}

/// The lens, for the frame's own pixel size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lens {
    /// Horizontal field of view, degrees.
    HfovDeg(f64),
    /// Focal length in pixels of the frame as given.
    FocalPx(f64),
}

impl Lens {
    pub fn intrinsics(self, width: u32, height: u32) -> Result<Intrinsics, OnlineError> {
        Ok(match self {
            Lens::HfovDeg(d) => Intrinsics::from_hfov(width, height, d)?,
            Lens::FocalPx(f) => {
                if !(f.is_finite() && f > 0.0) {
                    return Err(OnlineError::InvalidRequest(format!(
                        "focal length must be a positive number of pixels, got {}",
                        Shown(f)
                    )));
                }
                Intrinsics::from_focal_px(width, height, f)?
            }
        })
    }
}

/// A position prior in map coordinates or WGS84.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PriorInput {
    MapXy(Point),
    LatLon(LatLon),
}

/// Refuses a latitude/longitude that is not finite or off the globe.
fn check_on_earth(ll: LatLon) -> Result<(), OnlineError> {
    if !(ll.lat.is_finite() && ll.lon.is_finite()) || ll.lat.abs() > 90.0 || ll.lon.abs() > 180.0 {
        return Err(OnlineError::InvalidRequest(format!(
            "prior lat/lon ({}, {}) is not a position on Earth",
            Shown(ll.lat),
            Shown(ll.lon)
        )));
    }
    Ok(())
}

impl PriorInput {
    /// The prior in the field's map CRS (`None`: a field in local metres).
    pub fn to_map(self, crs: Option<&Crs>) -> Result<Point, OnlineError> {
        match self {
            PriorInput::MapXy(p) => {
                if !p.is_finite() {
                    return Err(OnlineError::InvalidRequest(format!(
                        "prior x/y ({}, {}) is not a finite position",
                        p.x, p.y
                    )));
                }
                Ok(p)
            }
            PriorInput::LatLon(ll) => {
                check_on_earth(ll)?;
                let crs = crs.ok_or_else(|| {
                    OnlineError::InvalidRequest(
                        "the field is in local metres: give the prior as x/y, not lat/lon".into(),
                    )
                })?;
                let (x, y) = crs.wgs84_to_xy(ll)?;
                Ok(Point::new(x, y))
            }
        }
    }
}

/// One frame's alignment request.
#[derive(Clone, Debug)]
pub struct AlignRequest {
    pub lens: Lens,
    pub prior: PriorInput,
    /// Height above ground, metres.
    pub altitude_m: f64,
    /// Image-top direction, degrees clockwise from north.
    pub heading_deg: f64,
    /// Tilt from nadir towards the image top / right, degrees.
    pub pitch_deg: f64,
    pub roll_deg: f64,
    /// The radius around the prior the truth is assumed to lie within (paper e_max).
    pub emax_m: f64,
    pub method: Method,
    pub refine: RefineSpec,
}

impl AlignRequest {
    /// A request for a frame the camera took with `pose`'s altitude and attitude
    /// (its position is not used: `prior` is), without refinement.
    pub fn at_pose(lens: Lens, prior: Point, pose: &Pose, emax_m: f64, method: Method) -> Self {
        Self {
            lens,
            prior: PriorInput::MapXy(prior),
            altitude_m: pose.altitude_m,
            heading_deg: pose.heading_deg,
            pitch_deg: pose.pitch_deg,
            roll_deg: pose.roll_deg,
            emax_m,
            method,
            refine: RefineSpec::default(),
        }
    }

    /// Checks every number before any work is done.
    pub fn validate(&self) -> Result<(), OnlineError> {
        let bad = |m: String| Err(OnlineError::InvalidRequest(m));
        if !self.altitude_m.is_finite() || self.altitude_m <= 0.0 {
            return bad(format!(
                "altitude must be a positive number of metres above ground, got {}",
                Shown(self.altitude_m)
            ));
        }
        match self.lens {
            Lens::HfovDeg(d) if !(d.is_finite() && d > 0.0 && d < 180.0) => {
                return bad(format!(
                    "horizontal field of view must be in (0°, 180°), got {}°",
                    Shown(d)
                ))
            }
            Lens::FocalPx(f) if !(f.is_finite() && f > 0.0) => {
                return bad(format!(
                    "focal length must be a positive number of pixels, got {}",
                    Shown(f)
                ))
            }
            _ => {}
        }
        for (name, v, max) in [
            ("heading", self.heading_deg, MAX_HEADING_DEG),
            ("pitch", self.pitch_deg, MAX_TILT_INPUT_DEG),
            ("roll", self.roll_deg, MAX_TILT_INPUT_DEG),
        ] {
            if !(v.is_finite() && v.abs() <= max) {
                return bad(format!(
                    "{name} {}° is not an angle from -{max}° to {max}°",
                    Shown(v)
                ));
            }
        }
        if !(self.emax_m.is_finite() && self.emax_m > 0.0 && self.emax_m <= MAX_EMAX_M) {
            return bad(format!(
                "e_max must be a positive number of metres up to {MAX_EMAX_M} (method global needs none), got {}",
                Shown(self.emax_m)
            ));
        }
        if let PriorInput::MapXy(p) = self.prior {
            if !p.is_finite() {
                return bad(format!(
                    "prior ({}, {}) is not finite",
                    Shown(p.x),
                    Shown(p.y)
                ));
            }
        }
        if let PriorInput::LatLon(ll) = self.prior {
            if !(ll.lat.is_finite() && ll.lon.is_finite()) {
                return bad(format!(
                    "prior lat/lon ({}, {}) is not finite",
                    ll.lat, ll.lon
                ));
            }
        }
        self.refine.validate()
    }
}

/// The parts of a request as a user or a stream message gives them, any of which
/// may be missing and filled from the photo's own metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RequestParts {
    pub prior: Option<PriorInput>,
    pub altitude_m: Option<f64>,
    pub lens: Option<Lens>,
    pub heading_deg: Option<f64>,
    pub pitch_deg: Option<f64>,
    pub roll_deg: Option<f64>,
    pub emax_m: Option<f64>,
    pub method: Option<Method>,
    pub refine: RefineSpec,
}

impl RequestParts {
    /// Values given here win over `defaults`.
    pub fn or(self, defaults: &RequestParts) -> RequestParts {
        RequestParts {
            prior: self.prior.or(defaults.prior),
            altitude_m: self.altitude_m.or(defaults.altitude_m),
            lens: self.lens.or(defaults.lens),
            heading_deg: self.heading_deg.or(defaults.heading_deg),
            pitch_deg: self.pitch_deg.or(defaults.pitch_deg),
            roll_deg: self.roll_deg.or(defaults.roll_deg),
            emax_m: self.emax_m.or(defaults.emax_m),
            method: self.method.or(defaults.method),
            refine: RefineSpec {
                heading_deg: self.refine.heading_deg.or(defaults.refine.heading_deg),
                scale: self.refine.scale.or(defaults.refine.scale),
            },
        }
    }

    /// Fills what is missing from a drone photo's EXIF/XMP: GPS position, relative
    /// altitude, gimbal yaw/pitch/roll, focal length (for an image `width_px` wide).
    pub fn fill_from_photo(&mut self, meta: &PhotoMetadata, width_px: u32) {
        if self.prior.is_none() {
            if let (Some(lat), Some(lon)) = (meta.lat, meta.lon) {
                self.prior = Some(PriorInput::LatLon(LatLon::new(lat, lon)));
            }
        }
        self.altitude_m = self.altitude_m.or(meta.relative_altitude_m);
        self.heading_deg = self.heading_deg.or(meta.heading_deg());
        self.pitch_deg = self.pitch_deg.or(meta.pitch_from_nadir_deg());
        self.roll_deg = self.roll_deg.or(meta.roll_deg());
        if self.lens.is_none() {
            self.lens = meta.focal_px(width_px).map(Lens::FocalPx);
        }
    }

    /// A complete request; names what is missing.
    pub fn build(self) -> Result<AlignRequest, OnlineError> {
        let missing = |what: &str| {
            OnlineError::InvalidRequest(format!(
                "no {what}: give it, or take it from the photo's EXIF/XMP"
            ))
        };
        let req = AlignRequest {
            lens: self
                .lens
                .ok_or_else(|| missing("lens (horizontal FOV or focal length in pixels)"))?,
            prior: self.prior.ok_or_else(|| missing("position prior"))?,
            altitude_m: self
                .altitude_m
                .ok_or_else(|| missing("altitude above ground"))?,
            heading_deg: self.heading_deg.unwrap_or(0.0),
            pitch_deg: self.pitch_deg.unwrap_or(0.0),
            roll_deg: self.roll_deg.unwrap_or(0.0),
            emax_m: self.emax_m.unwrap_or(super::DEFAULT_EMAX_M),
            method: self.method.unwrap_or(Method::Search),
            refine: self.refine,
        };
        req.validate()?;
        Ok(req)
    }
}

impl RequestParts {
    /// Checks the values that are present (missing ones may come from EXIF
    /// later), so that bad input is refused before anything is loaded.
    pub fn validate_given(&self) -> Result<(), OnlineError> {
        if let Some(PriorInput::LatLon(ll)) = self.prior {
            check_on_earth(ll)?;
        }
        AlignRequest {
            lens: self.lens.unwrap_or(Lens::HfovDeg(PLACEHOLDER_HFOV_DEG)),
            prior: self.prior.unwrap_or(PriorInput::MapXy(Point::default())),
            altitude_m: self.altitude_m.unwrap_or(PLACEHOLDER_ALTITUDE_M),
            heading_deg: self.heading_deg.unwrap_or(0.0),
            pitch_deg: self.pitch_deg.unwrap_or(0.0),
            roll_deg: self.roll_deg.unwrap_or(0.0),
            emax_m: self.emax_m.unwrap_or(super::DEFAULT_EMAX_M),
            method: self.method.unwrap_or(Method::Search),
            refine: self.refine,
        }
        .validate()
    }
}

/// Stand-ins for values not given yet, used only to check the given ones.
const PLACEHOLDER_HFOV_DEG: f64 = 60.0;
const PLACEHOLDER_ALTITUDE_M: f64 = 100.0;
