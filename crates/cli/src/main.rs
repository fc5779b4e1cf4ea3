//! `terrastride`: proprioceptive terrain characterisation and online gait adaptation for
//! legged robots. This binary parses, validates, calls the libraries, and reports errors once.

use std::io::Write;

use clap::{Parser, Subcommand};

mod compare;
#[cfg(unix)]
mod emulate;
mod engines;
mod experiments;
mod fit;
mod maps;
mod replay;
mod ros2;
mod run;
mod scan;
mod signals;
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
    /// Reproduce the paper's experiments on the simulator (four terrains, both objectives,
    /// five seeds) into a report with tables and figures. Takes a few minutes.
    Reproduce(experiments::ReproduceArgs),
    /// Join the parts of a `reproduce` run split with --shard K/N (run on several machines)
    /// into the report one run would have written, result for result.
    Merge(experiments::MergeArgs),
    /// Characterise a terrain: sweeps of leg height and stride with Table 2-style trends.
    Characterise(experiments::CharacteriseArgs),
    /// Adapt the gait online with the Dual EKF on a simulated terrain and report %c_T.
    Adapt(experiments::AdaptArgs),
    /// Find the best fixed gait on a terrain by cost of transport.
    Optimum(experiments::OptimumArgs),
    /// Fit the power-law terrain models to characterisation data and solve the gait problem.
    Fit(fit::FitArgs),
    /// List the Dynamixel servos on a serial bus, with model number and firmware.
    Scan(scan::ScanArgs),
    /// Walk a real PhantomX over its Dynamixel bus (safe start and stop), characterise the
    /// ground each cycle and, with --adapt, adapt the gait; the same loop as in simulation.
    ///
    /// Ctrl-C, SIGTERM and SIGHUP (a `kill`, `systemctl stop`, a closed terminal) all stop
    /// safely: ramp to the neutral stance, hold it, switch the torque off and read it back; a
    /// second Ctrl-C more than 0.5 s into that stop switches the torque off at once. Exit status: 0 when the
    /// walk ran its full --duration, 3 when it stopped safely before (a signal or a servo
    /// fault; the report says which), 1 on an error, 2 on a usage error.
    Run(run::RunArgs),
    /// Emulate the robot's servo bus: 18 AX-12A servos answering Dynamixel Protocol 1.0 on a
    /// pseudo-terminal, backed by the simulated PhantomX, to try the bus tools without a robot.
    ///
    /// It prints the pseudo-terminal's path alone on the first line of stdout, then serves
    /// the bus until --duration is up or Ctrl-C. Open that path as the serial port:
    /// `terrastride scan --port <path>` lists the 18 servos (IDs in Trossen's PhantomX
    /// numbering, LF coxa/femur/tibia = 1/3/5, RF = 2/4/6), and later `terrastride run --port <path>`
    /// drives the robot through it. Any Dynamixel tool that opens a serial port works too.
    ///
    /// Behind the bus the robot stands on the chosen terrain in real time: the physics runs
    /// in the background whether or not anyone polls. A servo reports its joint's true angle,
    /// speed and output torque as Present Position, Speed and Load, the supply voltage and 35
    /// °C. Writing Goal Position and Torque Enable moves the joint (torque off or Torque
    /// Limit 0 leaves it limp; a lower Torque Limit caps its drive); until a servo is written
    /// to, its joint holds the neutral stance. Note that the control tables start as a
    /// factory AX-12A's (Goal Position 512, torque off), so enabling torque before writing
    /// goals sends the joints to the centre of their range. Moving Speed and the compliance
    /// registers are not modelled.
    ///
    /// Once a second a status line goes to stderr (simulated time, the physics' real-time
    /// factor, distance walked, bus current, packets); at the end, a summary to stdout
    /// (distance, speed, heading drift, mean bus current, emulator counters), or JSON with
    /// --json. Faults: --corrupt spoils a fraction of every servo's replies, --silent mutes a
    /// servo for good or for a while.
    #[cfg(unix)]
    Emulate(emulate::EmulateArgs),
    /// Replay a log: an MCAP log of `adapt --record`, `characterise --record` or `run --record` through the
    /// pipeline, checked bit for bit; or a robot's own CSV log or ROS 2 bag (with a robot map): per-cycle slippage, sinkage and
    /// resistance per leg and robot, cycle periods, gait-phase plots.
    Replay(replay::ReplayArgs),
    /// Compare runs: is this ground different? Replays each log (CSV or ROS 2 bag with a robot map, or
    /// terrastride's MCAP), summarises slippage, sinkage and resistance over the run, and
    /// tests every pair (Welch's t-test per characteristic) with a distance matrix (text,
    /// JSON, a heat map with --out). --halves compares each run's two halves too.
    Compare(compare::CompareArgs),
    /// Walk a fixed tripod gait on a simulated terrain and report distance, current, CoT and
    /// the characteristics of every gait cycle.
    Walk(walk::WalkArgs),
    /// Sim-to-sim agreement: the same gait, terrain and seed on rapier and on MuJoCo, side by
    /// side (distance, heading, current, c_T, the three characteristics), the gait `adapt`
    /// converges to on each, and which findings hold on both. Needs a build with the
    /// `mujoco` feature.
    Engines(engines::EnginesArgs),
    /// The terrain node on ROS 2: subscribes a robot's sensor_msgs/JointState (and
    /// nav_msgs/Odometry, sensor_msgs/BatteryState), runs the same pipeline as `replay` live
    /// and publishes per gait cycle terrastride_msgs/TerrainCharacteristics on
    /// /terrastride/characteristics, diagnostic_msgs/DiagnosticArray on /diagnostics and,
    /// with --adapt, the recommended terrastride_msgs/GaitParameters on /terrastride/gait.
    ///
    /// Pure Rust (no ROS install); needs a build with the `ros2` feature. Discovery stays on
    /// this host unless ROS_AUTOMATIC_DISCOVERY_RANGE or --discovery opens it; ROS_DOMAIN_ID
    /// picks the domain. Malformed or out-of-order messages are counted and skipped; joint
    /// states that stop are reported after --silence and the gait is held. Ctrl-C or SIGTERM
    /// stops it with a summary. See docs/ros2.md.
    Ros2(ros2::Ros2Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Reproduce(args) => experiments::reproduce(&args),
        Command::Merge(args) => experiments::merge(&args),
        Command::Characterise(args) => experiments::characterise(&args),
        Command::Adapt(args) => experiments::adapt(&args),
        Command::Optimum(args) => experiments::optimum(&args),
        Command::Fit(args) => fit::run(&args),
        Command::Scan(args) => scan::run(&args),
        Command::Run(args) => run::run(&args),
        #[cfg(unix)]
        Command::Emulate(args) => emulate::run(&args),
        Command::Walk(args) => walk::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Compare(args) => compare::run(&args),
        Command::Engines(args) => engines::run(&args),
        Command::Ros2(args) => ros2::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // A safe stop before the planned end: its report is out; say why, in the status too.
        // Written without panicking: after a hang-up stderr is gone, and the status must
        // still come out.
        Err(e) if e.is::<signals::StoppedEarly>() => {
            let _ = writeln!(std::io::stderr(), "{e:#}");
            std::process::ExitCode::from(signals::STOPPED_EARLY_EXIT_CODE)
        }
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
