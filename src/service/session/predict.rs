//! Reads of a session's estimator that change nothing: a prediction to a
//! later time ([`Session::predict`]: a copy stepped with a sample `{t}`
//! without y, the control held, within the session's CPU budget), and the
//! export of its state ([`Session::export`]), which a new session or
//! `sved replay --state` continues from.

use std::sync::Arc;

use crate::service::limits::cpu::heavy;
use crate::service::ops::metrics::Metrics;
use crate::service::session::control::ControlError;
use crate::service::session::error::SessionError;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::live::Session;
use crate::service::session::step::{self, Batch, Track};
use crate::wire::Sample;
use crate::wire::batch::Shape;
use crate::wire::state::StateExport;

impl Session {
    /// The estimate the session would give at `t` (finite, not before its
    /// last sample) if a sample without a measurement came then. The
    /// session itself does not change.
    pub async fn predict(
        &self,
        t: f64,
        metrics: &Arc<Metrics>,
    ) -> Result<EstimateJson, ControlError> {
        let (est, budget) = {
            let st = self.state.lock().await;
            if st.failed {
                return Err(ControlError::Broken);
            }
            (st.track.est.clone(), st.fit.budget)
        };
        let last = est.t();
        if t.is_nan() || t < last {
            return Err(ControlError::PredictBefore { t, last });
        }
        let metrics = metrics.clone();
        let run = move || {
            let mut track = Track::bare(est);
            let sample = [Sample {
                t,
                ..Sample::default()
            }];
            step::run(
                &mut track,
                Batch::of(&sample, Shape::One),
                &metrics,
                &budget,
            )
        };
        let stepped = if budget.on_pool(1) {
            heavy::run(run).await.map_err(SessionError::Pool)?
        } else {
            run()
        };
        let mut out = stepped.map_err(|source| ControlError::Predict { t, last, source })?;
        Ok(out.answers.pop().expect("one sample, one estimate"))
    }

    /// The session's model, its estimator's state and whether its
    /// diagnostics are on, as JSON (`GET .../state`): with batches being
    /// logged, as after them.
    pub async fn export(&self) -> Result<String, ControlError> {
        let st = self.state.lock().await;
        if st.failed {
            return Err(ControlError::Broken);
        }
        let export = StateExport::of(&st.fit.spec, &st.track.est);
        // Serializing plain data to memory cannot fail.
        Ok(serde_json::to_string(&export).unwrap_or_default())
    }
}
