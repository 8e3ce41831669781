//! Render a frame from a north-up map raster at a pose, rectify it back to north-up,
//! and measure how closely the result matches the map.

use embedmatch_core::camera::{
    rectify, render_frame, Camera, CameraError, Intrinsics, MapRaster, Pose, Rectified,
    RectifyOptions, RenderedFrame, Supersample,
};
use embedmatch_core::geom::Point;
use image::{Rgb, RgbImage};

const SOURCE_GSD: f64 = 0.25;
const SOURCE_PX: u32 = 1000;
const ORIGIN: Point = Point::new(430_000.0, 5_550_200.0);
/// Mean absolute difference (grey levels) allowed between the rectified frame and
/// the map: two bilinear resamplings of a texture with ≥ 2 m wavelengths.
const MAX_MEAN_ABS_DIFF: f64 = 3.0;
/// Largest blob-centroid displacement allowed, in rectified pixels.
const MAX_BLOB_ERROR_PX: f64 = 0.5;

fn centre() -> Point {
    let half = f64::from(SOURCE_PX) * SOURCE_GSD / 2.0;
    ORIGIN + Point::new(half, -half)
}

/// A smooth multi-frequency colour texture (wavelengths 2–25 m).
fn texture_source() -> MapRaster {
    let waves: [(f64, f64, f64, f64); 5] = [
        (2.1, 0.3, 0.0, 40.0),
        (3.7, 1.9, 1.0, 35.0),
        (7.3, 2.6, 2.0, 30.0),
        (13.0, 0.9, 0.5, 25.0),
        (25.0, 2.2, 1.5, 20.0),
    ];
    let img = RgbImage::from_fn(SOURCE_PX, SOURCE_PX, |c, r| {
        let x = (f64::from(c) + 0.5) * SOURCE_GSD;
        let y = (f64::from(r) + 0.5) * SOURCE_GSD;
        let mut ch = [128.0; 3];
        for (k, &(lambda, dir, phase, amp)) in waves.iter().enumerate() {
            let t = (x * dir.cos() + y * dir.sin()) / lambda * std::f64::consts::TAU + phase;
            ch[k % 3] += amp * t.sin();
            ch[(k + 1) % 3] += 0.5 * amp * (t * 0.7 + 1.0).cos();
        }
        Rgb(ch.map(|v| v.clamp(0.0, 255.0) as u8))
    });
    MapRaster::new(img, ORIGIN, SOURCE_GSD).unwrap()
}

/// Dark Gaussian blobs (σ = 1 m) on white at known map positions.
fn blob_source() -> (MapRaster, Vec<Point>) {
    let sigma = 1.0;
    let mut blobs = Vec::new();
    for i in 0..16 {
        for j in 0..16 {
            blobs.push(
                ORIGIN
                    + Point::new(
                        10.0 + 15.0 * i as f64 + 1.3 * (j % 3) as f64,
                        -10.0 - 15.0 * j as f64,
                    ),
            );
        }
    }
    let mut dark = vec![0.0f64; (SOURCE_PX * SOURCE_PX) as usize];
    let reach_px = (5.0 / SOURCE_GSD) as i64;
    for b in &blobs {
        let bc = ((b.x - ORIGIN.x) / SOURCE_GSD) as i64;
        let br = ((ORIGIN.y - b.y) / SOURCE_GSD) as i64;
        for r in (br - reach_px).max(0)..(br + reach_px).min(i64::from(SOURCE_PX)) {
            for c in (bc - reach_px).max(0)..(bc + reach_px).min(i64::from(SOURCE_PX)) {
                let p = ORIGIN
                    + Point::new(
                        (c as f64 + 0.5) * SOURCE_GSD,
                        -(r as f64 + 0.5) * SOURCE_GSD,
                    );
                let d2 = (p.x - b.x).powi(2) + (p.y - b.y).powi(2);
                dark[(r * i64::from(SOURCE_PX) + c) as usize] +=
                    (-d2 / (2.0 * sigma * sigma)).exp();
            }
        }
    }
    let img = RgbImage::from_fn(SOURCE_PX, SOURCE_PX, |c, r| {
        let v = (255.0 * (1.0 - dark[(r * SOURCE_PX + c) as usize].min(1.0))) as u8;
        Rgb([v, v, v])
    });
    (MapRaster::new(img, ORIGIN, SOURCE_GSD).unwrap(), blobs)
}

