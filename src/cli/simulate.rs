//! `sved simulate`: runs the HTS simulator through the estimator and writes
//! samples.jsonl, truth.jsonl and estimates.jsonl.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::core::Estimator;
use crate::core::model::{HtsModel, IdentificationConfig};
use crate::core::simulation::{Simulation, SimulationConfig, Sinusoid};
use crate::wire::{Control, Estimate, Sample, Truth};

/// One simulated run: the samples, the truth and the estimates.
pub struct Run {
    pub samples: Vec<Sample>,
    pub truth: Vec<Truth>,
    pub estimates: Vec<Estimate>,
}

/// Simulates `config` and estimates with `model`.
pub fn run(config: &SimulationConfig, model: &HtsModel, progress: impl Fn(u64)) -> Run {
    let mut est = Estimator::new(&crate::core::Model::Hts(model.clone()));
    let mut run = Run {
        samples: Vec::new(),
        truth: Vec::new(),
        estimates: Vec::new(),
    };
    for step in Simulation::new(config.clone()) {
        let sample = Sample {
            t: step.t,
            y: Some(vec![Some(step.y[0]), Some(step.y[1])]),
            u: Some(Control(vec![step.u])),
        };
        est.step(&sample.measurement())
            .expect("simulated samples are valid");
        let mut e = Estimate::of(&est);
        e.truth = Some(step.x.to_vec());
        run.estimates.push(e);
        run.truth.push(Truth {
            t: step.t,
            x: step.x.to_vec(),
        });
        run.samples.push(sample);
        progress(step.index);
    }
    run
}

fn write_jsonl<T: serde::Serialize>(path: &Path, items: &[T]) -> Result<()> {
    let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = BufWriter::new(f);
    for it in items {
        serde_json::to_writer(&mut w, it)?;
        w.write_all(b"\n")?;
    }
    w.flush()?;
    Ok(())
}

/// Writes the three JSON-lines files of a run into `dir`.
pub fn write_run(dir: &Path, run: &Run) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_jsonl(&dir.join("samples.jsonl"), &run.samples)?;
    write_jsonl(&dir.join("truth.jsonl"), &run.truth)?;
    let mut est = run.estimates.clone();
    for e in &mut est {
        e.truth = None;
    }
    write_jsonl(&dir.join("estimates.jsonl"), &est)?;
    Ok(())
}

/// Arguments of `sved simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// True rider mass, kg.
    #[arg(long, default_value_t = 75.0)]
    pub mass: f64,
    /// Length of the run, s.
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Narrow the SVE's bounds online with the MMAE.
    #[arg(long)]
    pub identification: bool,
    /// Sinusoidal disturbance on theta: AMPLITUDE,FREQUENCY (rad, Hz).
    #[arg(long, value_parser = parse_pair)]
    pub disturbance: Option<(f64, f64)>,
    /// Measurement-noise standard deviations: SD_THETA,SD_RATE.
    #[arg(long, value_parser = parse_pair)]
    pub noise: Option<(f64, f64)>,
    /// True initial state: THETA,RATE (rad, rad/s); default 0,0.
    #[arg(long, value_parser = parse_state)]
    pub initial: Option<(f64, f64)>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Skip the PNG figures.
    #[arg(long)]
    pub no_figures: bool,
}

fn parse_pair(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or("expected two numbers: A,B")?;
    let a: f64 = a.trim().parse().map_err(|e| format!("{a}: {e}"))?;
    let b: f64 = b.trim().parse().map_err(|e| format!("{b}: {e}"))?;
    if !(a.is_finite() && b.is_finite() && a >= 0.0 && b >= 0.0) {
        return Err("both numbers must be finite and >= 0".into());
    }
    Ok((a, b))
}

fn parse_state(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or("expected two numbers: THETA,RATE")?;
    let a: f64 = a.trim().parse().map_err(|e| format!("{a}: {e}"))?;
    let b: f64 = b.trim().parse().map_err(|e| format!("{b}: {e}"))?;
    if !(a.is_finite() && b.is_finite()) {
        return Err("both numbers must be finite".into());
    }
    Ok((a, b))
}

/// Runs `sved simulate`.
pub fn command(a: SimulateArgs) -> Result<()> {
    if !(a.mass.is_finite() && a.mass > 0.0) {
        bail!("--mass must be a positive number");
    }
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 86_400.0) {
        bail!("--duration must be in (0, 86400] s");
    }
    let mut config = SimulationConfig {
        mass: a.mass,
        duration: a.duration,
        seed: a.seed,
        ..SimulationConfig::default()
    };
    if let Some((amp, freq)) = a.disturbance {
        config.disturbance[0] = Sinusoid {
            amplitude: amp,
            frequency: freq,
        };
    }
    if let Some((th, rate)) = a.initial {
        config.initial_state = [th, rate];
    }
    if let Some((s1, s2)) = a.noise {
        config.noise_sd = [s1, s2];
    }
    let mut model = HtsModel::paper();
    if a.identification {
        let mut id = IdentificationConfig::defaults_for(model.mass_range);
        let v = config.matched_measurement_noise();
        id.measurement_noise = nalgebra::Matrix2::new(v[0], 0.0, 0.0, v[1]);
        model.identification = Some(id);
    }
    let run = run(&config, &model, |_| {});
    write_run(&a.out, &run)?;
    let _ = a.no_figures;
    Ok(())
}
