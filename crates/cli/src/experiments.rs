//! `terrastride characterise | adapt | optimum | reproduce`: the paper's experiments on the
//! simulator. Millimetres at this edge (as the paper gives L_H and S_L); SI inside.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use terrastride_core::characteristics::Characteristic;
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::adapt::{AdaptReport, AdaptSpec, ObjectiveKind};
use terrastride_lab::experiments::{
    CharacteriseReport, CharacteriseSpec, OptimumReport, characterise_observed,
    characterise_on_terrain, optimum_on_terrain, sweep_trials,
};
use terrastride_lab::record::{
    DEFAULT_LIVE_PORT, LiveOptions, LogHeader, Outputs, Recorder, Replayed,
};
use terrastride_lab::reproduce::Shard;
use terrastride_lab::sim::{Engine, Simulator};
use terrastride_lab::split::{SplitCommand, SplitPart, SplitReport, SplitRun, TerrainSource};
use terrastride_sim::terrain::Terrain;

use crate::signals::{StopOnSignal, StopSignals, stopped_early};

/// Which objective, on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectiveArg {
    /// The paper's: the sum of the three characteristics, each relative to its initial mean.
    Torque,
    /// The measured cost of transport of every cycle.
    Cot,
}

impl From<ObjectiveArg> for ObjectiveKind {
    fn from(o: ObjectiveArg) -> Self {
        match o {
            ObjectiveArg::Torque => ObjectiveKind::Torque,
            ObjectiveArg::Cot => ObjectiveKind::Cot,
        }
    }
}

/// The physics engine of the simulator, on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum EngineArg {
    /// rapier3d: always built, the default.
    #[default]
    Rapier,
    /// MuJoCo: a build with the `mujoco` feature (README, "A second physics engine").
    Mujoco,
}

/// Which physics engine simulates the robot.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct EngineArgs {
    /// Physics engine of the articulated body; the servos, the electrical model and the
    /// foot–terrain law are the same on both.
    #[arg(long, value_enum, value_name = "ENGINE", default_value_t = EngineArg::Rapier)]
    pub engine: EngineArg,
}

impl EngineArgs {
    /// The engine, or an error before any work when this build does not carry it.
    pub fn engine(&self) -> anyhow::Result<Engine> {
        let engine = match self.engine {
            EngineArg::Rapier => Engine::Rapier,
            EngineArg::Mujoco => Engine::Mujoco,
        };
        if !engine.is_available() {
            bail!(
                "--engine {engine}: this build has no MuJoCo; build with `--features mujoco` \
                 after `scripts/mujoco.sh` (README, \"A second physics engine\")"
            );
        }
        Ok(engine)
    }

    /// The simulator of this engine with `seed`.
    pub fn simulator(&self, seed: u64) -> anyhow::Result<Simulator> {
        Ok(Simulator::new(self.engine()?, seed))
    }
}

/// The terrain to walk on.
#[derive(clap::Args, Debug, Clone)]
pub struct TerrainArgs {
    /// Built-in terrain: concrete, carpet, grass or mulch.
    #[arg(
        long,
        conflicts_with = "terrain_file",
        required_unless_present = "terrain_file"
    )]
    pub terrain: Option<String>,
    /// Terrain (or course) TOML file.
    #[arg(long, value_name = "PATH")]
    pub terrain_file: Option<PathBuf>,
}

impl TerrainArgs {
    /// The terrain the arguments name.
    pub fn load(&self) -> anyhow::Result<Terrain> {
        Ok(match (&self.terrain, &self.terrain_file) {
            (Some(name), None) => Terrain::builtin(name)?,
            (None, Some(path)) => Terrain::from_file(path)?,
            _ => bail!("give exactly one of --terrain NAME or --terrain-file PATH"),
        })
    }

    /// The terrain's TOML text, which a split run's parts carry.
    pub fn source(&self) -> anyhow::Result<TerrainSource> {
        Ok(match (&self.terrain, &self.terrain_file) {
            (Some(name), None) => TerrainSource::builtin(name)?,
            (None, Some(path)) => TerrainSource::file(path)?,
            _ => bail!("give exactly one of --terrain NAME or --terrain-file PATH"),
        })
    }
}

/// A part of a run split across machines.
#[derive(clap::Args, Debug)]
pub struct SplitArgs {
    /// Walk only part K of N of the run's independent gaits (every N-th, from the K-th) and
    /// write them to DIR/shard-K-of-N.json; `terrastride merge` joins the N parts into the
    /// report one run prints. For a cluster: one array task per part (see docs/cluster.md).
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Where --shard writes its part.
    #[arg(long, value_name = "DIR", default_value = "parts", requires = "shard")]
    out: PathBuf,
}

impl SplitArgs {
    /// Run part `--shard` of `run` and write it, if a part was asked for; `Ok(false)` if not.
    fn run_part(&self, run: impl FnOnce() -> anyhow::Result<SplitRun>) -> anyhow::Result<bool> {
        let Some(text) = &self.shard else {
            return Ok(false);
        };
        let shard = Shard::parse(text)?;
        let run = run()?;
        let b = bar(
            1,
            "walking {bar:40} {pos}/{len} gaits of this part, eta {eta}",
        );
        let part = terrastride_lab::split::run_part(&run, shard, &follow(&b))?;
        b.finish_and_clear();
        write_part(
            &self.out,
            shard,
            &part,
            part.walks.len(),
            part.wall_s,
            "gaits",
        )?;
        Ok(true)
    }
}

