//! A simulator for the true linear system of a linear or parametric model
//! (docs/estimator.md sections 1 and 8): x' = A x + B2 u + B1 w, y_j = C x(t_j) + v_j,
//! stepped by its exact zero-order-hold discretisation over the sample
//! period (the control held, w white with the given intensities, so that
//! its effect over a period is Gaussian with Van Loan's covariance), seeded
//! Gaussian measurement noise, and an input signal for excitation.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use super::discretize::zoh;
use super::model::Model;

/// The control applied to the plant, the same on every input channel.
#[derive(Clone, Debug, PartialEq)]
pub enum InputSignal {
    /// u = 0.
    Zero,
    /// u = amplitude from t = 0 on.
    Step {
        /// Level.
        amplitude: f64,
    },
    /// u = amplitude sin(2 pi frequency t).
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Hz.
        frequency: f64,
    },
    /// A sum of sines at [`MULTISINE_HZ`] with Schroeder phases (low crest
    /// factor), scaled so that its peak is about `amplitude`; each input
    /// channel gets the frequencies in a different order, so that channels
    /// are not collinear. The default: it excites a plant over two decades.
    MultiSine {
        /// Peak of the sum, about.
        amplitude: f64,
    },
}

/// Frequencies of the default multi-sine input, Hz.
pub const MULTISINE_HZ: [f64; 5] = [0.1, 0.23, 0.51, 1.1, 2.3];

impl Default for InputSignal {
    fn default() -> Self {
        InputSignal::MultiSine { amplitude: 1.0 }
    }
}

impl InputSignal {
    /// The control on input channel `channel` at time t.
    pub fn at(&self, channel: usize, t: f64) -> f64 {
        let tau = 2.0 * std::f64::consts::PI;
        match *self {
            InputSignal::Zero => 0.0,
            InputSignal::Step { amplitude } => amplitude,
            InputSignal::Sine {
                amplitude,
                frequency,
            } => amplitude * (tau * frequency * t).sin(),
            InputSignal::MultiSine { amplitude } => {
                let k = MULTISINE_HZ.len();
                let sum: f64 = (0..k)
                    .map(|i| {
                        let f = MULTISINE_HZ[(i + channel) % k];
                        // Schroeder phases: phi_i = -pi i (i + 1) / k.
                        let phase = -std::f64::consts::PI * (i * (i + 1)) as f64 / k as f64;
                        (tau * f * t + phase).sin()
                    })
                    .sum();
                // A Schroeder multi-sine of k unit sines peaks near sqrt(2 k).
                amplitude * sum / (2.0 * k as f64).sqrt()
            }
        }
    }
}

/// The true system and everything a run depends on; a run is reproducible from it.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearSimulationConfig {
    /// A of the true system (n x n).
    pub a: DMatrix<f64>,
    /// B2 (n x m).
    pub b2: DMatrix<f64>,
    /// B1 (n x r), where process noise enters.
    pub b1: DMatrix<f64>,
    /// C (p x n).
    pub c: DMatrix<f64>,
    /// True x(t0).
    pub x0: DVector<f64>,
    /// First sample time minus one period.
    pub t0: f64,
    /// Length of the run, s.
    pub duration: f64,
    /// Sample period, s.
    pub period: f64,
    /// Measurement-noise standard deviation per output (p).
    pub noise_sd: Vec<f64>,
    /// Process-noise intensity per column of B1 (r): w is white with
    /// E[w w'] = diag(sd^2) delta.
    pub process_noise_sd: Vec<f64>,
    /// The control.
    pub input: InputSignal,
    /// Seed of the noise generator.
    pub seed: u64,
}

/// One sample of a run: what the estimator gets (t, y, u) and the truth x.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantStep {
    /// Sample index j (from 1).
    pub index: u64,
    /// t_j = t0 + j T.
    pub t: f64,
    /// y_j = C x(t_j) + v_j.
    pub y: Vec<f64>,
    /// Control applied from t_j on.
    pub u: Vec<f64>,
    /// True state x(t_j).
    pub x: Vec<f64>,
}

