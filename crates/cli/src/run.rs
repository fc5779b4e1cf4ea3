//! `terrastride run`: walk a real PhantomX over its Dynamixel bus, characterise the ground
//! and (with `--adapt`) adapt the gait, with the same loop as in simulation.
//!
//! Order of events: open the port; PING every servo of the robot description (all must
//! answer, or nothing moves); listen with the torque off and take the pose; ramp slowly to
//! the gait's start pose; walk for `--duration` (adapting after `--initial-cycles`); then,
//! at the end, on Ctrl-C or on a servo fault (an overload, overheating or voltage flag, or a
//! servo silent for `--max-silence`), ramp to the neutral stance, hold it for `--hold`, and
//! switch every servo's torque off. Every sample that arrives is recorded with `--record`.
//! SIGTERM and SIGHUP (a `kill`, a closed terminal) stop the same way as Ctrl-C. The exit
//! A Ctrl-C pressed again more than half a second into the stop abandons the ramp and hold
//! and switches the torque off at once. The exit
//! status is 0 only when the walk ran its full `--duration`; a safe stop before it (a
//! signal, a servo fault) prints the report and exits with 3; an error exits with 1.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use terrastride_core::telemetry::JointRole;
use terrastride_dxl::plant::{DxlPlant, DxlPlantConfig, PlantHealth};
use terrastride_gait::cpg::GaitParams;
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::record::{LogHeader, Recorder};
use terrastride_lab::robot::{RobotRunReport, RobotRunSpec, RunStage, StopCause, run_robot};

use terrastride_gait::error::chain;

use crate::signals::{StopSignals, StoppedEarly};
use terrastride_lab::trial::{NoObserver, TrialObserver};

/// Scans of one ID (each a PING and one retry) before a servo counts as missing.
const PRESENCE_TRIES: usize = 4;

/// Ctrl-C presses in the first this long of the stop (s) do not abandon it: they are taken
/// as the same request, pressed twice in a hurry.
const ESCALATION_DEBOUNCE_S: f64 = 0.5;

/// Options of `terrastride run`.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub bus: crate::scan::BusArgs,
    /// Robot description (TOML; servo IDs and mounting directions per leg). Default: the
    /// built-in PhantomX AX Mark II with Trossen's numbering.
    #[arg(long, value_name = "FILE")]
    pub robot_file: Option<PathBuf>,
    /// Leg height L_H to start with, mm.
    #[arg(long, value_name = "MM", default_value_t = 35.0)]
    pub leg_height: f64,
    /// Stride length S_L to start with, mm.
    #[arg(long, value_name = "MM", default_value_t = 80.0)]
    pub stride: f64,
    /// Step frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 1.0)]
    pub frequency: f64,
    /// Walking time, s (Ctrl-C stops earlier, safely).
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub duration: f64,
    /// Adapt L_H and S_L online with the Dual EKF, objective `torque` (the servos cannot
    /// measure speed, so `cot` is for the simulator).
    #[arg(long)]
    pub adapt: bool,
    /// Cycles walked before adapting; they fix the objective's weights.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub initial_cycles: u32,
    /// A servo without a valid reply for this long stops the run safely, s.
    #[arg(long, value_name = "S", default_value_t = 3.0)]
    pub max_silence: f64,
    /// Time the neutral stance is held before the torque goes off, s.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    pub hold: f64,
    /// Record every stream (servo samples as they arrived, goals, gait phase, cycle records)
    /// to this MCAP file (must not exist), for Foxglove.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Print, per servo, the goal registers of the neutral stance and of the gait's start pose
    /// (where the first ramp goes), with each servo's direction and offset, and exit: the bus
    /// is not opened and nothing moves. Compare them with your robot before the first run.
    #[arg(long)]
    pub dry_run: bool,
}

/// One servo in the report.
#[derive(Serialize)]
struct ServoLine {
    id: u8,
    leg: String,
    joint: &'static str,
    samples: u64,
    rate_hz: Option<f64>,
    timeouts: u64,
    corrupted: u64,
    flagged: u64,
    flags: String,
    longest_silence_s: f64,
}

