//! `sved replay`: one Estimate per Sample, JSON lines in and out.

use std::io::{BufRead, BufReader, BufWriter, Read, Write};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::core::Estimator;
use crate::wire::{Estimate, ModelSpec, Sample};

/// Reads a model file (`-` is not allowed for the model).
pub fn read_model(path: &str) -> Result<crate::core::Model> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading model {path}"))?;
    ModelSpec::from_json(&text).map_err(|e| anyhow::anyhow!("model {path}: {e}"))
}

/// Streams samples from `input` through a fresh estimator into `output`.
/// A bad line stops the run with its line number and the reason.
pub fn replay(model: &crate::core::Model, input: impl BufRead, output: impl Write) -> Result<u64> {
    let mut est = Estimator::new(model);
    let mut out = BufWriter::with_capacity(1 << 16, output);
    let mut count = 0u64;
    for (i, line) in input.lines().enumerate() {
        let lineno = i + 1;
        let line = line.with_context(|| format!("line {lineno}: reading input"))?;
        if line.trim().is_empty() {
            continue;
        }
        let sample: Sample = match serde_json::from_str(&line) {
            Ok(s) => s,
            Err(e) => bail!("line {lineno}: invalid sample: {e}"),
        };
        if let Err(e) = est.step(&sample.measurement()) {
            bail!("line {lineno}: {e}");
        }
        serde_json::to_writer(&mut out, &Estimate::of(&est))?;
        out.write_all(b"\n")?;
        count += 1;
    }
    out.flush()?;
    Ok(count)
}

/// Arguments of `sved replay`.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Model JSON file.
    #[arg(long)]
    pub model: String,
    /// Samples, JSON lines (`-` = stdin).
    #[arg(long, default_value = "-")]
    pub samples: String,
    /// Estimates, JSON lines (`-` = stdout).
    #[arg(long, default_value = "-")]
    pub output: String,
}

/// Runs `sved replay`.
pub fn command(a: ReplayArgs) -> Result<()> {
    let model = read_model(&a.model)?;
    let input: Box<dyn Read> = if a.samples == "-" {
        Box::new(std::io::stdin().lock())
    } else {
        Box::new(
            std::fs::File::open(&a.samples).map_err(|e| anyhow::anyhow!("{}: {e}", a.samples))?,
        )
    };
    let output: Box<dyn Write> = if a.output == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(
            std::fs::File::create(&a.output).map_err(|e| anyhow::anyhow!("{}: {e}", a.output))?,
        )
    };
    replay(&model, BufReader::with_capacity(1 << 16, input), output)?;
    Ok(())
}
