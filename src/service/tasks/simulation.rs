//! Simulator sessions: the request, its validation, and the task that drives
//! the plant at real time times `speed` into the session: the HTS's
//! nonlinear [`Simulation`] for an HTS model, the true linear system
//! ([`LinearSimulation`]) of a linear or parametric one.

use std::sync::Arc;
use std::time::Duration;

use serde::Deserialize;
use serde_json::value::RawValue;
use serde_json::{Value, json};
use tracing::Instrument;

use crate::core::Model;
use crate::core::linear_simulation::{
    LinearSimulation, LinearSimulationConfig, PlantStep, TruthOptions,
};
use crate::core::simulation::{FALLEN_ANGLE, Simulation, SimulationConfig, Sinusoid};
use crate::service::app::{App, CreateError, Durability};
use crate::service::config::Config;
use crate::service::session::{Batch, Session, SessionInit, SessionLimits};
use crate::wire::batch::Shape;
use crate::wire::model::ModelInputError;
use crate::wire::model::{HtsSpec, IdentificationSpec};
use crate::wire::session::{Kind, Status};
use crate::wire::simulation::InputSpec;
use crate::wire::{Control, ModelSpec, Sample};

/// Longest simulated run, s.
pub const MAX_DURATION: f64 = 86_400.0;
/// Smallest non-zero speed factor.
pub const MIN_SPEED: f64 = 0.01;
/// Largest speed factor.
pub const MAX_SPEED: f64 = 10_000.0;
/// Shortest sample period of a simulated linear or parametric plant, s.
pub const MIN_PERIOD: f64 = 1e-3;
/// Samples between yields to the runtime at speed 0.
const YIELD_EVERY: u64 = 32;
/// The forgetting rate, 1/s, of a simulation whose model does not set one
/// (docs/estimator.md section 7): the demo's white noise spends about 0.01 of
/// the budget d = 1 per second, so the discounted budget settles near
/// 0.9 and the run stays realizable for as long as it runs (one simulated
/// hour measured: d + rho >= 0.89, the truth at most 0.0064 of the way to
/// the set's edge; `tests/estimator/long_run.rs`).
pub const DEFAULT_FORGETTING: f64 = 0.1;
/// The smallest MMAE measurement-noise variance of the default HTS model
/// (a noise-free output would make V singular).
const MIN_MATCHED_VARIANCE: f64 = 1e-10;

/// A sinusoidal disturbance on the measured angle.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceRequest {
    /// rad.
    pub amplitude: f64,
    /// Hz.
    pub frequency: f64,
}

/// The body of `POST /v1/simulations`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationRequest {
    /// True rider mass, kg (an HTS model: required).
    #[serde(default)]
    pub mass: Option<f64>,
    /// The true parameter (a parametric model: required).
    #[serde(default)]
    pub theta: Option<f64>,
    /// Length of the run, s (default 20).
    #[serde(default)]
    pub duration: Option<f64>,
    /// Simulated seconds per wall-clock second; 0 = as fast as possible (default 1).
    #[serde(default)]
    pub speed: Option<f64>,
    /// Noise seed (default 1).
    #[serde(default)]
    pub seed: Option<u64>,
    /// The estimator's model (any kind); default: the paper's HTS. Kept as
    /// its text, for [`crate::wire::model::parse_model`].
    #[serde(default)]
    pub model: Option<Box<RawValue>>,
    /// Measurement-noise standard deviations, one per output.
    #[serde(default)]
    pub noise: Option<Vec<f64>>,
    /// Process-noise intensities, one per column of b1 (linear and parametric).
    #[serde(default)]
    pub process_noise: Option<Vec<f64>>,
    /// The control (linear and parametric; default the multi-sine).
    #[serde(default)]
    pub input: Option<InputSpec>,
    /// Sample period, s (linear and parametric; default 0.01).
    #[serde(default)]
    pub period: Option<f64>,
    /// Disturbance on theta (HTS).
    #[serde(default)]
    pub disturbance: Option<DisturbanceRequest>,
    /// Online identification (default true); only without `model`.
    #[serde(default)]
    pub identification: Option<bool>,
    /// True initial state, one entry per state.
    #[serde(default)]
    pub initial_state: Option<Vec<f64>>,
    /// Free text.
    #[serde(default)]
    pub label: Option<String>,
    /// The estimator's per-sample diagnostics on (default off).
    #[serde(default)]
    pub diagnostics: bool,
}

