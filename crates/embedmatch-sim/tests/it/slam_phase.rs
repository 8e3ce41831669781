//! Accuracy of phase-correlation LocalAlign on frame pairs with known motion:
//! procedural textures rendered at exact sub-pixel positions (core suite), and
//! crops of the real wildnav basemap (skipped when the data folder is absent).

use embedmatch_core::geom::Point;
use embedmatch_embed::NorthUpImage;
use embedmatch_online::slam::{
    LocalAlign, LocalAlignError, PhaseCorrelation, PhaseCorrelationConfig, RectifiedFrame,
};
use image::{GrayImage, Luma, Rgb, RgbImage};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// A smooth random aerial-like texture: a sum of plane waves with a 1/f spectrum,
/// evaluated at continuous ground coordinates so that any shift is exact.
struct Texture {
    waves: Vec<([f64; 2], f64, [f64; 3])>,
}

impl Texture {
    fn new(seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let waves = (0..60)
            .map(|_| {
                // Wavelengths from 1.5 m to 30 m.
                let f = (1.0 / 30.0) * (20.0f64).powf(rng.random::<f64>());
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                let k = [
                    f * a.cos() * std::f64::consts::TAU,
                    f * a.sin() * std::f64::consts::TAU,
                ];
                let amp = 1.0 / f.sqrt();
                let mix = [
                    rng.random_range(0.5..1.0),
                    rng.random_range(0.3..1.0),
                    rng.random_range(0.2..0.8),
                ];
                (
                    k,
                    rng.random_range(0.0..std::f64::consts::TAU),
                    mix.map(|m| m * amp),
                )
            })
            .collect();
        Self { waves }
    }

    /// The texture on a `side`² pixel lattice centred at `centre`, channel-major
    /// `[3][side][side]`. cos(a + b) = cos a cos b − sin a sin b separates each wave
    /// into a column and a row factor, so a frame costs two products per wave and pixel.
    fn raster(&self, centre: Point, side: u32, gsd: f64) -> Vec<f64> {
        let n = side as usize;
        let half = side as f64 / 2.0;
        let xs: Vec<f64> = (0..n)
            .map(|i| centre.x + (i as f64 + 0.5 - half) * gsd)
            .collect();
        let ys: Vec<f64> = (0..n)
            .map(|j| centre.y - (j as f64 + 0.5 - half) * gsd)
            .collect();
        let mut out = vec![0.0; 3 * n * n];
        for (k, ph, amp) in &self.waves {
            let col: Vec<(f64, f64)> = xs.iter().map(|x| (k[0] * x).sin_cos()).collect();
            let row: Vec<(f64, f64)> = ys.iter().map(|y| (k[1] * y + ph).sin_cos()).collect();
            for (j, (sy, cy)) in row.iter().enumerate() {
                for (i, (sx, cx)) in col.iter().enumerate() {
                    let c = cx * cy - sx * sy;
                    for (ch, a) in amp.iter().enumerate() {
                        out[ch * n * n + j * n + i] += a * c;
                    }
                }
            }
        }
        out
    }
}

/// Photometric change between the two frames of a pair.
#[derive(Clone, Copy)]
struct Photometry {
    gain: f64,
    offset: f64,
    noise: f64,
}

