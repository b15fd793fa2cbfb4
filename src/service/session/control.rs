//! A session under its user's control: its estimator restarted from a
//! stated set ([`Session::reset`]) or given a new model
//! ([`Session::change_model`]), each logged like a batch (durable
//! sessions) and shown to subscribers as an event frame, in order with the
//! estimates; both replayed from the log ([`Session::replay_control`]).

use std::sync::Arc;

use crate::core::estimator::{ModelChangeError, ResetTo, first_change};
use crate::core::{Estimator, Model};
use crate::service::limits::cpu::{Budget, TooCostly};
use crate::service::ops::metrics::Metrics;
use crate::service::session::error::SessionError;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::fit::Fit;
use crate::service::session::live::{Session, State};
use crate::service::session::records::{self, Control};
use crate::service::session::registry::{Registry, RegistryError};
use crate::service::session::shown::{Event, Visible};
use crate::service::session::step::estimate_of;
use crate::wire::model::ResetSpec;
use crate::wire::session::Kind;
use crate::wire::{ModelError, ModelSpec};

/// Why a reset, a model change or a prediction was refused. Nothing changed.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The reset does not fit the session's model (the source names the field).
    #[error("reset")]
    Reset(#[source] ModelError),
    /// A simulation's reset with a time of its own.
    #[error(
        "reset: t: a simulation's estimator restarts at its last sample time (leave t out): \
         the simulator's next samples would be before a later one"
    )]
    SimulationTime,
    /// A logged model that no longer validates (restore).
    #[error("model")]
    Model(#[source] ModelError),
    /// The new model cannot take over the estimator's state.
    #[error(
        "model: {0}: the estimator's state cannot carry over; send the model with ?reset=true \
         to restart the estimator with it (at the session's last_t, the held control kept)"
    )]
    Incompatible(ModelChangeError),
    /// A simulation's new model does not fit its plant.
    #[error(
        "model: the simulation's plant has {old} {what}, the new model {new}: a simulation's \
         model keeps its plant's dimensions"
    )]
    Plant {
        /// "states", "controls" or "outputs".
        what: &'static str,
        /// The plant's.
        old: usize,
        /// The new model's.
        new: usize,
    },
    /// One sample of the new model could cost more than the request's budget.
    #[error(transparent)]
    TooCostly(#[from] TooCostly),
    /// The new model's session would pass the sessions' memory budget.
    #[error(transparent)]
    Memory(#[from] RegistryError),
    /// The store could not record the change (or an earlier entry).
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A read of a session whose log failed.
    #[error(
        "an earlier write of this session could not be logged: its estimator is ahead of its \
         log until the server restarts and restores it from the store"
    )]
    Broken,
    /// A prediction to before the last sample.
    #[error("t: {t} is before the session's last sample time {last}")]
    PredictBefore {
        /// The time asked for.
        t: f64,
        /// The session's last sample time.
        last: f64,
    },
    /// A prediction the estimator refused (past the CPU budget).
    #[error("t: predicting from {last} to {t}")]
    Predict {
        /// The time asked for.
        t: f64,
        /// The session's last sample time.
        last: f64,
        /// Why.
        #[source]
        source: SessionError,
    },
}

/// The event frame subscribers get: `{"event", "t", "reset"?, "estimate"}`.
fn frame(event: &str, t: f64, reset: Option<bool>, estimate: &EstimateJson) -> EstimateJson {
    let t = serde_json::to_string(&t).unwrap_or_else(|_| "null".into());
    let reset = reset.map_or(String::new(), |r| format!(",\"reset\":{r}"));
    let e = estimate.as_str();
    format!("{{\"event\":\"{event}\",\"t\":{t}{reset},\"estimate\":{e}}}").into()
}

/// Restarts `st`'s estimator at `to`: the event readers will see.
fn reset_in(st: &mut State, to: &ResetTo) -> Event {
    st.track.restart(st.track.est.reset(&st.fit.model, to));
    let latest = estimate_of(&st.track.est);
    Event {
        last_t: Some(to.t),
        frame: frame("reset", to.t, None, &latest),
        latest,
    }
}

/// `est` carried over to `model`, or restarted with it at its time.
fn changed(est: &Estimator, model: &Model, reset: bool) -> Result<Estimator, ModelChangeError> {
    if reset {
        let to = ResetTo {
            t: est.t(),
            ..ResetTo::default()
        };
        Ok(est.reset(model, &to))
    } else {
        est.with_model(model)
    }
}