/// The time of sample `index`: t0 + index T, computed as index / rate when
/// the rate 1/T is a whole number of hertz, so that 1999 samples at 100 Hz
/// are at 19.99 s, not 19.990000000000002.
pub fn sample_time(t0: f64, index: u64, period: f64) -> f64 {
    let rate = 1.0 / period;
    let whole = rate.round();
    let offset = if whole >= 1.0 && (rate - whole).abs() <= 1e-9 * rate {
        index as f64 / whole
    } else {
        index as f64 * period
    };
    t0 + offset
}

/// A running simulation of a linear system, one sample at a time.
#[derive(Clone, Debug)]
pub struct LinearSimulation {
    config: LinearSimulationConfig,
    phi: DMatrix<f64>,
    gamma: DMatrix<f64>,
    /// A square root of the process noise's covariance over one period.
    noise_root: DMatrix<f64>,
    rng: StdRng,
    x: DVector<f64>,
    u: DVector<f64>,
    index: u64,
}

impl LinearSimulation {
    /// A run at t0 with the input's value at t0 applied.
    pub fn new(config: LinearSimulationConfig) -> Self {
        let w = DMatrix::from_diagonal(&DVector::from_iterator(
            config.process_noise_sd.len(),
            config.process_noise_sd.iter().map(|s| s * s),
        ));
        let bwb = &config.b1 * w * config.b1.transpose();
        let d = zoh(&config.a, &config.b2, &bwb, config.period);
        let noise_root = psd_root(&d.qd);
        let m = config.b2.ncols();
        let u = DVector::from_fn(m, |i, _| config.input.at(i, config.t0));
        Self {
            rng: StdRng::seed_from_u64(config.seed),
            x: config.x0.clone(),
            phi: d.phi,
            gamma: d.gamma,
            noise_root,
            u,
            index: 0,
            config,
        }
    }

    /// The configuration of this run.
    pub fn config(&self) -> &LinearSimulationConfig {
        &self.config
    }

    /// Number of samples in the run.
    pub fn samples(&self) -> u64 {
        (self.config.duration / self.config.period + 1e-9).floor() as u64
    }

    /// Advances the plant by one period and samples it, or None at the end
    /// (or once the state is no longer finite: an unstable plant overflowed).
    pub fn step(&mut self) -> Option<PlantStep> {
        if self.index >= self.samples() || !self.x.iter().all(|v| v.is_finite()) {
            return None;
        }
        let n = self.x.len();
        let e = DVector::from_fn(n, |_, _| StandardNormal.sample(&mut self.rng));
        self.x = &self.phi * &self.x + &self.gamma * &self.u + &self.noise_root * e;
        if !self.x.iter().all(|v| v.is_finite()) {
            return None;
        }
        self.index += 1;
        let c = &self.config;
        let t = sample_time(c.t0, self.index, c.period);
        let clean = &c.c * &self.x;
        let y = (0..clean.len())
            .map(|i| {
                let v: f64 = StandardNormal.sample(&mut self.rng);
                clean[i] + c.noise_sd.get(i).copied().unwrap_or(0.0) * v
            })
            .collect();
        for i in 0..self.u.len() {
            self.u[i] = c.input.at(i, t);
        }
        Some(PlantStep {
            index: self.index,
            t,
            y,
            u: self.u.as_slice().to_vec(),
            x: self.x.as_slice().to_vec(),
        })
    }
}

impl Iterator for LinearSimulation {
    type Item = PlantStep;
    fn next(&mut self) -> Option<PlantStep> {
        self.step()
    }
}