/// Renders a `side`-px north-up frame centred at `centre`; `mask_rot` leaves out
/// the corners a frame rectified from this heading error would not image.
fn render(
    tex: &Texture,
    centre: Point,
    side: u32,
    gsd: f64,
    photo: Photometry,
    mask_rot_deg: Option<f64>,
    rng: &mut StdRng,
) -> NorthUpImage {
    let noise = Normal::new(0.0, photo.noise.max(1e-12)).unwrap();
    let half = side as f64 / 2.0;
    let n = side as usize;
    let values = tex.raster(centre, side, gsd);
    let rgb = RgbImage::from_fn(side, side, |i, j| {
        let at = j as usize * n + i as usize;
        Rgb([0, 1, 2].map(|ch| {
            let g = 128.0 + 9.0 * values[ch * n * n + at];
            (photo.gain * g + photo.offset + noise.sample(rng)).clamp(0.0, 255.0) as u8
        }))
    });
    let valid = mask_rot_deg.map(|deg| {
        let (s, c) = deg.to_radians().sin_cos();
        // Imaged area: the original square frame rotated by `deg`, shrunk to fit.
        let lim = half / (c.abs() + s.abs());
        GrayImage::from_fn(side, side, |i, j| {
            let (x, y) = (i as f64 + 0.5 - half, j as f64 + 0.5 - half);
            let (u, v) = (c * x + s * y, -s * x + c * y);
            Luma([u8::from(u.abs() <= lim && v.abs() <= lim) * 255])
        })
    });
    NorthUpImage {
        rgb,
        gsd_m: gsd,
        valid,
    }
}

struct Accuracy {
    rms_m: f64,
    max_m: f64,
    /// Share of pairs whose error is within 3 σ of the reported error.
    within_3_sigma: f64,
    failures: usize,
    mean_sigma_m: f64,
    mean_psr: f64,
}

fn measure(
    pc: &mut PhaseCorrelation,
    pairs: usize,
    side: u32,
    gsd: f64,
    max_shift_frac: f64,
    masks: bool,
    seed: u64,
) -> Accuracy {
    let tex = Texture::new(seed);
    let mut rng = StdRng::seed_from_u64(seed + 1);
    let (mut sum2, mut max, mut inside, mut failures) = (0.0, 0.0f64, 0usize, 0usize);
    let (mut sigma_sum, mut psr_sum) = (0.0, 0.0);
    let same = Photometry {
        gain: 1.0,
        offset: 0.0,
        noise: 3.0,
    };
    for _ in 0..pairs {
        let a_pos = Point::new(
            rng.random_range(-500.0..500.0),
            rng.random_range(-500.0..500.0),
        );
        let reach = max_shift_frac * side as f64 * gsd;
        let delta = Point::new(
            rng.random_range(-reach..reach),
            rng.random_range(-reach..reach),
        );
        let photo = Photometry {
            gain: rng.random_range(0.7..1.3),
            offset: rng.random_range(-25.0..25.0),
            noise: 6.0,
        };
        let (ra, rb) = if masks {
            (
                Some(rng.random_range(-20.0..20.0)),
                Some(rng.random_range(-20.0..20.0)),
            )
        } else {
            (None, None)
        };
        let a = render(&tex, a_pos, side, gsd, same, ra, &mut rng);
        let b = render(&tex, a_pos + delta, side, gsd, photo, rb, &mut rng);
        match pc.relative_motion(&a, &b) {
            Ok(m) => {
                let e = m.delta.distance(delta);
                sum2 += e * e;
                max = max.max(e);
                // Per-axis σ; the radial error of a 2-D Gaussian stays below 3σ in 98.9 %.
                inside += usize::from(e <= 3.0 * m.sigma_m);
                sigma_sum += m.sigma_m;
                psr_sum += m.quality;
            }
            Err(e) => {
                eprintln!("pair failed: {e}");
                failures += 1;
            }
        }
    }
    let ok = (pairs - failures).max(1) as f64;
    Accuracy {
        mean_sigma_m: sigma_sum / ok,
        mean_psr: psr_sum / ok,
        rms_m: (sum2 / ok).sqrt(),
        max_m: max,
        within_3_sigma: inside as f64 / ok,
        failures,
    }
}

fn report(what: &str, acc: &Accuracy, gsd: f64) {
    println!(
        "{what}: RMS {:.3} m ({:.3} px), max {:.3} m, mean σ {:.3} m, mean PSR {:.0}, \
         within 3σ {:.0} %, failures {}",
        acc.rms_m,
        acc.rms_m / gsd,
        acc.max_m,
        acc.mean_sigma_m,
        acc.mean_psr,
        100.0 * acc.within_3_sigma,
        acc.failures
    );
}

