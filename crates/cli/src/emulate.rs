//! `terrastride emulate`: the simulated PhantomX's 18 AX-12A servos answering Dynamixel
//! Protocol 1.0 on a pseudo-terminal, so the bus tools can be tried without a robot.
//!
//! The pty path goes to stdout first, alone on its line, and is flushed, so a script can read
//! it and open the port; status lines go to stderr, the summary to stdout.

use std::io::Write;
use std::str::FromStr;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use terrastride_dxl::emulator::{Emulator, EmulatorConfig, EmulatorStats, ServoFaults};
use terrastride_lab::emulated::{SimBusHandle, SimServoBackend, SimSnapshot};

/// One `--silent` servo: for good, or for `seconds` from the start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Silent {
    /// Dynamixel ID.
    pub id: u8,
    /// How long it stays silent, s (`None`: for good).
    pub seconds: Option<f64>,
}

impl FromStr for Silent {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (id, seconds) = match s.split_once(':') {
            Some((id, secs)) => (id, Some(secs)),
            None => (s, None),
        };
        let id: u8 = id
            .trim()
            .parse()
            .map_err(|_| format!("`{id}` is not a servo ID (0-253)"))?;
        let seconds = match seconds {
            None => None,
            Some(v) => match v.trim().parse::<f64>() {
                Ok(x) if x.is_finite() && x >= 0.0 => Some(x),
                _ => return Err(format!("`{v}` is not a number of seconds (>= 0)")),
            },
        };
        Ok(Silent { id, seconds })
    }
}

/// Options of `terrastride emulate`.
#[derive(clap::Args, Debug)]
pub struct EmulateArgs {
    #[command(flatten)]
    pub terrain: crate::experiments::TerrainArgs,
    /// Seed of the terrain relief and of the checksum corruption.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub engine: crate::experiments::EngineArgs,
    /// Run this long (wall clock), then print the summary and exit. Without it the emulator
    /// runs until Ctrl-C, then prints the summary.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Probability (0-1) that a reply goes out with a corrupted checksum, on every servo.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.0)]
    pub corrupt: f64,
    /// A servo that hears and says nothing: `ID` for good, `ID:SECONDS` for that long from
    /// the start. Repeatable.
    #[arg(long, value_name = "ID[:SECONDS]")]
    pub silent: Vec<Silent>,
    /// A servo whose every reply goes out this many milliseconds late (`ID:MS`; a host with
    /// a shorter timeout sees timeouts and stray replies). Repeatable.
    #[arg(long, value_name = "ID:MS")]
    pub late: Vec<Silent>,
    /// A servo that raises the overload flag in every reply and, as the Shutdown register
    /// says, drops its torque (`terrastride run` stops safely on it). Repeatable.
    #[arg(long, value_name = "ID")]
    pub overload: Vec<u8>,
    /// No status lines; the summary as JSON on stdout (after the pty path's line).
    #[arg(long)]
    pub json: bool,
}

/// The emulator's counters, as the summary reports them.
#[derive(Debug, Serialize)]
struct BusCounts {
    /// Valid instruction packets received.
    packets: u64,
    /// Instruction packets with a bad checksum.
    bad_packets: u64,
    /// Status packets sent.
    replies: u64,
    /// Replies sent with a corrupted checksum.
    corrupted: u64,
    /// Instructions not heard: the servo was silent or the line's baud rate is not its.
    ignored: u64,
}

impl From<EmulatorStats> for BusCounts {
    fn from(s: EmulatorStats) -> Self {
        BusCounts {
            packets: s.instructions,
            bad_packets: s.bad_instructions,
            replies: s.replies,
            corrupted: s.corrupted,
            ignored: s.silenced + s.baud_mismatches,
        }
    }
}

/// What `emulate` reports at the end.
#[derive(Debug, Serialize)]
struct Summary {
    port: String,
    terrain: String,
    seed: u64,
    wall_s: f64,
    sim_time_s: f64,
    /// Body displacement along world x (forward at the start), m.
    distance_m: f64,
    speed_mps: f64,
    heading_drift_deg: f64,
    mean_bus_current_a: f64,
    upright: bool,
    physics: SimSnapshot,
    bus: BusCounts,
}

