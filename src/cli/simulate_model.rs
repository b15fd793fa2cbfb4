//! `sved simulate --model MODEL.json`: any model. An HTS model runs the
//! HTS's nonlinear simulator (at --theta or --mass) and the paper's
//! figures; a linear or parametric model runs its true linear system (at
//! --theta) and is estimated as the model says and, where it identifies,
//! without identification too. Writes samples.jsonl, truth.jsonl,
//! estimates.jsonl (the model as given), estimates_constant.jsonl (without
//! identification) and the figures: every state with centre, bounds and
//! truth, the set projected on --plane, the MMAE posterior over the grid and
//! the coefficients' half-widths over time.

use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::prelude::{BLUE, RED};

use super::plots::{self, ellipse, image, series, states};
use super::simulate::{
    SimulateArgs, estimate_with, forgetting, models, progress_bar, run_hts, write_estimates,
    write_files,
};
use crate::core::Model;
use crate::core::linear_simulation::{LinearSimulation, LinearSimulationConfig, TruthOptions};
use crate::core::model::IdentificationConfig;
use crate::wire::{Control, Estimate, ModelSpec, Sample, Truth};

/// Runs `sved simulate --model path`.
pub fn command(a: SimulateArgs, path: &Path) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut spec: ModelSpec =
        serde_json::from_str(&text).with_context(|| format!("{}: not a model", path.display()))?;
    if let Some(lambda) = forgetting(&a)? {
        *forgetting_of(&mut spec) = Some(lambda);
    }
    let model = spec
        .validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 86_400.0) {
        bail!("--duration must be in (0, 86400] s");
    }
    match model {
        Model::Hts(h) => {
            let mut a = a;
            if let Some(theta) = a.theta.take() {
                a.mass = theta;
            }
            a.check()?;
            let config = a.config();
            let mut identified = h.clone();
            if identified.identification.is_none() {
                // The model has none: the paper's, matched to the run's noise.
                let mut id = IdentificationConfig::defaults_for(h.mass_range);
                id.measurement_noise = models(&config).1.identification.unwrap().measurement_noise;
                identified.identification = Some(id);
            }
            let mut constant = h;
            constant.identification = None;
            run_hts(&a, &config, &constant, &identified)
        }
        model => linear(&a, &model),
    }
}

fn forgetting_of(spec: &mut ModelSpec) -> &mut Option<f64> {
    match spec {
        ModelSpec::Hts(h) => &mut h.forgetting,
        ModelSpec::Linear(l) => &mut l.forgetting,
        ModelSpec::Parametric(p) => &mut p.forgetting,
    }
}

/// The linear or parametric model's run.
fn linear(a: &SimulateArgs, model: &Model) -> Result<()> {
    let n = model.states();
    let (i, j) = a.plane;
    if i >= n || j >= n {
        bail!("--plane {i},{j}: the model has {n} states (0 to {})", n - 1);
    }
    if a.disturbance.is_some() || a.initial.is_some() {
        bail!("--disturbance and --initial go with the HTS (no --model, or an hts model)");
    }
    let config = LinearSimulationConfig::of_model(
        model,
        TruthOptions {
            theta: a.theta,
            duration: a.duration,
            period: a.period,
            noise_sd: a.noise.clone().map(|n| n.0),
            process_noise_sd: a.process_noise.clone().map(|n| n.0),
            input: a
                .input
                .map(|i| i.signal())
                .transpose()
                .map_err(anyhow::Error::msg)?,
            initial_state: None,
            seed: a.seed,
        },
    )
    .map_err(|e| anyhow::anyhow!("--{}", e.to_string().replace('_', "-")))?;
    let planned = (config.duration / config.period + 1e-9).floor() as u64;
    let constant_model = without_identification(model);
    let passes = if constant_model.is_some() { 3 } else { 2 };
    let bar = progress_bar(planned, passes);
    let tick = |_| bar.inc(1);
    bar.set_message("simulating");
    let (samples, truth) = run_plant(config, tick);
    if (samples.len() as u64) < planned {
        let t = samples.last().map_or(0.0, |s| s.t);
        bar.suspend(|| {
            eprintln!("warning: the state overflowed after t = {t} s; the run stops there")
        });
    }
    bar.set_message("estimating");
    let asked = estimate_with(model, &samples, &truth, tick);
    let constant = constant_model.map(|m| {
        bar.set_message("estimating, without identification");
        estimate_with(&m, &samples, &truth, tick)
    });
    write_files(&a.out, &samples, &truth, &asked)?;
    if let Some(c) = &constant {
        write_estimates(&a.out.join("estimates_constant.jsonl"), c)?;
    }
    let summary = summary(model, &asked, constant.as_deref());
    if !a.no_figures {
        bar.set_message("drawing figures");
        let asked = plots::thin(asked, plots::MAX_POINTS);
        let constant = constant.map(|c| plots::thin(c, plots::MAX_POINTS));
        figures(a, model, &asked, constant.as_deref())?;
    }
    bar.finish_and_clear();
    eprintln!("{summary}");
    Ok(())
}

/// The same model without identification, if it has any.
fn without_identification(model: &Model) -> Option<Model> {
    match model {
        Model::Parametric(p) if p.identification.is_some() => {
            Some(Model::Parametric(p.without_identification()))
        }
        _ => None,
    }
}