#[test]
fn recovers_known_shifts_of_procedural_frames_to_a_small_fraction_of_a_pixel() {
    let gsd = 0.25;
    let mut shaped = PhaseCorrelation::default();
    let acc = measure(&mut shaped, 20, 256, gsd, 0.25, false, 3);
    report(
        "procedural 256 px, 0.25 m/px, shifts ≤ 25 % of the frame, gain/offset/noise changed",
        &acc,
        gsd,
    );
    assert_eq!(acc.failures, 0);
    assert!(acc.rms_m / gsd < 0.1, "RMS {} px", acc.rms_m / gsd);
    assert!(acc.max_m / gsd < 0.3, "max {} px", acc.max_m / gsd);
    assert!(acc.within_3_sigma >= 0.9, "{}", acc.within_3_sigma);
    // The same pairs with the raw (unshaped) peak and a plain parabola fit.
    let mut raw = PhaseCorrelation::new(PhaseCorrelationConfig {
        peak_sigma_px: 0.0,
        ..Default::default()
    })
    .unwrap();
    let plain = measure(&mut raw, 20, 256, gsd, 0.25, false, 3);
    report("same pairs, unshaped peak", &plain, gsd);
    assert!(acc.rms_m < plain.rms_m, "{} vs {}", acc.rms_m, plain.rms_m);
}

#[test]
fn respects_validity_masks_of_rotated_rectified_frames() {
    let gsd = 0.25;
    let acc = measure(&mut PhaseCorrelation::default(), 12, 256, gsd, 0.2, true, 5);
    let what = "procedural 256 px with rectification masks (±20° corners cut)";
    report(what, &acc, gsd);
    assert_eq!(acc.failures, 0);
    assert!(acc.rms_m / gsd < 0.15, "RMS {} px", acc.rms_m / gsd);
    assert!(acc.within_3_sigma >= 0.9, "{}", acc.within_3_sigma);
}

#[test]
fn motion_signs_follow_the_map_axes() {
    let tex = Texture::new(9);
    let mut rng = StdRng::seed_from_u64(9);
    let p = Photometry {
        gain: 1.0,
        offset: 0.0,
        noise: 0.0,
    };
    let a = render(&tex, Point::new(0.0, 0.0), 128, 0.5, p, None, &mut rng);
    let east = render(&tex, Point::new(5.0, 0.0), 128, 0.5, p, None, &mut rng);
    let north = render(&tex, Point::new(0.0, 5.0), 128, 0.5, p, None, &mut rng);
    let mut pc = PhaseCorrelation::default();
    let me = pc.relative_motion(&a, &east).unwrap();
    let mn = pc.relative_motion(&a, &north).unwrap();
    assert!(
        me.delta.distance(Point::new(5.0, 0.0)) < 0.1,
        "{:?}",
        me.delta
    );
    assert!(
        mn.delta.distance(Point::new(0.0, 5.0)) < 0.1,
        "{:?}",
        mn.delta
    );
    // Different frame sizes: the second frame is larger but centred on its position.
    let big = render(&tex, Point::new(-3.0, 2.0), 160, 0.5, p, None, &mut rng);
    let mb = pc.relative_motion(&a, &big).unwrap();
    assert!(
        mb.delta.distance(Point::new(-3.0, 2.0)) < 0.1,
        "{:?}",
        mb.delta
    );
    // The camera need not be at the image centre (bounding-box rectification):
    // motion is measured between the camera points.
    let off_a = OffCentre {
        image: a,
        camera: Point::new(2.0, -1.0),
        side: 128,
        gsd: 0.5,
    };
    let off_b = OffCentre {
        image: east,
        camera: Point::new(-4.0, 3.0),
        side: 128,
        gsd: 0.5,
    };
    let mo = pc.relative_motion(&off_a, &off_b).unwrap();
    // Cameras at (0,0)+(2,−1) and (5,0)+(−4,3).
    assert!(
        mo.delta.distance(Point::new(-1.0, 4.0)) < 0.1,
        "{:?}",
        mo.delta
    );
}

