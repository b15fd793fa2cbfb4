//! `sved simulate`: simulates the HTS once and replays the same samples
//! through the estimator twice, with constant norm bounds and with online
//! identification. Writes samples.jsonl, truth.jsonl and estimates.jsonl
//! (the mode asked for), the other mode's estimates, and the paper's
//! figures 4-13 as PNG (see [`super::plots`]). With `--model`, any model's
//! true system instead ([`super::simulate_model`]).

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::plots::{self, FigureInput, RunRef};
use crate::core::model::{HtsModel, IdentificationConfig};
use crate::core::simulation::{Simulation, SimulationConfig, Sinusoid};
use crate::core::{Estimator, Model};
use crate::wire::{Control, Estimate, Sample, Truth};

/// One simulated run: the samples, the truth and the estimates.
pub struct Run {
    /// What the estimator got, one per sample.
    pub samples: Vec<Sample>,
    /// The true state at each sample.
    pub truth: Vec<Truth>,
    /// The estimate after each sample, with `truth` set.
    pub estimates: Vec<Estimate>,
}

/// Simulates `config`: the samples an estimator gets and the true states.
/// Shorter than `config.samples()` when the plant fell.
pub fn simulate(config: &SimulationConfig) -> (Vec<Sample>, Vec<Truth>) {
    simulate_with(config, |_| {})
}

/// [`simulate`], calling `progress` with the index of each sample made.
pub fn simulate_with(
    config: &SimulationConfig,
    mut progress: impl FnMut(u64),
) -> (Vec<Sample>, Vec<Truth>) {
    let n = config.samples().min(1 << 24) as usize;
    let (mut samples, mut truth) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for step in Simulation::new(config.clone()) {
        samples.push(Sample {
            t: step.t,
            y: Some(vec![Some(step.y[0]), Some(step.y[1])]),
            u: Some(Control(vec![step.u])),
            sensor: None,
        });
        truth.push(Truth {
            t: step.t,
            x: step.x.to_vec(),
        });
        progress(step.index);
    }
    (samples, truth)
}

/// Replays `samples` through a fresh estimator of `model`; each estimate
/// gets the matching entry of `truth` (by position) as its `truth`.
pub fn estimate(model: &HtsModel, samples: &[Sample], truth: &[Truth]) -> Vec<Estimate> {
    estimate_with(&hts(model), samples, truth, |_| {})
}

fn hts(model: &HtsModel) -> Model {
    Model::Hts(model.clone())
}

/// [`estimate`] for any model, calling `progress` with the (1-based) index
/// of each sample done.
pub fn estimate_with(
    model: &Model,
    samples: &[Sample],
    truth: &[Truth],
    mut progress: impl FnMut(u64),
) -> Vec<Estimate> {
    let mut est = Estimator::new(model);
    let mut out = Vec::with_capacity(samples.len());
    for (i, sample) in samples.iter().enumerate() {
        est.step(&sample.measurement())
            .expect("simulated samples are valid");
        let mut e = Estimate::of(&est);
        e.truth = truth.get(i).map(|x| x.x.clone());
        out.push(e);
        progress(i as u64 + 1);
    }
    out
}

/// Simulates `config` and estimates with `model`; `progress` gets the index
/// of each sample estimated.
pub fn run(config: &SimulationConfig, model: &HtsModel, progress: impl Fn(u64)) -> Run {
    let (samples, truth) = simulate(config);
    let estimates = estimate_with(&hts(model), &samples, &truth, progress);
    Run {
        samples,
        truth,
        estimates,
    }
}

/// The two estimators of `sved simulate`: the paper's model with constant
/// bounds, and the same with identification whose MMAE measurement noise
/// matches `config` (docs/estimator.md section 5).
pub fn models(config: &SimulationConfig) -> (HtsModel, HtsModel) {
    let constant = HtsModel::paper();
    let mut identified = constant.clone();
    let mut id = IdentificationConfig::defaults_for(identified.mass_range);
    let v = config.matched_measurement_noise();
    id.measurement_noise = nalgebra::Matrix2::new(v[0], 0.0, 0.0, v[1]);
    identified.identification = Some(id);
    (constant, identified)
}

