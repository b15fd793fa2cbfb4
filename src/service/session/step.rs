//! Stepping a session's [`Track`] through a batch within the request's CPU
//! budget, writing each Estimate once with its seq (docs/estimator.md
//! section 6); a late sample within the reorder window put in its place,
//! the later samples re-applied and their estimates revised.

use std::time::Instant;

use crate::core::sve::SveError;
use crate::core::{Estimator, StepError};
use crate::service::limits::cpu::{Budget, Tally};
use crate::service::ops::metrics::Metrics;
use crate::service::session::error::{At, SessionError};
use crate::service::session::estimate::EstimateJson;
use crate::service::session::reorder::{HeldSample, Place, Reorder};
use crate::service::session::shown::Held;
use crate::wire::batch::Shape;
use crate::wire::output::Output;
use crate::wire::{Sample, Stamp};

/// What a batch steps: the estimator, the seq of its latest estimate
/// (none: estimates without one, a prediction's), and the samples a late
/// one can be put among (sessions with a reorder window).
#[derive(Clone, Debug)]
pub struct Track {
    /// The estimator.
    pub est: Estimator,
    /// The seq of the latest estimate.
    pub seq: Option<u64>,
    /// The reorder window's samples and checkpoints.
    pub reorder: Option<Reorder>,
}

impl Track {
    /// An estimator whose estimates carry no seq (a prediction).
    pub fn bare(est: Estimator) -> Self {
        Self {
            est,
            seq: None,
            reorder: None,
        }
    }

    /// Gives it a restarted estimator (a reset, a model change): nothing
    /// before it can be re-applied after it.
    pub fn restart(&mut self, est: Estimator) {
        if let Some(r) = &mut self.reorder {
            r.clear(est.t());
        }
        self.est = est;
    }

    /// The next seq, counted.
    fn next(&mut self) -> Stamp {
        match &mut self.seq {
            Some(s) => {
                *s += 1;
                Stamp::seq(*s)
            }
            None => Stamp::default(),
        }
    }
}

/// What a batch is stepped with: its samples, the simulator's true states
/// (added to each estimate), and how it came (for its errors).
#[derive(Clone, Copy)]
pub struct Batch<'a> {
    /// The samples, in order.
    pub samples: &'a [Sample],
    /// The true state of each sample (simulator sessions).
    pub truth: Option<&'a [Vec<f64>]>,
    /// One Sample or an array.
    pub shape: Shape,
}

impl<'a> Batch<'a> {
    /// A client's batch (no true states).
    pub fn of(samples: &'a [Sample], shape: Shape) -> Self {
        Self {
            samples,
            truth: None,
            shape,
        }
    }
}

/// A stepped batch: the answer (one estimate per sample, in the batch's
/// order) and every estimate it produced in seq order, revisions included.
#[derive(Debug, Default)]
pub struct Stepped {
    /// One estimate per sample.
    pub answers: Vec<EstimateJson>,
    /// What the history and subscribers get.
    pub held: Vec<Held>,
}

fn step_error(e: StepError, at: At, budget: &Budget) -> SessionError {
    match e {
        StepError::Integration(SveError::TooManySteps { limit, .. })
            if limit == budget.max_steps() =>
        {
            SessionError::StepsOverBudget {
                at,
                max_ms: budget.max_ms(),
                states: budget.states(),
                source: e,
            }
        }
        source => SessionError::Step { at, source },
    }
}

/// `est`'s estimate with `stamp` (and a true state), its text written
/// when a reader needs it.
fn written(est: &Estimator, stamp: Stamp, truth: Option<&[f64]>) -> EstimateJson {
    EstimateJson::of(Output::of(est, stamp, truth))
}

/// The Estimate of `est` as it stands, no sample applied (after a reset, a
/// model change, an import), written as any estimate is (no true state).
pub fn estimate_of(est: &Estimator) -> EstimateJson {
    written(est, Stamp::default(), None)
}

/// A batch's stepping context: its budget and what it has spent.
struct Run<'a> {
    metrics: &'a Metrics,
    budget: &'a Budget,
    tally: Tally,
    /// More than one sample: the batch runs on a copy.
    many: bool,
    /// A named sensor's y among the model's outputs (allocated only if used).
    placed: Vec<Option<f64>>,
    gated: u64,
    /// Late samples put in their place, and the estimates they revised.
    late: u64,
    revised: u64,
}