/// Write a part of a split run to `dir/shard-K-of-N.json` and say so.
fn write_part(
    dir: &std::path::Path,
    shard: Shard,
    part: &impl serde::Serialize,
    jobs: usize,
    wall_s: f64,
    what: &str,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(format!("shard-{}-of-{}.json", shard.index, shard.count));
    std::fs::write(&path, serde_json::to_string(part)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    let mut out = std::io::stdout().lock();
    print_or_pipe(writeln!(
        out,
        "part {}/{}: {jobs} {what} in {wall_s:.0} s wall-clock; wrote {} (join the parts with \
         `terrastride merge`)",
        shard.index,
        shard.count,
        path.display()
    ))
}

/// Where the streams of a run go: an MCAP file, a live Foxglove connection, or both (one
/// [`Recorder`] logs every message once; the file and the server are both its sinks).
#[derive(clap::Args, Debug, Clone)]
pub struct StreamArgs {
    /// Record every stream (telemetry, ground truth, goals, cycle records with
    /// characteristics and gait parameters, frame transforms for Foxglove's 3D panel) to this
    /// MCAP file (must not exist) and open it in Foxglove; `adapt` and `characterise` logs
    /// replay with `terrastride replay FILE.mcap`.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the same streams live on Foxglove's WebSocket protocol, paced to real time
    /// (plant time runs with the wall clock; --live-fast streams as fast as the simulation
    /// runs). In Foxglove: Open connection → Foxglove WebSocket → ws://127.0.0.1:8765.
    /// Needs a build with the `live` feature (`cargo build --release --features live`).
    #[arg(long)]
    pub live: bool,
    /// Address the live server binds (127.0.0.1: this machine only; 0.0.0.0: every
    /// interface).
    #[arg(
        long,
        value_name = "HOST",
        default_value = "127.0.0.1",
        requires = "live"
    )]
    pub live_host: String,
    /// Port of the live server (0: any free port; the address is printed).
    #[arg(long, value_name = "PORT", default_value_t = DEFAULT_LIVE_PORT, requires = "live")]
    pub live_port: u16,
    /// Stream live as fast as the simulation runs (5–7× real time), not in real time.
    #[arg(long, requires = "live")]
    pub live_fast: bool,
    /// Start the run only once a Foxglove client has subscribed to a stream.
    #[arg(long, requires = "live")]
    pub live_wait: bool,
}

impl StreamArgs {
    /// The recorder the arguments ask for, if any: opened, announced on stderr, and (with
    /// --live-wait) once a live client has subscribed.
    pub fn open(
        &self,
        header: &LogHeader,
        robot: &RobotDescription,
    ) -> anyhow::Result<Option<Recorder>> {
        let outputs = Outputs {
            mcap: self.record.clone(),
            live: self.live.then(|| LiveOptions {
                host: self.live_host.clone(),
                port: self.live_port,
                realtime: !self.live_fast,
            }),
        };
        if outputs == Outputs::default() {
            return Ok(None);
        }
        let recorder = Recorder::new(header, robot, &outputs)?;
        if let Some(url) = recorder.live_url() {
            eprintln!("live on {url} (in Foxglove: Open connection → Foxglove WebSocket → {url})");
            if self.live_wait {
                eprintln!("waiting for a Foxglove client to subscribe");
                recorder.wait_for_subscriber();
            }
        }
        Ok(Some(recorder))
    }
}

/// Finish a recorder (close the file, stop the live server) and say what was written.
pub fn close_recorder(recorder: Option<Recorder>) -> anyhow::Result<()> {
    if let Some(path) = recorder.map(Recorder::finish).transpose()?.flatten() {
        eprintln!("recorded {}", path.display());
    }
    Ok(())
}