/// The frame rectified, with its mask, back onto the source raster's grid.
fn rectify_at_source_gsd(frame: &RenderedFrame, cam: &Camera) -> Rectified {
    let options = RectifyOptions::at_gsd(SOURCE_GSD);
    rectify(&frame.rgb, Some(&frame.valid), cam, &options).unwrap()
}

fn camera(heading: f64, pitch: f64, roll: f64, distortion: (f64, f64)) -> Camera {
    let intr = Intrinsics::from_hfov(320, 240, 60.0)
        .unwrap()
        .with_distortion(distortion.0, distortion.1)
        .unwrap();
    let pose = Pose {
        position: centre() + Point::new(1.37, -0.61),
        altitude_m: 60.0,
        heading_deg: heading,
        pitch_deg: pitch,
        roll_deg: roll,
    };
    Camera::new(intr, pose).unwrap()
}

const ATTITUDES: [(f64, f64); 6] = [
    (0.0, 0.0),
    (20.0, 0.0),
    (0.0, -20.0),
    (-14.0, 14.0),
    (20.0, 20.0),
    (-20.0, -8.0),
];

#[test]
fn round_trip_recovers_the_map_for_all_headings_and_tilts() {
    let src = texture_source();
    let mut worst: f64 = 0.0;
    for heading in (0..360).step_by(45).map(f64::from) {
        for &(pitch, roll) in &ATTITUDES {
            let cam = camera(heading + 7.0, pitch, roll, (0.0, 0.0));
            let frame = render_frame(&src, &cam, Supersample::Auto).unwrap();
            assert_eq!(frame.valid_fraction(), 1.0, "frame must lie inside the map");
            let rect = rectify_at_source_gsd(&frame, &cam);
            let mask = rect.image.valid.as_ref().unwrap();
            let (mut sum, mut n) = (0.0, 0usize);
            for (c, r, px) in rect.image.rgb.enumerate_pixels() {
                if mask.get_pixel(c, r)[0] == 0 {
                    continue;
                }
                let p = rect.pixel_to_map([f64::from(c) + 0.5, f64::from(r) + 0.5]);
                let s = src.map_to_pixel(p);
                // Rectified pixel centres fall on map pixel centres (same GSD, grid
                // offset by the pose position's fractional pixel); compare to the
                // bilinear map value there.
                let fx = s[0] - 0.5 - (s[0] - 0.5).floor();
                let fy = s[1] - 0.5 - (s[1] - 0.5).floor();
                let x0 = ((s[0] - 0.5).floor()) as u32;
                let y0 = ((s[1] - 0.5).floor()) as u32;
                let g = |x: u32, y: u32, ch: usize| f64::from(src.rgb.get_pixel(x, y)[ch]);
                for ch in 0..3 {
                    let v = g(x0, y0, ch) * (1.0 - fx) * (1.0 - fy)
                        + g(x0 + 1, y0, ch) * fx * (1.0 - fy)
                        + g(x0, y0 + 1, ch) * (1.0 - fx) * fy
                        + g(x0 + 1, y0 + 1, ch) * fx * fy;
                    sum += (f64::from(px[ch]) - v).abs();
                }
                n += 3;
            }
            assert!(
                rect.valid_fraction() > 0.3,
                "heading {heading} pitch {pitch} roll {roll}"
            );
            let mad = sum / n as f64;
            worst = worst.max(mad);
            assert!(
                mad < MAX_MEAN_ABS_DIFF,
                "heading {heading} pitch {pitch} roll {roll}: mean abs diff {mad:.2}"
            );
        }
    }
    println!("worst mean abs diff over headings and tilts: {worst:.3} grey levels");
}

/// Intensity-weighted centroid of darkness within `radius_px` of `guess`, or None if
/// any pixel there is not imaged.
fn dark_centroid(
    rect: &embedmatch_core::camera::Rectified,
    guess: [f64; 2],
    radius_px: f64,
) -> Option<[f64; 2]> {
    let img = &rect.image.rgb;
    let mask = rect.image.valid.as_ref()?;
    let (x0, x1) = (
        (guess[0] - radius_px).floor() as i64,
        (guess[0] + radius_px).ceil() as i64,
    );
    let (y0, y1) = (
        (guess[1] - radius_px).floor() as i64,
        (guess[1] + radius_px).ceil() as i64,
    );
    if x0 < 0 || y0 < 0 || x1 >= i64::from(img.width()) || y1 >= i64::from(img.height()) {
        return None;
    }
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for y in y0..=y1 {
        for x in x0..=x1 {
            if mask.get_pixel(x as u32, y as u32)[0] == 0 {
                return None;
            }
            let w = 255.0 - f64::from(img.get_pixel(x as u32, y as u32)[0]);
            sw += w;
            sx += w * (x as f64 + 0.5);
            sy += w * (y as f64 + 0.5);
        }
    }
    (sw > 0.0).then(|| [sx / sw, sy / sw])
}

