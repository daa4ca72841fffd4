//! A first-order low-pass filter, allocation-free (the regressor filters
//! of the adaptive laws).

/// A first-order low-pass y ← y + a(x − y), a = dt/(dt + 1/(2π f_c));
/// f_c = 0 passes the input through. It starts from its first input.
#[derive(Debug, Clone, Copy)]
pub struct LowPass {
    tau: f64,
    y: Option<f64>,
}

impl LowPass {
    /// A low-pass with corner frequency `corner_hz` (0: pass-through).
    pub fn new(corner_hz: f64) -> Self {
        let tau = if corner_hz > 0.0 {
            1.0 / (2.0 * std::f64::consts::PI * corner_hz)
        } else {
            0.0
        };
        Self { tau, y: None }
    }

    /// Filters one input `x` taken `dt` seconds after the previous one.
    pub fn update(&mut self, x: f64, dt: f64) -> f64 {
        if self.tau == 0.0 || !x.is_finite() {
            return x;
        }
        let y = match self.y {
            Some(y) => y + dt / (dt + self.tau) * (x - y),
            None => x,
        };
        self.y = Some(y);
        y
    }

    /// Forgets the state: the next input passes unfiltered.
    pub fn reset(&mut self) {
        self.y = None;
    }
}
