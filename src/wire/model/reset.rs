//! The body of a reset (`POST /v1/sessions/{id}/reset`): where the
//! estimator restarts, checked against the session's model. What is not
//! given comes from the model; `t` defaults to the last sample's time.

use serde::{Deserialize, Serialize};

use super::{ModelError, Rows, err, finite, initial_p, probabilities, vector};
use crate::core::Model;
use crate::core::estimator::ResetTo;

/// A reset as it appears on the wire (and in a durable session's log, with
/// `t` filled in).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ResetSpec {
    /// The restart time; absent: the last sample's time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// The centre; absent: the model's x0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x0: Option<Vec<f64>>,
    /// P0 (or `p0_inv`); absent: the model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0: Option<Rows>,
    /// P0^-1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0_inv: Option<Rows>,
    /// The MMAE's probabilities; absent: the model's prior.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probabilities: Option<Vec<f64>>,
}

impl ResetSpec {
    /// Checks the reset against `model` for a session whose last sample was
    /// at `last_t`, naming the field of any error.
    pub fn validate(&self, model: &Model, last_t: f64) -> Result<ResetTo, ModelError> {
        let t = match self.t {
            Some(t) => finite("t", t)?,
            None => last_t,
        };
        if t < last_t {
            return err("t", format!("{t} is before the last sample time {last_t}"));
        }
        let n = model.states();
        let x0 = match &self.x0 {
            Some(x) => Some(vector("x0", x, n)?),
            None => None,
        };
        let p0 = match (&self.p0, &self.p0_inv) {
            (None, None) => None,
            _ => Some(initial_p(&self.p0, &self.p0_inv, n, None)?),
        };
        let probabilities = match (&self.probabilities, model.grid()) {
            (None, _) => None,
            (Some(_), None) => {
                return err(
                    "probabilities",
                    "the model has no identification to set probabilities of",
                );
            }
            (Some(p), Some(grid)) => probabilities("probabilities", Some(p), grid.len())?,
        };
        Ok(ResetTo {
            t,
            x0,
            p0,
            probabilities,
        })
    }
}