/// Runs the emulator.
///
/// # Errors
/// Bad arguments, a terrain that does not load, no pseudo-terminal, stdout closed before the
/// path was written.
pub fn run(args: &EmulateArgs) -> Result<()> {
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0 && d <= 1e7) {
            bail!("--duration must be a number of seconds > 0, got {d}");
        }
    }
    if !(0.0..=1.0).contains(&args.corrupt) {
        bail!(
            "--corrupt must be a probability in [0, 1], got {}",
            args.corrupt
        );
    }
    let terrain = args.terrain.load()?;
    let terrain_name = terrain.name.clone();
    let hexapod = terrastride_lab::sim::hexapod(terrain, args.engine.simulator(args.seed)?)?;
    let mut ids: Vec<u8> = hexapod
        .robot()
        .servo_map()
        .channels()
        .iter()
        .map(|c| c.id)
        .collect();
    ids.sort_unstable();
    for (flag, id) in args
        .silent
        .iter()
        .map(|s| ("--silent", s.id))
        .chain(args.late.iter().map(|s| ("--late", s.id)))
        .chain(args.overload.iter().map(|&id| ("--overload", id)))
    {
        if !ids.contains(&id) {
            bail!(
                "{flag} {id}: the robot has no servo with that ID (its IDs: {})",
                list(&ids)
            );
        }
    }
    if let Some(l) = args.late.iter().find(|l| l.seconds.is_none()) {
        bail!("--late {}: give the delay as ID:MS", l.id);
    }

    let backend = SimServoBackend::new(hexapod);
    let handle = backend.handle();
    let backend = backend.paced().context("starting the physics thread")?;
    let config = EmulatorConfig {
        ids: ids.clone(),
        seed: args.seed,
        ..EmulatorConfig::default()
    };
    let em = Emulator::spawn_pty(config, backend)
        .context("starting the emulator on a pseudo-terminal")?;
    let started = Instant::now();
    for &id in &ids {
        let silence = args.silent.iter().find(|s| s.id == id).map(|s| s.seconds);
        let base = match silence {
            None => ServoFaults::none(),
            Some(None) => ServoFaults::silent(),
            // Too long for a Duration is for good.
            Some(Some(s)) => Duration::try_from_secs_f64(s)
                .map_or_else(|_| ServoFaults::silent(), ServoFaults::silent_for),
        };
        let late_by = args
            .late
            .iter()
            .find(|l| l.id == id)
            .and_then(|l| l.seconds)
            .and_then(|ms| Duration::try_from_secs_f64(ms * 1e-3).ok());
        em.set_faults(
            id,
            ServoFaults {
                corrupt_probability: args.corrupt,
                late_by,
                overload: args.overload.contains(&id),
                ..base
            },
        );
    }
    let port = em
        .port_path()
        .context("the emulator did not name its pseudo-terminal")?
        .to_owned();
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{port}")?;
        out.flush()?;
    }
    if !args.json {
        eprintln!(
            "{} emulated AX-12A servos (IDs {}) at 1 Mbit/s on {port}: the simulated PhantomX \
             standing on {terrain_name}. Try: terrastride scan --port {port}",
            ids.len(),
            list(&ids)
        );
    }

    let end = args
        .duration
        .and_then(|d| started.checked_add(Duration::from_secs_f64(d)));
    // Ctrl-C, SIGTERM or SIGHUP end the emulation with its summary.
    let signals = crate::signals::StopSignals::install()?;
    let mut next = started + Duration::from_secs(1);
    loop {
        // Wake every 100 ms to notice a stop signal.
        let until = end
            .map_or(next, |e| e.min(next))
            .min(Instant::now() + Duration::from_millis(100));
        std::thread::sleep(until.saturating_duration_since(Instant::now()));
        if end.is_some_and(|e| Instant::now() >= e) || signals.count() > 0 {
            break;
        }
        if Instant::now() < next {
            continue;
        }
        if !args.json {
            eprintln!("{}", status_line(&handle, &em, started));
        }
        next += Duration::from_secs(1);
    }

    let physics = handle.snapshot();
    let bus = BusCounts::from(em.stats());
    let wall_s = started.elapsed().as_secs_f64();
    em.shutdown();
    let summary = Summary {
        port,
        terrain: terrain_name,
        seed: args.seed,
        wall_s,
        sim_time_s: physics.sim_time_s,
        distance_m: physics.distance_x_m,
        speed_mps: if physics.sim_time_s > 0.0 {
            physics.distance_x_m / physics.sim_time_s
        } else {
            0.0
        },
        heading_drift_deg: physics.heading_change_rad.to_degrees(),
        mean_bus_current_a: physics.mean_bus_current_a,
        upright: physics.min_up_z > 0.5,
        physics,
        bus,
    };
    let mut out = std::io::stdout().lock();
    let written = if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&summary)?)
    } else {
        print_summary(&mut out, &summary)
    };
    crate::experiments::print_or_pipe(written)
}

