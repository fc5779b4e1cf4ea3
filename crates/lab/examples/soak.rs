//! Soak: one simulated hour on a course whose terrain changes every 7 m, the Dual EKF adapting
//! (and re-adapting after every detected change), the whole run recorded to MCAP. Reports, per
//! ten simulated minutes, the resident memory, and at the end whether anything diverged: any
//! non-finite characteristic or current, any walked gait outside the bounds.
//!
//! `cargo run --release -p terrastride-lab --example soak -- [simulated_s] [--no-record]`
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::cpg::GaitBounds;
use terrastride_gait::plant::{JointGoals, Telemetry};
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::course::{CourseSpec, course, run_course_observed};
use terrastride_lab::record::{LogHeader, Recorder};
use terrastride_lab::trial::{Observers, Stage, TrialObserver};

/// Resident memory of this process, kB (Linux).
fn rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Memory and divergence, watched every tick and cycle.
struct Watch {
    bounds: GaitBounds,
    next_report_s: f64,
    cycles: u64,
    out_of_bounds: u64,
    non_finite: u64,
    rss_kb: Vec<(f64, u64)>,
}

impl TrialObserver for Watch {
    fn tick(&mut self, now_s: f64, _: &JointGoals, t: &Telemetry) {
        if t.bus_current.iter().any(|c| !c.bus_current_a.is_finite()) {
            self.non_finite += 1;
        }
        if now_s >= self.next_report_s {
            let rss = rss_kb().unwrap_or(0);
            eprintln!(
                "simulated {now_s:>6.0} s: RSS {:.1} MB",
                rss as f64 / 1024.0
            );
            self.rss_kb.push((now_s, rss));
            self.next_report_s += 600.0;
        }
    }

    fn cycle(&mut self, r: &CycleRecord, _: Stage) {
        self.cycles += 1;
        if self.bounds.check(&r.walked).is_err() {
            self.out_of_bounds += 1;
        }
        let values = r.characteristics.robot.map(|_, e| e.map(|e| e.value));
        if [values.slippage, values.sinkage, values.resistance]
            .into_iter()
            .flatten()
            .any(|v| !v.is_finite())
        {
            self.non_finite += 1;
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let simulated_s: f64 = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(3600.0);
    let record = !args.iter().any(|a| a == "--no-record");
    let robot = RobotDescription::phantomx();
    let cycle = ["concrete", "grass", "mulch", "carpet"];
    let spec = CourseSpec {
        // More patches than an hour's walk crosses (about 0.2 m/s × 3600 s / 7 m ≈ 100).
        patches: (0..160)
            .map(|i| cycle[i % cycle.len()].to_string())
            .collect(),
        max_duration_s: simulated_s,
        ..CourseSpec::default()
    };
    let mut plant = terrastride_lab::sim::hexapod(course(&spec)?, 1)?;
    let path = std::env::temp_dir().join(format!("terrastride-soak-{}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let mut recorder = if record {
        let header = LogHeader::new("course", &spec.patches.join(","), 1);
        Some(Recorder::create(&path, &header, &robot)?)
    } else {
        None
    };
    let mut watch = Watch {
        bounds: GaitBounds::for_robot(&robot),
        next_report_s: 0.0,
        cycles: 0,
        out_of_bounds: 0,
        non_finite: 0,
        rss_kb: Vec::new(),
    };
    let wall = std::time::Instant::now();
    let report = {
        let mut observers: Vec<&mut dyn TrialObserver> = vec![&mut watch];
        if let Some(r) = &mut recorder {
            observers.push(r);
        }
        run_course_observed(&mut plant, &robot, &spec, 1, &mut Observers(observers))?
    };
    let wall_s = wall.elapsed().as_secs_f64();
    if let Some(r) = recorder {
        r.finish()?;
    }
    let log_mb = std::fs::metadata(&path).map_or(0.0, |m| m.len() as f64 / 1e6);
    let _ = std::fs::remove_file(&path);
    let entered = report
        .patches
        .iter()
        .filter(|p| p.entered_s.is_some())
        .count();
    let detected = report
        .patches
        .iter()
        .filter(|p| p.detected_s.is_some())
        .count();
    let converged = report
        .patches
        .iter()
        .filter(|p| p.converged_s.is_some())
        .count();
    let last_x = report.trajectory.last().map_or(0.0, |p| p.body_x_m);
    println!(
        "soak: {simulated_s:.0} s simulated in {wall_s:.0} s wall ({:.1}× real time), {} cycles, walked {last_x:.1} m",
        simulated_s / wall_s,
        watch.cycles
    );
    println!(
        "patches: {entered} entered, {detected} changes detected, {converged} (re-)converged; {} detections in all",
        report.detections.len()
    );
    println!(
        "divergence: {} non-finite values, {} cycles walked outside the gait bounds",
        watch.non_finite, watch.out_of_bounds
    );
    if let (Some(first), Some(last)) = (watch.rss_kb.first(), watch.rss_kb.last()) {
        println!(
            "RSS: {:.1} MB at {:.0} s, {:.1} MB at {:.0} s{}",
            first.1 as f64 / 1024.0,
            first.0,
            last.1 as f64 / 1024.0,
            last.0,
            if record {
                format!("; recording {log_mb:.0} MB")
            } else {
                String::new()
            }
        );
    }
    if watch.non_finite > 0 || watch.out_of_bounds > 0 {
        return Err("the soak diverged".into());
    }
    Ok(())
}