/// What was printed, with a closed stdout (`| head`) not counted as an error.
pub(crate) fn print_or_pipe(r: std::io::Result<()>) -> anyhow::Result<()> {
    match r {
        // A closed pipe (`| head`) is not an error of the run.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}

pub(crate) fn bar(len: u64, template: &str) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::new(len);
    b.set_style(
        indicatif::ProgressStyle::with_template(template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b
}

/// A lab progress callback (`done` of `total`) that moves `b`; the total can grow as a job
/// plan learns its size.
pub(crate) fn follow(b: &indicatif::ProgressBar) -> impl Fn(usize, usize) + Sync + '_ {
    move |done, total| {
        b.set_length(total as u64);
        b.set_position(done as u64);
    }
}

/// `p` inside `robot`'s gait bounds, or an error that names the parameter, its value and the
/// bounds in the command line's units (mm for L_H and S_L, Hz for the frequency).
pub(crate) fn check_gait(robot: &RobotDescription, p: &GaitParams) -> anyhow::Result<()> {
    let b = GaitBounds::for_robot(robot);
    let checks = [
        (
            "L_H",
            "leg height",
            p.leg_height_m * 1e3,
            b.leg_height_m.map(|v| v * 1e3),
            "mm",
        ),
        (
            "S_L",
            "stride",
            p.stride_m * 1e3,
            b.stride_m.map(|v| v * 1e3),
            "mm",
        ),
        (
            "frequency",
            "frequency",
            p.frequency_hz,
            b.frequency_hz,
            "Hz",
        ),
    ];
    let all: Vec<String> = checks
        .iter()
        .map(|(_, name, _, [lo, hi], unit)| {
            format!(
                "{name} {}–{} {unit}",
                round_for_humans(*lo),
                round_for_humans(*hi)
            )
        })
        .collect();
    for (what, _, v, [lo, hi], unit) in checks {
        if !(v.is_finite() && v >= lo && v <= hi) {
            bail!(
                "{what} {} {unit} is out of bounds; this robot's bounds: {}",
                round_for_humans(v),
                all.join(", ")
            );
        }
    }
    Ok(())
}

/// `v` with at most a few significant decimals (195.5, 20, 0.1), for messages.
fn round_for_humans(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

// ---------------------------------------------------------------------------------------------
// adapt
// ---------------------------------------------------------------------------------------------

/// Adapt the gait online on a simulated terrain (paper §4.3) and report %c_T (Eq. 3).
///
/// Walks the initial gait for a window, adapts leg height and stride length with the Dual
/// EKF until it converges, then walks the adapted gait for a window.
#[derive(clap::Args, Debug)]
pub struct AdaptArgs {
    #[command(flatten)]
    terrain: TerrainArgs,
    /// What to minimise.
    #[arg(long, value_enum, default_value_t = ObjectiveArg::Cot)]
    objective: ObjectiveArg,
    /// Initial leg height L_H, mm.
    #[arg(long, value_name = "MM", default_value_t = 35.0)]
    leg_height: f64,
    /// Initial stride length S_L, mm.
    #[arg(long, value_name = "MM", default_value_t = 80.0)]
    stride: f64,
    /// Step frequency, Hz (held constant).
    #[arg(long, value_name = "HZ", default_value_t = 1.0)]
    frequency: f64,
    /// Longest adaptation, s (the trial walks the filter's gait then, converged or not).
    #[arg(long, value_name = "S", default_value_t = 45.0)]
    duration: f64,
    /// Cycles in the initial and the adapted window (2–100).
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(u32).range(2..=100))]
    window_cycles: u32,
    /// Seed of every random element.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    engine: EngineArgs,
    /// Print the full report (with the per-cycle trajectory) as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    streams: StreamArgs,
    #[command(flatten)]
    ros2: crate::ros2::SimRos2Args,
    /// Detect terrain changes and re-adapt on each patch (on by default for a terrain file
    /// with `[[patches]]`): windows and %c_T per patch, detection delay and re-convergence time.
    /// Needs --objective cot.
    #[arg(long, overrides_with = "no_detect_changes")]
    detect_changes: bool,
    /// Adapt once over the whole terrain, even a course (%c_T is then refused if its windows
    /// walked different patches).
    #[arg(long)]
    no_detect_changes: bool,
    /// With change detection: the longest walk, s.
    #[arg(long, value_name = "S", default_value_t = 200.0)]
    course_duration: f64,
}

/// Run `adapt`.
pub fn adapt(args: &AdaptArgs) -> anyhow::Result<()> {
    let sim = args.engine.simulator(args.seed)?;
    let terrain = args.terrain.load()?;
    let detect = if args.no_detect_changes {
        false
    } else {
        args.detect_changes || terrain.patches.len() > 1
    };
    if detect {
        return adapt_course(args, terrain, sim);
    }
    let mut spec = AdaptSpec::new(args.objective.into());
    spec.initial = GaitParams {
        leg_height_m: args.leg_height * 1e-3,
        stride_m: args.stride * 1e-3,
        frequency_hz: args.frequency,
    };
    check_gait(&RobotDescription::phantomx(), &spec.initial)?;
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        bail!("--duration must be in (0, 3600] s, got {}", args.duration);
    }
    spec.max_adapt_cycles = (args.duration * args.frequency).ceil().max(1.0) as u32;
    spec.min_adapt_cycles = spec.min_adapt_cycles.min(spec.max_adapt_cycles);
    spec.initial_cycles = args.window_cycles;
    spec.adapted_cycles = args.window_cycles;
    let name = terrain.name.clone();
    let course = terrain.clone();
    let header = LogHeader::new("adapt", &name, args.seed);
    let header = LogHeader {
        spec: Some(spec.clone()),
        engine: Some(sim.engine),
        ..header
    };
    let mut recorder = args.streams.open(&header, &RobotDescription::phantomx())?;
    let b = bar(
        1000,
        "adapting {bar:40} {percent:>3}% of the longest trial, eta {eta}",
    );
    let progress = |f: f64| b.set_position((f * 1000.0) as u64);
    if args.ros2.follow_gait {
        bail!(
            "--follow-gait: `adapt` adapts its own gait; `walk --ros2 --follow-gait` walks the one `terrastride ros2 --adapt` recommends"
        );
    }
    let mut ros2 = crate::ros2::open_sim(
        &args.ros2,
        &RobotDescription::phantomx(),
        spec.initial.frequency_hz,
    )?;
    let mut observers: Vec<&mut dyn terrastride_lab::trial::TrialObserver> = Vec::new();
    if let Some(r) = recorder.as_mut() {
        observers.push(r);
    }
    if let Some(r) = ros2.as_mut() {
        observers.push(r.as_mut());
    }
    let report = match observers.is_empty() {
        // With a log, a live server or ROS 2, a stop signal ends the trial and closes them
        // cleanly.
        false => {
            let mut observer = StopOnSignal {
                inner: &mut terrastride_lab::trial::Observers(observers),
                signals: StopSignals::install()?,
            };
            terrastride_lab::sim::adapt_observed(terrain, sim, &spec, &mut observer, progress)
        }
        true => terrastride_lab::sim::adapt_observed(
            terrain,
            sim,
            &spec,
            &mut terrastride_lab::trial::NoObserver,
            progress,
        ),
    };
    // Close the log even when the trial failed: what it recorded up to there is intact.
    close_recorder(recorder)?;
    let report = report.map_err(stopped_early)?;
    b.finish_and_clear();
    check_one_patch(&course, &report)?;
    let mut out = std::io::stdout().lock();
    print_or_pipe(if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)
    } else {
        print_adapt(&mut out, &name, sim, &report)
    })
}

/// On a course, %c_T is one result only if both windows walked the same patch: an error
/// that says where each walked otherwise.
/// `adapt --detect-changes`: the course runner on any terrain, one adaptation per patch.
fn adapt_course(
    args: &AdaptArgs,
    terrain: terrastride_sim::terrain::Terrain,
    sim: terrastride_lab::sim::Simulator,
) -> anyhow::Result<()> {
    use terrastride_lab::course::{CourseSpec, run_course_on};
    if args.objective != ObjectiveArg::Cot {
        bail!("--detect-changes adapts with --objective cot (the course runner's objective)");
    }
    if args.streams.record.is_some() || args.streams.live || args.ros2.ros2 {
        bail!(
            "--detect-changes: --record, --live and --ros2 are not offered with change detection"
        );
    }
    if !(args.course_duration.is_finite()
        && args.course_duration > 0.0
        && args.course_duration <= 3600.0)
    {
        bail!(
            "--course-duration must be in (0, 3600] s, got {}",
            args.course_duration
        );
    }
    let robot = RobotDescription::phantomx();
    let spec = CourseSpec {
        patches: terrain.patch_names.clone(),
        patch_m: f64::NAN,
        initial: GaitParams {
            leg_height_m: args.leg_height * 1e-3,
            stride_m: args.stride * 1e-3,
            frequency_hz: args.frequency,
        },
        max_duration_s: args.course_duration,
        window_cycles: args.window_cycles as usize,
        ..CourseSpec::default()
    };
    check_gait(&robot, &spec.initial)?;
    eprintln!(
        "walking {} ({} patches) with change detection, at most {:.0} s",
        terrain.name,
        terrain.patches.len(),
        spec.max_duration_s
    );
    let mut plant = terrastride_lab::sim::hexapod(terrain.clone(), sim)?;
    let report = run_course_on(
        &mut plant,
        &robot,
        &terrain,
        &spec,
        args.seed,
        &mut terrastride_lab::trial::NoObserver,
    )?;
    let mut out = std::io::stdout().lock();
    if args.json {
        return print_or_pipe(writeln!(out, "{}", serde_json::to_string_pretty(&report)?));
    }
    print_or_pipe(print_course(&mut out, &terrain, &report))
}