#[derive(Serialize)]
struct RunOutput<'a> {
    port: &'a str,
    baud: u32,
    run: &'a RobotRunReport,
    /// Servo samples handed to the controller (= recorded, with --record).
    samples_received: u64,
    /// Samples the plant delivered, summed over servos.
    samples_delivered: u64,
    /// Valid READ replies on the bus during the run.
    bus_reads: u64,
    bus_timeouts: u64,
    bus_checksum_failures: u64,
    /// Valid replies from another servo than the one asked (late replies), not delivered.
    bus_stray_frames: u64,
    /// Ticks that overran their end by more than 2 ms, and the worst overrun, s.
    late_ticks: u64,
    worst_overrun_s: f64,
    servos: Vec<ServoLine>,
    torque_off: bool,
    record: Option<&'a PathBuf>,
}

fn validate(args: &RunArgs, robot: &RobotDescription) -> Result<RobotRunSpec> {
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0) {
        bail!("--duration must be in (0, 86400] s, got {}", args.duration);
    }
    if !(args.max_silence.is_finite() && args.max_silence > 0.0) {
        bail!("--max-silence must be > 0 s, got {}", args.max_silence);
    }
    if args.max_silence > 3600.0 {
        bail!(
            "--max-silence must be at most 3600 s, got {}",
            args.max_silence
        );
    }
    if !(args.hold.is_finite() && (0.0..=60.0).contains(&args.hold)) {
        bail!("--hold must be in [0, 60] s, got {}", args.hold);
    }
    let gait = GaitParams {
        leg_height_m: args.leg_height * 1e-3,
        stride_m: args.stride * 1e-3,
        frequency_hz: args.frequency,
    };
    crate::experiments::check_gait(robot, &gait)?;
    if args.adapt && args.initial_cycles < 2 {
        bail!(
            "--initial-cycles must be at least 2 with --adapt, got {}",
            args.initial_cycles
        );
    }
    if let Some(p) = &args.record
        && p.exists()
    {
        bail!(
            "--record {}: the file exists (it is never overwritten)",
            p.display()
        );
    }
    Ok(RobotRunSpec {
        gait,
        walk_s: args.duration,
        adapt: args.adapt,
        initial_cycles: args.initial_cycles,
        hold_s: args.hold,
        ..RobotRunSpec::new(args.adapt)
    })
}

