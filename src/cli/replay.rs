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

/// Estimates per batch handed from the estimating thread to the writer.
const BATCH: usize = 512;

/// Streams samples from `input` through a fresh estimator into `output`.
/// A bad line stops the run with its line number and the reason, after the
/// estimates of the lines before it have been written. Parsing and estimation
/// run on the calling thread, serialisation on a second one.
pub fn replay(
    model: &crate::core::Model,
    input: impl BufRead,
    output: impl Write + Send,
) -> Result<u64> {
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<Estimate>>(8);
    std::thread::scope(|scope| {
        let writer = scope.spawn(move || -> Result<()> {
            let mut out = BufWriter::with_capacity(1 << 16, output);
            for batch in rx {
                for e in &batch {
                    serde_json::to_writer(&mut out, e)?;
                    out.write_all(b"\n")?;
                }
            }
            out.flush()?;
            Ok(())
        });
        let result = estimate_lines(model, input, |batch| tx.send(batch).is_ok());
        drop(tx);
        let written = writer.join().expect("writer thread panicked");
        let count = result?;
        written.context("writing estimates")?;
        Ok(count)
    })
}

/// Parses and estimates every line, handing batches of estimates to `sink`
/// (which returns false when the consumer has gone).
fn estimate_lines(
    model: &crate::core::Model,
    input: impl BufRead,
    mut sink: impl FnMut(Vec<Estimate>) -> bool,
) -> Result<u64> {
    let mut est = Estimator::new(model);
    let mut batch = Vec::with_capacity(BATCH);
    let mut count = 0u64;
    let mut outcome = Ok(());
    for (i, line) in input.lines().enumerate() {
        let lineno = i + 1;
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                outcome = Err(anyhow::anyhow!("line {lineno}: reading input: {e}"));
                break;
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        let sample: Sample = match serde_json::from_str(&line) {
            Ok(s) => s,
            Err(e) => {
                outcome = Err(anyhow::anyhow!("line {lineno}: invalid sample: {e}"));
                break;
            }
        };
        if let Err(e) = est.step(&sample.measurement()) {
            outcome = Err(anyhow::anyhow!("line {lineno}: {e}"));
            break;
        }
        batch.push(Estimate::of(&est));
        count += 1;
        if batch.len() == BATCH && !sink(std::mem::replace(&mut batch, Vec::with_capacity(BATCH))) {
            bail!("output closed");
        }
    }
    if !batch.is_empty() {
        sink(batch);
    }
    outcome.map(|_| count)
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
    let output: Box<dyn Write + Send> = if a.output == "-" {
        Box::new(std::io::stdout())
    } else {
        Box::new(
            std::fs::File::create(&a.output).map_err(|e| anyhow::anyhow!("{}: {e}", a.output))?,
        )
    };
    replay(&model, BufReader::with_capacity(1 << 16, input), output)?;
    Ok(())
}
