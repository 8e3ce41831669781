//! Small planar shapes in scene metres (x east, y south).

/// An oriented rectangle: centre, unit long axis, half length and half width.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    pub c: [f64; 2],
    /// Unit vector of the long axis (the short axis is its left perpendicular).
    pub u: [f64; 2],
    pub hl: f64,
    pub hw: f64,
}

impl Obb {
    pub fn new(c: [f64; 2], angle: f64, hl: f64, hw: f64) -> Self {
        Self {
            c,
            u: [angle.cos(), angle.sin()],
            hl,
            hw,
        }
    }

    /// Coordinates of `p` along the long axis and the short axis.
    #[inline]
    pub fn local(&self, p: [f64; 2]) -> [f64; 2] {
        let d = [p[0] - self.c[0], p[1] - self.c[1]];
        [
            d[0] * self.u[0] + d[1] * self.u[1],
            -d[0] * self.u[1] + d[1] * self.u[0],
        ]
    }

    /// Signed distance from `p` to the rectangle's boundary (negative inside).
    #[inline]
    pub fn sdf(&self, p: [f64; 2]) -> f64 {
        let l = self.local(p);
        let q = [l[0].abs() - self.hl, l[1].abs() - self.hw];
        let outside = q[0].max(0.0).hypot(q[1].max(0.0));
        outside + q[0].max(q[1]).min(0.0)
    }

    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (u, v) = (self.u, [-self.u[1], self.u[0]]);
        let at = |a: f64, b: f64| {
            [
                self.c[0] + a * u[0] + b * v[0],
                self.c[1] + a * u[1] + b * v[1],
            ]
        };
        [
            at(-self.hl, -self.hw),
            at(self.hl, -self.hw),
            at(self.hl, self.hw),
            at(-self.hl, self.hw),
        ]
    }

    /// Axis-aligned bounding box `(min, max)`.
    pub fn bbox(&self) -> ([f64; 2], [f64; 2]) {
        let cs = self.corners();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for c in cs {
            for k in 0..2 {
                lo[k] = lo[k].min(c[k]);
                hi[k] = hi[k].max(c[k]);
            }
        }
        (lo, hi)
    }

    /// Whether the two rectangles, each grown by `margin`, overlap (separating axes).
    pub fn overlaps(&self, other: &Obb, margin: f64) -> bool {
        let axes = [
            self.u,
            [-self.u[1], self.u[0]],
            other.u,
            [-other.u[1], other.u[0]],
        ];
        let proj = |o: &Obb, ax: [f64; 2]| {
            let c = o.c[0] * ax[0] + o.c[1] * ax[1];
            let r = o.hl * (o.u[0] * ax[0] + o.u[1] * ax[1]).abs()
                + o.hw * (-o.u[1] * ax[0] + o.u[0] * ax[1]).abs();
            (c, r)
        };
        axes.iter().all(|&ax| {
            let (ca, ra) = proj(self, ax);
            let (cb, rb) = proj(other, ax);
            (ca - cb).abs() < ra + rb + 2.0 * margin
        })
    }
}

/// Distance from `p` to segment `ab`, and the parameter t ∈ [0, 1] of the closest point.
#[inline]
pub fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64) {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1]];
    (d[0].hypot(d[1]), t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sdf_and_overlap() {
        let r = Obb::new([10.0, 10.0], std::f64::consts::FRAC_PI_4, 5.0, 2.0);
        assert!((r.sdf([10.0, 10.0]) + 2.0).abs() < 1e-12);
        let far = Obb::new([30.0, 10.0], 0.0, 3.0, 3.0);
        assert!(!r.overlaps(&far, 0.0));
        let near = Obb::new([13.0, 13.0], 0.0, 1.0, 1.0);
        assert!(r.overlaps(&near, 0.0));
        assert_eq!(
            segment_distance([1.0, 1.0], [0.0, 0.0], [2.0, 0.0]),
            (1.0, 0.5)
        );
    }
}