/// Gives `st` its new estimator and model: the event readers will see (a
/// reset moves `last_t` to the estimator's time).
fn install(st: &mut State, est: Estimator, fit: Fit, reset: bool) -> Event {
    let t = est.t();
    st.track.restart(est);
    st.shown.trim(fit.history_cap);
    st.fit = fit;
    let latest = estimate_of(&st.track.est);
    Event {
        last_t: reset.then_some(t),
        frame: frame("model", t, Some(reset), &latest),
        latest,
    }
}

/// A simulation's new model must have its plant's dimensions.
fn plant_fits(old: &Model, new: &Model) -> Result<(), ControlError> {
    match first_change(old.dimensions(), new.dimensions()) {
        Some((what, old, new)) => Err(ControlError::Plant { what, old, new }),
        None => Ok(()),
    }
}

impl Session {
    /// Restarts the estimator from `spec` (what it does not give: the
    /// model's; `t`: the last sample's time), keeping the held control;
    /// resolves to the restarted set's estimate once acknowledged (logged,
    /// for a durable session). Later samples must not be before its `t`.
    pub async fn reset(
        self: &Arc<Self>,
        spec: &ResetSpec,
        metrics: &Arc<Metrics>,
    ) -> Result<EstimateJson, ControlError> {
        if self.kind == Kind::Simulation && spec.t.is_some() {
            return Err(ControlError::SimulationTime);
        }
        let mut guard = self.state.lock().await;
        let st = &mut *guard;
        if st.failed {
            return Err(SessionError::LogBroken.into());
        }
        let to = spec
            .validate(&st.fit.model, st.track.est.t())
            .map_err(ControlError::Reset)?;
        let reset = ResetSpec {
            t: Some(to.t),
            ..spec.clone()
        };
        let event = reset_in(st, &to);
        let latest = event.latest.clone();
        let record = || records::control_json(&Control::Reset { reset });
        let applied = self.hand_over(st, record, event, metrics);
        drop(guard);
        applied.acknowledged().await?;
        metrics.reset_done();
        Ok(latest)
    }

    /// Gives the session the model `spec` (validated: `model`): its state
    /// carried over, or with `reset` the estimator restarted with it at its
    /// time (the held control kept). Its budget, history and largest batch
    /// follow the new model, within the sessions' memory budget of
    /// `registry`. Resolves once acknowledged (logged, if durable).
    pub async fn change_model(
        self: &Arc<Self>,
        spec: ModelSpec,
        model: Model,
        reset: bool,
        registry: &Registry,
        metrics: &Arc<Metrics>,
    ) -> Result<(), ControlError> {
        Budget::new(&model, self.limits.max_request).check_model()?;
        let mut guard = self.state.lock().await;
        let st = &mut *guard;
        if st.failed {
            return Err(SessionError::LogBroken.into());
        }
        if self.kind == Kind::Simulation {
            plant_fits(&st.fit.model, &model)?;
        }
        let est = changed(&st.track.est, &model, reset).map_err(ControlError::Incompatible)?;
        let fit = Fit::new(spec, model, &self.limits, self.reorder_window > 0.0);
        registry.resize(self, fit.bytes())?;
        let logged = Control::Model {
            model: Box::new(fit.spec.clone()),
            reset,
        };
        let event = install(st, est, fit, reset);
        let applied = self.hand_over(st, || records::control_json(&logged), event, metrics);
        drop(guard);
        applied.acknowledged().await?;
        metrics.model_changed();
        Ok(())
    }

    /// Replays a logged control change (restore) as it was applied.
    pub(super) fn replay_control(
        &mut self,
        seq: u64,
        control: Control,
    ) -> Result<(), ControlError> {
        let (limits, window) = (self.limits, self.reorder_window);
        let st = self.state.get_mut();
        let event = match control {
            Control::Reset { reset } => {
                let to = reset
                    .validate(&st.fit.model, st.track.est.t())
                    .map_err(ControlError::Reset)?;
                reset_in(st, &to)
            }
            Control::Model { model: spec, reset } => {
                let model = spec.validate().map_err(ControlError::Model)?;
                let est =
                    changed(&st.track.est, &model, reset).map_err(ControlError::Incompatible)?;
                let fit = Fit::new(*spec, model, &limits, window > 0.0);
                install(st, est, fit, reset)
            }
        };
        st.shown.show(st.fit.history_cap, &Visible::Control(event));
        st.entry = seq;
        let bytes = st.fit.bytes();
        self.set_bytes(bytes);
        Ok(())
    }
}