fn worst_blob_error(distortion: (f64, f64)) -> (f64, usize) {
    let (src, blobs) = blob_source();
    let mut worst: f64 = 0.0;
    let mut measured = 0;
    for heading in (0..360).step_by(45).map(f64::from) {
        for &(pitch, roll) in &ATTITUDES {
            let cam = camera(heading + 3.0, pitch, roll, distortion);
            let frame = render_frame(&src, &cam, Supersample::Auto).unwrap();
            let rect = rectify_at_source_gsd(&frame, &cam);
            for b in &blobs {
                let want = rect.map_to_pixel(*b);
                if let Some(got) = dark_centroid(&rect, want, 12.0) {
                    let err = (got[0] - want[0]).hypot(got[1] - want[1]);
                    worst = worst.max(err);
                    measured += 1;
                    assert!(
                        err < MAX_BLOB_ERROR_PX,
                        "heading {heading} pitch {pitch} roll {roll}: blob off by {err:.3} px"
                    );
                }
            }
        }
    }
    (worst, measured)
}

#[test]
fn blob_positions_survive_the_round_trip() {
    let (worst, measured) = worst_blob_error((0.0, 0.0));
    println!("worst blob error {worst:.3} px over {measured} blobs");
    assert!(measured > 200, "only {measured} blobs were fully imaged");
}

#[test]
fn blob_positions_survive_the_round_trip_with_distortion() {
    let (worst, measured) = worst_blob_error((-0.08, 0.01));
    println!("worst blob error with distortion {worst:.3} px over {measured} blobs");
    assert!(measured > 200, "only {measured} blobs were fully imaged");
}

#[test]
fn nadir_frame_at_map_gsd_is_an_exact_crop_and_heading_rotates_it() {
    let src = texture_source();
    // f = altitude / gsd makes frame pixels coincide with map pixels.
    let intr = Intrinsics::from_focal_px(64, 48, 200.0).unwrap();
    let pos = ORIGIN + Point::new(50.0, -60.0); // a pixel corner of the map
    let north = Camera::new(intr, Pose::nadir(pos, 50.0, 0.0)).unwrap();
    let frame = render_frame(&src, &north, Supersample::Fixed(1)).unwrap();
    let [c0, r0] = src.map_to_pixel(pos).map(|v| v.round() as u32);
    for (c, r, px) in frame.rgb.enumerate_pixels() {
        assert_eq!(
            px,
            src.rgb.get_pixel(c0 - 32 + c, r0 - 24 + r),
            "pixel ({c}, {r})"
        );
    }
    // Heading 90°: the image top looks east, the image right south.
    let east = Camera::new(intr, Pose::nadir(pos, 50.0, 90.0)).unwrap();
    let frame = render_frame(&src, &east, Supersample::Fixed(1)).unwrap();
    for (c, r, px) in frame.rgb.enumerate_pixels() {
        let map_col = c0 + 24 - 1 - r;
        let map_row = r0 - 32 + c;
        assert_eq!(px, src.rgb.get_pixel(map_col, map_row), "pixel ({c}, {r})");
    }
}

#[test]
fn windows_lie_inside_the_valid_area_at_offsets_from_the_camera() {
    let src = texture_source();
    let cam = camera(45.0, 15.0, -10.0, (0.0, 0.0));
    let frame = render_frame(&src, &cam, Supersample::Auto).unwrap();
    let rect = rectify(
        &frame.rgb,
        Some(&frame.valid),
        &cam,
        &RectifyOptions::at_gsd(0.5),
    )
    .unwrap();
    let wins = rect.windows(16.0, 4.0, 1.0).unwrap();
    assert!(
        wins.spec.centres_m.len() >= 20,
        "{} windows",
        wins.spec.centres_m.len()
    );
    let mask = rect.image.valid.as_ref().unwrap();
    let g = rect.gsd_m();
    for (c, off) in wins.spec.centres_m.iter().zip(&wins.offsets_m) {
        let px = [c[0] / g, c[1] / g];
        let p = rect.pixel_to_map(px) - rect.camera_xy;
        assert!((p.x - off.x).abs() < 1e-9 && (p.y - off.y).abs() < 1e-9);
        assert!((off.x / 4.0).fract().abs() < 1e-9 && (off.y / 4.0).fract().abs() < 1e-9);
        let half = 8.0 / g;
        for y in (px[1] - half) as u32..(px[1] + half) as u32 {
            for x in (px[0] - half) as u32..(px[0] + half) as u32 {
                assert_ne!(
                    mask.get_pixel(x, y)[0],
                    0,
                    "window at {off:?} covers an unimaged pixel"
                );
            }
        }
    }
    // Allowing partly imaged windows admits more of them.
    let loose = rect.windows(16.0, 4.0, 0.5).unwrap();
    assert!(loose.spec.centres_m.len() > wins.spec.centres_m.len());
}

