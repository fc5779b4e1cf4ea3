//! `terrastride replay FILE --map MAP`: characterise terrain from a recorded log.
//!
//! Dispatches on the file extension: `.csv` is read through a robot map (terrastride-logs);
//! `.mcap` re-runs an `adapt`, `characterise` or `run` log.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use terrastride_core::phase::SweepDirection;
use terrastride_logs::map::{RobotMap, Signal};
use terrastride_logs::overrides::MapOverrides;
use terrastride_logs::replay::{PhasePlotData, ReplayCycle, ReplaySummary, replay_bag, replay_csv};
use terrastride_logs::report;
use terrastride_logs::rosbag::BagTopics;

/// Replay a recorded log.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The log: a `.mcap` file written by `terrastride adapt --record`, `characterise
    /// --record` or `run --record`; a ROS 2 bag (rosbag2 with MCAP storage: its directory or
    /// its `.mcap`, with --map); or a `.csv` file (wide or long format, see docs/logs.md).
    pub file: PathBuf,
    /// Robot map TOML (columns, units, roles, reference joint), or `builtin:phantomx`,
    /// `builtin:quadruped`. Required for CSV logs.
    #[arg(long, value_name = "MAP")]
    pub map: Option<String>,
    /// Print JSON (cycles, then the summary) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write cycles.csv, replay.json, summary.txt and the gait-phase plots
    /// (phase_plot.svg, phase_plot.png) into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// CSV: the gait-phase reference instead of the map's: a joint, optionally with its
    /// signal (`FL_hip`, `FL_hip:goal`, `FL_hip:position`).
    #[arg(long, value_name = "JOINT[:SIGNAL]", value_parser = parse_reference)]
    pub reference: Option<(String, Option<Signal>)>,
    /// CSV: whether the reference's forward (swing) sweep increases or decreases its angle.
    #[arg(long, value_name = "DIRECTION", value_parser = parse_forward)]
    pub forward: Option<SweepDirection>,
    /// CSV: the shortest and longest plausible gait period, seconds (`0.2:2`).
    #[arg(long, value_name = "MIN_S:MAX_S", value_parser = parse_period)]
    pub period: Option<(f64, f64)>,
    /// CSV: a leg's phase offset in the gait, degrees (`FR=180`); repeat for more legs.
    #[arg(long = "offset", value_name = "LEG=DEG", value_parser = parse_offset)]
    pub offsets: Vec<(String, f64)>,
    /// CSV: where the foot lifts off and touches down, degrees of the leg's phase, for every
    /// leg (`-90:54`) or one (`FR=-90:54`); repeat for more legs. See docs/logs.md.
    #[arg(long = "sections", value_name = "[LEG=]LIFT_OFF:TOUCHDOWN", value_parser = parse_sections,
          allow_hyphen_values = true)]
    pub sections: Vec<(Option<String>, f64, f64)>,
    /// CSV: find each leg's lift-off and touchdown from its stance signal (a contact column,
    /// else its femur-role load) in a first pass over the log, print them, and characterise
    /// with them.
    #[arg(long)]
    pub detect_stance: bool,
    /// ROS 2 bag: the `sensor_msgs/msg/JointState` topic to read (default: the bag's only
    /// one).
    #[arg(long, value_name = "TOPIC")]
    pub topic: Option<String>,
    /// ROS 2 bag: the `nav_msgs/msg/Odometry` topic that gives the body's speed (default: the
    /// bag's only one, read where the map carries a `speed` signal).
    #[arg(long, value_name = "TOPIC")]
    pub odom_topic: Option<String>,
    /// CSV: write the map in use (with the changes above and any stance found) to this new
    /// TOML file, to give as --map next time.
    #[arg(long, value_name = "PATH")]
    pub write_map: Option<PathBuf>,
}

impl ReplayArgs {
    fn overrides(&self) -> MapOverrides {
        MapOverrides {
            reference: self.reference.clone(),
            forward: self.forward,
            period_s: self.period,
            offsets_deg: self.offsets.clone(),
            sections_deg: self.sections.clone(),
        }
    }

    fn csv_only_options(&self) -> Option<&'static str> {
        [
            (self.reference.is_some(), "--reference"),
            (self.forward.is_some(), "--forward"),
            (self.period.is_some(), "--period"),
            (!self.offsets.is_empty(), "--offset"),
            (!self.sections.is_empty(), "--sections"),
            (self.detect_stance, "--detect-stance"),
            (self.write_map.is_some(), "--write-map"),
        ]
        .into_iter()
        .find_map(|(given, name)| given.then_some(name))
    }
}

