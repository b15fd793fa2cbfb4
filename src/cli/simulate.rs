//! `sved simulate`: runs the HTS simulator through the estimator and writes
//! samples.jsonl, truth.jsonl and estimates.jsonl.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};

use crate::core::Estimator;
use crate::core::model::HtsModel;
use crate::core::simulation::{Simulation, SimulationConfig};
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
        est.step(&sample.measurement()).expect("simulated samples are valid");
        let mut e = Estimate::of(&est);
        e.truth = Some(step.x.to_vec());
        run.estimates.push(e);
        run.truth.push(Truth { t: step.t, x: step.x.to_vec() });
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
