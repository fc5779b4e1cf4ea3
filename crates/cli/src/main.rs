//! `terrastride`: proprioceptive terrain characterisation and online gait adaptation for
//! legged robots. This binary parses, validates, calls the libraries, and reports errors once.

use clap::{Parser, Subcommand};

mod fit;
mod replay;
mod scan;
mod walk;

/// Feel the terrain through the servos, adapt the gait to it.
///
/// terrastride implements Williamson, Kottege & Moghadam, "Terrain Characterisation and Gait
/// Adaptation by a Hexapod Robot" (ACRA 2016): a time-invariant gait phase, the terrain
/// characteristics slippage, sinkage and resistance, power-law terrain models and a Dual
/// Extended Kalman Filter that adapts leg height and stride length online.
#[derive(Parser, Debug)]
#[command(name = "terrastride", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fit the power-law terrain models to characterisation data and solve the gait problem.
    Fit(fit::FitArgs),
    /// List the Dynamixel servos on a serial bus, with model number and firmware.
    Scan(scan::ScanArgs),
    /// Characterise terrain from a robot's own log (CSV with a robot map): per-cycle
    /// slippage, sinkage and resistance per leg and robot, cycle periods, gait-phase plots.
    Replay(replay::ReplayArgs),
    /// Walk a fixed tripod gait on a simulated terrain and report distance, current, CoT and
    /// the characteristics of every gait cycle.
    Walk(walk::WalkArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Fit(args) => fit::run(&args),
        Command::Scan(args) => scan::run(&args),
        Command::Walk(args) => walk::run(&args),
        Command::Replay(args) => replay::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
