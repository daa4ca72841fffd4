//! Wind: a steady NED component plus Dryden gusts in body axes, with the
//! discrete noise scaled so that the gust standard deviation equals σ
//! (white noise of two-sided PSD π, i.e. samples N(0, π/T_s) held over T_s).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::PlantError;
use crate::rng::Rng;

/// The wind-spec grammar, shown with every parse error.
pub const WIND_GRAMMAR: &str = "wind spec grammar: none | SPEED@FROM | SPEED@FROM,GUSTS | GUSTS
  SPEED  steady wind speed in m/s        FROM  direction it blows from, degrees (0 = north, 90 = east)
  GUSTS  light | moderate               Dryden, MIL-F-8785C low altitude: at 50 m sigma_u = sigma_v 1.06 / 2.12 m/s,
                                        sigma_w 0.7 / 1.4 m/s, L_u = L_v 200 m, L_w 50 m; below, L_w = h
  examples none   5@270   5@270,light   moderate";

/// Dryden gust parameters, given at [`REFERENCE_HEIGHT`]; below it they
/// follow MIL-F-8785C's low-altitude model (see [`Dryden::at_height`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Dryden {
    /// σ_u, σ_v, σ_w at the reference height (m/s).
    pub sigma: [f64; 3],
    /// L_u, L_v, L_w at the reference height (m).
    pub length: [f64; 3],
    /// Airspeed the filters are built for (m/s).
    pub airspeed: f64,
}

/// The height the light and moderate tables are given at (m).
pub const REFERENCE_HEIGHT: f64 = 50.0;

/// The lowest height the low-altitude model is evaluated at (m): 10 ft,
/// as the MIL-F-8785C model is used in practice (L_w = h → 0 otherwise).
pub const MIN_HEIGHT: f64 = 3.048;

/// MIL-F-8785C low altitude, h in feet (10..1000): L_u = L_v =
/// h/(0.177 + 0.000823 h)^1.2, L_w = h, σ_u/σ_w = 1/(0.177 + 0.000823 h)^0.4.
fn low_altitude(h_m: f64) -> (f64, f64, f64) {
    let h = (h_m.clamp(MIN_HEIGHT, 304.8)) / 0.3048;
    let k = 0.177 + 0.000823 * h;
    let l_uv = h / k.powf(1.2) * 0.3048;
    let l_w = h * 0.3048;
    let sigma_uv_over_w = 1.0 / k.powf(0.4);
    (l_uv, l_w, sigma_uv_over_w)
}

impl Dryden {
    /// σ and L at height `h` above the ground (m): the reference values
    /// scaled as MIL-F-8785C's low-altitude model scales them, exactly the
    /// tables at 50 m. σ_w is held (it depends on the wind at 20 ft only);
    /// L_w = h, and L_u = L_v, shrink toward the ground while σ_u = σ_v
    /// grow. Near the ground vertical gusts are short (the ground blocks
    /// them): a downdraft at touch-down lasts a fraction of a second, not
    /// seconds.
    pub fn at_height(&self, h: f64) -> ([f64; 3], [f64; 3]) {
        let (l_uv, l_w, s_uv) = low_altitude(h);
        let (l_uv0, l_w0, s_uv0) = low_altitude(REFERENCE_HEIGHT);
        let s = s_uv / s_uv0;
        (
            [self.sigma[0] * s, self.sigma[1] * s, self.sigma[2]],
            [
                self.length[0] * l_uv / l_uv0,
                self.length[1] * l_uv / l_uv0,
                self.length[2] * l_w / l_w0,
            ],
        )
    }

    /// Low altitude (50 m), light turbulence.
    pub fn light(airspeed: f64) -> Self {
        Self {
            sigma: [1.06, 1.06, 0.7],
            length: [200.0, 200.0, 50.0],
            airspeed,
        }
    }
    /// Low altitude (50 m), moderate turbulence.
    pub fn moderate(airspeed: f64) -> Self {
        Self {
            sigma: [2.12, 2.12, 1.4],
            length: [200.0, 200.0, 50.0],
            airspeed,
        }
    }
}

/// Wind configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct WindConfig {
    /// Steady wind (NED, m/s): the velocity of the air mass.
    pub steady_ned: [f64; 3],
    /// Gusts, if any.
    pub gusts: Option<Dryden>,
}

impl WindConfig {
    /// No wind.
    pub fn calm() -> Self {
        Self::default()
    }
}

