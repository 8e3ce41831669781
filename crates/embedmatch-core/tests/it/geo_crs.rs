//! CRS conversions against PROJ's `cs2cs` (reference points committed in
//! `tests/fixtures/geotiff/proj_reference.txt`, made by `tools/make_geotiff_fixtures.sh`)
//! and lat/lon → projected → lat/lon round trips for every supported system.

use embedmatch_core::geo::crs::{supported_epsg_codes, EPSG_WEB_MERCATOR};
use embedmatch_core::geo::{Crs, LatLon};
use proptest::prelude::*;

/// The accuracy asked of forward conversions, against PROJ.
const MAX_FORWARD_ERROR_M: f64 = 1e-4;
/// Round trips must come back within this (metres on the ground).
const MAX_ROUND_TRIP_M: f64 = 1e-3;
const METRES_PER_DEGREE_LAT: f64 = 111_320.0;

struct Reference {
    epsg: u32,
    lat: f64,
    lon: f64,
    x: f64,
    y: f64,
}

fn references() -> Vec<Reference> {
    let text = include_str!("../../../../tests/fixtures/geotiff/proj_reference.txt");
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            Reference {
                epsg: f[0] as u32,
                lat: f[1],
                lon: f[2],
                x: f[3],
                y: f[4],
            }
        })
        .collect()
}

/// Ground distance in metres between two (lon, lat) points a few mm apart.
fn degrees_to_metres(lat: f64, dlon: f64, dlat: f64) -> f64 {
    (dlon * lat.to_radians().cos() * METRES_PER_DEGREE_LAT).hypot(dlat * METRES_PER_DEGREE_LAT)
}

#[test]
fn forward_and_inverse_match_proj_to_a_tenth_of_a_millimetre() {
    let refs = references();
    assert!(refs.len() > 400, "reference file incomplete");
    // Worst (forward, inverse) error per family of systems.
    let mut worst: std::collections::BTreeMap<String, (f64, f64)> = Default::default();
    let mut failures = Vec::new();
    for r in &refs {
        let crs = Crs::from_epsg(r.epsg).unwrap();
        let (x, y) = crs.wgs84_to_xy(LatLon::new(r.lat, r.lon)).unwrap();
        let fwd = if crs.is_geographic() {
            degrees_to_metres(r.lat, x - r.x, y - r.y)
        } else {
            (x - r.x).hypot(y - r.y)
        };
        // The inverse of PROJ's projected point must give back the input point.
        let back = crs.xy_to_wgs84(r.x, r.y).unwrap();
        let inv = degrees_to_metres(r.lat, back.lon - r.lon, back.lat - r.lat);
        if fwd >= MAX_FORWARD_ERROR_M || inv >= MAX_FORWARD_ERROR_M {
            failures.push(format!(
                "EPSG:{} at ({}, {}): forward {fwd:.2e} m, inverse {inv:.2e} m",
                r.epsg, r.lat, r.lon
            ));
        }
        let family = match r.epsg {
            32601..=32660 => "WGS84 UTM north".to_string(),
            32701..=32760 => "WGS84 UTM south".to_string(),
            25828..=25838 => "ETRS89 UTM".to_string(),
            c => format!("EPSG:{c}"),
        };
        let e = worst.entry(family).or_default();
        e.0 = e.0.max(fwd);
        e.1 = e.1.max(inv);
    }
    for (family, (f, i)) in &worst {
        println!("{family}: worst forward {f:.2e} m, worst inverse {i:.2e} m");
    }
    assert!(
        failures.is_empty(),
        "{} points off:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn every_supported_code_has_proj_reference_points() {
    let refs = references();
    for code in supported_epsg_codes() {
        if code == 4326 {
            continue; // identity
        }
        assert!(
            refs.iter().any(|r| r.epsg == code),
            "EPSG:{code} has no reference"
        );
    }
}

/// Latitude/longitude inside the area where `epsg` is meant to be used.
fn area_of_use(epsg: u32) -> ((f64, f64), (f64, f64)) {
    match epsg {
        4326 | 4258 => ((-89.0, 89.0), (-180.0, 180.0)),
        3857 => ((-85.0, 85.0), (-180.0, 180.0)),
        2180 => ((49.0, 55.0), (14.0, 24.5)),
        3035 => ((27.0, 72.0), (-17.0, 45.0)),
        c => {
            let zone = f64::from(c % 100);
            let cm = zone * 6.0 - 183.0;
            let lat = if (32701..=32760).contains(&c) {
                (-80.0, 0.0)
            } else {
                (0.0, 84.0)
            };
            (lat, (cm - 3.0, cm + 3.0))
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn round_trip_under_a_millimetre(idx in 0usize..1000, u in 0.0f64..1.0, v in 0.0f64..1.0) {
        let codes = supported_epsg_codes();
        let epsg = codes[idx % codes.len()];
        let ((la0, la1), (lo0, lo1)) = area_of_use(epsg);
        let lat = la0 + (la1 - la0) * u;
        let lon = lo0 + (lo1 - lo0) * v;
        let crs = Crs::from_epsg(epsg).unwrap();
        let (x, y) = crs.wgs84_to_xy(LatLon::new(lat, lon)).unwrap();
        let back = crs.xy_to_wgs84(x, y).unwrap();
        let err = degrees_to_metres(lat, back.lon - lon, back.lat - lat);
        prop_assert!(err < MAX_ROUND_TRIP_M, "EPSG:{} ({}, {}): {} m", epsg, lat, lon, err);
    }
}

#[test]
fn web_mercator_is_not_ground_metric_but_utm_is() {
    assert!(!Crs::from_epsg(EPSG_WEB_MERCATOR)
        .unwrap()
        .is_ground_metric());
    assert!(!Crs::wgs84().is_ground_metric());
    assert!(Crs::from_epsg(32634).unwrap().is_ground_metric());
    assert!(Crs::from_epsg(2180).unwrap().is_ground_metric());
}
