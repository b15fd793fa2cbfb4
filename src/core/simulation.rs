//! The HTS simulator (docs/estimator.md section 5): the nonlinear plant (17)-(18)
//! integrated by RK4 well below the sample period, a sampled state-feedback
//! controller with zero-order hold, seeded measurement noise and optional
//! sinusoidal output disturbance and reference.

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use super::hts::HtsPlant;
use super::linear_simulation::sample_time;

/// a sin(2 pi f t).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sinusoid {
    /// Amplitude a.
    pub amplitude: f64,
    /// Frequency f, Hz.
    pub frequency: f64,
}

impl Sinusoid {
    /// Value at time t.
    pub fn at(&self, t: f64) -> f64 {
        if self.amplitude == 0.0 {
            0.0
        } else {
            self.amplitude * (2.0 * std::f64::consts::PI * self.frequency * t).sin()
        }
    }
}

/// Everything a simulation run depends on; a run is reproducible from it.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulationConfig {
    /// Plant constants.
    pub plant: HtsPlant,
    /// True rider mass M2, kg.
    pub mass: f64,
    /// Length of the run, s.
    pub duration: f64,
    /// Sample period T, s.
    pub period: f64,
    /// RK4 steps of the plant per sample period.
    pub substeps: u32,
    /// True x(0) = (theta, theta_dot). Upright by default: from 0.3 rad the
    /// plant's nonlinearity (tan, cos in (17)-(18)) biases the MMAE towards a
    /// heavier rider for several seconds.
    pub initial_state: [f64; 2],
    /// Kfb of u = -Kfb (y - r).
    pub gain: [f64; 2],
    /// Reference on theta.
    pub reference: Sinusoid,
    /// Measurement-noise standard deviations (theta, theta_dot).
    pub noise_sd: [f64; 2],
    /// Output disturbance per output.
    pub disturbance: [Sinusoid; 2],
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        Self {
            plant: HtsPlant::default(),
            mass: 75.0,
            duration: 20.0,
            period: 0.01,
            substeps: 20,
            initial_state: [0.0, 0.0],
            gain: [-3000.0, -600.0],
            reference: Sinusoid {
                amplitude: 0.03,
                frequency: 0.3,
            },
            noise_sd: [0.002, 0.01],
            disturbance: [Sinusoid::default(); 2],
            seed: 1,
        }
    }
}

impl SimulationConfig {
    /// MMAE measurement-noise covariance matched to this run:
    /// V = diag(sd_i^2 + a_i^2 / 2) (docs/estimator.md section 5).
    pub fn matched_measurement_noise(&self) -> [f64; 2] {
        [0, 1].map(|i| {
            self.noise_sd[i] * self.noise_sd[i]
                + 0.5 * self.disturbance[i].amplitude * self.disturbance[i].amplitude
        })
    }

    /// Number of samples in the run.
    pub fn samples(&self) -> u64 {
        (self.duration / self.period + 1e-9).floor() as u64
    }
}

/// One sample of a run: what the estimator gets (t, y, u) and the truth x.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulationStep {
    /// Sample index j (from 1).
    pub index: u64,
    /// t_j = j T (see [`sample_time`]).
    pub t: f64,
    /// Measurement y_j = x(t_j) + v_j + disturbance.
    pub y: [f64; 2],
    /// Control applied from t_j on.
    pub u: f64,
    /// True state x(t_j).
    pub x: [f64; 2],
}

/// A running simulation, stepped one sample at a time.
#[derive(Clone, Debug)]
pub struct Simulation {
    config: SimulationConfig,
    rng: StdRng,
    x: [f64; 2],
    u: f64,
    index: u64,
    fallen: bool,
}

/// |theta| beyond which the vehicle has fallen and the run stops.
pub const FALLEN_ANGLE: f64 = 1.4;

impl Simulation {
    /// A run at t = 0 with u = 0.
    pub fn new(config: SimulationConfig) -> Self {
        Self {
            rng: StdRng::seed_from_u64(config.seed),
            x: config.initial_state,
            u: 0.0,
            index: 0,
            fallen: false,
            config,
        }
    }

    /// The configuration of this run.
    pub fn config(&self) -> &SimulationConfig {
        &self.config
    }

    /// True when the plant left the admissible region and the run stopped.
    pub fn fallen(&self) -> bool {
        self.fallen
    }

    /// Advances the plant by one period and samples it, or None at the end.
    pub fn step(&mut self) -> Option<SimulationStep> {
        let c = &self.config;
        if self.fallen || self.index >= c.samples() {
            return None;
        }
        let h = c.period / c.substeps as f64;
        for _ in 0..c.substeps {
            self.x = c.plant.rk4_step(c.mass, self.x, self.u, h);
        }
        if !(self.x[0].abs() < FALLEN_ANGLE && self.x[1].is_finite()) {
            self.fallen = true;
            return None;
        }
        self.index += 1;
        let t = sample_time(0.0, self.index, c.period);
        let mut y = [0.0; 2];
        for (i, yi) in y.iter_mut().enumerate() {
            let v: f64 = StandardNormal.sample(&mut self.rng);
            *yi = self.x[i] + c.noise_sd[i] * v + c.disturbance[i].at(t);
        }
        let r = c.reference.at(t);
        self.u = -(c.gain[0] * (y[0] - r) + c.gain[1] * y[1]);
        Some(SimulationStep {
            index: self.index,
            t,
            y,
            u: self.u,
            x: self.x,
        })
    }
}

impl Iterator for Simulation {
    type Item = SimulationStep;
    fn next(&mut self) -> Option<SimulationStep> {
        self.step()
    }
}
