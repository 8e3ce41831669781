//! What the scenes look like, measured: the two domains differ in colour but share
//! structure; shadows fall away from each domain's sun; 16 m windows are mostly
//! textured, with some hard uniform ones; cars move between domains.

use embedmatch_core::geom::Point;
use embedmatch_sim::scene::layout::BuildingKind;
use embedmatch_sim::scene::{Domain, Scene, SceneSpec};
use image::RgbImage;

const GSD: f64 = 0.5;
const SIDE_M: f64 = 1000.0;

fn luma(img: &RgbImage) -> Vec<f64> {
    img.pixels()
        .map(|p| 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]))
        .collect()
}

fn scene(seed: u64) -> Scene {
    Scene::generate(SceneSpec::square(SIDE_M, GSD, seed)).unwrap()
}

#[test]
fn domains_differ_in_colour_but_share_structure() {
    let s = scene(21);
    let tl = s.spec().top_left + Point::new(200.0, -200.0);
    let n = 600;
    let su = s.render_window(Domain::Summer, tl, GSD, n, n).unwrap();
    let au = s.render_window(Domain::Autumn, tl, GSD, n, n).unwrap();
    let mad: f64 = su
        .as_raw()
        .iter()
        .zip(au.as_raw())
        .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
        .sum::<f64>()
        / su.as_raw().len() as f64;
    // Structure: correlation of luminance gradients (edges of roads, fields, roofs).
    let grad = |l: &[f64]| -> Vec<f64> {
        let w = n as usize;
        let mut g = vec![0.0; w * w];
        for y in 1..w - 1 {
            for x in 1..w - 1 {
                let gx = l[y * w + x + 1] - l[y * w + x - 1];
                let gy = l[(y + 1) * w + x] - l[(y - 1) * w + x];
                g[y * w + x] = gx.hypot(gy);
            }
        }
        g
    };
    // Blur the gradients over 8 px so that edges that moved by a shadow still meet.
    let blur = |g: &[f64]| -> Vec<f64> {
        let w = n as usize;
        let b = 8;
        (0..w / b)
            .flat_map(|by| (0..w / b).map(move |bx| (bx, by)))
            .map(|(bx, by)| {
                let mut s = 0.0;
                for y in by * b..(by + 1) * b {
                    for x in bx * b..(bx + 1) * b {
                        s += g[y * w + x];
                    }
                }
                s
            })
            .collect()
    };
    let ga = blur(&grad(&luma(&su)));
    let gb = blur(&grad(&luma(&au)));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (ma, mb) = (mean(&ga), mean(&gb));
    let cov: f64 = ga.iter().zip(&gb).map(|(a, b)| (a - ma) * (b - mb)).sum();
    let va: f64 = ga.iter().map(|a| (a - ma).powi(2)).sum();
    let vb: f64 = gb.iter().map(|b| (b - mb).powi(2)).sum();
    let corr = cov / (va * vb).sqrt();
    println!("summer/autumn mean abs diff {mad:.1} levels, edge-density correlation {corr:.3}");
    assert!(mad > 12.0, "domains look too alike: {mad:.1}");
    assert!(corr > 0.4, "domains share too little structure: {corr:.3}");
}

#[test]
fn shadows_fall_away_from_each_domains_sun() {
    let s = scene(5);
    let houses: Vec<_> = s
        .layout()
        .buildings
        .iter()
        .filter(|b| matches!(b.kind, BuildingKind::House | BuildingKind::Barn))
        .collect();
    assert!(houses.len() >= 10, "{} houses", houses.len());
    for domain in Domain::ALL {
        let sun = domain.sun();
        let probe = |b: &&embedmatch_sim::scene::layout::Building, side: f64| {
            // A point just outside the footprint, towards (+1) or away from (−1) the sun.
            let reach = b.shape.hl.max(b.shape.hw) + 1.0;
            let p = [
                b.shape.c[0] + side * sun.toward[0] * reach,
                b.shape.c[1] + side * sun.toward[1] * reach,
            ];
            let tl = s.spec().top_left + Point::new(p[0] - 0.25, -(p[1] - 0.25));
            let img = s.render_window(domain, tl, 0.5, 1, 1).unwrap();
            luma(&img)[0]
        };
        let (mut dark, mut lit) = (0.0, 0.0);
        for b in &houses {
            dark += probe(b, -1.0);
            lit += probe(b, 1.0);
        }
        let ratio = dark / lit;
        println!(
            "{}: shadow side / sun side luminance {ratio:.2}",
            domain.name()
        );
        assert!(
            ratio < 0.8,
            "{}: no shadows on the far side ({ratio:.2})",
            domain.name()
        );
    }
}

#[test]
fn windows_are_mostly_textured_with_some_uniform_ones() {
    let s = scene(2);
    let n = 1600u32; // 800 m at 0.5 m/px
    let img = s
        .render_window(
            Domain::Summer,
            s.spec().top_left + Point::new(100.0, -100.0),
            GSD,
            n,
            n,
        )
        .unwrap();
    let l = luma(&img);
    let win = (16.0 / GSD) as usize;
    let w = n as usize;
    let mut stds = Vec::new();
    for wy in (0..w - win).step_by(win) {
        for wx in (0..w - win).step_by(win) {
            let (mut s1, mut s2) = (0.0, 0.0);
            for y in wy..wy + win {
                for x in wx..wx + win {
                    let v = l[y * w + x];
                    s1 += v;
                    s2 += v * v;
                }
            }
            let k = (win * win) as f64;
            stds.push((s2 / k - (s1 / k).powi(2)).max(0.0).sqrt());
        }
    }
    let textured = stds.iter().filter(|&&s| s > 5.0).count() as f64 / stds.len() as f64;
    let uniform = stds.iter().filter(|&&s| s < 3.0).count() as f64 / stds.len() as f64;
    println!(
        "16 m windows: {:.0} % textured (σ > 5), {:.1} % uniform (σ < 3)",
        textured * 100.0,
        uniform * 100.0
    );
    assert!(
        textured > 0.6,
        "only {:.0} % of windows are textured",
        textured * 100.0
    );
    assert!(uniform > 0.005, "no hard uniform areas");
}

#[test]
fn traffic_moves_between_domains_and_parked_cars_mostly_stay() {
    let s = scene(8);
    let cars = &s.layout().cars;
    let only = |bits: u8| cars.iter().filter(|c| c.domains == bits).count();
    println!(
        "cars: {} summer only, {} autumn only, {} in both",
        only(0b01),
        only(0b10),
        only(0b11)
    );
    assert!(
        only(0b01) >= 5 && only(0b10) >= 5,
        "traffic must differ between domains"
    );
    assert!(only(0b11) >= 1, "some parked cars stay");
}
