//! Geodetic positions and the local frame: latitude/longitude about a
//! home point ↔ north/east metres, with the projection PX4 uses for its
//! local position (`lib/geo`, `MapProjection`): the azimuthal equidistant
//! projection on a sphere of radius [`EARTH_RADIUS`]. Distances and
//! bearings from home are exact on that sphere; the error against the
//! WGS-84 ellipsoid is a few tenths of a per cent, the same as PX4's.

use serde::{Deserialize, Serialize};

use crate::l1_guidance::Ne;

/// Radius of the spherical Earth PX4's projection uses (m),
/// `CONSTANTS_RADIUS_OF_EARTH`.
pub const EARTH_RADIUS: f64 = 6_371_000.0;

/// A geodetic position: latitude and longitude in degrees (WGS-84),
/// altitude above mean sea level in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeoPoint {
    /// Latitude (deg, north positive), −90..90.
    pub lat: f64,
    /// Longitude (deg, east positive), −180..180.
    pub lon: f64,
    /// Altitude above mean sea level (m).
    pub alt_amsl: f64,
}

impl GeoPoint {
    /// Whether the latitude, longitude and altitude are finite and in range.
    pub fn is_valid(&self) -> bool {
        self.lat.is_finite()
            && self.lon.is_finite()
            && self.alt_amsl.is_finite()
            && self.lat.abs() <= 90.0
            && self.lon.abs() <= 180.0
    }
}

/// The projection about a reference point (home): geodetic ↔ local
/// north/east (m). Its sines and cosines are computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapProjection {
    lat0: f64,
    lon0: f64,
    sin_lat0: f64,
    cos_lat0: f64,
}

impl MapProjection {
    /// The projection about `lat0`, `lon0` (degrees).
    pub fn new(lat0: f64, lon0: f64) -> Self {
        let (lat0, lon0) = (lat0.to_radians(), lon0.to_radians());
        let (sin_lat0, cos_lat0) = lat0.sin_cos();
        Self {
            lat0,
            lon0,
            sin_lat0,
            cos_lat0,
        }
    }

    /// The reference latitude and longitude (degrees).
    pub fn reference(&self) -> (f64, f64) {
        (self.lat0.to_degrees(), self.lon0.to_degrees())
    }

    /// Latitude and longitude (degrees) → north and east of the reference
    /// (m). The point's distance from the reference is the great-circle
    /// distance, its bearing the initial great-circle course.
    pub fn project(&self, lat: f64, lon: f64) -> Ne {
        let (lat, lon) = (lat.to_radians(), lon.to_radians());
        let (sin_lat, cos_lat) = lat.sin_cos();
        let (sin_dlon, cos_dlon) = (lon - self.lon0).sin_cos();
        // cos of the angular distance c from the reference
        let cos_c = (self.sin_lat0 * sin_lat + self.cos_lat0 * cos_lat * cos_dlon).clamp(-1.0, 1.0);
        let c = cos_c.acos();
        // k = c / sin c, the azimuthal equidistant scale (1 at the reference)
        let k = if c.abs() < 1e-12 { 1.0 } else { c / c.sin() };
        Ne::new(
            k * (self.cos_lat0 * sin_lat - self.sin_lat0 * cos_lat * cos_dlon) * EARTH_RADIUS,
            k * cos_lat * sin_dlon * EARTH_RADIUS,
        )
    }

