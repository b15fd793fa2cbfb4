//! What is sent: simulator samples, pre-serialized into frames shared by
//! every session, and the in-process replay rate of the same samples.

use std::time::Duration;

use anyhow::{Result, bail};

use super::LoadArgs;
use super::answer::Encoding;
use super::client::{binary_frame, text_frame};
use crate::core::simulation::{Simulation, SimulationConfig};
use crate::wire::fields::Fields;
use crate::wire::{Control, Sample};

/// The frames of a run, shared by every session.
pub struct Plan {
    /// The frames in order, encoded once as masked WebSocket frames: text
    /// frames of JSON, or binary frames of CBOR (`--encoding cbor`).
    pub frames: Vec<Vec<u8>>,
    /// The encoding of the frames, and of the answers expected.
    pub encoding: Encoding,
    /// The Estimate fields the answers are to hold (`--fields`).
    pub fields: Fields,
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

/// The payload of a frame of `samples` (a bare Sample when `bare`, else an
/// array) in `encoding`.
fn payload(samples: &[Sample], bare: bool, encoding: Encoding) -> Result<Vec<u8>> {
    Ok(match (encoding, bare) {
        (Encoding::Json, true) => serde_json::to_vec(&samples[0])?,
        (Encoding::Json, false) => serde_json::to_vec(samples)?,
        (Encoding::Cbor, bare) => {
            let mut out = Vec::new();
            if bare {
                ciborium::into_writer(&samples[0], &mut out)?;
            } else {
                ciborium::into_writer(samples, &mut out)?;
            }
            out
        }
    })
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
        let bytes = payload(chunk, a.batch == 1, a.encoding)?;
        frames.push(match a.encoding {
            Encoding::Json => text_frame(&bytes, key),
            Encoding::Cbor => binary_frame(&bytes, key),
        });
        sizes.push(chunk.len() as u64);
    }
    let fields = match &a.fields {
        Some(list) => Fields::parse(list)?,
        None => Fields::ALL,
    };
    let interval = (a.rate > 0.0).then(|| Duration::from_secs_f64(a.batch as f64 / a.rate));
    Ok(Plan {
        frames,
        encoding: a.encoding,
        fields,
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

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;
    use crate::wire::batch::{Frame, parse_frame};
    use crate::wire::cbor::parse_cbor_frame;
    use crate::wire::websocket::{Message, Reader, Role};

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        load: LoadArgs,
    }

    /// The plan of `sved load ARGS`.
    fn plan_of(args: &str) -> Plan {
        let cli = Cli::parse_from(std::iter::once("load").chain(args.split_whitespace()));
        plan(&cli.load).unwrap()
    }

    /// The samples of every frame of `p`, read as the server reads them.
    fn read_back(p: &Plan) -> Vec<Sample> {
        let mut r = Reader::new(Role::Server, 1 << 20, &[]);
        let mut out = Vec::new();
        for bytes in &p.frames {
            r.push(bytes);
            let frame = match r.next_message().unwrap().unwrap() {
                Message::Text(t) => parse_frame(std::str::from_utf8(t).unwrap(), 100).unwrap(),
                Message::Binary(b) if p.encoding == Encoding::Cbor => {
                    parse_cbor_frame(b, 100).unwrap()
                }
                m => panic!("unexpected {m:?}"),
            };
            match frame {
                Frame::One(s) => out.push(s),
                Frame::Many(v) => out.extend(v),
            }
        }
        out
    }

    #[test]
    fn frames_hold_the_samples_in_either_encoding() {
        for args in [
            "--rate 100 --duration 0.1",
            "--rate 100 --duration 0.1 --batch 3",
            "--rate 100 --duration 0.1 --encoding cbor",
            "--rate 100 --duration 0.1 --batch 3 --encoding cbor --fields t,centre",
        ] {
            let p = plan_of(args);
            assert_eq!(read_back(&p), p.samples, "{args}");
            assert_eq!(p.frames.len(), p.sizes.len());
        }
        let p = plan_of("--rate 100 --duration 0.1 --fields t,bounds");
        assert_eq!(p.fields, Fields::parse("t,bounds").unwrap());
        assert_eq!(plan_of("--rate 100 --duration 0.1").fields, Fields::ALL);
    }
}