/// Sorted IDs as runs: "1-18", "1-4, 7".
fn list(ids: &[u8]) -> String {
    let mut runs: Vec<(u8, u8)> = Vec::new();
    for &id in ids {
        match runs.last_mut() {
            Some((_, last)) if last.checked_add(1) == Some(id) => *last = id,
            _ => runs.push((id, id)),
        }
    }
    runs.iter()
        .map(|&(a, b)| {
            if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn status_line(handle: &SimBusHandle, em: &Emulator, started: Instant) -> String {
    let s = handle.snapshot();
    let bus = em.stats();
    let mut line = format!(
        "{:>5.0} s  sim {:>7.2} s  physics {:>4.1}× real time  x {:+.3} m  current {:.2} A  \
         packets {} replies {}",
        started.elapsed().as_secs_f64(),
        s.sim_time_s,
        s.real_time_factor,
        s.distance_x_m,
        s.mean_bus_current_a,
        bus.instructions,
        bus.replies
    );
    if let Some(e) = &s.error {
        line.push_str(&format!("  PHYSICS STOPPED: {e}"));
    }
    line
}

fn print_summary(out: &mut impl Write, s: &Summary) -> std::io::Result<()> {
    let p = &s.physics;
    writeln!(
        out,
        "emulated PhantomX on {}, seed {}: {:.1} s wall, {:.2} s simulated",
        s.terrain, s.seed, s.wall_s, s.sim_time_s
    )?;
    writeln!(out, "distance        {:+.3} m along x", s.distance_m)?;
    writeln!(out, "speed           {:+.4} m/s", s.speed_mps)?;
    writeln!(out, "heading drift   {:+.2}°", s.heading_drift_deg)?;
    writeln!(
        out,
        "upright         {} (min body up-z {:.3})",
        if s.upright { "yes" } else { "NO" },
        p.min_up_z
    )?;
    writeln!(out, "bus current     {:.3} A (mean)", s.mean_bus_current_a)?;
    writeln!(
        out,
        "physics         {} steps in {:.2} s, real-time factor {:.1}×, worst lag {:.1} ms; \
         {} goal/torque writes, {} state reads",
        p.steps,
        p.stepping_wall_s,
        p.real_time_factor,
        p.worst_lag_s * 1e3,
        p.commands,
        p.state_reads
    )?;
    if let Some(e) = &p.error {
        writeln!(out, "physics stopped {e}")?;
    }
    let b = &s.bus;
    writeln!(
        out,
        "emulator        {} packets ({} with a bad checksum), {} replies, {} corrupted, {} \
         ignored (silent servo or wrong baud)",
        b.packets, b.bad_packets, b.replies, b.corrupted, b.ignored
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{Silent, list};

    #[test]
    fn ids_print_as_runs() {
        assert_eq!(list(&(1..=18).collect::<Vec<_>>()), "1-18");
        assert_eq!(list(&[1, 2, 3, 5, 7, 8]), "1-3, 5, 7-8");
        assert_eq!(list(&[]), "");
    }

    #[test]
    fn silent_parses_id_and_optional_seconds() {
        assert_eq!(
            "4".parse::<Silent>(),
            Ok(Silent {
                id: 4,
                seconds: None
            })
        );
        assert_eq!(
            "12:2.5".parse::<Silent>(),
            Ok(Silent {
                id: 12,
                seconds: Some(2.5)
            })
        );
        assert!("x".parse::<Silent>().is_err());
        assert!("300".parse::<Silent>().is_err());
        assert!("3:-1".parse::<Silent>().is_err());
        assert!("3:inf".parse::<Silent>().is_err());
    }
}