/// A rectified frame whose camera point is `camera` metres from the image centre.
struct OffCentre {
    image: NorthUpImage,
    camera: Point,
    side: u32,
    gsd: f64,
}

impl RectifiedFrame for OffCentre {
    fn rectified(&self) -> &NorthUpImage {
        &self.image
    }
    fn camera_px(&self) -> [f64; 2] {
        let c = self.side as f64 / 2.0;
        [c + self.camera.x / self.gsd, c - self.camera.y / self.gsd]
    }
}

/// The photometry (one for both frames) and the first frame's position of a
/// long-step pair, drawn in that order.
fn long_step_pair(rng: &mut StdRng) -> (Photometry, Point) {
    let p = Photometry {
        gain: rng.random_range(0.8..1.2),
        offset: rng.random_range(-15.0..15.0),
        noise: 4.0,
    };
    let start = Point::new(
        rng.random_range(-300.0..300.0),
        rng.random_range(-300.0..300.0),
    );
    (p, start)
}

/// Steps beyond the coarse peak's limit (40 % of the frame side), confirmed by
/// the second pass on common ground: before, each was refused as too large,
/// and a step past half the canvas peaked at its alias (the step minus the
/// canvas, a reversed step). Frames 64 m wide, steps of 27–30 m (42–47 % of the
/// frame) in the four axis directions.
#[test]
fn measures_steps_beyond_the_coarse_limit_confirmed_on_common_ground() {
    let (side, gsd) = (256u32, 0.25);
    let tex = Texture::new(12);
    let mut rng = StdRng::seed_from_u64(12);
    let mut pc = PhaseCorrelation::default();
    let frame_m = side as f64 * gsd;
    let steps = 12;
    let mut worst = 0.0f64;
    for k in 0..steps {
        let along = rng.random_range(0.42..0.47) * frame_m;
        let across = rng.random_range(-0.05..0.05) * frame_m;
        let delta = match k % 4 {
            0 => Point::new(along, across),
            1 => Point::new(-along, across),
            2 => Point::new(across, along),
            _ => Point::new(across, -along),
        };
        let (p, start) = long_step_pair(&mut rng);
        let a = render(&tex, start, side, gsd, p, None, &mut rng);
        let b = render(&tex, start + delta, side, gsd, p, None, &mut rng);
        let m = pc
            .relative_motion(&a, &b)
            .unwrap_or_else(|e| panic!("step {delta:?}: {e}"));
        let e = m.delta.distance(delta);
        assert!(
            e < 0.25,
            "step {delta:?} measured {:?}: {e:.2} m off",
            m.delta
        );
        worst = worst.max(e);
    }
    println!("{steps} steps of 42–47 % of the frame: worst error {worst:.3} m");
}

