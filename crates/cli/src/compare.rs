//! `terrastride compare A B …`: is this ground different? Replays each log, summarises its
//! characteristics over the run, and compares every pair (terrastride-logs' `runs`).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use terrastride_core::characteristics::Characteristic;
use terrastride_logs::replay::{replay_bag, replay_csv};
use terrastride_logs::rosbag::BagTopics;
use terrastride_logs::runs::{Comparison, RunAccumulator, RunStat, RunSummary, compare};

/// Compare runs.
#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// Two or more logs: `.csv` and ROS 2 bags (a rosbag2 directory or its `.mcap`), read
    /// through --map, or terrastride's own `.mcap` logs (`adapt`, `characterise`, `walk`,
    /// `run` with --record).
    #[arg(required = true, num_args = 1..)]
    pub files: Vec<PathBuf>,
    /// Robot map of the CSV logs and ROS 2 bags (a TOML file, `builtin:phantomx` or
    /// `builtin:quadruped`).
    #[arg(long, value_name = "MAP")]
    pub map: Option<String>,
    /// The ROS 2 bags' `sensor_msgs/msg/JointState` topic (default: each bag's only one).
    #[arg(long, value_name = "TOPIC")]
    pub topic: Option<String>,
    /// The ROS 2 bags' `nav_msgs/msg/Odometry` topic for the body's speed (default: each
    /// bag's only one, read where the map carries a `speed` signal).
    #[arg(long, value_name = "TOPIC")]
    pub odom_topic: Option<String>,
    /// Compare the characteristics per metre walked instead of per cycle: for runs walked at
    /// different speeds. Needs the body's speed in every log (a map `speed` signal, or a ROS 2
    /// bag's odometry).
    #[arg(long)]
    pub per_metre: bool,
    /// Also compare the first and the second half of each run (by cycles): a run whose halves
    /// are as far apart as two runs are is not one ground.
    #[arg(long)]
    pub halves: bool,
    /// Significance level of the test, before the Bonferroni correction over the
    /// characteristics.
    #[arg(long, default_value_t = 0.05, value_name = "ALPHA")]
    pub alpha: f64,
    /// Print JSON (runs, pairs, distance matrix) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write comparison.json, distance.csv and the heat map (distance.svg, distance.png)
    /// into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// One run's characteristics, cycle by cycle, and its summary.
struct Run {
    name: String,
    /// Each cycle's characteristics and, with the body's speed, the metres it walked.
    cycles: Vec<(terrastride_core::binner::CycleCharacteristics, Option<f64>)>,
    legs: Vec<String>,
}

impl Run {
    fn summary(&self, range: std::ops::Range<usize>) -> RunSummary {
        let mut acc = RunAccumulator::for_legs(self.legs.clone());
        for (c, walked) in &self.cycles[range] {
            acc.push(c);
            if let Some(d) = walked {
                acc.push_walked(c, *d);
            }
        }
        acc.finish()
    }
}

