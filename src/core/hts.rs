//! The Human Transport System (docs/estimator.md section 5): the nonlinear plant
//! (17)-(18) and its linearisation (19), alpha(M2) and beta(M2).

/// Physical constants of the HTS (the paper gives none; these are the defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HtsPlant {
    /// Mass of the vehicle, kg.
    pub m1: f64,
    /// Height of the rider's centre of mass, m.
    pub l2: f64,
    /// Rider's moment of inertia, kg m^2.
    pub i2: f64,
    /// Gravity, m/s^2.
    pub g: f64,
}

impl Default for HtsPlant {
    fn default() -> Self {
        Self {
            m1: 80.0,
            l2: 0.9,
            i2: 10.0,
            g: 9.81,
        }
    }
}

impl HtsPlant {
    /// m(M2, theta) of (18).
    pub fn m(&self, m2: f64, theta: f64) -> f64 {
        let lc = m2 * self.l2 * theta.cos();
        lc - (m2 + self.m1) * (m2 * self.l2 * self.l2 + self.i2) / lc
    }

    /// m0 = m(M2, 0), the denominator of the linearisation (19).
    pub fn m0(&self, m2: f64) -> f64 {
        self.m(m2, 0.0)
    }

    /// alpha(M2) = -(M2 + M1) g / m0, the destabilising term of (19), 1/s^2.
    pub fn alpha(&self, m2: f64) -> f64 {
        -(m2 + self.m1) * self.g / self.m0(m2)
    }

    /// beta(M2) = 1 / m0, the input gain of (19), 1/(kg m).
    pub fn beta(&self, m2: f64) -> f64 {
        1.0 / self.m0(m2)
    }

    /// theta'' of the nonlinear plant (17) for rider mass `m2` and force `u`.
    pub fn acceleration(&self, m2: f64, theta: f64, theta_dot: f64, u: f64) -> f64 {
        (u - (m2 + self.m1) * self.g * theta.tan()
            + m2 * self.l2 * theta.sin() * theta_dot * theta_dot)
            / self.m(m2, theta)
    }

    /// One classical RK4 step of the nonlinear plant with u held constant.
    pub fn rk4_step(&self, m2: f64, x: [f64; 2], u: f64, h: f64) -> [f64; 2] {
        let f = |s: [f64; 2]| [s[1], self.acceleration(m2, s[0], s[1], u)];
        let k1 = f(x);
        let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
        let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
        let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]]);
        [
            x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        ]
    }
}

/// alpha and beta tabulated over the admissible mass range, so that their
/// extremes over any sub-interval are found exactly for monotone functions
/// (endpoints) and to the table's resolution otherwise.
#[derive(Clone, Debug)]
pub struct ParameterTable {
    plant: HtsPlant,
    lo: f64,
    hi: f64,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    alpha_monotone: bool,
    beta_monotone: bool,
}

/// Extremes of alpha and beta over an interval of masses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extremes {
    /// (min, max) of alpha.
    pub alpha: (f64, f64),
    /// (min, max) of beta.
    pub beta: (f64, f64),
}

impl ParameterTable {
    /// Points of the table over the admissible range.
    pub const POINTS: usize = 1025;

    /// Tabulates alpha and beta over [lo, hi].
    pub fn new(plant: HtsPlant, lo: f64, hi: f64) -> Self {
        let n = Self::POINTS;
        let mass = |i: usize| lo + (hi - lo) * i as f64 / (n - 1) as f64;
        let alpha: Vec<f64> = (0..n).map(|i| plant.alpha(mass(i))).collect();
        let beta: Vec<f64> = (0..n).map(|i| plant.beta(mass(i))).collect();
        let monotone =
            |v: &[f64]| v.windows(2).all(|w| w[1] >= w[0]) || v.windows(2).all(|w| w[1] <= w[0]);
        Self {
            plant,
            lo,
            hi,
            alpha_monotone: monotone(&alpha),
            beta_monotone: monotone(&beta),
            alpha,
            beta,
        }
    }

    /// The plant the table was made for.
    pub fn plant(&self) -> &HtsPlant {
        &self.plant
    }

    /// min and max of alpha and beta over [a, b] (within the admissible range).
    pub fn extremes(&self, a: f64, b: f64) -> Extremes {
        let ends = |f: fn(&HtsPlant, f64) -> f64| {
            let fa = f(&self.plant, a);
            let fb = f(&self.plant, b);
            (fa.min(fb), fa.max(fb))
        };
        let mut alpha = ends(HtsPlant::alpha);
        let mut beta = ends(HtsPlant::beta);
        if !(self.alpha_monotone && self.beta_monotone) {
            let n = Self::POINTS - 1;
            let span = self.hi - self.lo;
            let first = (((a - self.lo) / span * n as f64).ceil().max(0.0)) as usize;
            let last = (((b - self.lo) / span * n as f64).floor().min(n as f64)) as usize;
            for i in first..=last.min(n) {
                if !self.alpha_monotone {
                    alpha = (alpha.0.min(self.alpha[i]), alpha.1.max(self.alpha[i]));
                }
                if !self.beta_monotone {
                    beta = (beta.0.min(self.beta[i]), beta.1.max(self.beta[i]));
                }
            }
        }
        Extremes { alpha, beta }
    }
}
