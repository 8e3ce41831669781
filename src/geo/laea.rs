//! Lambert azimuthal equal-area on the ellipsoid (oblique aspect), for EPSG:3035.
//!
//! proj4rs (like PROJ before 9.6) inverts the authalic latitude with a truncated
//! series that is off by up to a few millimetres at the edges of Europe; here the
//! inverse solves q(φ) = q exactly by Newton iteration (Snyder, "Map Projections — A
//! Working Manual", eqs. 3-12, 24-1…24-30), so round trips are exact to nanometres.

/// Parameters of one oblique ellipsoidal LAEA projection, precomputed.
#[derive(Clone, Debug)]
pub(crate) struct Laea {
    e: f64,
    e2: f64,
    lon0: f64,
    x0: f64,
    y0: f64,
    qp: f64,
    rq: f64,
    d: f64,
    sin_b1: f64,
    cos_b1: f64,
}

const NEWTON_MAX_STEPS: usize = 20;
const NEWTON_TOLERANCE_RAD: f64 = 1e-15;

impl Laea {
    /// Origin (lat0, lon0) in degrees, false easting/northing in metres, GRS80-like
    /// ellipsoid given by semi-major axis and inverse flattening.
    pub(crate) fn new(lat0: f64, lon0: f64, x0: f64, y0: f64, a: f64, inv_f: f64) -> Self {
        let f = 1.0 / inv_f;
        let e2 = f * (2.0 - f);
        let e = e2.sqrt();
        let q = |phi: f64| q_of(phi, e, e2);
        let qp = q(std::f64::consts::FRAC_PI_2);
        let rq = a * (qp / 2.0).sqrt();
        let phi1 = lat0.to_radians();
        let beta1 = (q(phi1) / qp).asin();
        let m1 = phi1.cos() / (1.0 - e2 * phi1.sin().powi(2)).sqrt();
        let d = a * m1 / (rq * beta1.cos());
        Self {
            e,
            e2,
            lon0: lon0.to_radians(),
            x0,
            y0,
            qp,
            rq,
            d,
            sin_b1: beta1.sin(),
            cos_b1: beta1.cos(),
        }
    }

    /// (lon, lat) in degrees → (x, y) in metres.
    pub(crate) fn forward(&self, lon: f64, lat: f64) -> Option<(f64, f64)> {
        let phi = lat.to_radians();
        let dl = lon.to_radians() - self.lon0;
        let beta = (q_of(phi, self.e, self.e2) / self.qp)
            .clamp(-1.0, 1.0)
            .asin();
        let (sb, cb) = beta.sin_cos();
        let denom = 1.0 + self.sin_b1 * sb + self.cos_b1 * cb * dl.cos();
        if denom <= 0.0 {
            return None; // the antipode of the origin
        }
        let b = self.rq * (2.0 / denom).sqrt();
        let x = b * self.d * cb * dl.sin();
        let y = (b / self.d) * (self.cos_b1 * sb - self.sin_b1 * cb * dl.cos());
        Some((x + self.x0, y + self.y0))
    }

    /// (x, y) in metres → (lon, lat) in degrees.
    pub(crate) fn inverse(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (x, y) = (x - self.x0, y - self.y0);
        let rho = ((x / self.d).powi(2) + (self.d * y).powi(2)).sqrt();
        if rho < 1e-12 {
            return Some((self.lon0.to_degrees(), self.origin_lat()));
        }
        let s = rho / (2.0 * self.rq);
        if s > 1.0 {
            return None;
        }
        let ce = 2.0 * s.asin();
        let (sce, cce) = ce.sin_cos();
        let q = self.qp * (cce * self.sin_b1 + self.d * y * sce * self.cos_b1 / rho);
        let lam = self.lon0
            + (x * sce)
                .atan2(self.d * rho * self.cos_b1 * cce - self.d * self.d * y * self.sin_b1 * sce);
        let phi = self.phi_of_q(q)?;
        Some((lam.to_degrees(), phi.to_degrees()))
    }

    fn origin_lat(&self) -> f64 {
        self.phi_of_q(self.qp * self.sin_b1)
            .map_or(0.0, f64::to_degrees)
    }

    /// Solves q(φ) = q for φ (Snyder eq. 3-16).
    fn phi_of_q(&self, q: f64) -> Option<f64> {
        let (e, e2) = (self.e, self.e2);
        if (q.abs() - self.qp).abs() < 1e-14 {
            return Some(std::f64::consts::FRAC_PI_2.copysign(q));
        }
        let mut phi = (q / 2.0).clamp(-1.0, 1.0).asin();
        for _ in 0..NEWTON_MAX_STEPS {
            let (s, c) = phi.sin_cos();
            let w = 1.0 - e2 * s * s;
            let step = w * w / (2.0 * c)
                * (q / (1.0 - e2) - s / w + ((1.0 - e * s) / (1.0 + e * s)).ln() / (2.0 * e));
            phi += step;
            if step.abs() < NEWTON_TOLERANCE_RAD {
                return Some(phi);
            }
        }
        phi.is_finite().then_some(phi)
    }
}

/// Snyder eq. 3-12.
fn q_of(phi: f64, e: f64, e2: f64) -> f64 {
    let s = phi.sin();
    (1.0 - e2) * (s / (1.0 - e2 * s * s) - ((1.0 - e * s) / (1.0 + e * s)).ln() / (2.0 * e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origin_maps_to_false_origin_and_back() {
        let p = Laea::new(52.0, 10.0, 4321000.0, 3210000.0, 6378137.0, 298.257222101);
        let (x, y) = p.forward(10.0, 52.0).unwrap();
        assert!((x - 4321000.0).abs() < 1e-6 && (y - 3210000.0).abs() < 1e-6);
        let (lon, lat) = p.inverse(x, y).unwrap();
        assert!((lon - 10.0).abs() < 1e-12 && (lat - 52.0).abs() < 1e-12);
    }
}
