//! Pose and lens metadata of a drone photo: EXIF GPS and focal length, and DJI's
//! XMP `drone-dji:` tags (relative altitude, gimbal yaw/pitch/roll), so that a real
//! drone JPEG can stand in for the pose options.
//!
//! DJI conventions: `GimbalPitchDegree` is −90° looking straight down, so the
//! tilt from nadir this crate uses (see [`super::Pose`]) is `pitch + 90°`;
//! `GimbalYawDegree` is the heading of the image top, degrees clockwise from north.

use std::io::Cursor;
use std::path::Path;

/// Width of a 35 mm film frame, millimetres: `FocalLengthIn35mmFilm` is scaled
/// to it.
const FILM_35MM_WIDTH_MM: f64 = 36.0;
/// Longest XMP packet searched for (bytes); DJI packets are a few kilobytes.
/// Largest photo whose metadata is read: far above any camera's file (tens of
/// MB), so only a device, a FIFO or a mistake is refused.
pub const MAX_PHOTO_BYTES: u64 = 1 << 30;
const MAX_XMP_SCAN_BYTES: usize = 1 << 20;
/// DJI's tilt value for a nadir-looking gimbal.
const DJI_NADIR_PITCH_DEG: f64 = -90.0;

#[derive(Debug, thiserror::Error)]
pub enum ExifError {
    #[error("{path}: cannot read: {error}")]
    Io {
        path: String,
        #[source]
        error: std::io::Error,
    },
    #[error("{path}: no EXIF or XMP pose metadata")]
    NoMetadata { path: String },
    #[error("{path}: {what}")]
    Malformed { path: String, what: String },
}

/// What a drone photo says about where it was taken and with which lens. Every
/// field is optional: cameras write different subsets.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PhotoMetadata {
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    /// Height above the take-off point (DJI `RelativeAltitude`), metres.
    pub relative_altitude_m: Option<f64>,
    /// Height above sea level / the ellipsoid (EXIF `GPSAltitude` or DJI
    /// `AbsoluteAltitude`), metres.
    pub absolute_altitude_m: Option<f64>,
    /// DJI gimbal angles, degrees, as stored.
    pub gimbal_yaw_deg: Option<f64>,
    pub gimbal_pitch_deg: Option<f64>,
    pub gimbal_roll_deg: Option<f64>,
    /// Aircraft body yaw (DJI `FlightYawDegree`).
    pub flight_yaw_deg: Option<f64>,
    pub focal_length_mm: Option<f64>,
    pub focal_length_35mm: Option<f64>,
    /// Sensor pixels per millimetre along x (EXIF `FocalPlaneXResolution`).
    pub focal_plane_px_per_mm: Option<f64>,
    /// Image width the EXIF values refer to (`PixelXDimension`).
    pub exif_width_px: Option<u32>,
}

impl PhotoMetadata {
    /// Reads a JPEG (or any file with an EXIF block and/or an XMP packet).
    pub fn read(path: &Path) -> Result<PhotoMetadata, ExifError> {
        let name = path.display().to_string();
        let bytes = crate::fsutil::read_regular_capped(path, MAX_PHOTO_BYTES).map_err(|error| {
            ExifError::Io {
                path: name.clone(),
                error,
            }
        })?;
        Self::parse(&bytes, &name)
    }

    /// Parses the metadata of an image held in memory; `name` labels errors.
    pub fn parse(bytes: &[u8], name: &str) -> Result<PhotoMetadata, ExifError> {
        let mut meta = PhotoMetadata::default();
        let mut found = false;
        if let Ok(exif) = ::exif::Reader::new().read_from_container(&mut Cursor::new(bytes)) {
            found = true;
            meta.read_exif(&exif);
        }
        if let Some(xmp) = find_xmp(bytes) {
            found = true;
            meta.read_dji_xmp(xmp, name)?;
        }
        if !found {
            return Err(ExifError::NoMetadata {
                path: name.to_string(),
            });
        }
        Ok(meta)
    }

