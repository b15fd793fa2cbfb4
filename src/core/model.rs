//! Validated models (docs/estimator.md sections 1 and 5): what the estimators are
//! built from. The wire module parses JSON into these; everything here is
//! already checked (dimensions, definiteness, finiteness).

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

use super::hts::HtsPlant;
use super::parametric::ParametricModel;
use super::sve::Integrator;

/// The general linear uncertain system of docs/estimator.md section 1.
#[derive(Clone, Debug)]
pub struct LinearSystem {
    /// A (n x n).
    pub a: DMatrix<f64>,
    /// B1 (n x r).
    pub b1: DMatrix<f64>,
    /// B2 (n x m).
    pub b2: DMatrix<f64>,
    /// K (q x n).
    pub k: DMatrix<f64>,
    /// G (q x m).
    pub g: DMatrix<f64>,
    /// C (p x n).
    pub c: DMatrix<f64>,
    /// Q (r x r), positive definite.
    pub q: DMatrix<f64>,
    /// R (p x p), positive semi-definite.
    pub r: DMatrix<f64>,
    /// Kd (qd x n), optional discrete uncertainty output.
    pub kd: Option<DMatrix<f64>>,
    /// Gd (qd x m).
    pub gd: Option<DMatrix<f64>>,
    /// P0 = N^-1 (n x n), positive definite.
    pub p0: DMatrix<f64>,
    /// x0 (n).
    pub x0: DVector<f64>,
    /// d > 0.
    pub d: f64,
    /// Initial time.
    pub t0: f64,
    /// lambda >= 0, the forgetting rate of the discounted IQC, 1/s (section 7).
    pub forgetting: f64,
    /// Integrator settings.
    pub integrator: Integrator,
    /// The named sensors, whose outputs follow the default sensor's in C
    /// and R (empty: only the default sensor).
    pub sensors: Vec<Sensor>,
    /// The outlier gate's budget share S, if any.
    pub gate: Option<f64>,
}

/// A named sensor: its outputs are rows `offset..offset + len` of the
/// model's C (and R, V), the other sensors' being missing in its samples.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensor {
    /// What samples call it.
    pub name: String,
    /// Its first output.
    pub offset: usize,
    /// Its number of outputs.
    pub len: usize,
}

impl LinearSystem {
    /// B1 Q^-1 B1', the uncertainty-input weight of (8).
    pub fn input_weight(&self) -> DMatrix<f64> {
        let q_inv = self
            .q
            .clone()
            .cholesky()
            .map(|c| c.inverse())
            .unwrap_or_else(|| DMatrix::zeros(self.q.nrows(), self.q.ncols()));
        &self.b1 * q_inv * self.b1.transpose()
    }

    /// Number of states n.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }
    /// Number of controls m.
    pub fn controls(&self) -> usize {
        self.b2.ncols()
    }
    /// Number of measured outputs p (of every sensor).
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }

    /// The named sensor `name`.
    pub fn sensor(&self, name: &str) -> Option<&Sensor> {
        self.sensors.iter().find(|s| s.name == name)
    }

    /// The default sensor's outputs: those before the first named sensor's.
    pub fn default_outputs(&self) -> usize {
        self.sensors.first().map_or(self.outputs(), |s| s.offset)
    }
}

/// Settings of the MMAE and the interval rule for the HTS (docs/estimator.md sections 3, 4).
#[derive(Clone, Debug)]
pub struct IdentificationConfig {
    /// Mass grid of the filter bank, kg, increasing.
    pub masses: Vec<f64>,
    /// c of the interval mu +- c sigma.
    pub confidence: f64,
    /// Least half-width of the interval, kg.
    pub min_half_width: f64,
    /// W, the process-noise intensity on theta'' (1 x 1).
    pub process_noise: f64,
    /// V, the measurement-noise covariance (2 x 2).
    pub measurement_noise: Matrix2<f64>,
    /// Floor applied to each probability.
    pub probability_floor: f64,
    /// Prior probabilities of the masses (summing to 1); `None` = uniform.
    pub prior: Option<Vec<f64>>,
}

impl IdentificationConfig {
    /// Defaults of docs/estimator.md: 11 masses over the range, c = 3, h_min half
    /// the grid spacing, W = 3e-4, V = diag(0.002^2, 0.01^2), floor 1e-9.
    pub fn defaults_for(range: (f64, f64)) -> Self {
        let masses: Vec<f64> = (0..11)
            .map(|i| range.0 + (range.1 - range.0) * i as f64 / 10.0)
            .collect();
        Self {
            min_half_width: default_min_half_width(&masses),
            masses,
            confidence: 3.0,
            process_noise: 3e-4,
            measurement_noise: Matrix2::new(0.002 * 0.002, 0.0, 0.0, 0.01 * 0.01),
            probability_floor: 1e-9,
            prior: None,
        }
    }
}