/// The plant a simulation runs.
#[derive(Clone, Debug)]
pub enum PlantConfig {
    /// The HTS's nonlinear plant under state feedback.
    Hts(SimulationConfig),
    /// The true linear system of a linear or parametric model.
    Linear(LinearSimulationConfig),
}

/// A validated simulation request.
pub struct SimulationPlan {
    /// The session to create.
    pub init: SessionInit,
    /// The run.
    pub plant: PlantConfig,
    /// Speed factor (0: as fast as possible).
    pub speed: f64,
}

/// Why a simulation was not started.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    /// A field of the request is out of its range or does not apply.
    #[error("{0}")]
    Request(String),
    /// The model does not parse or validate.
    #[error(transparent)]
    Model(#[from] ModelInputError),
    /// Its session could not be created.
    #[error(transparent)]
    Create(#[from] CreateError),
}

fn check(field: &str, v: f64, ok: bool, what: &str) -> Result<f64, SimulationError> {
    if v.is_finite() && ok {
        Ok(v)
    } else {
        Err(SimulationError::Request(format!(
            "{field}: must be {what}, got {v}"
        )))
    }
}

fn invalid_model(e: crate::wire::ModelError) -> SimulationError {
    SimulationError::Model(ModelInputError::Invalid(e))
}

/// Creates a simulator session for `req` and starts its run; `durability`:
/// in the store when the server has one, or in memory only (the demo).
pub fn start(
    app: &App,
    req: SimulationRequest,
    durability: Durability,
) -> Result<(Arc<Session>, String), SimulationError> {
    let plan = req.plan(&app.config)?;
    let (session, token) = app.create(plan.init, durability)?;
    tokio::spawn(drive(app.clone(), session.clone(), plan.plant, plan.speed));
    Ok((session, token))
}

/// The `kind` of a model given as JSON, if it has one.
fn kind_of(raw: &RawValue) -> Option<String> {
    let v: Value = serde_json::from_str(raw.get()).ok()?;
    v.get("kind")?.as_str().map(str::to_string)
}

/// The model's own forgetting rate, or [`DEFAULT_FORGETTING`] where it sets none.
fn with_default_forgetting(mut spec: ModelSpec) -> ModelSpec {
    let f = match &mut spec {
        ModelSpec::Hts(h) => &mut h.forgetting,
        ModelSpec::Linear(l) => &mut l.forgetting,
        ModelSpec::Parametric(p) => &mut p.forgetting,
    };
    f.get_or_insert(DEFAULT_FORGETTING);
    spec
}

impl SimulationRequest {
    /// The paper's HTS with identification matched to the run's noise, or
    /// without, and the default forgetting rate.
    fn default_model(&self, config: &SimulationConfig) -> ModelSpec {
        let mut h = HtsSpec::default();
        if self.identification.unwrap_or(true) {
            let v = config
                .matched_measurement_noise()
                .map(|v| v.max(MIN_MATCHED_VARIANCE));
            h.identification = Some(IdentificationSpec {
                measurement_noise: Some(vec![vec![v[0], 0.0], vec![0.0, v[1]]]),
                ..IdentificationSpec::default()
            });
        }
        ModelSpec::Hts(h)
    }

    /// Checks every field and builds the session and the run.
    pub fn plan(self, config: &Config) -> Result<SimulationPlan, SimulationError> {
        let duration = self.duration.unwrap_or(20.0);
        check(
            "duration",
            duration,
            duration > 0.0 && duration <= MAX_DURATION,
            "in (0, 86400] s",
        )?;
        let speed = self.speed.unwrap_or(1.0);
        check(
            "speed",
            speed,
            speed == 0.0 || (MIN_SPEED..=MAX_SPEED).contains(&speed),
            "0 or in [0.01, 10000]",
        )?;
        let is_hts = match &self.model {
            None => true,
            Some(raw) => kind_of(raw).as_deref() == Some("hts"),
        };
        let (spec, plant) = if is_hts {
            self.hts_plan(duration)?
        } else {
            self.linear_plan(duration)?
        };
        let spec = with_default_forgetting(spec);
        let model = spec.validate().map_err(invalid_model)?;
        if let (PlantConfig::Hts(config), Model::Hts(h)) = (&plant, &model) {
            let m0 = h.plant.m0(config.mass);
            check(
                "mass",
                config.mass,
                config.mass > 0.0 && m0.is_finite() && m0 < 0.0,
                "a positive mass the plant can carry (m0(M2) < 0)",
            )?;
        }
        let mut simulation = describe(&plant, speed);
        if let (Some(theta), Value::Object(o)) = (self.theta, &mut simulation) {
            o.insert("theta".into(), json!(theta));
        }
        if let (Some(input), Value::Object(o)) = (&self.input, &mut simulation) {
            o.insert("input".into(), json!(input));
        }
        let mut plant = plant;
        if let (PlantConfig::Hts(config), Model::Hts(h)) = (&mut plant, &model) {
            config.plant = h.plant;
        }
        Ok(SimulationPlan {
            init: SessionInit {
                kind: Kind::Simulation,
                label: self.label,
                spec,
                model,
                simulation: Some(simulation),
                limits: SessionLimits::of(config),
                state: None,
                diagnostics: self.diagnostics,
                reorder_window: 0.0,
                epoch: None,
            },
            plant,
            speed,
        })
    }

    /// An HTS run: the nonlinear plant at `mass` under the default controller.
    fn hts_plan(&self, duration: f64) -> Result<(ModelSpec, PlantConfig), SimulationError> {
        let refuse = |field: &str| {
            Err(SimulationError::Request(format!(
                "{field}: only for a linear or parametric model"
            )))
        };
        if self.theta.is_some() {
            return Err(SimulationError::Request(
                "theta: an HTS simulation takes the rider's mass, not theta".into(),
            ));
        }
        for (field, given) in [
            ("process_noise", self.process_noise.is_some()),
            ("input", self.input.is_some()),
            ("period", self.period.is_some()),
        ] {
            if given {
                return refuse(field);
            }
        }
        let Some(mass) = self.mass else {
            return Err(SimulationError::Request(
                "mass: required for an HTS simulation (the true rider mass, kg)".into(),
            ));
        };
        let mut config = SimulationConfig {
            mass,
            duration,
            seed: self.seed.unwrap_or(1),
            ..SimulationConfig::default()
        };
        if let Some(noise) = &self.noise {
            let [a, b] = noise[..] else {
                return Err(SimulationError::Request(format!(
                    "noise: the HTS has 2 outputs, got {} entries",
                    noise.len()
                )));
            };
            check("noise", a, a >= 0.0, "finite and >= 0")?;
            check("noise", b, b >= 0.0, "finite and >= 0")?;
            config.noise_sd = [a, b];
        }
        if let Some(d) = &self.disturbance {
            check(
                "disturbance.amplitude",
                d.amplitude,
                d.amplitude >= 0.0,
                ">= 0",
            )?;
            check(
                "disturbance.frequency",
                d.frequency,
                d.frequency >= 0.0,
                ">= 0",
            )?;
            config.disturbance[0] = Sinusoid {
                amplitude: d.amplitude,
                frequency: d.frequency,
            };
        }
        if let Some(x) = &self.initial_state {
            let [th, rate] = x[..] else {
                return Err(SimulationError::Request(format!(
                    "initial_state: the HTS has 2 states, got {} entries",
                    x.len()
                )));
            };
            check(
                "initial_state",
                th,
                th.abs() < FALLEN_ANGLE,
                "an angle below 1.4 rad in magnitude",
            )?;
            check("initial_state", rate, true, "finite")?;
            config.initial_state = [th, rate];
        }
        let spec = match &self.model {
            Some(v) => {
                if self.identification.is_some() {
                    return Err(SimulationError::Request(
                        "identification: give it in the model, not beside it".into(),
                    ));
                }
                crate::wire::model::parse_model(v.get())?.0
            }
            None => self.default_model(&config),
        };
        Ok((spec, PlantConfig::Hts(config)))
    }

    /// A linear or parametric run: the true linear system (at theta).
    fn linear_plan(&self, duration: f64) -> Result<(ModelSpec, PlantConfig), SimulationError> {
        for (field, given) in [
            ("mass", self.mass.is_some()),
            ("disturbance", self.disturbance.is_some()),
            ("identification", self.identification.is_some()),
        ] {
            if given {
                return Err(SimulationError::Request(format!(
                    "{field}: only for an HTS simulation"
                )));
            }
        }
        let null = RawValue::NULL;
        let (spec, model) =
            crate::wire::model::parse_model(self.model.as_deref().unwrap_or(null).get())?;
        let input = match &self.input {
            Some(i) => Some(i.signal().map_err(SimulationError::Request)?),
            None => None,
        };
        if let Some(period) = self.period {
            check("period", period, period >= MIN_PERIOD, "at least 0.001 s")?;
        }
        let config = LinearSimulationConfig::of_model(
            &model,
            TruthOptions {
                theta: self.theta,
                duration,
                period: self.period,
                noise_sd: self.noise.clone(),
                process_noise_sd: self.process_noise.clone(),
                input,
                initial_state: self.initial_state.clone(),
                seed: self.seed.unwrap_or(1),
            },
        )
        .map_err(|e| SimulationError::Request(e.to_string()))?;
        Ok((spec, PlantConfig::Linear(config)))
    }
}

/// What `GET /v1/sessions/{id}` shows of the run under `simulation`.
fn describe(plant: &PlantConfig, speed: f64) -> Value {
    match plant {
        PlantConfig::Hts(config) => json!({
            "mass": config.mass,
            "duration": config.duration,
            "speed": speed,
            "seed": config.seed,
            "noise": config.noise_sd,
            "disturbance": {
                "amplitude": config.disturbance[0].amplitude,
                "frequency": config.disturbance[0].frequency,
            },
            "initial_state": config.initial_state,
            "period": config.period,
            "samples": config.samples(),
        }),
        PlantConfig::Linear(c) => {
            let samples = (c.duration / c.period + 1e-9).floor() as u64;
            json!({
                "duration": c.duration,
                "speed": speed,
                "seed": c.seed,
                "noise": c.noise_sd,
                "process_noise": c.process_noise_sd,
                "initial_state": c.x0.as_slice(),
                "period": c.period,
                "samples": samples,
            })
        }
    }
}

/// A running plant of either kind, one sample at a time.
enum Plant {
    Hts(Box<Simulation>),
    Linear(Box<LinearSimulation>),
}

impl Plant {
    fn new(config: PlantConfig) -> Self {
        match config {
            PlantConfig::Hts(c) => Plant::Hts(Box::new(Simulation::new(c))),
            PlantConfig::Linear(c) => Plant::Linear(Box::new(LinearSimulation::new(c))),
        }
    }

    fn samples(&self) -> u64 {
        match self {
            Plant::Hts(s) => s.config().samples(),
            Plant::Linear(s) => s.samples(),
        }
    }

    fn step(&mut self) -> Option<PlantStep> {
        match self {
            Plant::Hts(s) => s.step().map(|s| PlantStep {
                index: s.index,
                t: s.t,
                y: s.y.to_vec(),
                u: vec![s.u],
                x: s.x.to_vec(),
            }),
            Plant::Linear(s) => s.step(),
        }
    }

    /// The HTS fell before the end of its run.
    fn fallen(&self) -> bool {
        matches!(self, Plant::Hts(s) if s.fallen())
    }
}

/// Runs the simulation into the session until its end, its deletion or
/// server shutdown. Sample j is applied at start + t_j / speed.
pub async fn drive(app: App, session: Arc<Session>, config: PlantConfig, speed: f64) {
    let span = tracing::info_span!("simulation", session = %session.id);
    async move {
        let _task = app.task();
        let mut closed = session.ended();
        let mut shutdown = app.shutdown_signal();
        let mut sim = Plant::new(config);
        let start = tokio::time::Instant::now();
        tracing::info!(speed, samples = sim.samples(), "simulation started");
        while let Some(step) = sim.step() {
            if closed.get().is_some() || *shutdown.borrow() {
                tracing::info!(t = step.t, "simulation stopped");
                return;
            }
            if speed > 0.0 {
                let offset = Duration::try_from_secs_f64(step.t / speed).unwrap_or(Duration::ZERO);
                let due = start.checked_add(offset).unwrap_or(start);
                tokio::select! {
                    _ = tokio::time::sleep_until(due) => {}
                    _ = &mut closed => continue,
                    _ = shutdown.changed() => continue,
                }
            } else if step.index % YIELD_EVERY == 0 {
                tokio::task::yield_now().await;
            }
            let sample = Sample {
                t: step.t,
                y: Some(step.y.iter().map(|v| Some(*v)).collect()),
                u: Some(Control(step.u)),
                sensor: None,
            };
            let truth = [step.x];
            let batch = Batch {
                samples: std::slice::from_ref(&sample),
                truth: Some(&truth),
                shape: Shape::One,
            };
            if let Err(e) = session.apply(batch, &app.metrics).await {
                tracing::error!(error = %e, t = step.t, "simulated sample refused");
                session.set_status(Status::Finished);
                return;
            }
        }
        let status = if sim.fallen() {
            Status::Fallen
        } else {
            Status::Finished
        };
        session.set_status(status);
        tracing::info!(samples = session.samples(), ?status, "simulation ended");
        if let Err(e) = session.persist().await {
            tracing::error!(error = %e, "snapshot at the end of the simulation failed");
        }
    }
    .instrument(span)
    .await
}