impl Run<'_> {
    /// Applies `s` to `est` within the budget.
    fn apply(&mut self, est: &mut Estimator, s: &Sample, at: At) -> Result<(), SessionError> {
        let m = s
            .measurement_of(est.sensors(), est.outputs(), &mut self.placed)
            .map_err(|source| SessionError::Sensor { at, source })?;
        let work = est
            .step_within(&m, self.budget.max_steps())
            .map_err(|e| step_error(e, at, self.budget))?;
        self.gated += u64::from(est.gated());
        // A batch runs on a copy (one sample is bounded by the step limit,
        // a late one is re-applied on a copy): refusing it changes nothing.
        if !self.tally.add(&work) && self.many {
            let index = match at {
                At::Index(i) => i,
                At::Only => 0,
            };
            return Err(SessionError::OverBudget {
                index,
                max_ms: self.budget.max_ms(),
                spent_ms: self.tally.spent_ms(),
            });
        }
        Ok(())
    }
}

/// Steps `track` through `batch` within `budget`, serializing each estimate.
/// On an error `track` may have moved: callers step a copy, or one sample
/// (whose failed step changes nothing).
pub fn run(
    track: &mut Track,
    batch: Batch<'_>,
    metrics: &Metrics,
    budget: &Budget,
) -> Result<Stepped, SessionError> {
    let samples = batch.samples;
    let mut out = Stepped {
        answers: Vec::with_capacity(samples.len()),
        held: Vec::with_capacity(samples.len()),
    };
    let mut run = Run {
        metrics,
        budget,
        tally: budget.tally(),
        many: samples.len() > 1,
        placed: Vec::new(),
        gated: 0,
        late: 0,
        revised: 0,
    };
    for (i, s) in samples.iter().enumerate() {
        let start = Instant::now();
        let at = match batch.shape {
            Shape::Many => At::Index(i),
            Shape::One => At::Only,
        };
        let truth = batch.truth.and_then(|t| t.get(i)).map(|x| &x[..]);
        if track.reorder.is_some() && s.t < track.est.t() {
            late(track, s, at, &mut run, &mut out)?;
        } else {
            if let Some(r) = &mut track.reorder {
                r.before(&track.est);
            }
            run.apply(&mut track.est, s, at)?;
            let stamp = track.next();
            let json = written(&track.est, stamp, truth);
            if let Some(r) = &mut track.reorder {
                r.after(s, stamp.seq.unwrap_or(0), track.est.t());
            }
            out.held.push(Held {
                t: s.t,
                seq: stamp.seq.unwrap_or(0),
                json: json.clone(),
            });
            out.answers.push(json);
        }
        run.metrics.processing.observe(start.elapsed());
    }
    if run.gated > 0 {
        metrics.gated(run.gated);
    }
    if run.late > 0 {
        metrics.reordered(run.late, run.revised);
    }
    Ok(out)
}

/// Puts the late sample `s` in its place: from the checkpoint before it,
/// the held samples up to its place re-applied (their estimates stand),
/// then `s` (its estimate is its answer), then the later ones, each with a
/// new estimate that revises its last. Nothing changes on an error.
fn late(
    track: &mut Track,
    s: &Sample,
    at: At,
    run: &mut Run,
    out: &mut Stepped,
) -> Result<(), SessionError> {
    let Some(r) = &track.reorder else {
        return Ok(());
    };
    let place: Place = r
        .place(s.t, track.est.t())
        .map_err(|source| SessionError::Late { at, source })?;
    let (from, checkpoint) = r.checkpoint(place.checkpoint);
    let mut est = checkpoint.clone();
    let held = r.samples();
    // A held sample re-applied is a sample once accepted: its error is the
    // late sample's.
    for h in held.range(from..place.at) {
        run.apply(&mut est, &h.sample, at)?;
    }
    let mut taken = Vec::new();
    if r.due(place.at) {
        taken.push((place.at, est.clone()));
    }
    run.apply(&mut est, s, at)?;
    // Only the late sample's own gate counts: the others counted once.
    let gated = run.gated;
    let mut seq = track.seq.unwrap_or(0);
    seq += 1;
    let json = written(&est, Stamp::seq(seq), None);
    let own = seq;
    let mut held_out = vec![Held {
        t: s.t,
        seq,
        json: json.clone(),
    }];
    let mut seqs = Vec::with_capacity(held.len() - place.at);
    for (k, h) in held.range(place.at..).enumerate() {
        let at_new = place.at + 1 + k;
        if r.due(at_new) {
            taken.push((at_new, est.clone()));
        }
        run.apply(&mut est, &h.sample, at)?;
        seq += 1;
        let stamp = Stamp {
            seq: Some(seq),
            revises: Some(h.seq),
        };
        held_out.push(Held {
            t: h.sample.t,
            seq,
            json: written(&est, stamp, None),
        });
        seqs.push(seq);
    }
    run.gated = gated;
    run.late += 1;
    run.revised += seqs.len() as u64;
    let last = est.t();
    let sample = HeldSample {
        sample: s.clone(),
        seq: own,
    };
    if let Some(r) = &mut track.reorder {
        r.insert(place, sample, &seqs, taken, last);
    }
    track.est = est;
    track.seq = Some(seq);
    out.answers.push(json);
    out.held.extend(held_out);
    Ok(())
}