fn print_course(
    out: &mut impl Write,
    terrain: &terrastride_sim::terrain::Terrain,
    r: &terrastride_lab::course::CourseReport,
) -> std::io::Result<()> {
    writeln!(
        out,
        "adapt on {} with change detection (cot, seed {}): {} detection(s)",
        terrain.name,
        r.seed,
        r.detections.len()
    )?;
    writeln!(
        out,
        "{:<3} {:<14} {:>8} {:>9} {:>8} {:>10} {:>8} {:>8}  %c_T (windows of {} cycles)",
        "#",
        "patch",
        "from x m",
        "entered s",
        "found +s",
        "settled +s",
        "L_H mm",
        "S_L mm",
        r.spec.window_cycles
    )?;
    let opt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.1}"));
    for (i, p) in r.patches.iter().enumerate() {
        let start = terrain.patches[i].0;
        let found = match (i, p.entered_s, p.detected_s) {
            (0, ..) => "start".to_string(),
            (_, Some(e), Some(d)) => format!("{:.1}", d - e),
            (_, Some(_), None) => "missed".to_string(),
            _ => "—".to_string(),
        };
        let since = if i == 0 { Some(0.0) } else { p.detected_s };
        let settled = since.zip(p.converged_s).map(|(a, b)| b - a);
        let pct = match &p.windows {
            None => "— (a window is not complete)".to_string(),
            Some(w) if w.straddles => "not given: a window walked another patch too".to_string(),
            Some(w) => w.percent_cot.map_or("—".into(), |v| format!("{v:.1} %")),
        };
        writeln!(
            out,
            "{:<3} {:<14} {:>8} {:>9} {:>8} {:>10} {:>8} {:>8}  {pct}",
            i + 1,
            p.terrain,
            if start.is_finite() {
                format!("{start:.1}")
            } else {
                "—".into()
            },
            opt(p.entered_s),
            found,
            opt(settled),
            opt(p.adapted_mm.map(|g| g[0])),
            opt(p.adapted_mm.map(|g| g[1])),
        )?;
    }
    let false_alarms = r
        .detections
        .iter()
        .filter(|d| !r.patches.iter().any(|p| p.detected_s == Some(d.time_s)))
        .count();
    writeln!(
        out,
        "found: delay from the body crossing onto the patch to the detection; settled: from the detection (the start) to convergence. False alarms: {false_alarms}."
    )
}

fn check_one_patch(
    terrain: &terrastride_sim::terrain::Terrain,
    r: &AdaptReport,
) -> anyhow::Result<()> {
    let Some([initial, adapted]) = r.window_x_m else {
        return Ok(());
    };
    let patches = |[lo, hi]: [f64; 2]| (terrain.patch_at(lo), terrain.patch_at(hi));
    let (a, b) = (patches(initial), patches(adapted));
    if a.0 == a.1 && b.0 == b.1 && a.0 == b.0 {
        return Ok(());
    }
    let span = |(p, q): (usize, usize)| {
        if p == q {
            format!("patch {}", p + 1)
        } else {
            format!("patches {}–{}", p + 1, q + 1)
        }
    };
    bail!(
        "{}: %c_T would compare different ground, so it is not reported: the initial window \
         walked {} (x {:.2}–{:.2} m) and the adapted window {} (x {:.2}–{:.2} m) of its {} \
         patches. Adapt with --detect-changes for one adaptation per patch",
        terrain.name,
        span(a),
        initial[0],
        initial[1],
        span(b),
        adapted[0],
        adapted[1],
        terrain.patches.len()
    )
}