/// The samples an estimator gets and the true states of a run.
fn run_plant(
    config: LinearSimulationConfig,
    mut progress: impl FnMut(u64),
) -> (Vec<Sample>, Vec<Truth>) {
    let (mut samples, mut truth) = (Vec::new(), Vec::new());
    for step in LinearSimulation::new(config) {
        samples.push(Sample {
            t: step.t,
            y: Some(step.y.iter().map(|v| Some(*v)).collect()),
            u: Some(Control(step.u)),
            sensor: None,
        });
        truth.push(Truth {
            t: step.t,
            x: step.x,
        });
        progress(step.index);
    }
    (samples, truth)
}

/// The parameter's name and the grid, for a parametric model.
fn parameter(model: &Model) -> Option<(String, &[f64])> {
    match model {
        Model::Parametric(p) => Some((p.name.clone().unwrap_or_else(|| "θ".into()), &p.grid[..])),
        _ => None,
    }
}

/// The figures of a linear or parametric run, into `a.out`.
fn figures(
    a: &SimulateArgs,
    model: &Model,
    asked: &[Estimate],
    constant: Option<&[Estimate]>,
) -> Result<()> {
    plots::register_font()?;
    let out = &a.out;
    let identifies = asked.iter().any(|e| e.identification.is_some());
    let at = match (parameter(model), a.theta) {
        (Some((name, _)), Some(theta)) => format!(", true {name} = {theta}"),
        _ => String::new(),
    };
    for state in 0..model.states() {
        let fig = states::labelled_state_figure(
            asked,
            state,
            format!("state x{}", state + 1),
            format!("State x{}: truth, SVE centre and set bounds{at}", state + 1),
            identifies,
        );
        series::draw(&out.join(format!("fig_state_x{}.png", state + 1)), &fig)?;
    }
    let (i, j) = a.plane;
    let t = asked.last().map_or(0.0, |e| e.t);
    let mut sets = Vec::new();
    if let Some(c) = constant {
        sets.push(ellipse::SetRef {
            estimates: c,
            label: "bounds of the whole grid",
            colour: BLUE,
        });
    }
    sets.push(ellipse::SetRef {
        estimates: asked,
        label: if identifies {
            "online identification"
        } else {
            "the model's bounds"
        },
        colour: RED,
    });
    ellipse::draw_sets(
        &out.join("fig_set.png"),
        &ellipse::Plane {
            title: format!(
                "The set at t = {t:.2} s projected on (x{}, x{}){at}",
                i + 1,
                j + 1
            ),
            states: (i, j),
            labels: (format!("state x{}", i + 1), format!("state x{}", j + 1)),
        },
        &sets,
    )?;
    if let (true, Some((name, grid))) = (identifies, parameter(model)) {
        let title =
            format!("MMAE probabilities over the grid of {name}{at} (lighter = more probable)");
        let g = image::Grid {
            values: grid,
            name: &name,
            unit: "",
        };
        image::draw_posterior(&out.join("fig_posterior.png"), asked, &g, title)?;
        let Model::Parametric(p) = model else {
            unreachable!("parameter() is parametric only")
        };
        let terms: Vec<String> = (0..p.a_terms.len())
            .map(|k| format!("a_terms[{k}]"))
            .chain((0..p.b2_terms.len()).map(|k| format!("b2_terms[{k}]")))
            .collect();
        let fig = states::half_width_figure(
            asked,
            &terms,
            format!("Half-widths of the coefficients over the identified interval{at}"),
        );
        series::draw(&out.join("fig_half_widths.png"), &fig)?;
    }
    Ok(())
}

/// One line: the volume (area) of the final set with and without
/// identification, their ratio, and the most probable grid point.
fn summary(model: &Model, asked: &[Estimate], constant: Option<&[Estimate]>) -> String {
    let fmt = |e: Option<&Estimate>| match e {
        Some(e) if e.verifiable && !e.realizable => "0 (empty: not realizable)".to_string(),
        Some(e) => e.volume.map_or("n/a".to_string(), |v| format!("{v:.5}")),
        None => "n/a".into(),
    };
    let what = if model.states() == 2 {
        "area"
    } else {
        "volume"
    };
    let last = asked.last();
    let t = last.map_or(0.0, |e| e.t);
    let mut line = format!(
        "simulate: {} samples, {what} of the set at t = {t:.2} s: ",
        asked.len()
    );
    match constant {
        Some(c) => {
            let ratio = match (c.last().and_then(|e| e.volume), last.and_then(|e| e.volume)) {
                (Some(c), Some(i)) if c > 0.0 => format!("{:.3}", i / c),
                _ => "n/a".into(),
            };
            line += &format!(
                "without identification {}, identification {} (ratio {ratio})",
                fmt(c.last()),
                fmt(last)
            );
        }
        None => line += &fmt(last),
    }
    if let (Some(id), Some((name, grid))) = (
        last.and_then(|e| e.identification.as_ref()),
        parameter(model),
    ) && let Some((k, p)) = id
        .probabilities()
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
    {
        line += &format!(
            "; most probable {name} {} (p = {p:.3}, mean {:.4})",
            grid[k],
            id.mean_std().0
        );
    }
    line
}
