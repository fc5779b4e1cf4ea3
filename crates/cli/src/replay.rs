//! `terrastride replay FILE --map MAP`: characterise terrain from a recorded log.
//!
//! Dispatches on the file extension: `.csv` is read through a robot map (terrastride-logs);
//! `.mcap` re-runs an `adapt`, `characterise` or `run` log.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use terrastride_logs::map::RobotMap;
use terrastride_logs::replay::{ReplaySummary, replay_csv};
use terrastride_logs::report;

/// Replay a recorded log.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The log: a `.mcap` file written by `terrastride adapt --record`, `characterise
    /// --record` or `run --record`, or a `.csv` file (wide or long format, see docs/logs.md).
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
}

fn load_map(arg: &str) -> anyhow::Result<RobotMap> {
    if let Some(name) = arg.strip_prefix("builtin:") {
        return RobotMap::builtin(name)
            .with_context(|| format!("no built-in map {name:?} (phantomx, quadruped)"));
    }
    Ok(RobotMap::from_file(Path::new(arg))?)
}

/// Run the subcommand.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let ext = args
        .file
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("csv") => run_csv(args),
        Some("mcap") => crate::experiments::replay_mcap(&args.file, args.json),
        _ => bail!(
            "{}: unknown log type; replay reads .mcap (from `adapt --record`, `characterise --record`) and .csv (with --map)",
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

fn run_csv(args: &ReplayArgs) -> anyhow::Result<()> {
    let Some(map) = &args.map else {
        bail!(
            "{}: a CSV log needs --map MAP.toml (or builtin:phantomx) to say which column is which joint",
            args.file.display()
        );
    };
    let map = load_map(map)?;
    let file_name = args.file.display().to_string();
    let input = File::open(&args.file).with_context(|| format!("cannot open {file_name}"))?;
    let input = std::io::BufReader::with_capacity(1 << 16, input);
    let mut files = match &args.out {
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let mut csv = create(dir, "cycles.csv")?;
            writeln!(csv, "{}", report::csv_header())?;
            let json = report::JsonStream::new(create(dir, "replay.json")?, &file_name)?;
            Some((csv, json))
        }
        None => None,
    };
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let mut json_out = if args.json {
        Some(report::JsonStream::new(&mut out, &file_name)?)
    } else {
        None
    };
    let mut text_header = !args.json;
    let mut io_err: Option<std::io::Error> = None;
    let replayed = replay_csv(input, &file_name, &map, |c| {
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
    let checked = replayed
        .map_err(anyhow::Error::from)
        .and_then(|(summary, plot)| nothing_usable(&file_name, &summary).map(|()| (summary, plot)));
    let (summary, plot) = match checked {
        Ok(r) => r,
        Err(e) => {
            if let Some(j) = json_out {
                let _ = j.fail(&format!("{e:#}"));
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

/// An error when the replay found no load sample to use or no gait cycle, naming the likely
/// cause, rather than a report of zero cycles.
fn nothing_usable(file: &str, s: &ReplaySummary) -> anyhow::Result<()> {
    if s.valid_load_samples == 0 {
        bail!(
            "{file}: no usable load sample in {} rows (every load cell empty or not a number, \
             unknown joint names, or only a header): nothing to characterise",
            s.reader.rows
        );
    }
    if s.cycles.is_empty() {
        bail!(
            "{file}: {} load samples but no gait cycle: the reference signal never completed a \
             cycle within the map's period bounds (check the time column's unit, the reference \
             joint and signal, its forward direction, and [phase] period bounds)",
            s.valid_load_samples
        );
    }
    Ok(())
}