/// What a user chooses of a simulation of a linear or parametric model;
/// everything else follows from the model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TruthOptions {
    /// The true parameter (a parametric model: required, within its grid).
    pub theta: Option<f64>,
    /// Length of the run, s.
    pub duration: f64,
    /// Sample period, s (default 0.01).
    pub period: Option<f64>,
    /// Measurement-noise standard deviations, one per output (default: the
    /// square roots of the diagonal of identification's V, else 0.01).
    pub noise_sd: Option<Vec<f64>>,
    /// Process-noise intensities, one per column of B1 (default: the square
    /// roots of the diagonal of identification's W, else 0).
    pub process_noise_sd: Option<Vec<f64>>,
    /// The control (default the multi-sine).
    pub input: Option<InputSignal>,
    /// True x(t0) (default the model's x0).
    pub initial_state: Option<Vec<f64>>,
    /// Seed of the noise generator.
    pub seed: u64,
}

/// Why a simulation cannot be made of a model; each names its field.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TruthError {
    /// The HTS is simulated by its own nonlinear simulator.
    #[error("model: the HTS has its own simulator (give mass, not theta)")]
    Hts,
    /// A parametric model needs its true parameter.
    #[error("theta: required for a parametric model (the true value of {name})")]
    MissingTheta {
        /// The parameter's name.
        name: String,
    },
    /// theta given for a linear model.
    #[error("theta: a linear model has no parameter")]
    UnexpectedTheta,
    /// theta outside the grid.
    #[error("theta: {theta} is outside the grid [{lo}, {hi}]")]
    ThetaOutOfRange {
        /// Given.
        theta: f64,
        /// theta_1.
        lo: f64,
        /// theta_N.
        hi: f64,
    },
    /// A list of the wrong length.
    #[error("{field}: needs {expected} entries (one per {what}), has {got}")]
    WrongLength {
        /// The field.
        field: &'static str,
        /// What each entry is for.
        what: &'static str,
        /// Needed.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// A number that must be finite (and non-negative, or positive).
    #[error("{field}: must be {what}, got {value}")]
    Bad {
        /// The field.
        field: &'static str,
        /// What it must be.
        what: &'static str,
        /// Given.
        value: f64,
    },
}

fn entries(
    field: &'static str,
    what: &'static str,
    v: Vec<f64>,
    n: usize,
    non_negative: bool,
) -> Result<Vec<f64>, TruthError> {
    if v.len() != n {
        return Err(TruthError::WrongLength {
            field,
            what,
            expected: n,
            got: v.len(),
        });
    }
    for x in &v {
        if !x.is_finite() || (non_negative && *x < 0.0) {
            let what = if non_negative {
                "finite and >= 0"
            } else {
                "finite"
            };
            return Err(TruthError::Bad {
                field,
                what,
                value: *x,
            });
        }
    }
    Ok(v)
}

/// sqrt of the diagonal of `m`.
fn root_diagonal(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, i)].max(0.0).sqrt()).collect()
}