fn write_jsonl<T: serde::Serialize>(path: &Path, items: &[T]) -> Result<()> {
    write_lines(path, items, |w, it| Ok(serde_json::to_writer(w, it)?))
}

/// Writes estimates as JSON lines without their `truth` (that is in truth.jsonl).
pub(super) fn write_estimates(path: &Path, estimates: &[Estimate]) -> Result<()> {
    // Numbered as a session numbers the estimates of its samples.
    let numbered: Vec<Estimate> = (1..)
        .zip(estimates)
        .map(|(seq, e)| Estimate {
            seq: Some(seq),
            truth: None,
            ..e.clone()
        })
        .collect();
    write_lines(path, &numbered, |w, e| Ok(serde_json::to_writer(w, e)?))
}

fn write_lines<T>(
    path: &Path,
    items: &[T],
    mut one: impl FnMut(&mut BufWriter<File>, &T) -> Result<()>,
) -> Result<()> {
    let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = BufWriter::new(f);
    for it in items {
        one(&mut w, it)?;
        w.write_all(b"\n")?;
    }
    w.flush()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Writes the three JSON-lines files of a run into `dir`.
pub fn write_run(dir: &Path, run: &Run) -> Result<()> {
    write_files(dir, &run.samples, &run.truth, &run.estimates)
}

/// samples.jsonl, truth.jsonl and estimates.jsonl (without `truth`) in `dir`.
pub(super) fn write_files(
    dir: &Path,
    samples: &[Sample],
    truth: &[Truth],
    es: &[Estimate],
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_jsonl(&dir.join("samples.jsonl"), samples)?;
    write_jsonl(&dir.join("truth.jsonl"), truth)?;
    write_estimates(&dir.join("estimates.jsonl"), es)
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
    /// Put the estimates with online identification (the MMAE narrowing the
    /// SVE's bounds) in estimates.jsonl, not those with constant bounds;
    /// both are always computed.
    #[arg(long)]
    pub identification: bool,
    /// Sinusoidal disturbance on theta: AMPLITUDE,FREQUENCY (rad, Hz).
    #[arg(long, value_parser = parse_pair)]
    pub disturbance: Option<(f64, f64)>,
    /// Measurement-noise standard deviations, one per output: SD,SD,...
    /// (the HTS: SD_THETA,SD_RATE; with --model: default the square roots of
    /// identification's V, else 0.01).
    #[arg(long, value_parser = parse_list)]
    pub noise: Option<Numbers>,
    /// The model to simulate and estimate with (a JSON file, any kind): its
    /// true system is run at --theta (parametric) and its estimates written
    /// with identification as the model says and without. Default: the
    /// paper's HTS.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The true parameter of a parametric model (within its grid); for an
    /// HTS model, the rider's mass (as --mass).
    #[arg(long)]
    pub theta: Option<f64>,
    /// Process-noise intensities, one per column of b1 (--model linear or
    /// parametric; default the square roots of identification's W, else 0).
    #[arg(long, value_parser = parse_list)]
    pub process_noise: Option<Numbers>,
    /// The control (--model linear or parametric): zero, step:A, sine:A,HZ,
    /// multisine or multisine:A (the default, peak about 1).
    #[arg(long)]
    pub input: Option<crate::wire::simulation::InputSpec>,
    /// Sample period, s (--model linear or parametric; default 0.01).
    #[arg(long)]
    pub period: Option<f64>,
    /// The forgetting rate lambda (1/s) of the estimators, overriding the
    /// model's (default: the model's own; the paper's HTS: 0).
    #[arg(long)]
    pub forgetting: Option<f64>,
    /// The pair of states the set is drawn on (--model): I,J counted from 0.
    #[arg(long, value_parser = parse_plane, default_value = "0,1")]
    pub plane: (usize, usize),
    /// True initial state: THETA,RATE (rad, rad/s); default 0,0.
    #[arg(long, value_parser = parse_state)]
    pub initial: Option<(f64, f64)>,
    /// Output directory: samples.jsonl, truth.jsonl, estimates.jsonl (the
    /// mode asked for), estimates_constant.jsonl or
    /// estimates_identification.jsonl (the other mode, same samples) and
    /// fig04_theta.png ... fig13_ellipses.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Skip the PNG figures (and the extra 50 and 100 kg runs they need).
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

/// A comma-separated list of numbers given to one flag.
#[derive(Clone, Debug, PartialEq)]
pub struct Numbers(pub Vec<f64>);

/// Comma-separated finite numbers >= 0.
fn parse_list(s: &str) -> Result<Numbers, String> {
    s.split(',')
        .map(|a| {
            let v: f64 = a.trim().parse().map_err(|e| format!("{a}: {e}"))?;
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(format!("{a}: must be finite and >= 0"))
            }
        })
        .collect::<Result<_, _>>()
        .map(Numbers)
}

fn parse_plane(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s.split_once(',').ok_or("expected two state indices: I,J")?;
    let a: usize = a.trim().parse().map_err(|e| format!("{a}: {e}"))?;
    let b: usize = b.trim().parse().map_err(|e| format!("{b}: {e}"))?;
    if a == b {
        return Err("the two states must differ".into());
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

/// Sample count from which a run shows a progress bar (on a terminal).
pub const LONG_RUN_SAMPLES: u64 = 10_000;

pub(super) fn progress_bar(samples: u64, passes: u64) -> ProgressBar {
    if samples < LONG_RUN_SAMPLES || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(samples * passes), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template("{msg:32} [{bar:40}] {percent:>3}% (eta {eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

impl SimulateArgs {
    /// The simulation the arguments describe (after [`Self::check`]).
    pub fn config(&self) -> SimulationConfig {
        let mut config = SimulationConfig {
            mass: self.mass,
            duration: self.duration,
            seed: self.seed,
            ..SimulationConfig::default()
        };
        if let Some((amp, freq)) = self.disturbance {
            config.disturbance[0] = Sinusoid {
                amplitude: amp,
                frequency: freq,
            };
        }
        if let Some((th, rate)) = self.initial {
            config.initial_state = [th, rate];
        }
        if let Some([s1, s2]) = self.noise.as_ref().map(|n| &n.0[..]) {
            config.noise_sd = [*s1, *s2];
        }
        config
    }

    /// Rejects a mass or duration out of range, and options that do not
    /// go with the HTS.
    pub fn check(&self) -> Result<()> {
        if !(self.mass.is_finite() && self.mass > 0.0) {
            bail!("--mass must be a positive number");
        }
        if let Some(Numbers(noise)) = &self.noise
            && noise.len() != 2
        {
            bail!(
                "--noise: the HTS has 2 outputs (SD_THETA,SD_RATE), got {} numbers",
                noise.len()
            );
        }
        for (flag, given) in [
            ("--theta", self.theta.is_some()),
            ("--process-noise", self.process_noise.is_some()),
            ("--input", self.input.is_some()),
            ("--period", self.period.is_some()),
        ] {
            if given {
                bail!("{flag} goes with --model (a linear or parametric model)");
            }
        }
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 86_400.0) {
            bail!("--duration must be in (0, 86400] s");
        }
        Ok(())
    }
}

/// The --forgetting flag, checked.
pub(super) fn forgetting(a: &SimulateArgs) -> Result<Option<f64>> {
    match a.forgetting {
        Some(l) if !(l.is_finite() && l >= 0.0) => {
            bail!("--forgetting must be a finite number >= 0 (1/s)")
        }
        other => Ok(other),
    }
}

/// Runs `sved simulate`.
pub fn command(a: SimulateArgs) -> Result<()> {
    if let Some(path) = a.model.clone() {
        return super::simulate_model::command(a, &path);
    }
    a.check()?;
    let config = a.config();
    let (mut constant_model, mut id_model) = models(&config);
    if let Some(lambda) = forgetting(&a)? {
        constant_model.forgetting = lambda;
        id_model.forgetting = lambda;
    }
    run_hts(&a, &config, &constant_model, &id_model)
}

/// The HTS simulation of `config`, estimated with `constant_model` and
/// `id_model`, written as `a` asks.
pub(super) fn run_hts(
    a: &SimulateArgs,
    config: &SimulationConfig,
    constant_model: &HtsModel,
    id_model: &HtsModel,
) -> Result<()> {
    let passes = if a.no_figures { 3 } else { 7 };
    let bar = progress_bar(config.samples(), passes);
    let tick = |_| bar.inc(1);

    bar.set_message("simulating");
    let (samples, truth) = simulate_with(config, tick);
    if (samples.len() as u64) < config.samples() {
        let t = samples.last().map_or(0.0, |s| s.t);
        bar.suspend(|| eprintln!("warning: the plant fell after t = {t} s; the run stops there"));
    }
    bar.set_message("estimating, constant bounds");
    let constant = estimate_with(&hts(constant_model), &samples, &truth, tick);
    bar.set_message("estimating, identification");
    let identified = estimate_with(&hts(id_model), &samples, &truth, tick);

    let (asked, other, other_name) = if a.identification {
        (&identified, &constant, "estimates_constant.jsonl")
    } else {
        (&constant, &identified, "estimates_identification.jsonl")
    };
    write_files(&a.out, &samples, &truth, asked)?;
    write_estimates(&a.out.join(other_name), other)?;
    drop((samples, truth));
    let masses = id_model
        .identification
        .as_ref()
        .map_or(Vec::new(), |id| id.masses.clone());
    let summary = summary(&constant, &identified, &masses);

    if !a.no_figures {
        let constant = plots::thin(constant, plots::MAX_POINTS);
        let identified = plots::thin(identified, plots::MAX_POINTS);
        let extra = |mass: f64| {
            bar.set_message(format!("simulating, {mass} kg"));
            let cfg = SimulationConfig {
                mass,
                ..config.clone()
            };
            let (s, t) = simulate_with(&cfg, tick);
            let es = estimate_with(&hts(id_model), &s, &t, tick);
            plots::thin(es, plots::MAX_POINTS)
        };
        let (lo, hi) = id_model.mass_range;
        let light = extra(lo);
        let heavy = extra(hi);
        bar.set_message("drawing figures");
        let run = |mass, estimates| RunRef { mass, estimates };
        plots::write_figures(
            &a.out,
            &FigureInput {
                constant: run(config.mass, &constant),
                identification: run(config.mass, &identified),
                light: run(lo, &light),
                heavy: run(hi, &heavy),
                masses: &masses,
            },
        )?;
    }
    bar.finish_and_clear();
    eprintln!("{summary}");
    Ok(())
}

/// One line: the area of the set at the end with and without
/// identification, their ratio, and the most probable mass at the end.
pub fn summary(constant: &[Estimate], identified: &[Estimate], masses: &[f64]) -> String {
    let area = |es: &[Estimate]| es.last().and_then(|e| e.volume);
    let fmt = |es: &[Estimate]| match es.last() {
        Some(e) if e.verifiable && !e.realizable => "0 (empty: not realizable)".to_string(),
        _ => area(es).map_or("n/a".to_string(), |v| format!("{v:.5}")),
    };
    let (ac, ai) = (area(constant), area(identified));
    let ratio = match (ac, ai) {
        (Some(c), Some(i)) if c > 0.0 => format!("{:.3}", i / c),
        _ => "n/a".into(),
    };
    let t = identified.last().or(constant.last()).map_or(0.0, |e| e.t);
    let id = identified.last().and_then(|e| e.identification.as_ref());
    let best = id.and_then(|id| {
        let (k, p) = id
            .probabilities()
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))?;
        Some(format!(
            "most probable mass {} kg (p = {p:.3}, mean {:.2} kg)",
            masses.get(k).copied().unwrap_or(f64::NAN),
            id.mean_std().0
        ))
    });
    format!(
        "simulate: {} samples, area at t = {t:.2} s: constant bounds {}, identification {} \
         (ratio {ratio}); {}",
        identified.len().max(constant.len()),
        fmt(constant),
        fmt(identified),
        best.unwrap_or_else(|| "no identification".into())
    )
}
