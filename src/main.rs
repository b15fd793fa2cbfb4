use std::io::{BufReader, Read, Write};
use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, Parser, Subcommand};

use sved::cli;
use sved::core::model::{HtsModel, IdentificationConfig};
use sved::core::simulation::{Sinusoid, SimulationConfig};

/// Set-valued state estimation with online model identification.
#[derive(Parser)]
#[command(name = "sved", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Replay a JSON-lines file of samples through a model; one Estimate per line out.
    Replay(ReplayArgs),
    /// Simulate the HTS, estimate, and write samples, truth, estimates and figures.
    Simulate(SimulateArgs),
}

#[derive(Args)]
struct ReplayArgs {
    /// Model JSON file.
    #[arg(long)]
    model: String,
    /// Samples, JSON lines (`-` = stdin).
    #[arg(long, default_value = "-")]
    samples: String,
    /// Estimates, JSON lines (`-` = stdout).
    #[arg(long, default_value = "-")]
    output: String,
}

#[derive(Args)]
struct SimulateArgs {
    /// True rider mass, kg.
    #[arg(long, default_value_t = 75.0)]
    mass: f64,
    /// Length of the run, s.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Narrow the SVE's bounds online with the MMAE.
    #[arg(long)]
    identification: bool,
    /// Sinusoidal disturbance on theta: AMPLITUDE,FREQUENCY (rad, Hz).
    #[arg(long, value_parser = parse_pair)]
    disturbance: Option<(f64, f64)>,
    /// Measurement-noise standard deviations: SD_THETA,SD_RATE.
    #[arg(long, value_parser = parse_pair)]
    noise: Option<(f64, f64)>,
    /// True initial state: THETA,RATE (rad, rad/s); default 0,0.
    #[arg(long, value_parser = parse_state)]
    initial: Option<(f64, f64)>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Skip the PNG figures.
    #[arg(long)]
    no_figures: bool,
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
    let (a, b) = s.split_once(',').ok_or("expected two numbers: THETA,RATE")?;
    let a: f64 = a.trim().parse().map_err(|e| format!("{a}: {e}"))?;
    let b: f64 = b.trim().parse().map_err(|e| format!("{b}: {e}"))?;
    if !(a.is_finite() && b.is_finite()) {
        return Err("both numbers must be finite".into());
    }
    Ok((a, b))
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Replay(a)) => replay(a),
        Some(Command::Simulate(a)) => simulate(a),
        None => bail!("no command given; see --help"),
    }
}

fn replay(a: ReplayArgs) -> Result<()> {
    let model = cli::replay::read_model(&a.model)?;
    let input: Box<dyn Read> = if a.samples == "-" {
        Box::new(std::io::stdin().lock())
    } else {
        Box::new(std::fs::File::open(&a.samples).map_err(|e| anyhow::anyhow!("{}: {e}", a.samples))?)
    };
    let output: Box<dyn Write> = if a.output == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(std::fs::File::create(&a.output).map_err(|e| anyhow::anyhow!("{}: {e}", a.output))?)
    };
    cli::replay::replay(&model, BufReader::with_capacity(1 << 16, input), output)?;
    Ok(())
}

fn simulate(a: SimulateArgs) -> Result<()> {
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
        config.disturbance[0] = Sinusoid { amplitude: amp, frequency: freq };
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
    let run = cli::simulate::run(&config, &model, |_| {});
    cli::simulate::write_run(&a.out, &run)?;
    let _ = a.no_figures;
    Ok(())
}