impl FromStr for WindConfig {
    type Err = PlantError;
    fn from_str(spec: &str) -> Result<Self, PlantError> {
        let bad = |r: &str| PlantError::WindSpec {
            spec: spec.into(),
            reason: r.into(),
        };
        let s = spec.trim();
        if s == "none" || s.is_empty() {
            return Ok(Self::calm());
        }
        let mut cfg = Self::calm();
        for part in s.split(',') {
            let part = part.trim();
            match part {
                "light" => cfg.gusts = Some(Dryden::light(22.0)),
                "moderate" => cfg.gusts = Some(Dryden::moderate(22.0)),
                _ => {
                    let (v, from) = part.split_once('@').ok_or_else(|| {
                        bad(&format!("`{part}` is neither SPEED@FROM nor a gust level"))
                    })?;
                    let v: f64 = v
                        .parse()
                        .map_err(|_| bad(&format!("speed `{v}` is not a number")))?;
                    let from: f64 = from
                        .parse()
                        .map_err(|_| bad(&format!("direction `{from}` is not a number")))?;
                    if !(v.is_finite() && (0.0..=30.0).contains(&v)) {
                        return Err(bad("speed must be within 0..30 m/s"));
                    }
                    if !(from.is_finite() && (0.0..=360.0).contains(&from)) {
                        return Err(bad("direction must be within 0..360 degrees"));
                    }
                    // blowing FROM `from` means the air moves toward from + 180°
                    let to = (from + 180.0).to_radians();
                    cfg.steady_ned = [v * to.cos(), v * to.sin(), 0.0];
                }
            }
        }
        Ok(cfg)
    }
}

/// The wind in the `--wind` grammar ([`WIND_GRAMMAR`]): `none`,
/// `SPEED@FROM`, `SPEED@FROM,light|moderate`, `light` or `moderate`, which
/// parses back to the same wind (to 1e-6 m/s and degrees). Two things the
/// grammar cannot say are written out in words: gusts other than the light
/// and moderate tables (`dryden σ=…/…/… m/s L=…/…/… m`) and a vertical
/// steady component (`down …`).
impl fmt::Display for WindConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let num = |v: f64| {
            let r = (v * 1e6).round() / 1e6;
            // -0 reads as 0.
            format!("{}", r + 0.0)
        };
        let [n, e, d] = self.steady_ned;
        let speed = n.hypot(e);
        let mut parts: Vec<String> = Vec::new();
        if speed > 1e-9 {
            // The air moves toward (n, e): it blows from the opposite way.
            let from = (-e).atan2(-n).to_degrees().rem_euclid(360.0);
            let from = if num(from) == "360" { 0.0 } else { from };
            parts.push(format!("{}@{}", num(speed), num(from)));
        }
        if d != 0.0 {
            parts.push(format!("down {} m/s", num(d)));
        }
        if let Some(g) = self.gusts {
            let same = |t: Dryden| t.sigma == g.sigma && t.length == g.length;
            if same(Dryden::light(g.airspeed)) {
                parts.push("light".into());
            } else if same(Dryden::moderate(g.airspeed)) {
                parts.push("moderate".into());
            } else {
                let three = |v: [f64; 3]| v.map(num).join("/");
                parts.push(format!(
                    "dryden σ={} m/s L={} m",
                    three(g.sigma),
                    three(g.length)
                ));
            }
        }
        if parts.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&parts.join(","))
        }
    }
}

/// The gust filters' state.
#[derive(Debug, Clone)]
pub struct Wind {
    cfg: WindConfig,
    xu: f64,
    xv: [f64; 2],
    xw: [f64; 2],
    gust: [f64; 3],
    rng: Rng,
}