fn read_run(file: &Path, map: Option<&str>, topics: BagTopics) -> anyhow::Result<Run> {
    let name = file.display().to_string();
    let ext = file
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let is_bag = file.is_dir()
        || (ext.as_deref() == Some("mcap") && terrastride_logs::rosbag::is_ros2_mcap(file));
    let kind = if is_bag { Some("bag") } else { ext.as_deref() };
    match kind {
        Some("csv" | "bag") => {
            let Some(map) = map else {
                bail!(
                    "{name}: a CSV log or a ROS 2 bag needs --map MAP.toml (or builtin:phantomx)"
                );
            };
            let map = crate::maps::map_source(map)?.resolve(&Default::default())?;
            let mut cycles = Vec::new();
            let keep = |c: terrastride_logs::replay::ReplayCycle| {
                if c.reference.is_some() {
                    cycles.push((c.characteristics, c.distance_m));
                }
            };
            let (summary, _) = if is_bag {
                replay_bag(file, &map, topics, keep)?
            } else {
                let input =
                    std::fs::File::open(file).with_context(|| format!("cannot open {name}"))?;
                replay_csv(
                    std::io::BufReader::with_capacity(1 << 16, input),
                    &name,
                    &map,
                    keep,
                )?
            };
            if summary.cycles.is_empty() {
                bail!(
                    "{name}: no gait cycle found (run `terrastride replay {name} --map …` for the likely cause)"
                );
            }
            let legs = map.legs.iter().map(|l| l.name.clone()).collect();
            Ok(Run { name, cycles, legs })
        }
        Some("mcap") => {
            let (log, err) = terrastride_lab::record::read_log(file);
            if let Some(e) = err {
                return Err(
                    anyhow::Error::from(e).context(format!("{name}: cannot compare a damaged log"))
                );
            }
            let cycles: Vec<_> = log
                .cycles
                .into_iter()
                .map(|(_, c)| (c.characteristics, None))
                .collect();
            if cycles.is_empty() {
                bail!("{name}: the log holds no cycle records");
            }
            let legs = terrastride_gait::robot::RobotDescription::phantomx()
                .legs
                .iter()
                .map(|l| l.name.clone())
                .collect();
            Ok(Run { name, cycles, legs })
        }
        _ => bail!(
            "{name}: unknown log type; compare reads .csv and ROS 2 bags (with --map) and terrastride's .mcap logs"
        ),
    }
}

/// Run the subcommand.
pub fn run(args: &CompareArgs) -> anyhow::Result<()> {
    let result = run_inner(args);
    // With --json, stdout is one JSON document whatever failed.
    if let Err(e) = &result {
        if args.json && !PRINTED.load(std::sync::atomic::Ordering::Relaxed) {
            println!(
                "{}",
                serde_json::json!({ "error": { "message": format!("{e:#}") } })
            );
        }
    }
    result
}

