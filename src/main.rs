use anyhow::{Result, bail};
use clap::{Parser, Subcommand};

use sved::cli;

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
    Replay(cli::replay::ReplayArgs),
    /// Simulate the HTS, estimate, and write samples, truth, estimates and figures.
    Simulate(cli::simulate::SimulateArgs),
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
        Some(Command::Replay(a)) => cli::replay::command(a),
        Some(Command::Simulate(a)) => cli::simulate::command(a),
        None => bail!("no command given; see --help"),
    }
}
