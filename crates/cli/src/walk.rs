//! `terrastride walk`: walk a fixed tripod gait on the simulator and report what it measured.
//!
//! Millimetres at this edge (as the paper gives L_H and S_L); SI inside.

use std::path::PathBuf;

use std::io::Write;

use anyhow::bail;
use terrastride_core::binner::Estimate;
use terrastride_gait::cpg::GaitParams;
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::csv_log::CsvRecorder;

use crate::signals::{StopOnSignal, StopSignals};
use terrastride_lab::trial::{Observers, TrialObserver};
use terrastride_lab::walk::{WalkReport, WalkSpec, walk_on_sim};
use terrastride_sim::hexapod::TelemetryConfig;

/// Walk a fixed gait on a simulated terrain.
#[derive(clap::Args, Debug)]
pub struct WalkArgs {
    #[command(flatten)]
    pub terrain: crate::experiments::TerrainArgs,
    /// Leg height L_H, mm.
    #[arg(long, value_name = "MM")]
    pub leg_height: f64,
    /// Stride length S_L, mm.
    #[arg(long, value_name = "MM")]
    pub stride: f64,
    /// Step frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 1.0)]
    pub frequency: f64,
    /// Walking time, s.
    #[arg(long, value_name = "S")]
    pub duration: f64,
    /// Seed of every random element.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub engine: crate::experiments::EngineArgs,
    /// Servo polling rate, Hz per servo (1–1000).
    #[arg(long, value_name = "HZ", default_value_t = 25.0)]
    pub telemetry_rate: f64,
    /// Fraction of status packets dropped at random, in [0, 1).
    #[arg(long, value_name = "P", default_value_t = 0.10)]
    pub drop: f64,
    /// Physics step, ms, in [0.05, 2] (1 is the longest step within 5 % of a converged
    /// reference; see BENCHMARKS.md).
    #[arg(long, value_name = "MS", default_value_t = 1.0)]
    pub dt_ms: f64,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also write the telemetry (loads, measured positions) and the goals as a long-format
    /// CSV log (the file must not exist), replayable with `terrastride replay FILE --map
    /// builtin:phantomx`.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    // --record, --live: a walk's log is for viewing; replay re-runs adapt, characterise and run logs.
    #[command(flatten)]
    pub streams: crate::experiments::StreamArgs,
    #[command(flatten)]
    pub ros2: crate::ros2::SimRos2Args,
}

