//! What is sent: simulator samples, pre-serialized into frames shared by
//! every session, and the in-process replay rate of the same samples.

use std::time::Duration;

use anyhow::{Result, bail};

use super::LoadArgs;
use super::client::text_frame;
use crate::core::simulation::{Simulation, SimulationConfig};
use crate::wire::{Control, Sample};

/// The frames of a run, shared by every session.
pub struct Plan {
    /// The frames in order, encoded once as masked WebSocket text frames.
    pub frames: Vec<Vec<u8>>,
    /// The masking key of every client frame. One key for the run: masking
    /// guards browsers' proxies, not a load generator, and the server accepts
    /// any key (RFC 6455 section 5.3).
    pub key: [u8; 4],
    /// Samples in each frame.
    pub sizes: Vec<u64>,
    /// Frame period (paced), or None (unpaced).
    pub interval: Option<Duration>,
    /// The samples.
    pub samples: Vec<Sample>,
}

/// The sessions' model: the HTS, identification matched to the simulator.
pub fn model_json(identification: bool) -> serde_json::Value {
    if identification {
        let v = SimulationConfig::default().matched_measurement_noise();
        serde_json::json!({"kind": "hts",
            "identification": {"measurement_noise": [[v[0], 0.0], [0.0, v[1]]]}})
    } else {
        serde_json::json!({"kind": "hts"})
    }
}

/// Simulates and serializes the frames of a run.
pub fn plan(a: &LoadArgs) -> Result<Plan> {
    let n = if a.rate > 0.0 {
        (a.rate * a.duration).ceil() as usize
    } else {
        a.samples
    };
    if n == 0 {
        bail!("no sample to send: raise --rate, --duration or --samples");
    }
    let config = SimulationConfig {
        duration: (n as f64 + 1.0) * 0.01,
        ..SimulationConfig::default()
    };
    let samples: Vec<Sample> = Simulation::new(config)
        .take(n)
        .map(|s| Sample {
            t: s.t,
            y: Some(vec![Some(s.y[0]), Some(s.y[1])]),
            u: Some(Control(vec![s.u])),
            sensor: None,
        })
        .collect();
    if samples.len() < n {
        bail!("the simulation stopped after {} samples", samples.len());
    }
    let key: [u8; 4] = rand::random();
    let mut frames = Vec::new();
    let mut sizes = Vec::new();
    for chunk in samples.chunks(a.batch) {
        let text = if a.batch == 1 {
            serde_json::to_string(&chunk[0])?
        } else {
            serde_json::to_string(chunk)?
        };
        frames.push(text_frame(text.as_bytes(), key));
        sizes.push(chunk.len() as u64);
    }
    let interval = (a.rate > 0.0).then(|| Duration::from_secs_f64(a.batch as f64 / a.rate));
    Ok(Plan {
        frames,
        key,
        sizes,
        interval,
        samples,
    })
}

/// Samples per second of `sved replay` on the same samples, in process.
pub fn replay_rate(p: &Plan, identification: bool) -> Result<f64> {
    let spec: crate::wire::ModelSpec = serde_json::from_value(model_json(identification))?;
    let model = spec.validate()?;
    let mut input = Vec::new();
    for s in &p.samples {
        serde_json::to_writer(&mut input, s)?;
        input.push(b'\n');
    }
    let start = std::time::Instant::now();
    let n = crate::cli::replay::replay(&model, &input[..], std::io::sink())?;
    Ok(n as f64 / start.elapsed().as_secs_f64())
}

/// Samples the in-process reference is timed on.
const REFERENCE_SAMPLES: usize = 20_000;
/// Estimators it deals them to, round-robin, as a server deals frames to its
/// sessions (each step then starts from another estimator's state).
const REFERENCE_ESTIMATORS: usize = 1_000;
/// Passes timed; the fastest is the figure (a pass is about 40 ms).
const REFERENCE_PASSES: usize = 5;
/// Samples each estimator has had before the timing starts.
const REFERENCE_WARM_UP: usize = 500;

/// What one sample costs in process on this machine now, µs: the server's
/// work per sample (the estimator's step and the Estimate JSON, no I/O, no
/// parsing) for the plan's samples dealt round-robin to 1,000 estimators
/// past their start-up, the best of five passes. The same binary's figures
/// swing with the virtual machine's speed from one hour to the next;
/// measured beside a run, this says which speed the run had.
pub fn reference_cost(p: &Plan, identification: bool) -> Result<f64> {
    let spec: crate::wire::ModelSpec = serde_json::from_value(model_json(identification))?;
    let model = spec.validate()?;
    // Past the start-up transient first, as the server's sessions are.
    let warm = p.samples.len().saturating_sub(1).min(REFERENCE_WARM_UP);
    let per = REFERENCE_SAMPLES / REFERENCE_ESTIMATORS;
    let samples = &p.samples[warm..p.samples.len().min(warm + per)];
    if samples.is_empty() {
        anyhow::bail!("no samples to time");
    }
    let mut fresh = crate::core::Estimator::new(&model);
    for s in &p.samples[..warm] {
        fresh.step(&s.measurement())?;
    }
    let mut json = String::with_capacity(4096);
    let mut best = f64::INFINITY;
    for _ in 0..REFERENCE_PASSES {
        let mut bank = vec![fresh.clone(); REFERENCE_ESTIMATORS];
        let start = std::time::Instant::now();
        for s in samples {
            for est in &mut bank {
                est.step(&s.measurement())?;
                json.clear();
                crate::wire::write_estimate(est, None, &mut json);
                std::hint::black_box(&json);
            }
        }
        best = best.min(start.elapsed().as_secs_f64());
    }
    Ok(best / (samples.len() * REFERENCE_ESTIMATORS) as f64 * 1e6)
}