    fn read_exif(&mut self, exif: &::exif::Exif) {
        use ::exif::{In, Tag, Value};
        let field = |tag: Tag| exif.get_field(tag, In::PRIMARY).map(|f| &f.value);
        let rationals = |tag: Tag| -> Option<Vec<f64>> {
            match field(tag)? {
                Value::Rational(v) => Some(v.iter().map(|r| r.to_f64()).collect()),
                Value::SRational(v) => Some(v.iter().map(|r| r.to_f64()).collect()),
                _ => None,
            }
        };
        let ascii_first = |tag: Tag| -> Option<u8> {
            match field(tag)? {
                Value::Ascii(v) => v.first().and_then(|s| s.first().copied()),
                _ => None,
            }
        };
        let dms = |v: Vec<f64>| -> Option<f64> {
            let d =
                v.first()? + v.get(1).unwrap_or(&0.0) / 60.0 + v.get(2).unwrap_or(&0.0) / 3600.0;
            d.is_finite().then_some(d)
        };
        if let Some(lat) = rationals(Tag::GPSLatitude).and_then(dms) {
            let south = ascii_first(Tag::GPSLatitudeRef) == Some(b'S');
            self.lat = Some(if south { -lat } else { lat });
        }
        if let Some(lon) = rationals(Tag::GPSLongitude).and_then(dms) {
            let west = ascii_first(Tag::GPSLongitudeRef) == Some(b'W');
            self.lon = Some(if west { -lon } else { lon });
        }
        if let Some(alt) = rationals(Tag::GPSAltitude).and_then(|v| v.first().copied()) {
            let below = field(Tag::GPSAltitudeRef).and_then(|v| v.get_uint(0)) == Some(1);
            self.absolute_altitude_m = Some(if below { -alt } else { alt });
        }
        self.focal_length_mm = rationals(Tag::FocalLength)
            .and_then(|v| v.first().copied())
            .filter(|f| f.is_finite() && *f > 0.0);
        self.focal_length_35mm = field(Tag::FocalLengthIn35mmFilm)
            .and_then(|v| v.get_uint(0))
            .filter(|&f| f > 0)
            .map(f64::from);
        if let Some(res) = rationals(Tag::FocalPlaneXResolution).and_then(|v| v.first().copied()) {
            // Unit: 2 = inch (the default), 3 = centimetre, 4 = millimetre.
            let unit = field(Tag::FocalPlaneResolutionUnit)
                .and_then(|v| v.get_uint(0))
                .unwrap_or(2);
            let per_mm = match unit {
                3 => Some(res / 10.0),
                4 => Some(res),
                2 => Some(res / 25.4),
                _ => None,
            };
            self.focal_plane_px_per_mm = per_mm.filter(|v| v.is_finite() && *v > 0.0);
        }
        self.exif_width_px = field(Tag::PixelXDimension)
            .and_then(|v| v.get_uint(0))
            .filter(|&w| w > 0);
    }

    fn read_dji_xmp(&mut self, xmp: &str, name: &str) -> Result<(), ExifError> {
        let num = |tag: &str| -> Result<Option<f64>, ExifError> {
            match xmp_value(xmp, tag) {
                None => Ok(None),
                Some(text) => {
                    let t = text.trim().trim_start_matches('+');
                    t.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .map(Some)
                        .ok_or_else(|| ExifError::Malformed {
                            path: name.to_string(),
                            what: format!("XMP drone-dji:{tag} is {text:?}, not a number"),
                        })
                }
            }
        };
        if let Some(v) = num("RelativeAltitude")? {
            self.relative_altitude_m = Some(v);
        }
        if let Some(v) = num("AbsoluteAltitude")? {
            self.absolute_altitude_m = Some(v);
        }
        // XMP positions are more precise than EXIF's rationals on some models;
        // "Longtitude" is how several DJI firmwares spell it.
        if let Some(v) = num("GpsLatitude")? {
            self.lat = Some(v);
        }
        if let Some(v) = num("GpsLongitude")?.or(num("GpsLongtitude")?) {
            self.lon = Some(v);
        }
        self.gimbal_yaw_deg = num("GimbalYawDegree")?.or(self.gimbal_yaw_deg);
        self.gimbal_pitch_deg = num("GimbalPitchDegree")?.or(self.gimbal_pitch_deg);
        self.gimbal_roll_deg = num("GimbalRollDegree")?.or(self.gimbal_roll_deg);
        self.flight_yaw_deg = num("FlightYawDegree")?.or(self.flight_yaw_deg);
        Ok(())
    }

    /// Heading of the image top (gimbal yaw, else the aircraft's), degrees
    /// clockwise from north, in [0, 360).
    pub fn heading_deg(&self) -> Option<f64> {
        self.gimbal_yaw_deg
            .or(self.flight_yaw_deg)
            .map(|y| y.rem_euclid(360.0))
    }

    /// Tilt from nadir towards the image top, this crate's convention.
    pub fn pitch_from_nadir_deg(&self) -> Option<f64> {
        self.gimbal_pitch_deg.map(|p| p - DJI_NADIR_PITCH_DEG)
    }

    pub fn roll_deg(&self) -> Option<f64> {
        self.gimbal_roll_deg
    }

