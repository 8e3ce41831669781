//! Drone frames from a procedural scene: a frame rendered from the autumn raster at
//! a tilted, rotated pose rectifies back onto the autumn map, and differs from the
//! summer map over the same ground (the cross-domain pair alignment must bridge).

use embedmatch_core::camera::{
    rectify, render_frame, Camera, Intrinsics, Pose, RectifyOptions, Supersample,
};
use embedmatch_core::geom::Point;
use embedmatch_sim::scene::{Domain, Scene, SceneSpec};

#[test]
fn autumn_frame_rectifies_onto_the_autumn_map_not_the_summer_one() {
    let scene = Scene::generate(SceneSpec::square(400.0, 0.25, 12)).unwrap();
    let tl = scene.spec().top_left;
    // Only the ground around the camera: 260 m × 260 m at 0.25 m/px.
    let map_tl = tl + Point::new(75.0, -60.0);
    let autumn = scene
        .map_raster(Domain::Autumn, map_tl, 0.25, 1040, 1040)
        .unwrap();
    let summer = scene
        .map_raster(Domain::Summer, map_tl, 0.25, 1040, 1040)
        .unwrap();
    let intr = Intrinsics::from_hfov(384, 384, 60.0).unwrap();
    let pose = Pose {
        position: tl + Point::new(205.3, -190.8),
        altitude_m: 90.0,
        heading_deg: 233.0,
        pitch_deg: 12.0,
        roll_deg: -7.0,
    };
    let cam = Camera::new(intr, pose).unwrap();
    let frame = render_frame(&autumn, &cam, Supersample::Auto).unwrap();
    assert_eq!(frame.valid_fraction(), 1.0);
    let rect = rectify(
        &frame.rgb,
        Some(&frame.valid),
        &cam,
        &RectifyOptions::at_gsd(0.25),
    )
    .unwrap();
    let mask = rect.image.valid.as_ref().unwrap();
    let (mut d_autumn, mut d_summer, mut n) = (0.0, 0.0, 0usize);
    for (x, y, px) in rect.image.rgb.enumerate_pixels() {
        if mask.get_pixel(x, y)[0] == 0 {
            continue;
        }
        let p = rect.pixel_to_map([f64::from(x) + 0.5, f64::from(y) + 0.5]);
        let s = autumn.map_to_pixel(p);
        let (c, r) = (s[0].floor() as u32, s[1].floor() as u32);
        let a = autumn.rgb.get_pixel(c, r);
        let b = summer.rgb.get_pixel(c, r);
        for ch in 0..3 {
            d_autumn += (f64::from(px[ch]) - f64::from(a[ch])).abs();
            d_summer += (f64::from(px[ch]) - f64::from(b[ch])).abs();
        }
        n += 3;
    }
    let (ma, ms) = (d_autumn / n as f64, d_summer / n as f64);
    println!("rectified frame vs autumn map {ma:.1}, vs summer map {ms:.1} grey levels");
    // Nearest-pixel comparison of a twice-resampled textured scene: a few levels.
    assert!(ma < 8.0, "frame does not land on its own map: {ma:.1}");
    assert!(
        ms > 2.0 * ma,
        "the seasons are not different enough: {ms:.1} vs {ma:.1}"
    );
}
