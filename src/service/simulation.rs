//! Simulator sessions: the request, its validation, and the task that drives
//! the HTS [`Simulation`] at real time times `speed` into the session.

use std::sync::Arc;
use std::time::Duration;

use serde::Deserialize;
use serde_json::{Value, json};
use tracing::Instrument;

use super::error::ApiError;
use super::session::{Kind, Session, SessionInit, Status};
use super::state::App;
use crate::core::Model;
use crate::core::simulation::{FALLEN_ANGLE, Simulation, SimulationConfig, Sinusoid};
use crate::wire::model::{HtsSpec, IdentificationSpec};
use crate::wire::{Control, ModelSpec, Sample};

/// Longest simulated run, s.
pub const MAX_DURATION: f64 = 86_400.0;
/// Smallest non-zero speed factor.
pub const MIN_SPEED: f64 = 0.01;
/// Largest speed factor.
pub const MAX_SPEED: f64 = 10_000.0;
/// Samples between yields to the runtime at speed 0.
const YIELD_EVERY: u64 = 32;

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
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationRequest {
    /// True rider mass, kg.
    pub mass: f64,
    /// Length of the run, s (default 20).
    #[serde(default)]
    pub duration: Option<f64>,
    /// Simulated seconds per wall-clock second; 0 = as fast as possible (default 1).
    #[serde(default)]
    pub speed: Option<f64>,
    /// Noise seed (default 1).
    #[serde(default)]
    pub seed: Option<u64>,
    /// The estimator's model (HTS only); default: the paper's.
    #[serde(default)]
    pub model: Option<Value>,
    /// Measurement-noise standard deviations [theta, rate].
    #[serde(default)]
    pub noise: Option<[f64; 2]>,
    /// Disturbance on theta.
    #[serde(default)]
    pub disturbance: Option<DisturbanceRequest>,
    /// Online identification (default true); only without `model`.
    #[serde(default)]
    pub identification: Option<bool>,
    /// True initial state [theta, rate].
    #[serde(default)]
    pub initial_state: Option<[f64; 2]>,
    /// Free text.
    #[serde(default)]
    pub label: Option<String>,
}

/// A validated simulation request.
pub struct SimulationPlan {
    /// The session to create.
    pub init: SessionInit,
    /// The run.
    pub config: SimulationConfig,
    /// Speed factor (0: as fast as possible).
    pub speed: f64,
}

fn check(field: &str, v: f64, ok: bool, what: &str) -> Result<f64, ApiError> {
    if v.is_finite() && ok {
        Ok(v)
    } else {
        Err(ApiError::InvalidRequest(format!(
            "{field}: must be {what}, got {v}"
        )))
    }
}

/// Parses a model given as JSON (named `model` in messages).
pub fn model_from_value(v: Value) -> Result<(ModelSpec, Model), ApiError> {
    let spec: ModelSpec =
        serde_json::from_value(v).map_err(|e| ApiError::InvalidModel(format!("model: {e}")))?;
    let model = spec
        .validate()
        .map_err(|e| ApiError::InvalidModel(format!("model.{}: {}", e.field, e.reason)))?;
    Ok((spec, model))
}

impl SimulationRequest {
    /// Checks every field and builds the session and the run.
    pub fn plan(
        self,
        history: usize,
        subscriber_buffer: usize,
    ) -> Result<SimulationPlan, ApiError> {
        let mut config = SimulationConfig {
            mass: self.mass,
            ..SimulationConfig::default()
        };
        let duration = self.duration.unwrap_or(config.duration);
        config.duration = check(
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
        config.seed = self.seed.unwrap_or(1);
        if let Some([a, b]) = self.noise {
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
        if let Some([th, rate]) = self.initial_state {
            check(
                "initial_state",
                th,
                th.abs() < FALLEN_ANGLE,
                "an angle below 1.4 rad in magnitude",
            )?;
            check("initial_state", rate, true, "finite")?;
            config.initial_state = [th, rate];
        }
        let (spec, model) = match self.model {
            Some(v) => {
                if self.identification.is_some() {
                    return Err(ApiError::InvalidRequest(
                        "identification: give it in the model, not beside it".into(),
                    ));
                }
                let (spec, model) = model_from_value(v)?;
                if !matches!(spec, ModelSpec::Hts(_)) {
                    return Err(ApiError::InvalidModel(
                        "model.kind: a simulation needs an hts model".into(),
                    ));
                }
                (spec, model)
            }
            None => {
                let mut h = HtsSpec::default();
                if self.identification.unwrap_or(true) {
                    let v = config.matched_measurement_noise();
                    h.identification = Some(IdentificationSpec {
                        measurement_noise: Some(vec![vec![v[0], 0.0], vec![0.0, v[1]]]),
                        ..IdentificationSpec::default()
                    });
                }
                let spec = ModelSpec::Hts(h);
                let model = spec.validate().map_err(|e| {
                    ApiError::InvalidModel(format!("model.{}: {}", e.field, e.reason))
                })?;
                (spec, model)
            }
        };
        if let Model::Hts(h) = &model {
            config.plant = h.plant;
        }
        let m0 = config.plant.m0(config.mass);
        check(
            "mass",
            config.mass,
            config.mass > 0.0 && m0.is_finite() && m0 < 0.0,
            "a positive mass the plant can carry (m0(M2) < 0)",
        )?;
        let simulation = json!({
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
        });
        Ok(SimulationPlan {
            init: SessionInit {
                kind: Kind::Simulation,
                label: self.label,
                spec,
                model,
                simulation: Some(simulation),
                history,
                subscriber_buffer,
            },
            config,
            speed,
        })
    }
}

/// Runs the simulation into the session until its end, its deletion or
/// server shutdown. Sample j is applied at start + t_j / speed.
pub async fn drive(app: App, session: Arc<Session>, config: SimulationConfig, speed: f64) {
    let span = tracing::info_span!("simulation", session = %session.id);
    async move {
        let _task = app.task();
        let mut closed = session.ended();
        let mut shutdown = app.shutdown_signal();
        let mut sim = Simulation::new(config);
        let start = tokio::time::Instant::now();
        tracing::info!(
            speed,
            samples = sim.config().samples(),
            "simulation started"
        );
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
                y: Some(vec![Some(step.y[0]), Some(step.y[1])]),
                u: Some(Control(vec![step.u])),
            };
            let truth = [step.x];
            if let Err(e) = session
                .apply(
                    std::slice::from_ref(&sample),
                    Some(&truth),
                    false,
                    &app.metrics,
                )
                .await
            {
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