fn print_adapt(
    out: &mut impl Write,
    terrain: &str,
    sim: Simulator,
    r: &AdaptReport,
) -> std::io::Result<()> {
    writeln!(
        out,
        "adapt on {terrain}, objective {}, seed {}, engine {}",
        r.objective.name(),
        sim.seed,
        sim.engine
    )?;
    writeln!(
        out,
        "{:<10} {:>8} {:>8} {:>10} {:>10} {:>8}  cycles",
        "window", "L_H mm", "S_L mm", "current A", "speed m/s", "c_T"
    )?;
    for (name, w) in [("initial", &r.initial), ("adapted", &r.adapted)] {
        writeln!(
            out,
            "{:<10} {:>8.1} {:>8.1} {:>10.3} {:>10.4} {:>8.3}  {}–{}",
            name,
            w.leg_height_mm,
            w.stride_mm,
            w.current_a,
            w.speed_mps,
            w.cost_of_transport,
            w.cycles[0],
            w.cycles[1] - 1
        )?;
    }
    writeln!(out, "%c_T (Eq. 3)  {:.1} %", r.percent_cot)?;
    match r.convergence_time_s {
        Some(t) => writeln!(
            out,
            "converged     after {t:.1} s, {} cycles ({} filter updates; adapted for {:.1} s)",
            r.convergence_cycles
                .map_or_else(|| "?".to_string(), |n| n.to_string()),
            r.adapt_cycles,
            r.adaptation_time_s
        )?,
        None => writeln!(
            out,
            "converged     no, within {:.1} s ({} filter updates); walked the filter's last nominal gait",
            r.adaptation_time_s, r.adapt_cycles
        )?,
    }
    if let Some(w) = &r.torque_weights {
        writeln!(
            out,
            "torque weights slippage {:.4} N·m, sinkage {:.3} 1/(N·m), resistance {:.3} 1/(N·m)",
            w.slippage, w.sinkage, w.resistance
        )?;
    }
    if !r.filter_events.is_empty() {
        let ev: Vec<String> = r
            .filter_events
            .iter()
            .map(|(n, k)| format!("{n} ×{k}"))
            .collect();
        writeln!(out, "filter events {}", ev.join(", "))?;
    }
    writeln!(out)?;
    writeln!(
        out,
        "cycle  t s     stage    L_H mm  S_L mm  resist N·m  slipp 1/(N·m)  sink N·m   c_T"
    )?;
    let o = |v: Option<f64>, p: usize| v.map_or("—".to_string(), |v| format!("{v:.p$}"));
    for p in &r.trajectory {
        writeln!(
            out,
            "{:>5} {:>6.1}  {:<8} {:>6.1} {:>7.1} {:>11} {:>14} {:>9} {:>6}",
            p.cycle,
            p.time_s,
            format!("{:?}", p.stage).to_lowercase(),
            p.leg_height_mm,
            p.stride_mm,
            o(p.characteristics.resistance, 4),
            o(p.characteristics.slippage, 2),
            o(p.characteristics.sinkage, 4),
            o(p.cost_of_transport, 2)
        )?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// characterise
// ---------------------------------------------------------------------------------------------

/// The most values a sweep list takes (each is a trial of its own).
const MAX_SWEEP_VALUES: usize = 20;

fn parse_list(s: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    let n = s.split(',').count();
    if n > MAX_SWEEP_VALUES {
        bail!("{what}: {n} values; a sweep takes at most {MAX_SWEEP_VALUES} (each is a trial)");
    }
    s.split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .with_context(|| format!("{what}: '{x}' is not a number (mm)"))
        })
        .collect()
}

/// Characterise a terrain (paper §4.2): trials at constant S_L with varying L_H and at
/// constant L_H with varying S_L, with a Table 2-style verdict of the trends.
#[derive(clap::Args, Debug)]
pub struct CharacteriseArgs {
    #[command(flatten)]
    terrain: TerrainArgs,
    /// Leg heights of the constant-stride sweep, mm, comma-separated.
    #[arg(long, value_name = "MM,...", default_value = "20,30,40,50")]
    leg_heights: String,
    /// The constant stride of that sweep, mm.
    #[arg(long, value_name = "MM", default_value_t = 120.0)]
    fixed_stride: f64,
    /// Strides of the constant-leg-height sweep, mm, comma-separated.
    #[arg(long, value_name = "MM,...", default_value = "60,100,140,180")]
    strides: String,
    /// The constant leg height of that sweep, mm.
    #[arg(long, value_name = "MM", default_value_t = 30.0)]
    fixed_leg_height: f64,
    /// Measured cycles per trial.
    #[arg(long, value_name = "N", default_value_t = 6)]
    cycles: u32,
    /// Seed.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    engine: EngineArgs,
    #[command(flatten)]
    split: SplitArgs,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    // With --record or --live the trials run one after another in sweep order (each is a
    // fresh seeded simulator, so the results are those of the parallel run), each announced
    // on `/terrastride/trial` with its index and gait.
    #[command(flatten)]
    streams: StreamArgs,
}

/// Run `characterise`.
pub fn characterise(args: &CharacteriseArgs) -> anyhow::Result<()> {
    let sim = args.engine.simulator(args.seed)?;
    let terrain = args.terrain.load()?;
    let spec = CharacteriseSpec {
        leg_heights_mm: parse_list(&args.leg_heights, "--leg-heights")?,
        fixed_stride_mm: args.fixed_stride,
        strides_mm: parse_list(&args.strides, "--strides")?,
        fixed_leg_height_mm: args.fixed_leg_height,
        frequency_hz: 1.0,
        cycles: args.cycles,
    };
    if args.cycles < 2 || args.cycles > 600 {
        bail!("--cycles must be in 2..=600, got {}", args.cycles);
    }
    let trials = sweep_trials(&spec);
    for (_, _, p) in &trials {
        check_gait(&RobotDescription::phantomx(), p)?;
    }
    if args.split.shard.is_some() && (args.streams.record.is_some() || args.streams.live) {
        bail!("--shard walks part of a sweep; record or stream the whole run instead");
    }
    if args.split.run_part(|| {
        Ok(SplitRun {
            command: SplitCommand::Characterise { spec: spec.clone() },
            terrain: args.terrain.source()?,
            engine: sim.engine,
            seed: sim.seed,
        })
    })? {
        return Ok(());
    }
    let b = bar(
        trials.len() as u64,
        "characterising {bar:40} {pos}/{len} trials, eta {eta}",
    );
    let header = LogHeader {
        sweep: Some(spec.clone()),
        terrain_class: Some(terrastride_lab::experiments::TerrainClass::of(&terrain)),
        engine: Some(sim.engine),
        ..LogHeader::new("characterise", &terrain.name, args.seed)
    };
    let report = match args.streams.open(&header, &RobotDescription::phantomx())? {
        Some(mut recorder) => {
            let mut observer = StopOnSignal {
                inner: &mut recorder,
                signals: StopSignals::install()?,
            };
            let r = characterise_observed(&terrain, sim, &spec, &mut observer, &|| b.inc(1));
            close_recorder(Some(recorder))?;
            r.map_err(stopped_early)?
        }
        None => characterise_on_terrain(&terrain, sim, &spec, &|| b.inc(1))?,
    };
    b.finish_and_clear();
    let mut out = std::io::stdout().lock();
    print_or_pipe(if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)
    } else {
        print_characterise(&mut out, &report, sim.engine)
    })
}