    /// North and east of the reference (m) → latitude and longitude
    /// (degrees); the inverse of [`MapProjection::project`].
    pub fn reproject(&self, p: Ne) -> (f64, f64) {
        let (x, y) = (p.n / EARTH_RADIUS, p.e / EARTH_RADIUS);
        let c = x.hypot(y);
        if c < 1e-15 {
            return self.reference();
        }
        let (sin_c, cos_c) = c.sin_cos();
        let lat = (cos_c * self.sin_lat0 + x * sin_c * self.cos_lat0 / c)
            .clamp(-1.0, 1.0)
            .asin();
        let lon =
            self.lon0 + (y * sin_c).atan2(c * self.cos_lat0 * cos_c - x * self.sin_lat0 * sin_c);
        // longitude back into −180..180
        let lon =
            (lon + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        (lat.to_degrees(), lon.to_degrees())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dms(d: f64, m: f64) -> f64 {
        d.signum() * (d.abs() + m / 60.0)
    }

    /// Ed Williams' Aviation Formulary, the worked example: from LAX
    /// (33°57'N 118°24'W) to JFK (40°38'N 73°47'W) the great-circle
    /// distance is 0.623585 rad (2144 nm) and the initial true course
    /// 66° (1.150035 rad). The azimuthal equidistant projection about LAX
    /// keeps both: distance = |(n, e)| / R, course = atan2(e, n).
    #[test]
    fn lax_to_jfk_matches_the_published_distance_and_course() {
        let lax = (dms(33.0, 57.0), -dms(118.0, 24.0));
        let jfk = (dms(40.0, 38.0), -dms(73.0, 47.0));
        let p = MapProjection::new(lax.0, lax.1).project(jfk.0, jfk.1);
        let d = p.n.hypot(p.e) / EARTH_RADIUS;
        assert!((d - 0.623585).abs() < 2e-6, "distance {d} rad");
        let nm = d * 180.0 * 60.0 / std::f64::consts::PI;
        assert!((nm - 2144.0).abs() < 0.5, "{nm} nm");
        let course = p.e.atan2(p.n);
        assert!((course - 1.150035).abs() < 2e-6, "course {course} rad");
    }

    /// One minute of latitude is one nautical mile on this sphere
    /// (1 852 m · 6 371 000 / 6 366 707: the sphere is a little larger
    /// than the one that defines the nautical mile), and east of the
    /// reference a degree of longitude shrinks by cos(lat).
    #[test]
    fn small_offsets_are_flat_earth_metres() {
        let home = MapProjection::new(47.397742, 8.545594); // PX4 SITL home
        let one_minute_north = home.project(47.397742 + 1.0 / 60.0, 8.545594);
        let expected = EARTH_RADIUS * (1.0f64 / 60.0).to_radians();
        assert!((one_minute_north.n - expected).abs() < 1e-6);
        assert!(one_minute_north.e.abs() < 1e-9);
        let east = home.project(47.397742, 8.545594 + 0.001);
        let flat = EARTH_RADIUS * 0.001f64.to_radians() * 47.397742f64.to_radians().cos();
        assert!((east.e - flat).abs() < 1e-4, "{} vs {flat}", east.e);
        // PX4's 1e-7° resolution is about a centimetre
        let step = home.project(47.397742 + 1e-7, 8.545594).n;
        assert!((step - 0.0111).abs() < 1e-4, "{step}");
    }

    #[test]
    fn reproject_inverts_project() {
        for (lat0, lon0) in [
            (47.397742, 8.545594),
            (-33.9, 151.2),
            (0.0, 179.99),
            (64.8, -147.7),
        ] {
            let m = MapProjection::new(lat0, lon0);
            for (n, e) in [
                (0.0, 0.0),
                (500.0, -80.0),
                (-12_000.0, 3_000.0),
                (0.01, 0.01),
            ] {
                let (lat, lon) = m.reproject(Ne::new(n, e));
                let back = m.project(lat, lon);
                assert!(
                    (back.n - n).abs() < 1e-6 && (back.e - e).abs() < 1e-6,
                    "({n}, {e}) about ({lat0}, {lon0}) → ({lat}, {lon}) → {back:?}"
                );
            }
        }
    }

    #[test]
    fn crossing_the_antimeridian_wraps_the_longitude() {
        let m = MapProjection::new(0.0, 179.999);
        let (_, lon) = m.reproject(Ne::new(0.0, 1_000.0));
        assert!(lon < -179.99, "{lon}");
        assert!((m.project(0.0, lon).e - 1_000.0).abs() < 1e-6);
    }
}