/// Run the subcommand.
pub fn run(args: &WalkArgs) -> anyhow::Result<()> {
    let terrain = args.terrain.load()?;
    let robot = RobotDescription::phantomx();
    let params = GaitParams {
        leg_height_m: args.leg_height * 1e-3,
        stride_m: args.stride * 1e-3,
        frequency_hz: args.frequency,
    };
    crate::experiments::check_gait(&robot, &params)?;
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        bail!("--duration must be in (0, 3600] s, got {}", args.duration);
    }
    if !(args.dt_ms.is_finite() && (0.05..=2.0).contains(&args.dt_ms)) {
        bail!(
            "--dt-ms must be in [0.05, 2] ms (shorter steps take hours of wall time, longer ones \
             are not stable), got {}",
            args.dt_ms
        );
    }
    if !(args.telemetry_rate.is_finite() && (1.0..=1000.0).contains(&args.telemetry_rate)) {
        bail!(
            "--telemetry-rate must be in [1, 1000] Hz per servo, got {}",
            args.telemetry_rate
        );
    }
    if !(args.drop.is_finite() && (0.0..1.0).contains(&args.drop)) {
        bail!("--drop must be in [0, 1), got {}", args.drop);
    }
    let mut spec = WalkSpec::new(terrain, params, args.duration, args.seed);
    spec.sim.engine = args.engine.engine()?;
    spec.sim.dt_s = args.dt_ms * 1e-3;
    spec.sim.telemetry = TelemetryConfig {
        rate_hz: args.telemetry_rate,
        drop_probability: args.drop,
        ..TelemetryConfig::paper()
    };

    let bar = if args.duration >= 5.0 {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "walking {bar:40} {percent:>3}% simulated, eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    let mut csv = args
        .csv
        .as_deref()
        .map(|p| CsvRecorder::create(p, &spec.robot))
        .transpose()?;
    let header = terrastride_lab::record::LogHeader {
        params: Some(params),
        engine: Some(spec.sim.engine),
        ..terrastride_lab::record::LogHeader::new("walk", &spec.terrain.name, args.seed)
    };
    let mut recorder = args.streams.open(&header, &spec.robot)?;
    let mut ros2 = crate::ros2::open_sim(&args.ros2, &spec.robot, params.frequency_hz)?;
    let mut observers: Vec<&mut dyn TrialObserver> = Vec::new();
    if let Some(r) = ros2.as_mut() {
        observers.push(r.as_mut());
    }
    if let Some(w) = &mut csv {
        observers.push(w);
    }
    if let Some(m) = &mut recorder {
        observers.push(m);
    }
    // With a log, a live server or ROS 2, a stop signal ends the walk and closes them
    // cleanly.
    let signals = if observers.is_empty() {
        None
    } else {
        Some(StopSignals::install()?)
    };
    let mut observers = Observers(observers);
    let progress = |f: f64| {
        if let Some(b) = &bar {
            b.set_position((f * 1000.0) as u64);
        }
    };
    let report = match signals {
        Some(signals) => {
            let mut observer = StopOnSignal {
                inner: &mut observers,
                signals,
            };
            walk_on_sim(&spec, &mut observer, progress)
        }
        None => walk_on_sim(&spec, &mut observers, progress),
    };
    drop(observers);
    // Close the log even when the walk failed: what it recorded up to there is intact.
    crate::experiments::close_recorder(recorder)?;
    if let Some(w) = csv {
        w.finish()?;
    }
    let report = report.map_err(crate::signals::stopped_early)?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let mut out = std::io::stdout().lock();
    let written = if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)
    } else {
        print_text(&mut out, &report)
    };
    match written {
        // A closed pipe (`| head`) is not an error of the walk.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}

fn fmt_est(e: &Option<Estimate>) -> String {
    match e {
        Some(e) => format!(
            "{:>7.4} [{:.4}, {:.4}] n={:<3}",
            e.value, e.ci95_lo, e.ci95_hi, e.samples
        ),
        None => format!("{:>7} {:>16} n={:<3}", "—", "", 0),
    }
}

fn print_text(out: &mut impl Write, r: &WalkReport) -> std::io::Result<()> {
    writeln!(
        out,
        "walk on {}: L_H {:.0} mm, S_L {:.0} mm, {:.2} Hz, {:.1} s, seed {}, engine {}",
        r.terrain,
        r.leg_height_m * 1e3,
        r.stride_m * 1e3,
        r.frequency_hz,
        r.duration_s,
        r.seed,
        r.engine
    )?;
    writeln!(
        out,
        "distance        {:.3} m forward ({:.1} % of the no-slip {:.3} m), {:+.3} m sideways",
        r.distance_m,
        100.0 * r.distance_m / r.no_slip_distance_m.max(1e-9),
        r.no_slip_distance_m,
        r.lateral_m
    )?;
    let window = match &r.window {
        Some(w) => format!("(cycles {}–{})", w.cycles[0], w.cycles[1] - 1),
        None => "(no whole cycle from cycle 2 on: walk longer for these)".to_string(),
    };
    let opt = |v: Option<f64>, p: usize| v.map_or("—".to_string(), |v| format!("{v:.p$}"));
    writeln!(out, "speed           {} m/s {window}", opt(r.speed_mps, 4))?;
    writeln!(out, "heading drift   {:+.2}°", r.heading_drift_deg)?;
    writeln!(
        out,
        "upright         {} (min body up-z {:.3})",
        if r.upright { "yes" } else { "NO" },
        r.min_up_z
    )?;
    writeln!(
        out,
        "bus current     {} A (mean) {window}",
        opt(r.mean_bus_current_a, 3)
    )?;
    writeln!(
        out,
        "cost of transp. {} {window}",
        opt(r.cost_of_transport, 3)
    )?;
    writeln!(
        out,
        "|torque| mean   coxa {:.3}, femur {:.3}, tibia {:.3} N·m",
        r.mean_abs_torque_nm[0], r.mean_abs_torque_nm[1], r.mean_abs_torque_nm[2]
    )?;
    writeln!(
        out,
        "feet (truth)    slip {:.4} m/s, sinkage {:.2} mm, in contact {:.0} %",
        r.feet.mean_slip_speed_mps,
        r.feet.mean_sinkage_m * 1e3,
        100.0 * r.feet.contact_fraction
    )?;
    writeln!(
        out,
        "telemetry       {:.1} Hz per servo delivered, {:.1} % lost",
        r.telemetry_rate_hz,
        100.0 * r.drop_fraction
    )?;
    writeln!(
        out,
        "simulation      {} steps in {:.2} s wall, real-time factor {:.1}×",
        r.steps, r.wall_s, r.real_time_factor
    )?;
    writeln!(out)?;
    writeln!(
        out,
        "cycle  {:<38} {:<38} {:<38} {:>7} {:>8}",
        "slippage 1/(N·m) [95 %]",
        "sinkage N·m [95 %]",
        "resistance N·m [95 %]",
        "c_T",
        "current A"
    )?;
    for c in &r.cycles {
        let k = &c.characteristics;
        let e = c.energy.as_ref();
        writeln!(
            out,
            "{:>5}  {:<38} {:<38} {:<38} {:>7} {:>8}",
            k.cycle,
            fmt_est(&k.robot.slippage),
            fmt_est(&k.robot.sinkage),
            fmt_est(&k.robot.resistance),
            opt(e.and_then(|e| e.cost_of_transport), 3),
            opt(e.map(|e| e.mean_current_a), 3),
        )?;
    }
    writeln!(
        out,
        " mean  {:<38} {:<38} {:<38}",
        opt(r.means.slippage, 4),
        opt(r.means.sinkage, 4),
        opt(r.means.resistance, 4)
    )?;
    Ok(())
}