/// Run the subcommand.
pub fn run(args: &RunArgs) -> Result<()> {
    let robot = match &args.robot_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading the robot description {}", p.display()))?;
            RobotDescription::from_toml_str(&text, &p.display().to_string())?
        }
        None => RobotDescription::phantomx(),
    };
    let spec = validate(args, &robot)?;
    let map = robot.servo_map();
    if args.dry_run {
        return crate::experiments::print_or_pipe(print_dry_run(
            &mut std::io::stdout().lock(),
            &robot,
            &spec,
        ));
    }
    // From here on a stop signal (Ctrl-C, SIGTERM, SIGHUP) asks for the safe stop (ramp to
    // the stance, hold, torque off) rather than killing the process; a second Ctrl-C during
    // the stop switches the torque off at once.
    let signals = StopSignals::install()?;
    let mut bus = args.bus.open()?;

    // Every servo must answer before anything moves. A noisy bus gets a few tries per servo
    // (a scan tries twice, so at 10 % corrupted replies it misses one of 18 servos one time
    // in six).
    let ids: Vec<u8> = map.channels().iter().map(|c| c.id).collect();
    let mut found = Vec::with_capacity(ids.len());
    for &id in &ids {
        for _ in 0..PRESENCE_TRIES {
            let entry = bus
                .scan([id])
                .with_context(|| format!("pinging servo {id} on {}", args.bus.port))?;
            if let Some(e) = entry.into_iter().next() {
                found.push(e);
                break;
            }
        }
    }
    let missing: Vec<String> = map
        .channels()
        .iter()
        .filter(|c| !found.iter().any(|f| f.id == c.id))
        .map(|c| {
            format!(
                "{} ({} {})",
                c.id,
                robot.legs[c.leg].name,
                JointRole::ALL[c.joint].name()
            )
        })
        .collect();
    if !missing.is_empty() {
        bail!(
            "{} of {} servos did not answer on {} at {} bit/s: {}; nothing was moved (check \
             power, wiring, IDs with `terrastride scan`, and the robot description's servo_ids)",
            missing.len(),
            ids.len(),
            args.bus.port,
            args.bus.baud,
            missing.join(", ")
        );
    }
    // Positions, loads and the register range are the AX-12A's: another model would be
    // driven wrongly (an MX-28's 4096-unit range read as 1024), so it is refused.
    for f in &mut found {
        for _ in 0..PRESENCE_TRIES {
            if f.model_number.is_some() {
                break;
            }
            f.model_number = bus
                .read_u16(f.id, terrastride_dxl::ax12::MODEL_NUMBER_REG.address)
                .ok();
        }
    }
    let wrong: Vec<String> = found
        .iter()
        .filter(|f| f.model_number != Some(terrastride_dxl::ax12::MODEL_NUMBER))
        .map(|f| format!("{} ({})", f.id, f.model_name()))
        .collect();
    if !wrong.is_empty() {
        bail!(
            "servo(s) {} are not AX-12A servos (or their model could not be read); `run` drives \
             AX-12A position and load registers only, so nothing was moved",
            wrong.join(", ")
        );
    }
    bus.reset_stats();

    if let Some(reason) = signals.reason() {
        return Err(StoppedEarly {
            reason: format!("{reason} while the servos were scanned; nothing was moved"),
        }
        .into());
    }

    let mut recorder = match &args.record {
        Some(path) => {
            let header = LogHeader {
                params: Some(spec.gait),
                run: Some(spec.clone()),
                robot: Some(robot.clone()),
                ..LogHeader::new("run", &args.bus.port, 0)
            };
            Some(Recorder::create(path, &header, &robot)?)
        }
        None => None,
    };
    // The plant's clock starts here, after the slow set-up, so the listening stage gets its
    // full time.
    let plant_config = DxlPlantConfig {
        max_silence: Duration::from_secs_f64(args.max_silence),
        ..DxlPlantConfig::default()
    };
    let mut plant = DxlPlant::new(bus, map.clone(), plant_config);
    let health = plant.health();
    let mut none = NoObserver;
    let observer: &mut dyn TrialObserver = match recorder.as_mut() {
        Some(r) => r,
        None => &mut none,
    };
    if !args.json {
        eprintln!(
            "{} servos answered on {}; reading the pose, then ramping to the start pose (Ctrl-C \
             stops safely)",
            ids.len(),
            args.bus.port
        );
    }
    let bar = if args.json {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("walking {bar:40} {percent:>3}%, eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    };
    // The stop's start (plant time) and the Ctrl-C presses counted so far: only a Ctrl-C
    // pressed after the debounce abandons the stop. SIGTERM and SIGHUP never do: one request
    // from a supervisor or a dropped session often comes as two signals milliseconds apart.
    let mut stop_began: Option<(f64, usize)> = None;
    let mut should_stop = |now_s: f64, stage: RunStage| -> Option<String> {
        let pressed = signals.count();
        if stage == RunStage::Stopping {
            let interrupts = signals.interrupts();
            let (began_s, before) = stop_began.get_or_insert((now_s, interrupts));
            if now_s - *began_s < ESCALATION_DEBOUNCE_S {
                *before = interrupts;
                return None;
            }
            return (interrupts > *before).then(|| "a second Ctrl-C during the stop".into());
        }
        if pressed > 0 {
            return Some(signals.reason().unwrap_or("stopped by a signal").into());
        }
        let h = health.lock().unwrap_or_else(|e| e.into_inner());
        h.stop_reason.as_ref().map(|(_, why)| why.clone())
    };
    let result = run_robot(&mut plant, &robot, &spec, observer, &mut should_stop, |f| {
        bar.set_position((f * 1000.0) as u64)
    });
    bar.finish_and_clear();
    // Whatever happened, the torque goes off (after the stance hold inside run_robot), and
    // the log is closed, before any error is reported.
    // The bus's counters of the run, before the torque-off read-backs add to them.
    let stats = plant.bus().stats().clone();
    let torque_off = plant.torque_off();
    let finished = recorder.map(|r| r.finish()).transpose();
    let torque_note = match &torque_off {
        Ok(t) if t.all_off() => "the torque is off".to_string(),
        Ok(t) => format!(
            "TORQUE NOT CONFIRMED OFF: still on {:?}, no answer from {:?}",
            t.still_on, t.unconfirmed
        ),
        Err(e) => format!("TORQUE NOT CONFIRMED OFF: {}", chain(e)),
    };
    let report = match result {
        Ok(r) => r,
        Err(e) => {
            if let Err(f) = &finished {
                let _ = writeln!(std::io::stderr(), "error: closing the log: {}", chain(f));
            }
            bail!("the run failed: {} ({torque_note})", chain(&e));
        }
    };
    finished.context("closing the log")?;
    let torque_off = torque_off.map_err(|_| anyhow::anyhow!("{torque_note}"))?;
    if !torque_off.all_off() {
        bail!("{torque_note}");
    }

    let h: PlantHealth = health.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let servos: Vec<ServoLine> = map
        .channels()
        .iter()
        .zip(&h.channels)
        .map(|(c, s)| ServoLine {
            id: c.id,
            leg: robot.legs[c.leg].name.clone(),
            joint: JointRole::ALL[c.joint].name(),
            samples: s.samples,
            rate_hz: stats.servo(c.id).and_then(|b| b.read_rate_hz()),
            timeouts: s.timeouts,
            corrupted: s.corrupted,
            flagged: s.flagged,
            flags: match terrastride_dxl::StatusError::from_bits_truncate(s.flags_seen) {
                f if f.is_empty() => String::new(),
                f => f.to_string(),
            },
            longest_silence_s: s.longest_silence_s,
        })
        .collect();
    let out = RunOutput {
        port: &args.bus.port,
        baud: args.bus.baud,
        run: &report,
        samples_received: report.samples,
        samples_delivered: h.channels.iter().map(|c| c.samples).sum(),
        bus_reads: stats.reads,
        bus_timeouts: stats.timeouts,
        bus_checksum_failures: stats.checksum_failures,
        bus_stray_frames: stats.stray_frames,
        late_ticks: h.late_ticks,
        worst_overrun_s: h.worst_overrun_s,
        servos,
        torque_off: true,
        record: args.record.as_ref(),
    };
    // The report goes out whatever the stop; a closed stdout (the terminal hung up) is no
    // reason to lose the exit status.
    let printed = if args.json {
        serde_json::to_string_pretty(&out)
            .map_err(std::io::Error::other)
            .and_then(|text| writeln!(std::io::stdout().lock(), "{text}"))
    } else {
        print_text(&mut std::io::stdout().lock(), &out)
    };
    match &report.stopped {
        StopCause::Duration => crate::experiments::print_or_pipe(printed),
        // After a hang-up the terminal is gone (writes fail with EIO): the report is lost,
        // but the exit status still says the run stopped safely.
        StopCause::Requested { reason, .. } => Err(StoppedEarly {
            reason: reason.clone(),
        }
        .into()),
    }
}

/// The registers `run` would write first, per servo, without touching the bus.
fn print_dry_run(
    w: &mut impl Write,
    robot: &RobotDescription,
    spec: &RobotRunSpec,
) -> std::io::Result<()> {
    let map = robot.servo_map();
    let stance = terrastride_lab::robot::neutral_stance(robot).map_err(std::io::Error::other)?;
    let cpg = terrastride_gait::cpg::TripodCpg::new(
        robot,
        spec.gait,
        terrastride_gait::cpg::GaitBounds::for_robot(robot),
    )
    .map_err(std::io::Error::other)?;
    let start = cpg.joint_goals().map_err(std::io::Error::other)?;
    writeln!(
        w,
        "{}: the registers of the first goals (nothing is sent; torque stays off)",
        robot.name
    )?;
    writeln!(
        w,
        "{:>4} {:>3} {:>6} {:>4} {:>9}  {:>20}  {:>20}",
        "ID", "leg", "joint", "dir", "offset °", "neutral stance ° reg", "gait start ° reg"
    )?;
    for c in map.channels() {
        let (q_n, q_s) = (stance[c.leg][c.joint], start[c.leg][c.joint]);
        writeln!(
            w,
            "{:>4} {:>3} {:>6} {:>+4} {:>9.1}  {:>13.1} {:>6}  {:>13.1} {:>6}",
            c.id,
            robot.legs[c.leg].name,
            JointRole::ALL[c.joint].name(),
            c.direction,
            c.offset_rad.to_degrees(),
            q_n.to_degrees(),
            map.angle_to_units(c, q_n),
            q_s.to_degrees(),
            map.angle_to_units(c, q_s)
        )?;
    }
    writeln!(
        w,
        "`run` reads each servo's position first, ramps from there to the gait start at \
         {:.2} rad/s, walks, and ends at the neutral stance.",
        spec.ramp_speed_rad_s
    )
}

fn print_text(w: &mut impl Write, out: &RunOutput<'_>) -> std::io::Result<()> {
    let r = out.run;
    match &r.stopped {
        StopCause::Duration => writeln!(w, "walked {:.1} s (the full --duration)", r.walked_s)?,
        StopCause::Requested { at_s, reason } => writeln!(
            w,
            "stopped at {at_s:.1} s: {reason}; walked {:.1} s",
            r.walked_s
        )?,
    }
    writeln!(
        w,
        "{} gait cycles; {} filter updates{}; last gait L_H {:.1} mm, S_L {:.1} mm",
        r.cycles.len(),
        r.adapt_cycles,
        r.convergence_time_s
            .map_or(String::new(), |t| format!(" (converged after {t:.1} s)")),
        r.last_gait.leg_height_m * 1e3,
        r.last_gait.stride_m * 1e3
    )?;
    if let Some([lh, sl]) = r.nominal_mm {
        writeln!(w, "filter's nominal gait: L_H {lh:.1} mm, S_L {sl:.1} mm")?;
    }
    for (name, k) in &r.filter_events {
        writeln!(w, "filter event {name}: {k}")?;
    }
    if let Some(why) = &r.stop_abandoned {
        writeln!(
            w,
            "stop stage abandoned ({why}): torque switched off at once"
        )?;
    }
    writeln!(
        w,
        "{} servo samples received ({} delivered by the bus plant, {} valid READs, {} timeouts, \
         {} bad checksums, {} stray replies)",
        out.samples_received,
        out.samples_delivered,
        out.bus_reads,
        out.bus_timeouts,
        out.bus_checksum_failures,
        out.bus_stray_frames
    )?;
    if out.late_ticks > 0 {
        writeln!(
            w,
            "{} control ticks overran by more than 2 ms (worst {:.1} ms)",
            out.late_ticks,
            out.worst_overrun_s * 1e3
        )?;
    }
    writeln!(
        w,
        "{:>4} {:>3} {:>6} {:>8} {:>8} {:>8} {:>9} {:>10}  flags",
        "ID", "leg", "joint", "samples", "rate Hz", "timeouts", "corrupted", "silence s"
    )?;
    for s in &out.servos {
        writeln!(
            w,
            "{:>4} {:>3} {:>6} {:>8} {:>8} {:>8} {:>9} {:>10.2}  {}",
            s.id,
            s.leg,
            s.joint,
            s.samples,
            s.rate_hz.map_or("-".into(), |r| format!("{r:.1}")),
            s.timeouts,
            s.corrupted,
            s.longest_silence_s,
            if s.flags.is_empty() { "-" } else { &s.flags }
        )?;
    }
    writeln!(w, "torque off")?;
    if let Some(p) = out.record {
        writeln!(w, "recorded {}", p.display())?;
    }
    Ok(())
}