fn parse_f64(s: &str, what: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{what} {s:?} is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{what} {s:?} is not finite"))
    }
}

fn parse_reference(s: &str) -> Result<(String, Option<Signal>), String> {
    match s.split_once(':') {
        None => Ok((s.to_string(), None)),
        Some((j, "goal")) => Ok((j.to_string(), Some(Signal::Goal))),
        Some((j, "position")) => Ok((j.to_string(), Some(Signal::Position))),
        Some((_, sig)) => Err(format!(
            "reference signal {sig:?}: the reference is a position wave, \"goal\" or \"position\""
        )),
    }
}

fn parse_forward(s: &str) -> Result<SweepDirection, String> {
    match s {
        "increasing" => Ok(SweepDirection::Increasing),
        "decreasing" => Ok(SweepDirection::Decreasing),
        _ => Err(format!("{s:?}: \"increasing\" or \"decreasing\"")),
    }
}

fn parse_period(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: give MIN_S:MAX_S, e.g. 0.2:2"))?;
    let (lo, hi) = (parse_f64(a, "MIN_S")?, parse_f64(b, "MAX_S")?);
    if !(lo > 0.0 && hi > lo) {
        return Err(format!("{s:?}: need 0 < MIN_S < MAX_S (seconds)"));
    }
    Ok((lo, hi))
}

fn parse_offset(s: &str) -> Result<(String, f64), String> {
    let (leg, deg) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: give LEG=DEG, e.g. FR=180"))?;
    Ok((leg.to_string(), parse_f64(deg, "offset")?))
}

fn parse_sections(s: &str) -> Result<(Option<String>, f64, f64), String> {
    let (leg, rest) = match s.split_once('=') {
        Some((leg, rest)) => (Some(leg.to_string()), rest),
        None => (None, s),
    };
    let (a, b) = rest
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: give [LEG=]LIFT_OFF:TOUCHDOWN in degrees, e.g. -90:54"))?;
    Ok((leg, parse_f64(a, "lift-off")?, parse_f64(b, "touchdown")?))
}

/// Run the subcommand.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let result = run_any(args);
    // With --json, stdout is one JSON document whatever failed: an error found before the
    // replay started (a map, an option, a file) gets an error object too.
    if let Err(e) = &result {
        if args.json && !JSON_ERROR_PRINTED.load(std::sync::atomic::Ordering::Relaxed) {
            print_json_error(&args.file.display().to_string(), e);
        }
    }
    result
}

/// Set once an error object is on stdout.
static JSON_ERROR_PRINTED: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

fn run_any(args: &ReplayArgs) -> anyhow::Result<()> {
    let ext = args
        .file
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let is_bag = args.file.is_dir()
        || (ext.as_deref() == Some("mcap") && terrastride_logs::rosbag::is_ros2_mcap(&args.file));
    if (args.topic.is_some() || args.odom_topic.is_some()) && !is_bag {
        bail!(
            "--topic and --odom-topic pick a ROS 2 bag's topics; {} is not a ROS 2 bag",
            args.file.display()
        );
    }
    if is_bag {
        return run_csv(args, LogKind::Bag);
    }
    match ext.as_deref() {
        Some("csv") => run_csv(args, LogKind::Csv),
        Some("mcap") => {
            if let Some(opt) = args.csv_only_options() {
                bail!(
                    "{opt} changes a robot map, which only CSV logs use; an MCAP log carries its own robot"
                );
            }
            crate::experiments::replay_mcap(&args.file, args.json)
        }
        _ => bail!(
            "{}: unknown log type; replay reads .mcap (terrastride's own, from `adapt --record`, `characterise --record`, `run --record`; or a ROS 2 bag), a rosbag2 directory, and .csv (with --map)",
            args.file.display()
        ),
    }
}

fn create(dir: &Path, name: &str) -> anyhow::Result<BufWriter<File>> {
    let p = dir.join(name);
    Ok(BufWriter::new(File::create(&p).with_context(|| {
        format!("cannot create {}", p.display())
    })?))
}

/// A log read through a robot map.
#[derive(Clone, Copy, PartialEq)]
enum LogKind {
    Csv,
    Bag,
}

