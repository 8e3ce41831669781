//! GeoTIFF georeferencing: the model transform (ModelTransformation, or
//! ModelPixelScale + ModelTiepoint), the EPSG code from the GeoKey directory, and
//! GDAL's nodata tag.

use super::error::Problem;
use super::tiff_file::{tag, Ifd, TiffFile};
use super::transform::GeoTransform;

const KEY_MODEL_TYPE: u16 = 1024;
const KEY_RASTER_TYPE: u16 = 1025;
const KEY_GEOGRAPHIC_TYPE: u16 = 2048;
const KEY_PROJECTED_CS_TYPE: u16 = 3072;
const MODEL_TYPE_PROJECTED: u16 = 1;
const MODEL_TYPE_GEOGRAPHIC: u16 = 2;
const RASTER_PIXEL_IS_POINT: u16 = 2;
const USER_DEFINED: u16 = 32767;

/// What the GeoTIFF tags of one image say about where it is.
#[derive(Clone, Debug, Default)]
pub(crate) struct GeoTags {
    pub transform: Option<GeoTransform>,
    pub epsg: Option<u32>,
    /// The GeoKeys define their own CRS instead of naming an EPSG code.
    pub user_defined_crs: bool,
    pub nodata: Option<f64>,
}

pub(crate) fn read_geo_tags(tf: &TiffFile, ifd: &Ifd) -> Result<GeoTags, Problem> {
    let keys = match tf.unsigned(ifd, tag::GEO_KEY_DIRECTORY)? {
        Some(v) => parse_key_directory(&v)?,
        None => Vec::new(),
    };
    let key = |id: u16| keys.iter().find(|k| k.0 == id).map(|k| k.1);
    let transform = read_model_transform(tf, ifd)?;
    let transform = match (transform, key(KEY_RASTER_TYPE)) {
        // The tiepoint names a pixel's centre, not its corner.
        (Some(t), Some(RASTER_PIXEL_IS_POINT)) => Some(t.shifted(-0.5, -0.5)),
        (t, _) => t,
    };
    let code = match key(KEY_MODEL_TYPE) {
        Some(MODEL_TYPE_PROJECTED) => key(KEY_PROJECTED_CS_TYPE),
        Some(MODEL_TYPE_GEOGRAPHIC) => key(KEY_GEOGRAPHIC_TYPE),
        _ => key(KEY_PROJECTED_CS_TYPE).or(key(KEY_GEOGRAPHIC_TYPE)),
    };
    let user_defined_crs = code == Some(USER_DEFINED);
    let epsg = match code {
        Some(0) | Some(USER_DEFINED) | None => None,
        Some(c) => Some(u32::from(c)),
    };
    let nodata = match tf.ascii(ifd, tag::GDAL_NODATA)? {
        None => None,
        Some(s) => {
            let t = s.trim();
            let v: f64 = t.parse().map_err(|_| {
                Problem::malformed(format!("GDAL_NODATA value {t:?} is not a number"))
            })?;
            v.is_finite().then_some(v)
        }
    };
    Ok(GeoTags {
        transform,
        epsg,
        user_defined_crs,
        nodata,
    })
}

/// The (key id, value) pairs of the GeoKey directory whose value is stored inline.
fn parse_key_directory(v: &[u64]) -> Result<Vec<(u16, u16)>, Problem> {
    let bad = || Problem::malformed("GeoKeyDirectory is truncated");
    let header = v.get(..4).ok_or_else(bad)?;
    let n = header[3] as usize;
    let body = v.get(4..4 + 4 * n).ok_or_else(bad)?;
    Ok(body
        .chunks_exact(4)
        .filter(|k| k[1] == 0)
        .map(|k| (k[0] as u16, k[3] as u16))
        .collect())
}

fn read_model_transform(tf: &TiffFile, ifd: &Ifd) -> Result<Option<GeoTransform>, Problem> {
    if let Some(m) = tf.float(ifd, tag::MODEL_TRANSFORMATION)? {
        if m.len() < 16 {
            return Err(Problem::malformed(format!(
                "ModelTransformation has {} values, expected 16",
                m.len()
            )));
        }
        let t = GeoTransform {
            coeffs: [m[3], m[0], m[1], m[7], m[4], m[5]],
        };
        return checked(t, "ModelTransformation").map(Some);
    }
    let tie = tf.float(ifd, tag::MODEL_TIEPOINT)?;
    let scale = tf.float(ifd, tag::MODEL_PIXEL_SCALE)?;
    match (tie, scale) {
        (None, None) => Ok(None),
        (Some(_), None) => Err(Problem::unsupported(
            "tiepoints without ModelPixelScale (ground control points)",
        )),
        (None, Some(_)) => Err(Problem::malformed("ModelPixelScale without ModelTiepoint")),
        (Some(tp), Some(s)) => {
            if tp.len() < 6 || s.len() < 2 {
                return Err(Problem::malformed(
                    "ModelTiepoint or ModelPixelScale too short",
                ));
            }
            let (i, j, x, y) = (tp[0], tp[1], tp[3], tp[4]);
            let t = GeoTransform {
                coeffs: [x - i * s[0], s[0], 0.0, y + j * s[1], 0.0, -s[1]],
            };
            checked(t, "ModelPixelScale/ModelTiepoint").map(Some)
        }
    }
}

fn checked(t: GeoTransform, what: &str) -> Result<GeoTransform, Problem> {
    let [x0, _, _, y0, _, _] = t.coeffs;
    let limit = crate::field::MAX_MAP_COORD_M;
    if [x0, y0].iter().any(|v| v.is_nan() || v.abs() > limit) {
        return Err(Problem::malformed(format!(
            "{what} puts the raster's corner at ({}, {}), more than {} map units from the CRS origin",
            crate::numfmt::Shown(x0),
            crate::numfmt::Shown(y0),
            crate::numfmt::Shown(limit)
        )));
    }
    if t.is_valid() {
        Ok(t)
    } else {
        Err(Problem::malformed(format!(
            "{what} gives a degenerate pixel-to-map transform {:?}",
            t.coeffs
        )))
    }
}
