//! `sved replay`: one Estimate per Sample, JSON lines in and out, from a
//! model's initial set or from a session's exported state (`--state`, what
//! `GET /v1/sessions/{id}/state` answers), which it continues bit for bit.

use std::io::{BufRead, BufReader, BufWriter, Read, Write};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::core::Estimator;
use crate::wire::state::parse_export;
use crate::wire::{ModelSpec, Sample, Stamp, write_stamped};

/// Reads a model file (`-` is not allowed for the model).
pub fn read_model(path: &str) -> Result<crate::core::Model> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading model {path}"))?;
    ModelSpec::from_json(&text).map_err(|e| anyhow::anyhow!("model {path}: {e}"))
}

/// Reads an exported state (`{"model", "state", "diagnostics"?}`) and
/// builds the estimator it describes.
pub fn read_state(path: &str) -> Result<Estimator> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading state {path}"))?;
    let e = parse_export(&text).map_err(|e| anyhow::anyhow!("state file {path}: {e}"))?;
    let mut est = Estimator::restore(&e.model, &e.state)
        .map_err(|err| anyhow::anyhow!("state file {path}: state: {err}"))?;
    est.set_diagnostics(e.diagnostics);
    Ok(est)
}

/// Samples per batch handed from the parsing thread to the estimating one.
const BATCH: usize = 512;

/// Streams samples from `input` through a fresh estimator into `output`.
/// A bad line stops the run with its line number and the reason, after the
/// estimates of the lines before it have been written. Parsing runs on the
/// calling thread; estimation and the JSON writing on a second one.
pub fn replay(
    model: &crate::core::Model,
    input: impl BufRead,
    output: impl Write + Send,
) -> Result<u64> {
    replay_from(Estimator::new(model), 0, input, output)
}

/// [`replay`] through `est` as it is (a restored state, say), its
/// estimates numbered from `seq_after + 1`.
pub fn replay_from(
    est: Estimator,
    seq_after: u64,
    input: impl BufRead,
    output: impl Write + Send,
) -> Result<u64> {
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<(usize, Sample)>>(8);
    std::thread::scope(|scope| {
        let estimator = scope.spawn(move || estimate_batches(est, seq_after, rx, output));
        let parsed = parse_lines(input, |batch| tx.send(batch).is_ok());
        drop(tx);
        // The estimator stops at its first bad sample, which comes before
        // any line the parser refused (the parser sends only good lines).
        let count = estimator.join().expect("estimating thread panicked")?;
        parsed?;
        Ok(count)
    })
}

/// Estimates every sample received and writes its Estimate as a JSON line.
fn estimate_batches(
    mut est: Estimator,
    seq_after: u64,
    rx: std::sync::mpsc::Receiver<Vec<(usize, Sample)>>,
    output: impl Write,
) -> Result<u64> {
    let mut out = BufWriter::with_capacity(1 << 16, output);
    let mut json = String::with_capacity(4096);
    let mut count = 0u64;
    let mut outcome = Ok(());
    let mut placed = Vec::new();
    'batches: for batch in rx {
        for (lineno, sample) in batch {
            let stepped = sample
                .measurement_of(est.sensors(), est.outputs(), &mut placed)
                .map_err(anyhow::Error::from)
                .and_then(|m| est.step(&m).map_err(anyhow::Error::from));
            if let Err(e) = stepped {
                outcome = Err(anyhow::anyhow!("line {lineno}: {e}"));
                break 'batches;
            }
            json.clear();
            // Numbered as a session numbers the estimates of these samples.
            write_stamped(&est, Stamp::seq(seq_after + count + 1), None, &mut json);
            json.push('\n');
            out.write_all(json.as_bytes())
                .context("writing estimates")?;
            count += 1;
        }
    }
    out.flush().context("writing estimates")?;
    outcome.map(|()| count)
}

/// Parses every non-blank line as a Sample, handing batches of (line number,
/// sample) to `sink` (which returns false when the consumer has gone).
fn parse_lines(
    input: impl BufRead,
    mut sink: impl FnMut(Vec<(usize, Sample)>) -> bool,
) -> Result<()> {
    let mut batch = Vec::with_capacity(BATCH);
    for (i, line) in input.lines().enumerate() {
        let lineno = i + 1;
        let line = line.map_err(|e| anyhow::anyhow!("line {lineno}: reading input: {e}"));
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                sink(batch);
                return Err(e);
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<Sample>(&line) {
            Ok(s) => batch.push((lineno, s)),
            Err(e) => {
                sink(batch);
                bail!("line {lineno}: invalid sample: {e}");
            }
        }
        if batch.len() == BATCH && !sink(std::mem::replace(&mut batch, Vec::with_capacity(BATCH))) {
            // The estimator stopped (a bad sample or a closed output): it reports why.
            return Ok(());
        }
    }
    sink(batch);
    Ok(())
}

/// Arguments of `sved replay`.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Model JSON file.
    #[arg(long, required_unless_present = "state", conflicts_with = "state")]
    pub model: Option<String>,
    /// A session's exported state (`GET /v1/sessions/{id}/state`, JSON): the
    /// run continues from it, with its model.
    #[arg(long)]
    pub state: Option<String>,
    /// Samples, JSON lines (`-` = stdin).
    #[arg(long, default_value = "-")]
    pub samples: String,
    /// Estimates, JSON lines (`-` = stdout).
    #[arg(long, default_value = "-")]
    pub output: String,
    /// Adds each sample's diagnostics (innovation, energy, budget share,
    /// log-likelihoods) to its estimate, as a session created with
    /// `"diagnostics": true` does (a `--state` export may turn them on too).
    #[arg(long)]
    pub diagnostics: bool,
    /// Numbers the estimates from N + 1 (their `seq`), as the session whose
    /// `--state` this is goes on numbering them (its `seq`, `GET
    /// /v1/sessions/{id}`); default: from 1.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seq_after: u64,
}

/// Runs `sved replay`.
pub fn command(a: ReplayArgs) -> Result<()> {
    let mut est = match (&a.state, &a.model) {
        (Some(state), _) => read_state(state)?,
        (None, Some(model)) => Estimator::new(&read_model(model)?),
        (None, None) => bail!("give --model or --state"),
    };
    if a.diagnostics {
        est.set_diagnostics(true);
    }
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
    replay_from(
        est,
        a.seq_after,
        BufReader::with_capacity(1 << 16, input),
        output,
    )?;
    Ok(())
}
