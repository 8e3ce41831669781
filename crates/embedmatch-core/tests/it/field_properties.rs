//! Property tests of bilinear sampling and MEA.

use embedmatch_core::field::RandomField;
use embedmatch_core::field::{EmbeddingField, Grid, InMemoryField};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea, WindowSet};
use proptest::prelude::*;
use std::sync::OnceLock;

const D: usize = 32;

fn field() -> &'static InMemoryField {
    static F: OnceLock<InMemoryField> = OnceLock::new();
    F.get_or_init(|| {
        let grid = Grid::local(Point::new(1000.0, 2000.0), 4.0, 16.0, [40, 50], D);
        RandomField::new(D, 8.0, 42)
            .unwrap()
            .rasterize(grid)
            .unwrap()
    })
}

fn sample(p: Point) -> Vec<f32> {
    let mut v = vec![0.0; D];
    field().sample(p, &mut v).unwrap();
    v
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

proptest! {
    #[test]
    fn sampling_is_exact_at_nodes(r in 0usize..40, c in 0usize..50) {
        let f = field();
        let v = sample(f.grid().cell_center(r, c));
        prop_assert!(max_diff(&v, f.vector(r, c)) < 1e-6);
    }

    #[test]
    fn sampling_is_continuous_across_cell_edges(r in 1usize..39, c in 1usize..49, t in 0.0f64..1.0) {
        let f = field();
        let node = f.grid().cell_center(r, c);
        // Approach the vertical edge x = node.x from both sides at a random height.
        let y = node.y - 4.0 * t;
        let eps = 1e-6;
        let left = sample(Point::new(node.x - eps, y));
        let right = sample(Point::new(node.x + eps, y));
        prop_assert!(max_diff(&left, &right) < 1e-4);
        let above = sample(Point::new(node.x + 4.0 * t, node.y + eps));
        let below = sample(Point::new(node.x + 4.0 * t, node.y - eps));
        prop_assert!(max_diff(&above, &below) < 1e-4);
    }

    #[test]
    fn analytic_gradient_matches_finite_differences(x in 1010.0f64..1180.0, y in 1860.0f64..1990.0) {
        let f = field();
        let p = Point::new(x, y);
        // Stay away from cell edges, where the bilinear surface has kinks.
        let c = f.grid().to_cell(p);
        prop_assume!((c.col.fract() - 0.5).abs() < 0.45 && (c.row.fract() - 0.5).abs() < 0.45);
        let (mut v, mut dx, mut dy) = (vec![0.0; D], vec![0.0; D], vec![0.0; D]);
        f.sample_with_gradient(p, &mut v, &mut dx, &mut dy).unwrap();
        let h = 1e-3;
        for k in 0..D {
            let fx = (sample(p + Point::new(h, 0.0))[k] - sample(p - Point::new(h, 0.0))[k]) / (2.0 * h as f32);
            let fy = (sample(p + Point::new(0.0, h))[k] - sample(p - Point::new(0.0, h))[k]) / (2.0 * h as f32);
            prop_assert!((fx - dx[k]).abs() < 2e-3, "d/dx[{}]: {} vs {}", k, fx, dx[k]);
            prop_assert!((fy - dy[k]).abs() < 2e-3, "d/dy[{}]: {} vs {}", k, fy, dy[k]);
        }
    }

    #[test]
    fn mea_gradient_matches_finite_differences(x in 1050.0f64..1140.0, y in 1900.0f64..1950.0) {
        let f = field();
        let truth = Point::new(1100.3, 1921.7);
        let frame = frame_from_field(truth);
        let mea = Mea::new(f, &frame);
        let p = Point::new(x, y) + Point::new(0.013, 0.029);
        // The windows lie a whole number of cells from p, so all of them cross a
        // lattice line (a kink of the bilinear surface) together when p is within
        // the difference step of one: stay a little away from those lines.
        let c = f.grid().to_cell(p);
        let away = |t: f64| (t - t.round()).abs() > 0.01;
        prop_assume!(away(c.col) && away(c.row));
        let (s, g) = mea.score_with_gradient(p).unwrap();
        let h = 1e-3;
        let sx = (mea.score(p + Point::new(h, 0.0)).unwrap().score - mea.score(p - Point::new(h, 0.0)).unwrap().score) / (2.0 * h);
        let sy = (mea.score(p + Point::new(0.0, h)).unwrap().score - mea.score(p - Point::new(0.0, h)).unwrap().score) / (2.0 * h);
        prop_assert!((s.score - mea.score(p).unwrap().score).abs() < 1e-5);
        prop_assert!((sx - g.x).abs() < 2e-3 && (sy - g.y).abs() < 2e-3, "({}, {}) vs ({}, {})", sx, sy, g.x, g.y);
    }

    #[test]
    fn noise_free_mea_is_one_at_the_truth(x in 1040.0f64..1150.0, y in 1880.0f64..1960.0) {
        let truth = Point::new(x, y);
        let frame = frame_from_field(truth);
        let s = Mea::new(field(), &frame).score(truth).unwrap();
        prop_assert_eq!(s.valid_windows, 169);
        prop_assert!((s.score - 1.0).abs() < 1e-5, "{}", s.score);
    }
}

fn frame_from_field(truth: Point) -> WindowSet {
    let mut w = WindowSet::new(D);
    for off in square_layout(64.0, 16.0, 4.0).unwrap() {
        w.push(off, &sample(truth + off)).unwrap();
    }
    w
}

#[test]
fn mea_is_not_available_when_most_windows_are_off_the_field() {
    let f = field();
    let e = f.grid().extent();
    let inside = Point::new(e.min_x + 40.0, e.max_y - 40.0);
    let frame = frame_from_field(inside);
    let mea = Mea::new(f, &frame);
    assert!(mea.score(inside).is_some());
    // Frame centre on the west edge: 6 of 13 columns are off the map, 7/13 > 0.5.
    assert_eq!(
        mea.score(Point::new(e.min_x, inside.y))
            .unwrap()
            .valid_windows,
        7 * 13
    );
    // One column further west: under half the windows remain.
    assert!(mea.score(Point::new(e.min_x - 4.0, inside.y)).is_none());
    assert!(mea.score(Point::new(e.min_x - 500.0, inside.y)).is_none());
}