fn print_characterise(
    out: &mut impl Write,
    r: &CharacteriseReport,
    engine: Engine,
) -> std::io::Result<()> {
    writeln!(
        out,
        "characterise {} ({} terrain), seed {}, engine {engine}, {} cycles per trial",
        r.terrain,
        r.class.name(),
        r.seed,
        r.spec.cycles
    )?;
    writeln!(
        out,
        "{:<18} {:<30} {:<30} {:<30} {:>9} {:>9} {:>7}",
        "gait mm",
        "resistance N·m ± sd (n, samples)",
        "slippage 1/(N·m) ± sd",
        "sinkage N·m ± sd",
        "current A",
        "speed m/s",
        "c_T"
    )?;
    for t in &r.trials {
        let cell = |c: Characteristic| {
            t.report.summary.get(c).map_or("—".to_string(), |s| {
                format!("{:.4} ± {:.4} ({}, {})", s.mean, s.sd, s.cycles, s.samples)
            })
        };
        writeln!(
            out,
            "{:<18} {:<30} {:<30} {:<30} {:>9.3} {:>9.4} {:>7.2}",
            format!(
                "L_H {:.0}, S_L {:.0}",
                t.report.window.leg_height_mm, t.report.window.stride_mm
            ),
            cell(Characteristic::Resistance),
            cell(Characteristic::Slippage),
            cell(Characteristic::Sinkage),
            t.report.window.current_a,
            t.report.window.speed_mps,
            t.report.window.cost_of_transport
        )?;
    }
    writeln!(out)?;
    writeln!(
        out,
        "trends (change beyond {:.0} % of the sweep mean):",
        100.0 * terrastride_lab::experiments::TREND_THRESHOLD
    )?;
    for (sweep, c, t) in &r.trends {
        writeln!(
            out,
            "  {:<14} {:<11} {}",
            match sweep {
                terrastride_lab::experiments::Sweep::LegHeight => "increased L_H",
                terrastride_lab::experiments::Sweep::Stride => "increased S_L",
            },
            c.name(),
            t.map_or("—", |t| t.describe())
        )?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// optimum
// ---------------------------------------------------------------------------------------------

/// Find the best fixed gait on a terrain by cost of transport: a 4 × 4 grid over the bounds,
/// then a refinement around the best — the yardstick for an adapted gait.
#[derive(clap::Args, Debug)]
pub struct OptimumArgs {
    #[command(flatten)]
    terrain: TerrainArgs,
    /// Measured cycles per gait.
    #[arg(long, value_name = "N", default_value_t = 6)]
    cycles: u32,
    /// Seed.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    engine: EngineArgs,
    #[command(flatten)]
    split: SplitArgs,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Run `optimum`.
pub fn optimum(args: &OptimumArgs) -> anyhow::Result<()> {
    let sim = args.engine.simulator(args.seed)?;
    let terrain = args.terrain.load()?;
    if args.cycles < 2 || args.cycles > 600 {
        bail!("--cycles must be in 2..=600, got {}", args.cycles);
    }
    if args.split.run_part(|| {
        Ok(SplitRun {
            command: SplitCommand::Optimum {
                cycles: args.cycles,
                frequency_hz: 1.0,
            },
            terrain: args.terrain.source()?,
            engine: sim.engine,
            seed: sim.seed,
        })
    })? {
        return Ok(());
    }
    let b = bar(20, "searching {bar:40} {pos}/{len} gaits, eta {eta}");
    let report = optimum_on_terrain(&terrain, sim, args.cycles, 1.0, &follow(&b))?;
    b.finish_and_clear();
    let mut out = std::io::stdout().lock();
    print_or_pipe(if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)
    } else {
        print_optimum(&mut out, &report, sim.engine, args.cycles)
    })
}

fn print_optimum(
    out: &mut impl Write,
    report: &OptimumReport,
    engine: Engine,
    cycles: u32,
) -> std::io::Result<()> {
    writeln!(
        out,
        "optimum on {}, seed {}, engine {engine}, {cycles} cycles per gait",
        report.terrain, report.seed
    )?;
    writeln!(
        out,
        "{:>8} {:>8} {:>10} {:>10} {:>8}",
        "L_H mm", "S_L mm", "current A", "speed m/s", "c_T"
    )?;
    for p in &report.points {
        writeln!(
            out,
            "{:>8.1} {:>8.1} {:>10.3} {:>10.4} {:>8.3}",
            p.leg_height_mm, p.stride_mm, p.current_a, p.speed_mps, p.cost_of_transport
        )?;
    }
    for f in &report.failed {
        writeln!(
            out,
            "{:>8.1} {:>8.1}   walk failed, left out: {}",
            f.leg_height_mm, f.stride_mm, f.reason
        )?;
    }
    writeln!(
        out,
        "best: L_H {:.1} mm, S_L {:.1} mm, c_T {:.3}{}",
        report.best.leg_height_mm,
        report.best.stride_mm,
        report.best.cost_of_transport,
        if report.failed.is_empty() {
            String::new()
        } else {
            format!(
                " (among the gaits that walked; {} failed)",
                report.failed.len()
            )
        }
    )
}

// ---------------------------------------------------------------------------------------------
// reproduce
// ---------------------------------------------------------------------------------------------

/// Reproduce the paper's §4–5 on the simulator: characterisation on four terrains, optimum
/// gaits, adaptation for both objectives over several seeds, Figures 3, 5, 6 and the
/// trajectories, into DIR/report.md and DIR/report.html.
#[derive(clap::Args, Debug)]
pub struct ReproduceArgs {
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR", default_value = "reproduce-report")]
    out: PathBuf,
    /// Seeds of the adaptation trials: 1..=N.
    #[arg(long, value_name = "N", default_value_t = 5)]
    seeds: u64,
    /// Worker threads (default: one per core).
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Run only part K of N of the run's independent jobs (every N-th, from the K-th) and
    /// write them to DIR/shard-K-of-N.json; `terrastride merge` joins the N parts into the
    /// report. For a cluster: one array task per part (see docs/cluster.md).
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    #[command(flatten)]
    engine: EngineArgs,
    /// In a build with MuJoCo, skip the report's two-engine section (the `engines` command's
    /// walks and adaptation on both engines, about a minute on two cores).
    #[arg(long)]
    no_engines: bool,
}

/// `merge`: the parts of a split `reproduce`, `characterise` or `optimum` run into its report.
#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The parts: `shard-K-of-N.json` files, or directories holding them.
    #[arg(required = true, num_args = 1.., value_name = "PATH")]
    parts: Vec<PathBuf>,
    /// Output directory of a `reproduce` run's report (created if missing).
    #[arg(long, value_name = "DIR", default_value = "reproduce-report")]
    out: PathBuf,
    /// Print a `characterise` or `optimum` run's report as JSON (as the command's --json).
    #[arg(long)]
    json: bool,
}

