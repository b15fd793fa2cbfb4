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