impl Wind {
    /// New wind state.
    pub fn new(cfg: WindConfig, rng: Rng) -> Self {
        Self {
            cfg,
            xu: 0.0,
            xv: [0.0; 2],
            xw: [0.0; 2],
            gust: [0.0; 3],
            rng,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &WindConfig {
        &self.cfg
    }

    /// Advances the gust filters by `dt` at height `h` above the ground (m).
    pub fn step(&mut self, dt: f64, h: f64) {
        let Some(d) = self.cfg.gusts else { return };
        let (sigma, length) = d.at_height(h);
        let scale = (std::f64::consts::PI / dt).sqrt();
        let v = d.airspeed;
        // u: σ√(2a/π)/(s + a), a = V/L_u
        let a = v / length[0];
        let n = self.rng.normal() * scale;
        let phi = (-a * dt).exp();
        self.xu = phi * self.xu + (1.0 - phi) / a * n;
        self.gust[0] = sigma[0] * (2.0 * a / std::f64::consts::PI).sqrt() * self.xu;
        // v, w: σ√(3a/π)(s + a/√3)/(s + a)²
        for (i, x) in [(1usize, &mut self.xv), (2usize, &mut self.xw)] {
            let a = v / length[i];
            let n = self.rng.normal() * scale;
            // x1' = x2, x2' = −a²x1 − 2a x2 + n (semi-implicit Euler)
            x[1] += (-a * a * x[0] - 2.0 * a * x[1] + n) * dt;
            x[0] += x[1] * dt;
            self.gust[i] = sigma[i]
                * (3.0 * a / std::f64::consts::PI).sqrt()
                * (a / 3f64.sqrt() * x[0] + x[1]);
        }
    }

    /// The current gust (body axes, m/s).
    pub fn gust_body(&self) -> [f64; 3] {
        self.gust
    }

    /// The steady wind (NED, m/s).
    pub fn steady_ned(&self) -> [f64; 3] {
        self.cfg.steady_ned
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_specs() {
        let w: WindConfig = "5@270".parse().expect("valid");
        // from the west: air moves east
        assert!(w.steady_ned[0].abs() < 1e-9 && (w.steady_ned[1] - 5.0).abs() < 1e-9);
        let w: WindConfig = "5@0,light".parse().expect("valid");
        assert!((w.steady_ned[0] + 5.0).abs() < 1e-9 && w.gusts.is_some());
        assert!(
            "moderate"
                .parse::<WindConfig>()
                .expect("valid")
                .gusts
                .is_some()
        );
        for bad in ["5", "x@3", "5@y", "100@0", "gale", "5@400", "5@-10"] {
            let e = bad.parse::<WindConfig>().expect_err(bad).to_string();
            assert!(e.contains("SPEED@FROM"), "{e}");
        }
    }

    /// The wind prints in the grammar it parses from, and back.
    #[test]
    fn displays_in_its_grammar() {
        for spec in [
            "none",
            "5@270",
            "5@0,light",
            "moderate",
            "12.5@45,moderate",
            "3@180",
        ] {
            let w: WindConfig = spec.parse().expect(spec);
            assert_eq!(w.to_string(), spec);
            let again: WindConfig = w.to_string().parse().expect(spec);
            assert_eq!(again.to_string(), spec);
        }
        assert_eq!(WindConfig::calm().to_string(), "none");
    }

    /// Gust standard deviation over a long run matches σ: the correct
    /// discrete noise scaling (mavsim's N(0,1) would give ~0.056σ at 10 ms).
    #[test]
    fn dryden_std_matches_sigma() {
        let d = Dryden::moderate(22.0);
        let mut w = Wind::new(
            WindConfig {
                steady_ned: [0.0; 3],
                gusts: Some(d),
            },
            Rng::new(42),
        );
        let dt = 0.01;
        let n = 600_000; // 6000 s: ~660 correlation times for u, ~2600 for w
        let mut s2 = [0.0; 3];
        let mut s1 = [0.0; 3];
        for _ in 0..n {
            w.step(dt, REFERENCE_HEIGHT);
            let g = w.gust_body();
            for i in 0..3 {
                s1[i] += g[i];
                s2[i] += g[i] * g[i];
            }
        }
        for i in 0..3 {
            let mean = s1[i] / n as f64;
            let std = (s2[i] / n as f64 - mean * mean).sqrt();
            assert!(
                (std / d.sigma[i] - 1.0).abs() < 0.12,
                "axis {i}: std {std} vs σ {}",
                d.sigma[i]
            );
        }
    }

    /// The low-altitude model: the tables hold at 50 m; near the ground
    /// σ_w is the same but L_w = h, so a vertical gust decorrelates within
    /// a fraction of a second (lag-0.5 s autocorrelation small), while at
    /// 50 m it lasts seconds.
    #[test]
    fn near_the_ground_vertical_gusts_are_short() {
        let d = Dryden::moderate(22.0);
        let (s50, l50) = d.at_height(REFERENCE_HEIGHT);
        assert!((s50[0] - 2.12).abs() < 1e-12 && (l50[2] - 50.0).abs() < 1e-9);
        let (s3, l3) = d.at_height(3.0);
        assert_eq!(s3[2], d.sigma[2]);
        assert!((l3[2] - MIN_HEIGHT).abs() < 1e-9 && l3[0] < l50[0] && s3[0] > s50[0]);
        let corr = |h: f64| {
            let mut w = Wind::new(
                WindConfig {
                    steady_ned: [0.0; 3],
                    gusts: Some(d),
                },
                Rng::new(7),
            );
            let dt = 0.01;
            let lag = 50;
            let g: Vec<f64> = (0..200_000)
                .map(|_| {
                    w.step(dt, h);
                    w.gust_body()[2]
                })
                .collect();
            let var: f64 = g.iter().map(|x| x * x).sum::<f64>() / g.len() as f64;
            let cov: f64 =
                g.windows(lag + 1).map(|p| p[0] * p[lag]).sum::<f64>() / (g.len() - lag) as f64;
            (cov / var, var.sqrt())
        };
        let (c3, std3) = corr(3.0);
        let (c50, _) = corr(REFERENCE_HEIGHT);
        assert!(
            c3 < 0.2 && c50 > 0.6,
            "lag-0.5 s correlation at 3 m {c3}, at 50 m {c50}"
        );
        assert!((std3 / d.sigma[2] - 1.0).abs() < 0.15, "σ_w at 3 m: {std3}");
    }
}