fn run_csv(args: &ReplayArgs, kind: LogKind) -> anyhow::Result<()> {
    let Some(map) = &args.map else {
        bail!(
            "{}: a {} needs --map MAP.toml (or builtin:quadruped) to say which column or joint name is which joint",
            args.file.display(),
            if kind == LogKind::Csv {
                "CSV log"
            } else {
                "ROS 2 bag"
            }
        );
    };
    let source = crate::maps::map_source(map)?;
    let mut overrides = args.overrides();
    let mut map = source.resolve(&overrides)?;
    let file_name = args.file.display().to_string();
    let topics = BagTopics {
        joint_states: args.topic.as_deref(),
        odometry: args.odom_topic.as_deref(),
    };
    // One pass over the log through `map`, whatever its kind.
    let replay_with = |map: &RobotMap,
                       on_cycle: &mut dyn FnMut(ReplayCycle)|
     -> anyhow::Result<(ReplaySummary, PhasePlotData)> {
        Ok(match kind {
            LogKind::Csv => {
                let input =
                    File::open(&args.file).with_context(|| format!("cannot open {file_name}"))?;
                let input = std::io::BufReader::with_capacity(1 << 16, input);
                replay_csv(input, &file_name, map, on_cycle)?
            }
            LogKind::Bag => replay_bag(&args.file, map, topics, on_cycle)?,
        })
    };
    if let Some(path) = &args.write_map {
        if path.exists() {
            bail!(
                "--write-map {}: the file exists; give a new name",
                path.display()
            );
        }
    }
    if args.detect_stance {
        // First pass: the stance profiles only (they depend on the phase and the offsets, not
        // on the sections).
        let found = replay_with(&map, &mut |_| {}).and_then(|(summary, _)| {
            nothing_usable(&file_name, &map, kind, &summary).map(|()| summary.stance)
        });
        let found = match found {
            Ok(f) => f,
            Err(e) => {
                if args.json {
                    print_json_error(&file_name, &e);
                }
                return Err(e);
            }
        };
        let missing: Vec<&str> = map
            .legs
            .iter()
            .zip(&found)
            .filter(|(_, e)| e.is_none())
            .map(|(l, _)| l.name.as_str())
            .collect();
        if !missing.is_empty() {
            let e = anyhow::anyhow!(
                "{file_name}: --detect-stance: no stance found for leg(s) {}: a leg needs a \
                 `contact` signal or a femur-role load, seen over at least three quarters of \
                 its phase, whose mean differs between swing and stance",
                missing.join(", ")
            );
            if args.json {
                print_json_error(&file_name, &e);
            }
            return Err(e);
        }
        for e in found.iter().flatten() {
            overrides
                .sections_deg
                .push((Some(e.leg.clone()), e.lift_off_deg, e.touchdown_deg));
        }
        map = source.resolve(&overrides)?;
    }
    if let Some(path) = &args.write_map {
        let text = source.edited_toml(&overrides)?;
        let header = format!(
            "# Robot map written by `terrastride replay --write-map` from {}{}.\n",
            source.origin,
            if args.detect_stance {
                format!(", with the sections found in {file_name}")
            } else {
                String::new()
            }
        );
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .and_then(|mut f| f.write_all(format!("{header}{text}").as_bytes()))
            .with_context(|| format!("cannot write {}", path.display()))?;
        if !args.json {
            println!("wrote map {}", path.display());
        }
    }
    let map = map;
    let legs: Vec<String> = map.legs.iter().map(|l| l.name.clone()).collect();
    let mut files = match &args.out {
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let mut csv = create(dir, "cycles.csv")?;
            writeln!(csv, "{}", report::csv_header())?;
            let json = report::JsonStream::new(create(dir, "replay.json")?, &file_name, &legs)?;
            Some((csv, json))
        }
        None => None,
    };
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let mut json_out = if args.json {
        Some(report::JsonStream::new(&mut out, &file_name, &legs)?)
    } else {
        None
    };
    let mut text_header = !args.json;
    let mut io_err: Option<std::io::Error> = None;
    let replayed = replay_with(&map, &mut |c| {
        let mut step = || -> std::io::Result<()> {
            if let Some((csv, json)) = &mut files {
                report::write_csv_rows(csv, &map, &c)?;
                json.cycle(&c)?;
            }
            match &mut json_out {
                Some(j) => j.cycle(&c)?,
                None => {
                    let o = std::io::stdout();
                    let mut o = o.lock();
                    if std::mem::take(&mut text_header) {
                        writeln!(o, "{}", report::text_header())?;
                    }
                    report::write_text(&mut o, &map, &c)?;
                }
            }
            Ok(())
        };
        if io_err.is_none() {
            io_err = step().err();
        }
    });
    // A replay that failed, or found nothing to characterise, is an error: with --json the
    // document on stdout is closed with an error object, never left cut off or passed off as
    // a result.
    let checked = replayed.and_then(|(summary, plot)| {
        nothing_usable(&file_name, &map, kind, &summary).map(|()| (summary, plot))
    });
    let (summary, plot) = match checked {
        Ok(r) => r,
        Err(e) => {
            if let Some(j) = json_out {
                let _ = j.fail(&format!("{e:#}"));
                JSON_ERROR_PRINTED.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            return Err(e);
        }
    };
    if let Some(e) = io_err {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            return Ok(());
        }
        return Err(e.into());
    }
    match json_out {
        Some(j) => {
            j.finish(&summary)?;
        }
        None => {
            writeln!(out)?;
            report::write_summary_text(&mut out, &summary)?;
        }
    }
    out.flush()?;
    if let (Some(dir), Some((mut csv, json))) = (&args.out, files) {
        csv.flush()?;
        json.finish(&summary)?;
        let mut s = create(dir, "summary.txt")?;
        report::write_summary_text(&mut s, &summary)?;
        s.flush()?;
        terrastride_logs::plot::write_phase_plots(
            &plot,
            &dir.join("phase_plot.svg"),
            &dir.join("phase_plot.png"),
        )?;
        if !args.json {
            println!(
                "wrote {} (cycles.csv, replay.json, summary.txt, phase_plot.svg, phase_plot.png)",
                dir.display()
            );
        }
    }
    Ok(())
}

