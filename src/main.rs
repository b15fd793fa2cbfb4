//! The `sved` binary: parses the command line and runs a subcommand of
//! `sved::cli` (`sved serve` without one).

use anyhow::Result;
use clap::{Parser, Subcommand};

use sved::cli;

// glibc's malloc spends a fifth of the server's time on its 1-2 KB estimate
// strings (consolidating fastbins on every large-bin request); mimalloc does not.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Set-valued state estimation with online model identification.
///
/// Without a subcommand: `sved serve` with its defaults (and SVED_... variables).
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
    /// Serve sessions over HTTP and WebSocket (the default without a subcommand).
    Serve(cli::serve::ServeArgs),
    /// Load-test a server: N sessions streaming samples over WebSocket.
    Load(cli::load::LoadArgs),
    /// GET a URL and exit 0 on a 2xx answer (container health checks).
    Probe(cli::probe::ProbeArgs),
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
        Some(Command::Serve(a)) => cli::serve::command(a),
        Some(Command::Load(a)) => cli::load::command(a),
        Some(Command::Probe(a)) => cli::probe::command(a),
        None => cli::serve::command(cli::serve::ServeArgs::from_env()?),
    }
}