/// Whether stdout already holds the document (then an error after it is on stderr only).
static PRINTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn run_inner(args: &CompareArgs) -> anyhow::Result<()> {
    if !(args.alpha > 0.0 && args.alpha < 1.0) {
        bail!("--alpha {}: must be in (0, 1)", args.alpha);
    }
    let mut runs: Vec<(String, RunSummary)> = Vec::new();
    for f in &args.files {
        let topics = BagTopics {
            joint_states: args.topic.as_deref(),
            odometry: args.odom_topic.as_deref(),
        };
        let run = read_run(f, args.map.as_deref(), topics)?;
        let n = run.cycles.len();
        if args.halves {
            if n < 4 {
                bail!("{}: {n} cycles: --halves needs at least 4", run.name);
            }
            runs.push((format!("{} (first half)", run.name), run.summary(0..n / 2)));
            runs.push((format!("{} (second half)", run.name), run.summary(n / 2..n)));
        } else {
            runs.push((run.name.clone(), run.summary(0..n)));
        }
    }
    if runs.len() < 2 {
        bail!("compare needs two runs or more (or one with --halves)");
    }
    if args.per_metre {
        for (name, s) in &mut runs {
            *s = s.per_metre_walked().with_context(|| {
                format!(
                    "{name}: --per-metre needs the body's speed: a map `speed` signal (a joint with no leg, \
                     speed = {{ unit = \"m/s\" }}), or a ROS 2 bag's nav_msgs/msg/Odometry; terrastride's own \
                     MCAP logs have none"
                )
            })?;
        }
    }
    let cmp = compare(&runs, args.alpha);
    let doc = serde_json::json!({
        "basis": if args.per_metre { "per_metre_walked" } else { "per_cycle" },
        "runs": runs.iter().map(|(name, s)| serde_json::json!({ "name": name, "summary": s })).collect::<Vec<_>>(),
        "comparison": cmp,
    });
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    PRINTED.store(true, std::sync::atomic::Ordering::Relaxed);
    let printed = if args.json {
        writeln!(out, "{doc}")
    } else {
        write_text(&mut out, &runs, &cmp, args.per_metre)
    };
    match printed {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
        r => r?,
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        std::fs::write(dir.join("comparison.json"), format!("{doc:#}\n"))
            .with_context(|| format!("cannot write {}", dir.join("comparison.json").display()))?;
        let mut csv = String::from("run");
        for r in &cmp.runs {
            csv += &format!(",{}", csv_field(r));
        }
        csv.push('\n');
        for (r, row) in cmp.runs.iter().zip(&cmp.distance) {
            csv += &csv_field(r);
            for d in row {
                csv += &format!(",{d:.6}");
            }
            csv.push('\n');
        }
        std::fs::write(dir.join("distance.csv"), csv)
            .with_context(|| format!("cannot write {}", dir.join("distance.csv").display()))?;
        terrastride_logs::plot::write_distance_heatmap(
            &cmp,
            &dir.join("distance.svg"),
            &dir.join("distance.png"),
        )?;
        if !args.json {
            println!(
                "wrote {} (comparison.json, distance.csv, distance.svg, distance.png)",
                dir.display()
            );
        }
    }
    Ok(())
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn fmt_stat(v: &Option<RunStat>) -> String {
    v.map_or("—".into(), |r| {
        format!("{:.4} [{:.4}, {:.4}]", r.mean, r.ci95_lo, r.ci95_hi)
    })
}

fn write_text(
    out: &mut impl Write,
    runs: &[(String, RunSummary)],
    cmp: &Comparison,
    per_metre: bool,
) -> std::io::Result<()> {
    let per = if per_metre { "/m" } else { "" };
    writeln!(
        out,
        "runs (robot level{}, mean over cycles [95 % interval]): slippage (1/(N·m){per}), sinkage (N·m{per}), resistance (N·m{per})",
        if per_metre { ", per metre walked" } else { "" }
    )?;
    for (i, (name, s)) in runs.iter().enumerate() {
        writeln!(
            out,
            "  [{i}] {name}: {} cycles; {} | {} | {}",
            s.cycles,
            fmt_stat(&s.robot.slippage),
            fmt_stat(&s.robot.sinkage),
            fmt_stat(&s.robot.resistance)
        )?;
    }
    writeln!(
        out,
        "\ndistance (√Σ Cohen's d² over the characteristics; × = differ at α = {} after Bonferroni)",
        cmp.alpha
    )?;
    write!(out, "      ")?;
    for i in 0..cmp.runs.len() {
        write!(out, "{:>9}", format!("[{i}]"))?;
    }
    writeln!(out)?;
    for (a, row) in cmp.distance.iter().enumerate() {
        write!(out, "  {:>4}", format!("[{a}]"))?;
        for (b, d) in row.iter().enumerate() {
            let mark = if cmp.pair(a, b).is_some_and(|p| p.differ) && a != b {
                "×"
            } else {
                " "
            };
            write!(out, "{:>8.2}{mark}", d)?;
        }
        writeln!(out)?;
    }
    writeln!(
        out,
        "\npairs (Welch's t-test per characteristic: difference A − B, p)"
    )?;
    for p in &cmp.pairs {
        let parts: Vec<String> = p
            .differences
            .iter()
            .map(|d| {
                let unit = if d.characteristic == Characteristic::Slippage {
                    "1/(N·m)"
                } else {
                    "N·m"
                };
                format!(
                    "{} {:+.4} {unit}{per}, p = {:.2e}",
                    d.characteristic.name(),
                    d.difference,
                    d.p_value
                )
            })
            .collect();
        writeln!(
            out,
            "  [{}] vs [{}]: {} (distance {:.2}); {}",
            p.a,
            p.b,
            if p.differ {
                "different"
            } else {
                "not told apart"
            },
            p.distance,
            parts.join("; ")
        )?;
    }
    Ok(())
}