#[test]
fn frame_outside_the_map_is_marked_invalid() {
    let src = texture_source();
    let intr = Intrinsics::from_hfov(160, 120, 60.0).unwrap();
    // Camera over the map's east edge: about half the frame sees the map.
    let pos = ORIGIN + Point::new(f64::from(SOURCE_PX) * SOURCE_GSD, -100.0);
    let cam = Camera::new(intr, Pose::nadir(pos, 40.0, 0.0)).unwrap();
    let frame = render_frame(&src, &cam, Supersample::Auto).unwrap();
    let f = frame.valid_fraction();
    assert!((f - 0.5).abs() < 0.02, "valid fraction {f}");
    for (c, r, v) in frame.valid.enumerate_pixels() {
        assert_eq!(v[0] != 0, c < 80, "pixel ({c}, {r})");
    }
}

#[test]
fn bad_rectify_inputs_are_refused() {
    let cam = camera(0.0, 0.0, 0.0, (0.0, 0.0));
    let wrong = RgbImage::new(100, 100);
    assert!(matches!(
        rectify(&wrong, None, &cam, &RectifyOptions::at_gsd(0.25)),
        Err(CameraError::FrameSizeMismatch { .. })
    ));
    let frame = RgbImage::new(320, 240);
    for g in [0.0, -1.0, f64::NAN] {
        assert!(matches!(
            rectify(&frame, None, &cam, &RectifyOptions::at_gsd(g)),
            Err(CameraError::InvalidGsd(_))
        ));
    }
    assert!(matches!(
        rectify(&frame, None, &cam, &RectifyOptions::at_gsd(0.001)),
        Err(CameraError::OutputTooLarge { .. })
    ));
    let rect = rectify(&frame, None, &cam, &RectifyOptions::at_gsd(0.5)).unwrap();
    assert!(rect.windows(0.0, 4.0, 1.0).is_err());
    let huge = Intrinsics::from_hfov(40_000, 40_000, 60.0).unwrap();
    let huge_cam = Camera::new(huge, *cam.pose()).unwrap();
    assert!(matches!(
        render_frame(&texture_source(), &huge_cam, Supersample::Auto),
        Err(CameraError::OutputTooLarge { .. })
    ));
    assert!(rect.windows(16.0, -4.0, 1.0).is_err());
    assert!(rect.windows(16.0, 4.0, 1.5).is_err());
}

#[test]
fn fixed_size_output_is_centred_on_the_nadir_point() {
    let src = texture_source();
    let cam = camera(77.0, 10.0, 5.0, (0.0, 0.0));
    let frame = render_frame(&src, &cam, Supersample::Auto).unwrap();
    let rect = rectify(
        &frame.rgb,
        Some(&frame.valid),
        &cam,
        &RectifyOptions::centred(0.25, 200, 160),
    )
    .unwrap();
    assert_eq!(rect.image.rgb.dimensions(), (200, 160));
    assert_eq!(rect.nadir_px, [100.0, 80.0]);
    let p = rect.pixel_to_map([100.0, 80.0]);
    assert!(p.distance(cam.pose().position) < 1e-9);
    // Same ground, same pixels as the footprint-sized output.
    let full = rectify(
        &frame.rgb,
        Some(&frame.valid),
        &cam,
        &RectifyOptions::at_gsd(0.25),
    )
    .unwrap();
    let off = [full.nadir_px[0] - 100.0, full.nadir_px[1] - 80.0];
    let mask = rect.image.valid.as_ref().unwrap();
    let mut compared = 0;
    for (x, y, px) in rect.image.rgb.enumerate_pixels() {
        if mask.get_pixel(x, y)[0] == 0 {
            continue;
        }
        let (fx, fy) = (x as f64 + off[0], y as f64 + off[1]);
        assert_eq!(px, full.image.rgb.get_pixel(fx as u32, fy as u32));
        compared += 1;
    }
    assert!(compared > 10_000, "{compared}");
}