    /// Focal length in pixels for an image `width_px` wide: from the sensor's pixel
    /// density when recorded, else from the 35 mm equivalent.
    pub fn focal_px(&self, width_px: u32) -> Option<f64> {
        let w = f64::from(width_px);
        if let (Some(f), Some(per_mm)) = (self.focal_length_mm, self.focal_plane_px_per_mm) {
            // The density refers to the full-resolution image.
            let scale = self.exif_width_px.map_or(1.0, |ew| w / f64::from(ew));
            return Some(f * per_mm * scale);
        }
        self.focal_length_35mm
            .map(|f35| f35 / FILM_35MM_WIDTH_MM * w)
    }
}

/// The XMP packet's text, found in a JPEG APP1 segment or anywhere in the first
/// megabyte (other containers).
fn find_xmp(bytes: &[u8]) -> Option<&str> {
    let hay = &bytes[..bytes.len().min(MAX_XMP_SCAN_BYTES)];
    let start = find(hay, b"<x:xmpmeta")?;
    let end_tag = b"</x:xmpmeta>";
    let end = find(&hay[start..], end_tag)? + start + end_tag.len();
    std::str::from_utf8(&hay[start..end]).ok()
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// The value of `drone-dji:TAG`, written as an attribute (`drone-dji:TAG="v"`) or as
/// an element (`<drone-dji:TAG>v</drone-dji:TAG>`).
fn xmp_value<'a>(xmp: &'a str, tag: &str) -> Option<&'a str> {
    let key = format!("drone-dji:{tag}");
    let mut from = 0;
    while let Some(i) = xmp[from..].find(&key) {
        let at = from + i + key.len();
        let rest = &xmp[at..];
        let trimmed = rest.trim_start();
        if let Some(r) = trimmed.strip_prefix('=') {
            let r = r.trim_start();
            let quote = r.chars().next()?;
            if quote == '"' || quote == '\'' {
                let body = &r[1..];
                return body.find(quote).map(|e| &body[..e]);
            }
        } else if let Some(r) = rest.strip_prefix('>') {
            return r.find('<').map(|e| &r[..e]);
        }
        from = at;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const XMP: &str = r#"<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF><rdf:Description
        drone-dji:AbsoluteAltitude="+312.45" drone-dji:RelativeAltitude="+98.70"
        drone-dji:GpsLatitude="60.40512" drone-dji:GpsLongtitude="22.46633"
        drone-dji:GimbalRollDegree="+0.00" drone-dji:GimbalYawDegree="-45.30"
        drone-dji:GimbalPitchDegree="-89.90" drone-dji:FlightYawDegree="-44.1">
        <drone-dji:FlightRollDegree>+1.2</drone-dji:FlightRollDegree>
        </rdf:Description></rdf:RDF></x:xmpmeta>"#;

    #[test]
    fn dji_xmp_attributes_and_elements_are_read() {
        assert_eq!(xmp_value(XMP, "RelativeAltitude"), Some("+98.70"));
        assert_eq!(xmp_value(XMP, "FlightRollDegree"), Some("+1.2"));
        assert_eq!(xmp_value(XMP, "Missing"), None);
        let mut bytes = b"\xff\xd8junk".to_vec();
        bytes.extend_from_slice(XMP.as_bytes());
        let m = PhotoMetadata::parse(&bytes, "x.jpg").unwrap();
        assert_eq!(m.relative_altitude_m, Some(98.7));
        assert_eq!(m.lat, Some(60.40512));
        assert_eq!(m.lon, Some(22.46633));
        assert!((m.heading_deg().unwrap() - 314.7).abs() < 1e-9);
        assert!((m.pitch_from_nadir_deg().unwrap() - 0.1).abs() < 1e-9);
    }

    #[test]
    fn a_file_without_metadata_or_with_garbage_values_is_refused() {
        let e = PhotoMetadata::parse(b"\xff\xd8\xff\xd9", "plain.jpg").unwrap_err();
        assert!(matches!(e, ExifError::NoMetadata { .. }), "{e}");
        let bad = XMP.replace("+98.70", "high");
        let e = PhotoMetadata::parse(bad.as_bytes(), "bad.jpg").unwrap_err();
        assert!(e.to_string().contains("RelativeAltitude"), "{e}");
    }

    #[test]
    fn focal_length_in_pixels_from_sensor_density_or_35mm() {
        let m = PhotoMetadata {
            focal_length_mm: Some(10.0),
            focal_plane_px_per_mm: Some(400.0),
            exif_width_px: Some(4000),
            ..Default::default()
        };
        assert!((m.focal_px(1000).unwrap() - 1000.0).abs() < 1e-9);
        let m = PhotoMetadata {
            focal_length_35mm: Some(24.0),
            ..Default::default()
        };
        assert!((m.focal_px(3600).unwrap() - 2400.0).abs() < 1e-9);
        assert_eq!(PhotoMetadata::default().focal_px(100), None);
    }
}