/// Steps of 36–44 % of the frame over rows of fields 6 m apart, with
/// rectification masks of up to ±45° (a turn): the per-frame windows weaken the
/// true peak on the whole frames, and a copy of the rows nearer zero shift can
/// outscore it there; on the ground the frames share at each shift only the
/// true one holds. Measured against the correlation before the common-ground
/// choice (`candidates: 1`, every peak judged by its whole-frame PSR) on the
/// same pairs: 0 wrong and 3 refused of 24, against 6 wrong and 1 refused.
#[test]
fn confirms_long_steps_over_repeated_rows_on_common_ground() {
    let (side, gsd) = (256u32, 0.25);
    let frame_m = side as f64 * gsd;
    let pairs = 24;
    let mut tex = Texture::new(31);
    for w in &mut tex.waves {
        w.2 = w.2.map(|a| a * 0.5);
    }
    let f = std::f64::consts::TAU / 6.0;
    tex.waves.push(([f, 0.0], 0.0, [9.0, 7.0, 5.0]));
    let count = |pc: &mut PhaseCorrelation| {
        let mut rng = StdRng::seed_from_u64(31);
        let (mut wrong, mut refused) = (0usize, 0usize);
        for _ in 0..pairs {
            let sign = if rng.random() { 1.0 } else { -1.0 };
            let delta = Point::new(
                sign * rng.random_range(0.36..0.44) * frame_m,
                rng.random_range(-0.05..0.05) * frame_m,
            );
            let (p, start) = long_step_pair(&mut rng);
            let ra = Some(rng.random_range(-45.0..45.0));
            let rb = Some(rng.random_range(-45.0..45.0));
            let a = render(&tex, start, side, gsd, p, ra, &mut rng);
            let b = render(&tex, start + delta, side, gsd, p, rb, &mut rng);
            match pc.relative_motion(&a, &b) {
                Ok(m) if m.delta.distance(delta) > 1.0 => wrong += 1,
                Ok(_) => {}
                Err(_) => refused += 1,
            }
        }
        (wrong, refused)
    };
    let chosen = count(&mut PhaseCorrelation::default());
    let whole_frame = count(
        &mut PhaseCorrelation::new(PhaseCorrelationConfig {
            candidates: 1,
            min_confirmed_psr: None,
            ..Default::default()
        })
        .unwrap(),
    );
    println!(
        "{pairs} long steps over rows: wrong / refused {} / {} chosen on common ground, \
         {} / {} by the whole-frame peak",
        chosen.0, chosen.1, whole_frame.0, whole_frame.1
    );
    assert_eq!(chosen.0, 0, "wrong steps: {chosen:?}");
    assert!(chosen.1 <= 6, "refused: {chosen:?}");
    // The pairs provoke the failure the choice removes.
    assert!(whole_frame.0 >= 3, "{whole_frame:?}");
}

#[test]
fn refuses_featureless_mismatched_and_non_overlapping_pairs() {
    let mut rng = StdRng::seed_from_u64(4);
    let noise = Normal::new(128.0f64, 4.0).unwrap();
    let flat = |rng: &mut StdRng| NorthUpImage {
        rgb: RgbImage::from_fn(128, 128, |_, _| {
            let v = noise.sample(rng).clamp(0.0, 255.0) as u8;
            Rgb([v, v, v])
        }),
        gsd_m: 0.25,
        valid: None,
    };
    let (a, b) = (flat(&mut rng), flat(&mut rng));
    let mut pc = PhaseCorrelation::default();
    let err = pc.relative_motion(&a, &b).unwrap_err();
    // Two frames of independent noise: no peak strong enough to be a candidate.
    assert!(
        matches!(err, LocalAlignError::Ambiguous { weak: None, .. }),
        "{err:?}"
    );

    let tex = Texture::new(2);
    let p = Photometry {
        gain: 1.0,
        offset: 0.0,
        noise: 2.0,
    };
    let a = render(&tex, Point::new(0.0, 0.0), 128, 0.25, p, None, &mut rng);
    let mut coarse = render(&tex, Point::new(1.0, 0.0), 128, 0.25, p, None, &mut rng);
    coarse.gsd_m = 0.3;
    let err = pc.relative_motion(&a, &coarse).unwrap_err();
    assert!(matches!(err, LocalAlignError::GsdMismatch { .. }), "{err}");

    let mut bad_mask = render(&tex, Point::new(1.0, 0.0), 128, 0.25, p, None, &mut rng);
    bad_mask.valid = Some(GrayImage::new(64, 64));
    let err = pc.relative_motion(&a, &bad_mask).unwrap_err();
    assert!(err.to_string().contains("validity mask is 64×64"), "{err}");

    // 28 m apart on a 32 m frame: almost no common ground.
    let far = render(&tex, Point::new(28.0, 0.0), 128, 0.25, p, None, &mut rng);
    let err = pc.relative_motion(&a, &far);
    assert!(err.is_err(), "{err:?}");
}