/// A JSON document holding only the error, for a failure before any cycle was written.
fn print_json_error(file: &str, e: &anyhow::Error) {
    JSON_ERROR_PRINTED.store(true, std::sync::atomic::Ordering::Relaxed);
    let doc =
        serde_json::json!({ "file": file, "cycles": [], "error": { "message": format!("{e:#}") } });
    println!("{doc}");
}

/// An error when the replay found no load sample to use or no gait cycle, naming the likely
/// cause, rather than a report of zero cycles.
fn nothing_usable(
    file: &str,
    map: &RobotMap,
    kind: LogKind,
    s: &ReplaySummary,
) -> anyhow::Result<()> {
    if s.valid_load_samples == 0 {
        bail!(
            "{file}: no usable load sample in {} rows (every load cell empty or not a number, \
             unknown joint names, or only a header): nothing to characterise",
            s.reader.rows
        );
    }
    if s.cycles.is_empty() {
        let p = &s.phase;
        let rc = &map.reference.phase;
        let reference = &map.joints[map.reference.joint].name;
        let signal = map.reference.signal.name();
        let cause = if s.reference_samples < 8 {
            format!(
                "only {} samples of the reference ({reference} {signal}): check --reference and \
                 that the map's column for it is the right one",
                s.reference_samples
            )
        } else if p.rejected_period_bounds > 0 && p.rejected_period_bounds * 2 >= p.cycles_rejected
        {
            let seen = p.rejected_period_range_s.map_or(String::new(), |(lo, hi)| {
                format!(" the wave's cycles took {lo:.3}–{hi:.3} s;")
            });
            // A bag's time is its stamps; only a CSV's time column has a unit to get wrong.
            let unit = match kind {
                LogKind::Csv => format!("the time column's unit (now {:?}) and ", map.time_unit),
                LogKind::Bag => String::new(),
            };
            format!(
                "{} of {} candidate cycles fell outside the period bounds {:.3}–{:.3} s;{seen} \
                 check {unit}the bounds (--period MIN_S:MAX_S)",
                p.rejected_period_bounds, p.cycles_rejected, rc.min_period_s, rc.max_period_s
            )
        } else if p.rejected_asymmetric + p.rejected_no_sweep > 0 {
            format!(
                "{} candidate cycles had a lopsided or missing forward sweep: check the reference's \
                 direction (--forward increasing|decreasing, now {}) and forward_fraction",
                p.rejected_asymmetric + p.rejected_no_sweep,
                match rc.forward {
                    SweepDirection::Increasing => "increasing",
                    SweepDirection::Decreasing => "decreasing",
                }
            )
        } else if p.turning_points < 3 {
            format!(
                "the reference ({reference} {signal}) has {} turning points in {} samples: is it \
                 the joint that swings fore and aft?",
                p.turning_points, s.reference_samples
            )
        } else {
            format!(
                "{} candidate cycles rejected ({} for a period jump): check the reference joint \
                 and its signal",
                p.cycles_rejected, p.rejected_period_jump
            )
        };
        bail!(
            "{file}: {} load samples but no gait cycle from the reference: {cause}",
            s.valid_load_samples
        );
    }
    Ok(())
}