/// Run `merge`.
pub fn merge(args: &MergeArgs) -> anyhow::Result<()> {
    let mut files = Vec::new();
    for p in &args.parts {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("cannot read the directory {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("shard-") && n.ends_with(".json"))
                })
                .collect();
            if found.is_empty() {
                bail!("{}: no shard-K-of-N.json in this directory", p.display());
            }
            found.sort();
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    let (mut parts, mut split_parts) = (Vec::new(), Vec::new());
    for f in &files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not the JSON of a part", f.display()))?;
        if value.get("run").is_some() {
            let part: SplitPart = serde_json::from_value(value).with_context(|| {
                format!(
                    "{}: not a part of a characterise or optimum run",
                    f.display()
                )
            })?;
            split_parts.push(part);
        } else {
            let part: terrastride_lab::reproduce::ShardResults = serde_json::from_value(value)
                .with_context(|| {
                    format!("{}: not the results of a reproduce shard", f.display())
                })?;
            parts.push(part);
        }
    }
    if !split_parts.is_empty() {
        if !parts.is_empty() {
            bail!("merge: the parts mix a reproduce run with a characterise or optimum run");
        }
        return merge_split(split_parts, args.json);
    }
    if args.json {
        bail!(
            "merge --json: a reproduce run's report is a directory (its results.json); drop --json"
        );
    }
    let results = terrastride_lab::reproduce::merge(parts)?;
    eprintln!(
        "merge: {} parts of a run of {} terrains, seeds {:?}; writing {}",
        files.len(),
        results.spec.terrains.len(),
        results.spec.seeds,
        args.out.display()
    );
    write_report_and_summary(&results, &args.out)
}

/// Merge the parts of a split `characterise` or `optimum` run and print its report.
fn merge_split(parts: Vec<SplitPart>, json: bool) -> anyhow::Result<()> {
    let run = parts[0].run.clone();
    eprintln!(
        "merge: {} parts of {} on {}, seed {}, engine {}",
        parts.len(),
        match run.command {
            SplitCommand::Characterise { .. } => "a characterisation sweep",
            SplitCommand::Optimum { .. } => "an optimum search (walking its refinement here)",
        },
        run.terrain.origin,
        run.seed,
        run.engine
    );
    let optimum = matches!(run.command, SplitCommand::Optimum { .. });
    if optimum && !run.engine.is_available() {
        bail!(
            "merge: the parts ran on {}, which this build has no engine for; build with \
             `--features mujoco` (README, \"A second physics engine\")",
            run.engine
        );
    }
    let b = if optimum {
        bar(4, "refining {bar:40} {pos}/{len} gaits, eta {eta}")
    } else {
        indicatif::ProgressBar::hidden()
    };
    let report = terrastride_lab::split::merge(parts, &follow(&b))?;
    b.finish_and_clear();
    let mut out = std::io::stdout().lock();
    print_or_pipe(match (&report, json) {
        (SplitReport::Characterise(r), true) => {
            writeln!(out, "{}", serde_json::to_string_pretty(r)?)
        }
        (SplitReport::Optimum(r), true) => writeln!(out, "{}", serde_json::to_string_pretty(r)?),
        (SplitReport::Characterise(r), false) => print_characterise(&mut out, r, run.engine),
        (SplitReport::Optimum(r), false) => {
            let SplitCommand::Optimum { cycles, .. } = run.command else {
                unreachable!("an optimum report comes of an optimum run")
            };
            print_optimum(&mut out, r, run.engine, cycles)
        }
    })
}

