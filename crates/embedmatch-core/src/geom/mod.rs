//! Points and rectangles in the map CRS (metres, x east, y north), and the
//! north-up raster with its windows that embedders read.

mod north_up;

pub use north_up::{NorthUpImage, WindowSpec};

use serde::{Deserialize, Serialize};
use std::ops::{Add, Div, Mul, Sub};

/// A point in metres in the projected, north-up map CRS (x east, y north).
///
/// It doubles as a plain 2-D vector (a difference, a direction) wherever one is
/// needed, such as the procedural scenes, whose metres run x east and y south.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
}

impl Point {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// The unit vector at `angle` radians from the x axis towards the y axis,
    /// `(cos, sin)`.
    pub fn from_angle(angle: f64) -> Self {
        Self::new(angle.cos(), angle.sin())
    }

    /// The angle from the x axis towards the y axis, radians in [−π, π]: the
    /// inverse of [`Point::from_angle`] for a non-zero vector.
    pub fn angle(self) -> f64 {
        self.y.atan2(self.x)
    }

    /// The vector a quarter turn from the x axis towards the y axis, `(−y, x)`:
    /// the left-hand normal on a map with y up, the right-hand one in a scene or
    /// image with y down.
    pub fn perp(self) -> Self {
        Self::new(-self.y, self.x)
    }

    /// The vector turned by `radians` from the x axis towards the y axis.
    pub fn rotated(self, radians: f64) -> Self {
        let (s, c) = radians.sin_cos();
        Self::new(c * self.x - s * self.y, s * self.x + c * self.y)
    }

    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }

    pub fn distance(self, other: Point) -> f64 {
        (self - other).norm()
    }

    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Point {
    type Output = Point;
    fn add(self, o: Point) -> Point {
        Point::new(self.x + o.x, self.y + o.y)
    }
}

impl Sub for Point {
    type Output = Point;
    fn sub(self, o: Point) -> Point {
        Point::new(self.x - o.x, self.y - o.y)
    }
}

impl Mul<f64> for Point {
    type Output = Point;
    fn mul(self, k: f64) -> Point {
        Point::new(self.x * k, self.y * k)
    }
}

/// Each coordinate divided by `k` (not multiplied by `1 / k`, which rounds
/// differently).
impl Div<f64> for Point {
    type Output = Point;
    fn div(self, k: f64) -> Point {
        Point::new(self.x / k, self.y / k)
    }
}

impl From<[f64; 2]> for Point {
    fn from([x, y]: [f64; 2]) -> Point {
        Point::new(x, y)
    }
}

impl From<Point> for [f64; 2] {
    fn from(p: Point) -> [f64; 2] {
        [p.x, p.y]
    }
}

/// An axis-aligned rectangle in map metres, bounds inclusive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Extent {
    pub min_x: f64,
    pub min_y: f64,
    pub max_x: f64,
    pub max_y: f64,
}

impl Extent {
    pub fn contains(&self, p: Point) -> bool {
        p.x >= self.min_x && p.x <= self.max_x && p.y >= self.min_y && p.y <= self.max_y
    }

    pub fn width(&self) -> f64 {
        self.max_x - self.min_x
    }

    pub fn height(&self) -> f64 {
        self.max_y - self.min_y
    }

    pub fn center(&self) -> Point {
        Point::new(
            0.5 * (self.min_x + self.max_x),
            0.5 * (self.min_y + self.max_y),
        )
    }

    /// Distance from `p` to the rectangle (0 inside).
    pub fn distance_to(&self, p: Point) -> f64 {
        let dx = (self.min_x - p.x).max(p.x - self.max_x).max(0.0);
        let dy = (self.min_y - p.y).max(p.y - self.max_y).max(0.0);
        dx.hypot(dy)
    }

    /// The rectangle shrunk by `margin` on every side (may become empty: min > max).
    pub fn shrunk(&self, margin: f64) -> Extent {
        Extent {
            min_x: self.min_x + margin,
            min_y: self.min_y + margin,
            max_x: self.max_x - margin,
            max_y: self.max_y - margin,
        }
    }

    pub fn is_empty(&self) -> bool {
        !(self.min_x <= self.max_x && self.min_y <= self.max_y)
    }
}

/// A map coordinate for a message: decimetres, or powers of ten for values no
/// map has (a prior in the wrong unit), which would otherwise print 300 digits.
pub fn coordinate_text(v: f64) -> String {
    if v.abs() < 1e9 {
        format!("{v:.1}")
    } else {
        format!("{v:.3e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_a_rectangle_is_zero_inside_and_euclidean_outside() {
        let e = Extent {
            min_x: 0.0,
            min_y: 0.0,
            max_x: 10.0,
            max_y: 5.0,
        };
        assert_eq!(e.distance_to(Point::new(3.0, 2.0)), 0.0);
        assert_eq!(e.distance_to(Point::new(-4.0, 2.0)), 4.0);
        assert_eq!(e.distance_to(Point::new(13.0, 9.0)), 5.0);
        assert_eq!(coordinate_text(430500.04), "430500.0");
        assert_eq!(coordinate_text(1e308), "1.000e308");
    }

    #[test]
    fn directions_angles_and_normals_agree() {
        let a = 0.7;
        let u = Point::from_angle(a);
        assert_eq!((u.x, u.y), (a.cos(), a.sin()));
        assert!((u.norm() - 1.0).abs() < 1e-15);
        assert!((u.angle() - a).abs() < 1e-15);
        let n = u.perp();
        assert_eq!(n.x * u.x + n.y * u.y, 0.0);
        assert!((n.angle() - (a + std::f64::consts::FRAC_PI_2)).abs() < 1e-14);
        let p = Point::new(3.0, -6.0);
        assert_eq!(p / 3.0, Point::new(1.0, -2.0));
        assert_eq!(<[f64; 2]>::from(p), [3.0, -6.0]);
        assert_eq!(Point::from([3.0, -6.0]), p);
    }
}
