//! GeoJSON (RFC 7946, WGS84 lon/lat) of a SLAM run, for QGIS and web maps: the
//! aligned track as a LineString, the odometry-only track as another, and each
//! fix as a Point with its score and confidence.
//!
//! Conversion from map metres to WGS84 belongs to the CRS code; the caller passes
//! it in as `to_lat_lon`.

use super::tracker::{FixOutcome, ImagePoint};
use super::tum::{write_atomically, TrajectoryError};
use embedmatch_core::geom::Point;
use serde_json::{json, Value};
use std::path::Path;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct GeoJsonOptions {
    /// Add the odometry-only track.
    pub odometry_track: bool,
    /// Add rejected fixes as points too (with `"accepted": false`).
    pub rejected_fixes: bool,
    /// Seconds per image point, written as a `timestamp` property of fixes.
    pub timestamps: Option<Vec<f64>>,
}

/// The feature collection as a JSON value.
pub fn geojson<C>(
    points: &[ImagePoint],
    to_lat_lon: C,
    options: &GeoJsonOptions,
) -> Result<Value, TrajectoryError>
where
    C: Fn(Point) -> (f64, f64),
{
    if points.is_empty() {
        return Err(TrajectoryError::Invalid(
            "no image points to write as GeoJSON".into(),
        ));
    }
    if let Some(t) = &options.timestamps {
        if t.len() != points.len() {
            return Err(TrajectoryError::Invalid(format!(
                "{} timestamps for {} image points",
                t.len(),
                points.len()
            )));
        }
    }
    let lon_lat = |i: usize, what: &str, p: Point| -> Result<Value, TrajectoryError> {
        let (lat, lon) = to_lat_lon(p);
        if !(lat.is_finite() && lon.is_finite() && lat.abs() <= 90.0 && lon.abs() <= 180.0) {
            return Err(TrajectoryError::Invalid(format!(
                "{what} of image point {i} ({:.2}, {:.2}) converts to lat {lat}, lon {lon}, not a WGS84 position",
                p.x, p.y
            )));
        }
        Ok(json!([lon, lat]))
    };
    let track = |what: &str, get: fn(&ImagePoint) -> Point| -> Result<Value, TrajectoryError> {
        let coords = points
            .iter()
            .map(|ip| lon_lat(ip.index, what, get(ip)))
            .collect::<Result<Vec<_>, _>>()?;
        // A LineString needs two positions; a single image point is a Point.
        let geometry = if coords.len() >= 2 {
            json!({"type": "LineString", "coordinates": coords})
        } else {
            json!({"type": "Point", "coordinates": coords[0]})
        };
        Ok(json!({
            "type": "Feature",
            "geometry": geometry,
            "properties": {"kind": "track", "name": what, "points": points.len()}
        }))
    };
    let mut features = vec![track("estimate", |ip| ip.estimate)?];
    if options.odometry_track {
        features.push(track("odometry", |ip| ip.odometry_only)?);
    }
    for ip in points {
        let (accepted, s) = match &ip.fix {
            FixOutcome::Accepted(s) => (true, s),
            FixOutcome::Rejected(s) if options.rejected_fixes => (false, s),
            _ => continue,
        };
        let mut props = json!({
            "kind": "fix",
            "index": ip.index,
            "accepted": accepted,
            "score": s.score,
            "margin": s.margin,
            "z": s.z,
            "on_rim": s.on_rim,
            "emax_m": ip.emax_m,
            "error_radius_m": ip.error_radius_m,
        });
        if let Some(t) = &options.timestamps {
            props["timestamp"] = json!(t[ip.index]);
        }
        features.push(json!({
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": lon_lat(ip.index, "fix", s.position)?},
            "properties": props,
        }));
    }
    Ok(json!({"type": "FeatureCollection", "features": features}))
}

/// Writes [`geojson`] to `path`; the file appears complete or not at all.
pub fn write_geojson<C>(
    path: &Path,
    points: &[ImagePoint],
    to_lat_lon: C,
    options: &GeoJsonOptions,
) -> Result<(), TrajectoryError>
where
    C: Fn(Point) -> (f64, f64),
{
    let value = geojson(points, to_lat_lon, options)?;
    let text = serde_json::to_string_pretty(&value).map_err(TrajectoryError::GeoJson)?;
    write_atomically(path, text.as_bytes())
}