/// Run `reproduce`.
pub fn reproduce(args: &ReproduceArgs) -> anyhow::Result<()> {
    if args.seeds == 0 || args.seeds > 100 {
        bail!("--seeds must be in 1..=100, got {}", args.seeds);
    }
    if let Some(n) = args.threads {
        if n == 0 {
            bail!("--threads must be ≥ 1");
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("setting up the worker threads")?;
    }
    let spec = terrastride_lab::reproduce::ReproduceSpec {
        seeds: (1..=args.seeds).collect(),
        engine: args.engine.engine()?,
        ..Default::default()
    };
    eprintln!(
        "reproduce: {} terrains, seeds 1–{}, both objectives, engine {}, on {} threads; writing {}",
        spec.terrains.len(),
        args.seeds,
        spec.engine,
        rayon::current_num_threads(),
        args.out.display()
    );
    let shard = args
        .shard
        .as_deref()
        .map(terrastride_lab::reproduce::Shard::parse)
        .transpose()?;
    let b = bar(
        1,
        "{elapsed_precise} {bar:40} {pos}/{len} jobs, eta {eta}  {msg}",
    );
    let on_progress = |p: terrastride_lab::reproduce::Progress| {
        b.set_length(p.total as u64);
        b.set_position(p.done as u64);
        b.set_message(p.label);
    };
    if let Some(shard) = shard {
        let part = terrastride_lab::reproduce::run_shard(&spec, shard, &on_progress)?;
        b.finish_and_clear();
        return write_part(
            &args.out,
            shard,
            &part,
            part.outputs.len(),
            part.wall_s,
            "jobs",
        );
    }
    let mut results = terrastride_lab::reproduce::run(&spec, &on_progress)?;
    b.finish_and_clear();
    if Engine::Mujoco.is_available() && !args.no_engines {
        let b = bar(1, "both engines {bar:40} {pos}/{len} runs, eta {eta}");
        results.engines = Some(terrastride_lab::engines::agreement(
            &terrastride_lab::engines::AgreementSpec::default(),
            &follow(&b),
        )?);
        b.finish_and_clear();
    }
    write_report_and_summary(&results, &args.out)
}

/// Write the report of a run into `dir` and print its summary.
fn write_report_and_summary(
    results: &terrastride_lab::reproduce::ReproduceResults,
    dir: &std::path::Path,
) -> anyhow::Result<()> {
    let files = terrastride_lab::report::write(results, dir)?;
    let stats = terrastride_lab::report::adapt_stats(results);
    let mut out = std::io::stdout().lock();
    print_or_pipe((|| {
        writeln!(
            out,
            "simulated {:.0} s in {:.0} s wall-clock",
            results.simulated_s, results.wall_s
        )?;
        writeln!(
            out,
            "{:<9} {:<7} {:>16} {:>22} {:>22}",
            "terrain",
            "obj",
            "%c_T med/worst",
            "convergence s med/worst",
            "over optimum % med/worst"
        )?;
        for s in &stats {
            writeln!(
                out,
                "{:<9} {:<7} {:>7.1} / {:<7.1} {:>10.1} / {:<10.1} {:>10.1} / {:<10.1}",
                s.terrain,
                s.objective.name(),
                s.percent_cot.0,
                s.percent_cot.1,
                s.convergence_s.0,
                s.convergence_s.1,
                s.gap_percent.0,
                s.gap_percent.1
            )?;
        }
        writeln!(
            out,
            "wrote {} files; open {}",
            files.len(),
            dir.join("report.html").display()
        )
    })())
}

// ---------------------------------------------------------------------------------------------
// replay
// ---------------------------------------------------------------------------------------------

/// `replay FILE.mcap`: run the pipeline again from a recorded `adapt` or `characterise` log
/// and check that every cycle's characteristics and gait parameters come out bit-identical.
pub fn replay_mcap(file: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let r = match terrastride_lab::record::replay(file) {
        Ok(r) => r,
        Err(e) => {
            use terrastride_lab::record::ReplayError;
            if matches!(e, ReplayError::Damaged { .. } | ReplayError::Message { .. }) {
                // Everything before the damage: the cycle records that were read intact.
                let (log, _) = terrastride_lab::record::read_log(file);
                let mut out = std::io::stdout().lock();
                let cycles: Vec<_> = log.cycles.iter().map(|(_, c)| c).collect();
                print_or_pipe(if json {
                    writeln!(out, "{}", serde_json::to_string_pretty(&cycles)?)
                } else {
                    print_logged_cycles(&mut out, &cycles, log.ticks.len())
                })?;
            }
            return Err(e.into());
        }
    };
    let mut out = std::io::stdout().lock();
    print_or_pipe(if json {
        writeln!(out, "{}", serde_json::to_string_pretty(&r)?)
    } else {
        print_replay(&mut out, file, &r)
    })?;
    if !r.identical() {
        let (same, logged) = r.cycles();
        bail!("the replay differs from the log ({same} of {logged} cycles identical)");
    }
    Ok(())
}

fn print_replay(out: &mut impl Write, file: &std::path::Path, r: &Replayed) -> std::io::Result<()> {
    let h = r.header();
    let objective = match r {
        Replayed::Adapt(a) => format!(", objective {}", a.report.objective.name()),
        Replayed::Characterise(_) | Replayed::Run(_) => String::new(),
    };
    writeln!(
        out,
        "replayed {}: {} on {}{objective}, seed {}",
        file.display(),
        h.kind,
        h.terrain,
        h.seed
    )?;
    if let Replayed::Characterise(c) = r {
        writeln!(
            out,
            "trials          {} of {} logged trials identical ({} planned)",
            c.identical_trials, c.logged_trials, c.planned_trials
        )?;
    }
    let (same, logged) = r.cycles();
    writeln!(
        out,
        "cycles          {same} of {logged} logged cycle records identical bit for bit"
    )?;
    match r {
        Replayed::Adapt(a) => {
            if let Some(c) = a.first_difference {
                writeln!(out, "first difference at cycle {c}")?;
            }
            writeln!(
                out,
                "%c_T (Eq. 3)    {:.1} %; adapted L_H {:.1} mm, S_L {:.1} mm",
                a.report.percent_cot, a.report.adapted.leg_height_mm, a.report.adapted.stride_mm
            )
        }
        Replayed::Run(r) => {
            if let Some(c) = r.first_difference {
                writeln!(out, "first difference at cycle {c}")?;
            }
            writeln!(
                out,
                "filter updates  {}; last gait L_H {:.1} mm, S_L {:.1} mm",
                r.report.adapt_cycles,
                r.report.last_gait.leg_height_m * 1e3,
                r.report.last_gait.stride_m * 1e3
            )
        }
        Replayed::Characterise(c) => {
            if let Some((t, cycle)) = c.first_difference {
                writeln!(out, "first difference in trial {t} at cycle {cycle}")?;
            }
            writeln!(out)?;
            print_characterise(out, &c.report, h.engine.unwrap_or_default())
        }
    }
}

fn print_logged_cycles(
    out: &mut impl Write,
    cycles: &[&terrastride_gait::controller::CycleRecord],
    ticks: usize,
) -> std::io::Result<()> {
    writeln!(
        out,
        "intact before the damage: {ticks} ticks of telemetry, {} cycle records",
        cycles.len()
    )?;
    writeln!(
        out,
        "cycle  L_H mm  S_L mm  resist N·m  slipp 1/(N·m)  sink N·m   c_T"
    )?;
    let o = |v: Option<f64>, p: usize| v.map_or("—".to_string(), |v| format!("{v:.p$}"));
    for c in cycles {
        let r = &c.characteristics.robot;
        writeln!(
            out,
            "{:>5} {:>7.1} {:>7.1} {:>11} {:>14} {:>9} {:>6}",
            c.cycle,
            c.walked.leg_height_m * 1e3,
            c.walked.stride_m * 1e3,
            o(r.resistance.map(|e| e.value), 4),
            o(r.slippage.map(|e| e.value), 2),
            o(r.sinkage.map(|e| e.value), 4),
            o(c.energy.and_then(|e| e.cost_of_transport), 2)
        )?;
    }
    Ok(())
}
