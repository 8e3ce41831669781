//! Property tests of the camera geometry: projection and back-projection invert
//! each other for any valid pose, with and without distortion.

use embedmatch_core::camera::{Camera, Intrinsics, Pose};
use embedmatch_core::geom::Point;
use proptest::prelude::*;

fn any_camera() -> impl Strategy<Value = Camera> {
    (
        (200u32..2000, 150u32..1500, 30.0f64..100.0),
        (-0.1f64..0.05, -0.01f64..0.02),
        (5.0f64..500.0, 0.0f64..360.0, -20.0f64..20.0, -20.0f64..20.0),
        (-1e6f64..1e6, -1e6f64..1e7),
    )
        .prop_filter_map(
            "valid camera",
            |((w, h, fov), (k1, k2), (alt, hd, p, r), (x, y))| {
                let intr = Intrinsics::from_hfov(w, h, fov)
                    .ok()?
                    .with_distortion(k1, k2)
                    .ok()?;
                let pose = Pose {
                    position: Point::new(x, y),
                    altitude_m: alt,
                    heading_deg: hd,
                    pitch_deg: p,
                    roll_deg: r,
                };
                Camera::new(intr, pose).ok()
            },
        )
}

proptest! {
    #[test]
    fn pixel_to_ground_to_pixel(cam in any_camera(), u in 0.0f64..1.0, v in 0.0f64..1.0) {
        let intr = cam.intrinsics();
        let px = [u * f64::from(intr.width), v * f64::from(intr.height)];
        let g = cam.pixel_to_ground(px).expect("every image ray hits the ground");
        let back = cam.ground_to_pixel(g).expect("the ground point is in front");
        prop_assert!((back[0] - px[0]).abs() < 1e-6 && (back[1] - px[1]).abs() < 1e-6,
            "{px:?} -> {g:?} -> {back:?}");
    }

    #[test]
    fn homography_round_trip(cam in any_camera(), dx in -200.0f64..200.0, dy in -200.0f64..200.0) {
        let h = cam.ground_offset_to_normalised();
        let hi = h.inverse().expect("invertible");
        if let Some(n) = h.apply([dx, dy]) {
            let back = hi.apply(n).expect("maps back to the ground");
            let tol = 1e-9 * (1.0 + dx.abs() + dy.abs());
            prop_assert!((back[0] - dx).abs() < tol && (back[1] - dy).abs() < tol);
            let back2 = cam.normalised_to_ground_offset().apply(n).expect("on the ground");
            prop_assert!((back2[0] - dx).abs() < tol && (back2[1] - dy).abs() < tol);
        }
    }

    #[test]
    fn footprint_contains_the_principal_ground_point(cam in any_camera()) {
        let fp = cam.footprint();
        let c = cam.principal_ground_point();
        // Winding test: the point is on the same side of every edge.
        let mut sign = 0.0f64;
        for i in 0..fp.len() {
            let (a, b) = (fp[i], fp[(i + 1) % fp.len()]);
            let cross = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
            if sign == 0.0 { sign = cross.signum(); }
            prop_assert!(cross * sign > 0.0);
        }
    }
}