impl LinearSimulationConfig {
    /// The true system of `model` at `opts.theta`, with the options' noise,
    /// input and initial state (or the defaults of [`TruthOptions`]).
    pub fn of_model(model: &Model, opts: TruthOptions) -> Result<Self, TruthError> {
        let (sys, a, b2, ident) = match model {
            Model::Hts(_) => return Err(TruthError::Hts),
            Model::Linear(l) => {
                if opts.theta.is_some() {
                    return Err(TruthError::UnexpectedTheta);
                }
                (l, l.a.clone(), l.b2.clone(), None)
            }
            Model::Parametric(p) => {
                let Some(theta) = opts.theta else {
                    let name = p.name.clone().unwrap_or_else(|| "the parameter".into());
                    return Err(TruthError::MissingTheta { name });
                };
                let (lo, hi) = p.range();
                if !(theta.is_finite() && (lo..=hi).contains(&theta)) {
                    return Err(TruthError::ThetaOutOfRange { theta, lo, hi });
                }
                let (a, b2) = p.system_at(theta);
                let ident = p
                    .identification
                    .as_ref()
                    .map(|i| (&i.measurement_noise, &i.process_noise));
                (&p.system, a, b2, ident)
            }
        };
        let (n, p, r) = (sys.states(), sys.outputs(), sys.b1.ncols());
        let noise_sd = match opts.noise_sd {
            Some(v) => entries("noise", "output", v, p, true)?,
            None => ident.map_or(vec![0.01; p], |(v, _)| root_diagonal(v)),
        };
        let process_noise_sd = match opts.process_noise_sd {
            Some(v) => entries("process_noise", "column of b1", v, r, true)?,
            None => ident.map_or(vec![0.0; r], |(_, w)| root_diagonal(w)),
        };
        let x0 = match opts.initial_state {
            Some(v) => DVector::from_vec(entries("initial_state", "state", v, n, false)?),
            None => sys.x0.clone(),
        };
        let period = opts.period.unwrap_or(0.01);
        if !(period.is_finite() && period > 0.0) {
            return Err(TruthError::Bad {
                field: "period",
                what: "a positive number of seconds",
                value: period,
            });
        }
        Ok(Self {
            a,
            b2,
            b1: sys.b1.clone(),
            c: sys.c.clone(),
            x0,
            t0: sys.t0,
            duration: opts.duration,
            period,
            noise_sd,
            process_noise_sd,
            input: opts.input.unwrap_or_default(),
            seed: opts.seed,
        })
    }
}

/// L with L L' = S for a symmetric positive semi-definite S (from its
/// eigen-decomposition, negative rounding clipped to 0).
fn psd_root(s: &DMatrix<f64>) -> DMatrix<f64> {
    let eig = s.clone().symmetric_eigen();
    let roots = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
    &eig.eigenvectors * DMatrix::from_diagonal(&roots)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_times_are_whole_multiples_of_the_period() {
        assert_eq!(sample_time(0.0, 1999, 0.01), 19.99);
        assert_eq!(sample_time(0.0, 3, 0.1), 0.3);
        assert_eq!(sample_time(1.0, 2, 0.02), 1.04);
        assert_eq!(sample_time(0.0, 3, 0.3), 3.0 * 0.3);
    }

    #[test]
    fn the_multisine_peaks_near_its_amplitude() {
        let u = InputSignal::MultiSine { amplitude: 2.0 };
        let peak = (0..100_000)
            .map(|k| u.at(0, k as f64 * 1e-3).abs())
            .fold(0.0, f64::max);
        assert!((1.0..=3.0).contains(&peak), "peak {peak}");
    }

    /// x' = a x + w, no input, noise-free measurement: the sampled state is
    /// e^{a T} times the previous one plus noise of variance
    /// q (e^{2 a T} - 1) / (2 a): checked on the sample variance of a long run.
    #[test]
    fn the_process_noise_has_van_loans_variance() {
        let (a, sd, period) = (-2.0, 0.5, 0.1);
        let sim = LinearSimulation::new(LinearSimulationConfig {
            a: DMatrix::from_element(1, 1, a),
            b2: DMatrix::zeros(1, 0),
            b1: DMatrix::from_element(1, 1, 1.0),
            c: DMatrix::from_element(1, 1, 1.0),
            x0: DVector::zeros(1),
            t0: 0.0,
            duration: 20_000.0,
            period,
            noise_sd: vec![0.0],
            process_noise_sd: vec![sd],
            input: InputSignal::Zero,
            seed: 3,
        });
        let phi = (a * period).exp();
        let qd = sd * sd * ((2.0 * a * period).exp() - 1.0) / (2.0 * a);
        let mut prev = 0.0;
        let (mut sum, mut count) = (0.0, 0.0);
        for s in sim {
            let e = s.x[0] - phi * prev;
            sum += e * e;
            count += 1.0;
            prev = s.x[0];
        }
        let var = sum / count;
        assert!((var / qd - 1.0).abs() < 0.03, "variance {var} vs {qd}");
    }
}