/// Bilinear sample of an RGB image at continuous pixel coordinates.
fn bilinear(img: &RgbImage, x: f64, y: f64) -> [f64; 3] {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as u32, y0 as u32);
    let mut out = [0.0; 3];
    for (dx, dy, w) in [
        (0, 0, (1.0 - fx) * (1.0 - fy)),
        (1, 0, fx * (1.0 - fy)),
        (0, 1, (1.0 - fx) * fy),
        (1, 1, fx * fy),
    ] {
        let p = img.get_pixel(x0 + dx, y0 + dy);
        for c in 0..3 {
            out[c] += w * p[c] as f64;
        }
    }
    out
}

#[test]
#[cfg_attr(
    not(has_wildnav),
    ignore = "needs the WildNav tiles (../shared/data/wildnav-tiles)"
)]
fn recovers_known_shifts_on_real_basemap_crops() {
    let dir = crate::inputs::wildnav_dir();
    let tiles: Vec<_> = ["sat_map_01.png", "sat_map_05.png", "sat_map_12.png"]
        .iter()
        .map(|n| dir.join(n))
        .collect();
    assert!(
        tiles.iter().all(|p| p.exists()),
        "{}: tiles missing",
        dir.display()
    );
    // Drone-like frames: 256 px at twice the tile's pixel size (about 0.27 m/px),
    // cut by bilinear resampling so shifts can be sub-pixel.
    let (side, zoom) = (256u32, 2.0);
    let gsd = 0.137 * zoom;
    let mut rng = StdRng::seed_from_u64(21);
    let noise = Normal::new(0.0, 5.0).unwrap();
    let mut pc = PhaseCorrelation::default();
    let (mut errs, mut failures) = (Vec::new(), 0usize);
    for path in &tiles {
        let img = image::open(path).expect("tile PNG").to_rgb8();
        let (w, h) = (img.width() as f64, img.height() as f64);
        for _ in 0..8 {
            let margin = side as f64 * zoom * 0.75;
            let (cx, cy) = (
                rng.random_range(margin..w - margin),
                rng.random_range(margin..h - margin),
            );
            let d = [rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0)];
            let gain = rng.random_range(0.75..1.25);
            let crop = |cx: f64, cy: f64, gain: f64, rng: &mut StdRng| {
                let rgb = RgbImage::from_fn(side, side, |i, j| {
                    let x = cx + (i as f64 + 0.5 - side as f64 / 2.0) * zoom;
                    let y = cy + (j as f64 + 0.5 - side as f64 / 2.0) * zoom;
                    Rgb(bilinear(&img, x, y)
                        .map(|v| (gain * v + noise.sample(rng)).clamp(0.0, 255.0) as u8))
                });
                NorthUpImage {
                    rgb,
                    gsd_m: gsd,
                    valid: None,
                }
            };
            let a = crop(cx, cy, 1.0, &mut rng);
            let b = crop(cx + d[0], cy + d[1], gain, &mut rng);
            // Tile pixels: x east, y south; d[] is in tile pixels.
            let truth = Point::new(d[0] * gsd / zoom, -d[1] * gsd / zoom);
            match pc.relative_motion(&a, &b) {
                Ok(m) => errs.push(m.delta.distance(truth)),
                Err(e) => {
                    println!("wildnav pair refused: {e}");
                    failures += 1;
                }
            }
        }
    }
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    let max = errs.iter().copied().fold(0.0, f64::max);
    println!(
        "wildnav crops 256 px at {gsd:.3} m/px, shifts ≤ 50 tile px, gain ±25 %, noise σ 5: \
         RMS {rms:.3} m ({:.3} px), max {max:.3} m, refused {failures} of {}",
        rms / gsd,
        errs.len() + failures
    );
    assert!(
        failures * 4 <= errs.len() + failures,
        "too many refused pairs"
    );
    assert!(rms / gsd < 0.25, "RMS {} px", rms / gsd);
}