/// Half the largest spacing of the grid (for a uniform grid, half the spacing).
pub fn default_min_half_width(masses: &[f64]) -> f64 {
    0.5 * masses.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max)
}

/// The HTS as an uncertain system (20)-(23), with optional identification.
#[derive(Clone, Debug)]
pub struct HtsModel {
    /// Plant constants.
    pub plant: HtsPlant,
    /// Admissible rider masses [M_lo, M_hi], kg.
    pub mass_range: (f64, f64),
    /// P0 = N^-1.
    pub p0: Matrix2<f64>,
    /// x0.
    pub x0: Vector2<f64>,
    /// d > 0.
    pub d: f64,
    /// Q (1 x 1), the weight of w.
    pub q: f64,
    /// R (2 x 2), the weight of v.
    pub r: Matrix2<f64>,
    /// Initial time.
    pub t0: f64,
    /// lambda >= 0, the forgetting rate of the discounted IQC, 1/s (section 7).
    pub forgetting: f64,
    /// MMAE identification, or constant bounds over the whole range.
    pub identification: Option<IdentificationConfig>,
    /// Integrator settings.
    pub integrator: Integrator,
    /// The outlier gate's budget share S, if any.
    pub gate: Option<f64>,
}

impl HtsModel {
    /// The paper's set-up: 50..100 kg, N = diag(0.2742, 0.0027), x0 = (0.3, 0),
    /// d = 1, Q = R = I, no identification.
    pub fn paper() -> Self {
        Self {
            plant: HtsPlant::default(),
            mass_range: (50.0, 100.0),
            p0: Matrix2::new(1.0 / 0.2742, 0.0, 0.0, 1.0 / 0.0027),
            x0: Vector2::new(0.3, 0.0),
            d: 1.0,
            q: 1.0,
            r: Matrix2::identity(),
            t0: 0.0,
            forgetting: 0.0,
            identification: None,
            integrator: Integrator::default(),
            gate: None,
        }
    }

    /// The paper's set-up with identification at its defaults.
    pub fn paper_with_identification() -> Self {
        let mut m = Self::paper();
        m.identification = Some(IdentificationConfig::defaults_for(m.mass_range));
        m
    }
}

/// A validated model of any kind. Built once per session, so the size
/// difference of the variants does not matter.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Model {
    /// The HTS preset.
    Hts(HtsModel),
    /// A general linear uncertain system.
    Linear(LinearSystem),
    /// A linear system whose A and B2 depend on one unknown parameter (section 8).
    Parametric(ParametricModel),
}

impl Model {
    /// Number of states n.
    pub fn states(&self) -> usize {
        match self {
            Model::Hts(_) => 2,
            Model::Linear(l) => l.states(),
            Model::Parametric(p) => p.system.states(),
        }
    }
    /// Number of controls m.
    pub fn controls(&self) -> usize {
        match self {
            Model::Hts(_) => 1,
            Model::Linear(l) => l.controls(),
            Model::Parametric(p) => p.system.controls(),
        }
    }
    /// Number of measured outputs p.
    pub fn outputs(&self) -> usize {
        match self {
            Model::Hts(_) => 2,
            Model::Linear(l) => l.outputs(),
            Model::Parametric(p) => p.system.outputs(),
        }
    }
    /// The outlier gate's budget share S, if any.
    pub fn gate(&self) -> Option<f64> {
        match self {
            Model::Hts(h) => h.gate,
            Model::Linear(l) => l.gate,
            Model::Parametric(p) => p.system.gate,
        }
    }

    /// The system's named sensors (the HTS has only its default pair).
    pub fn sensors(&self) -> &[Sensor] {
        match self {
            Model::Hts(_) => &[],
            Model::Linear(l) => &l.sensors,
            Model::Parametric(p) => &p.system.sensors,
        }
    }

    /// The forgetting rate lambda of the discounted IQC (section 7).
    pub fn forgetting(&self) -> f64 {
        match self {
            Model::Hts(h) => h.forgetting,
            Model::Linear(l) => l.forgetting,
            Model::Parametric(p) => p.system.forgetting,
        }
    }
}