/// An image point with both what phase correlation needs (the rectified image)
/// and what Embed Match needs (window vectors).
struct ImageFrame {
    image: NorthUpImage,
    windows: embedmatch_core::mea::WindowSet,
}

impl RectifiedFrame for ImageFrame {
    fn rectified(&self) -> &NorthUpImage {
        &self.image
    }
}

#[test]
fn phase_correlation_is_the_odometry_of_the_embed_match_loop() {
    use embedmatch_core::align::{self, AlignConfig, AlignError, Fix, Method, Prior};
    use embedmatch_core::field::Grid;
    use embedmatch_core::mea::{square_layout, Mea};
    use embedmatch_online::slam::{EmbedMatchSlam, FlightReport, SlamConfig};
    use embedmatch_sim::{FrameNoise, FrameSynth, RandomField};

    let (gsd, side, spacing) = (0.25, 256u32, 12.0);
    let truth: Vec<Point> = (0..40)
        .map(|i| {
            let s = i as f64 * spacing;
            Point::new(60.0 + s * 0.95, 100.0 + 25.0 * (s / 90.0).sin())
        })
        .collect();
    let tex = Texture::new(31);
    let model = RandomField::new(32, 8.0, 31).unwrap();
    let grid = Grid::local(Point::new(0.0, 200.0), 4.0, 16.0, [51, 151], 32);
    let field = model.rasterize(grid).unwrap();
    let noise = FrameNoise {
        noise_deg: 45.0,
        dropout: 0.1,
        shift: 0.2,
    };
    let synth = FrameSynth::new(32, square_layout(64.0, 16.0, 4.0).unwrap(), noise, 31).unwrap();
    let config = AlignConfig::default();
    let matcher = |f: &ImageFrame, prior: Prior| -> Result<Fix, AlignError> {
        align::align(
            &Mea::new(&field, &f.windows),
            Method::Search,
            Some(prior),
            &config,
        )
    };
    let mut slam = EmbedMatchSlam::new(
        SlamConfig::new(truth[0], 1.0),
        PhaseCorrelation::default(),
        matcher,
    )
    .unwrap();
    let mut rng = StdRng::seed_from_u64(31);
    let mut sigmas = Vec::new();
    for &t in &truth {
        let photo = Photometry {
            gain: rng.random_range(0.8..1.2),
            offset: rng.random_range(-15.0..15.0),
            noise: 5.0,
        };
        let image = render(&tex, t, side, gsd, photo, None, &mut rng);
        let windows = synth
            .frame(
                |p, o: &mut [f32]| {
                    model.eval(p, o);
                    true
                },
                t,
                &mut rng,
            )
            .unwrap();
        let p = slam.push(ImageFrame { image, windows }).unwrap();
        assert!(p.odometry_lost.is_none(), "{:?}", p.odometry_lost);
        if let Some(m) = p.motion {
            sigmas.push(m.sigma_m);
        }
    }
    let report = FlightReport::new(&truth, slam.points(), 2.0).unwrap();
    let s = &report.summary;
    let max_sigma = sigmas.iter().copied().fold(0.0, f64::max);
    println!(
        "phase-correlation odometry over {:.0} m ({} frames at {spacing} m): alone max {:.3} m, \
         final {:.3} m (largest step σ {max_sigma:.3} m); with Embed Match max {:.3} m, accepted {}",
        s.distance_m, s.frames, s.vo_max_error_m, s.vo_final_error_m, s.em_max_error_m, s.accepted_fixes
    );
    assert!(s.distance_m > 450.0);
    assert!(s.vo_final_error_m < 0.5, "{}", s.vo_final_error_m);
    assert!(max_sigma < 0.1, "{max_sigma}");
    assert!(s.em_max_error_m < 1.0, "{}", s.em_max_error_m);
    assert_eq!(s.wrong_accepted_fixes, 0);
    assert!(
        s.accepted_fixes * 10 >= s.frames * 9,
        "{}",
        s.accepted_fixes
    );
}
