//! Half-run matching: can a run's first half be matched to a second half on the same ground?
//!
//! Each log is cut at its middle into two halves, each replayed on its own (CSV through the
//! robot map). A first half is matched to the nearest second half of all runs, in a feature
//! space z-scored over all halves; a match is right when that second half is on the same
//! ground (any seed). Two feature sets on the same halves:
//!
//! * **characteristics**: the robot's run means of slippage, sinkage and resistance;
//! * **per leg**: each leg's run means of the three (a robot value needs every leg in its
//!   cycle, a leg's does not, so sparse logs keep more cycles);
//! * **`compare`**: the nearest by `terrastride compare`'s distance (Cohen's d of the robot
//!   values over the two halves' own cycle-to-cycle spread), no z-scoring;
//! * **with load shape**: the characteristics and every loaded joint's signed mean and RMS
//!   per section, pooled over the legs (`replay`'s load shape);
//! * **naive profile**: the mean |load| of each joint role (coxa, femur, tibia) in each
//!   section (lift, lower, support), pooled over the legs — 9 numbers, no model.
//!
//! Two sets of logs, each at the logger's own rate and at 20 Hz with 30 % of the samples
//! dropped: the simulated PhantomX on the four built-in terrains (`walk --csv`, 3 seeds, 40 s)
//! and on concrete and three grounds a little off it (5 seeds), and synthetic trots at 3.3 Hz on four synthetic grounds close together (`--seeds N` each,
//! default 15; 40 s, at 20 Hz 120 s).
//!
//! ```sh
//! cargo run --release -p terrastride-lab --example half_run_matching [-- --synthetic] [--seeds N]
//! ```

use terrastride_core::characteristics::Characteristic;
use terrastride_core::phase::Section;
use terrastride_core::telemetry::JointRole;
use terrastride_gait::cpg::GaitParams;
use terrastride_lab::csv_log::CsvRecorder;
use terrastride_lab::walk::{WalkSpec, walk_on_sim};
use terrastride_logs::map::{QUADRUPED_MAP_TOML, RobotMap};
use terrastride_logs::replay::replay_csv;
use terrastride_logs::runs::{RunSummary, compare};
use terrastride_logs::synth::{SynthConfig, SynthLoads, SynthLog};
use terrastride_sim::hexapod::TelemetryConfig;
use terrastride_sim::terrain::Terrain;

/// One half of a run: its ground, its feature vectors and its run summary.
struct Half {
    ground: usize,
    characteristics: Vec<f64>,
    per_leg: Vec<f64>,
    profile: Vec<f64>,
    shape: Vec<f64>,
    summary: RunSummary,
}

/// The two halves of a CSV log (the header and comment lines kept in both), cut at the
/// middle of its time span.
fn halves(csv: &str) -> (String, String) {
    let mut head = String::new();
    let mut rows: Vec<(f64, &str)> = Vec::new();
    for line in csv.lines() {
        let t = line
            .split(',')
            .next()
            .and_then(|f| f.trim().parse::<f64>().ok());
        match t {
            Some(t) => rows.push((t, line)),
            None => {
                head += line;
                head.push('\n');
            }
        }
    }
    let (t0, t1) = (
        rows.first().map_or(0.0, |r| r.0),
        rows.last().map_or(0.0, |r| r.0),
    );
    let mid = 0.5 * (t0 + t1);
    let mut a = head.clone();
    let mut b = head;
    for (t, line) in rows {
        let out = if t < mid { &mut a } else { &mut b };
        out.push_str(line);
        out.push('\n');
    }
    (a, b)
}

/// Features of one half: the characteristics' run means (robot and per leg), the load shape,
/// and the naive profile from the phase plot's mean load per 5° of every role joint.
fn features(csv: &str, map: &RobotMap, ground: usize) -> Option<Half> {
    let (summary, plot) = replay_csv(csv.as_bytes(), "half.csv", map, |_| {}).ok()?;
    let r = &summary.run.robot;
    let characteristics = vec![r.slippage?.mean, r.sinkage?.mean, r.resistance?.mean];
    let mut per_leg = Vec::new();
    for leg in &summary.run.legs {
        for ch in Characteristic::ALL {
            per_leg.push(leg.values.get(ch).as_ref()?.mean);
        }
    }
    let mut profile = Vec::new();
    for role in JointRole::ALL {
        for section in Section::ALL {
            let (mut sum, mut n) = (0.0, 0usize);
            for jp in &plot.joints {
                let Some(j) = map.joint_named(&jp.joint) else {
                    continue;
                };
                if map.joints[j].role != Some(role) {
                    continue;
                }
                for (bin, mean) in jp.mean_by_phase.iter().enumerate() {
                    let deg = (bin as f64 + 0.5) * 5.0;
                    if let (Some(m), Some(s)) = (mean, jp.sections.section_of(deg))
                        && s == section
                    {
                        sum += m.abs();
                        n += 1;
                    }
                }
            }
            if n > 0 {
                profile.push(sum / n as f64);
            }
        }
    }
    // The characteristics and the load shape: each joint's signed mean and RMS per section,
    // pooled over the legs by joint name after the leg prefix (hip, knee, abd...).
    let mut shape = characteristics.clone();
    let mut kinds: Vec<&str> = summary
        .shapes
        .iter()
        .map(|j| j.joint.split_once('_').map_or(j.joint.as_str(), |(_, k)| k))
        .collect();
    kinds.sort_unstable();
    kinds.dedup();
    for kind in kinds {
        for sec in 0..3 {
            let (mut m, mut r, mut n) = (0.0, 0.0, 0.0);
            for j in summary.shapes.iter().filter(|j| j.joint.ends_with(kind)) {
                if let (Some(a), Some(b)) = (j.sections[sec].signed_mean_nm, j.sections[sec].rms_nm)
                {
                    m += a;
                    r += b;
                    n += 1.0;
                }
            }
            if n > 0.0 {
                shape.push(m / n);
                shape.push(r / n);
            }
        }
    }
    Some(Half {
        ground,
        characteristics,
        per_leg,
        profile,
        shape,
        summary: summary.run,
    })
}

/// Share of first halves whose nearest second half (z-scored features) is on the same ground.
fn matched(first: &[Half], second: &[Half], pick: impl Fn(&Half) -> &Vec<f64>) -> (usize, usize) {
    let all: Vec<&Vec<f64>> = first.iter().chain(second).map(&pick).collect();
    let dims = all.iter().map(|v| v.len()).min().unwrap_or(0);
    let mut mean = vec![0.0; dims];
    let mut sd = vec![0.0; dims];
    for d in 0..dims {
        let xs: Vec<f64> = all.iter().map(|v| v[d]).collect();
        mean[d] = xs.iter().sum::<f64>() / xs.len() as f64;
        sd[d] = (xs.iter().map(|x| (x - mean[d]).powi(2)).sum::<f64>() / (xs.len() - 1) as f64)
            .sqrt()
            .max(1e-12);
    }
    let z = |v: &Vec<f64>| -> Vec<f64> { (0..dims).map(|d| (v[d] - mean[d]) / sd[d]).collect() };
    let mut right = 0;
    for a in first {
        let za = z(pick(a));
        let nearest = second
            .iter()
            .min_by(|x, y| {
                let dist = |h: &Half| {
                    let zh = z(pick(h));
                    za.iter()
                        .zip(&zh)
                        .map(|(p, q)| (p - q).powi(2))
                        .sum::<f64>()
                };
                dist(x).total_cmp(&dist(y))
            })
            .map(|h| h.ground);
        right += usize::from(nearest == Some(a.ground));
    }
    (right, first.len())
}

/// First halves whose nearest second half by `compare`'s distance is on the same ground.
fn matched_by_compare(first: &[Half], second: &[Half]) -> usize {
    let runs: Vec<(String, RunSummary)> = first
        .iter()
        .chain(second)
        .enumerate()
        .map(|(i, h)| (i.to_string(), h.summary.clone()))
        .collect();
    let c = compare(&runs, 0.05);
    let n = first.len();
    (0..n)
        .filter(|&a| {
            let nearest = (0..second.len())
                .filter(|&b| c.distance[a][n + b].is_finite())
                .min_by(|&x, &y| c.distance[a][n + x].total_cmp(&c.distance[a][n + y]));
            nearest.map(|b| second[b].ground) == Some(first[a].ground)
        })
        .count()
}

fn evaluate(label: &str, logs: &[(usize, String)], map: &RobotMap) {
    let (mut first, mut second) = (Vec::new(), Vec::new());
    for (ground, csv) in logs {
        let (a, b) = halves(csv);
        for (half, out) in [(a, &mut first), (b, &mut second)] {
            match features(&half, map, *ground) {
                Some(h) => out.push(h),
                None => eprintln!("{label}: a half without characteristics, left out"),
            }
        }
    }
    let (c, n) = matched(&first, &second, |h| &h.characteristics);
    let (l, _) = matched(&first, &second, |h| &h.per_leg);
    let k = matched_by_compare(&first, &second);
    let (s, _) = matched(&first, &second, |h| &h.shape);
    let (p, _) = matched(&first, &second, |h| &h.profile);
    println!(
        "{label:<52} characteristics {c:>2}  per leg {l:>2}  compare {k:>2}  with load shape {s:>2}  naive profile {p:>2}  (of {n})"
    );
}

/// `walk --csv` logs of the PhantomX, 40 s on each terrain for each seed, walked in parallel.
fn sim_logs(telemetry: TelemetryConfig, terrains: &[Terrain], seeds: u64) -> Vec<(usize, String)> {
    use rayon::prelude::*;
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.15,
        frequency_hz: 1.0,
    };
    let jobs: Vec<(usize, u64)> = (0..terrains.len())
        .flat_map(|g| (1..=seeds).map(move |seed| (g, seed)))
        .collect();
    jobs.into_par_iter()
        .map(|(g, seed)| {
            let mut spec = WalkSpec::new(terrains[g].clone(), params, 40.0, seed);
            spec.sim.telemetry = telemetry;
            let mut csv = CsvRecorder::new(Vec::new(), "walk.csv".as_ref(), &spec.robot).unwrap();
            walk_on_sim(&spec, &mut csv, |_| {}).unwrap();
            (g, String::from_utf8(csv.finish().unwrap()).unwrap())
        })
        .collect()
}

/// Concrete and three grounds a little off it: 15 % less friction, 30 % softer, and a thin
/// pile that drags on the foot (a quarter of carpet's).
fn near_concrete() -> Vec<Terrain> {
    let base = include_str!("../../sim/src/terrains/concrete.toml");
    let variant = |name: &str, from: &str, to: &str| {
        assert!(base.contains(from), "{from}");
        let text = base.replacen(from, to, 1).replacen(
            "name = \"concrete\"",
            &format!("name = \"{name}\""),
            1,
        );
        Terrain::from_toml_str(&text, name).unwrap()
    };
    vec![
        Terrain::builtin("concrete").unwrap(),
        variant(
            "concrete, 15 % less friction",
            "static = 0.95          # rubber on concrete\nkinetic = 0.85",
            "static = 0.81\nkinetic = 0.72",
        ),
        variant(
            "concrete, 30 % softer",
            "stiffness = 3.0e4      # N/m, rubber tip on a hard surface",
            "stiffness = 2.1e4",
        ),
        variant(
            "concrete with a thin pile",
            "slip_velocity = 0.01   # m/s",
            "slip_velocity = 0.01\n\n[layer]\nheight = 0.006\nviscous = 4.0\ndry = 0.3\ndry_velocity = 0.02",
        ),
    ]
}

fn synth_logs(sparse: bool, seeds: u64) -> Vec<(usize, String)> {
    let base = SynthLoads::default();
    // Four grounds close together: firm, 3 % more slippery, 2 % softer, 6 % draggier (the
    // load noise is 0.4 N·m a sample).
    let grounds = [
        base,
        SynthLoads {
            support_nm: base.support_nm * 0.97,
            ..base
        },
        SynthLoads {
            sinkage_nm: base.sinkage_nm * 1.02,
            ..base
        },
        SynthLoads {
            resistance_nm: base.resistance_nm * 1.06,
            ..base
        },
    ];
    let mut logs = Vec::new();
    for (g, loads) in grounds.into_iter().enumerate() {
        for seed in 1..=seeds {
            let mut cfg = SynthConfig::fast_trot(100 * g as u64 + seed);
            cfg.loads = loads;
            cfg.load_noise_nm = 0.4;
            if sparse {
                cfg.rate_hz = 20.0;
                cfg.servo_rate_hz = None;
                cfg.jitter_frac = 0.0;
                cfg.drop_prob = 0.3;
                cfg.duration_s = 120.0;
            }
            let mut s = String::new();
            std::io::Read::read_to_string(&mut SynthLog::new(cfg), &mut s).unwrap();
            logs.push((g, s));
        }
    }
    logs
}

fn main() {
    // Every role joint plotted, so that the phase plot's mean load per 5° covers them all.
    let joints: Vec<String> = RobotMap::phantomx()
        .joints
        .iter()
        .filter(|j| j.role.is_some())
        .map(|j| format!("{:?}", j.name))
        .collect();
    let text = format!(
        "{}\n[replay]\nplot = [{}]\n",
        terrastride_logs::map::PHANTOMX_MAP_TOML,
        joints.join(", ")
    );
    let phantomx = RobotMap::from_toml_str(&text, "phantomx-all-plotted.toml").unwrap();
    let paper = TelemetryConfig::paper();
    let args: Vec<String> = std::env::args().collect();
    let seeds = match args.iter().position(|a| a == "--seeds") {
        Some(i) => match args.get(i + 1).and_then(|s| s.parse::<u64>().ok()) {
            Some(n) if n >= 1 => n,
            _ => {
                eprintln!("--seeds takes a whole number of seeds per ground, at least 1");
                std::process::exit(2);
            }
        },
        None => 15,
    };
    // `--synthetic`: the synthetic trots only (seconds, where the simulator takes minutes).
    if !std::env::args().any(|a| a == "--synthetic") {
        let sparse = TelemetryConfig {
            rate_hz: 20.0,
            drop_probability: 0.3,
            ..paper
        };
        let builtins: Vec<Terrain> = ["concrete", "carpet", "grass", "mulch"]
            .map(|t| Terrain::builtin(t).unwrap())
            .into();
        evaluate(
            "PhantomX, 4 terrains × 3 seeds, 25 Hz, 10 % drops",
            &sim_logs(paper, &builtins, 3),
            &phantomx,
        );
        evaluate(
            "PhantomX, the same at 20 Hz, 30 % drops",
            &sim_logs(sparse, &builtins, 3),
            &phantomx,
        );
        let near = near_concrete();
        evaluate(
            "PhantomX, 4 grounds near concrete × 5 seeds, 25 Hz",
            &sim_logs(paper, &near, 5),
            &phantomx,
        );
        evaluate(
            "PhantomX, the same at 20 Hz, 30 % drops",
            &sim_logs(sparse, &near, 5),
            &phantomx,
        );
    }
    let mut text = QUADRUPED_MAP_TOML.to_string();
    text = text.replacen(
        "[cleaning]",
        "[sections]\nlift_off_deg = -90.0\nstance_share = 0.6\n\n[replay]\nplot = [\"FL_hip\", \"FL_knee\", \"FR_hip\", \"FR_knee\", \"RL_hip\", \"RL_knee\", \"RR_hip\", \"RR_knee\"]\n\n[cleaning]",
        1,
    );
    let quadruped = RobotMap::from_toml_str(&text, "quadruped-trot.toml").unwrap();
    evaluate(
        &format!("synthetic 3.3 Hz trots, 4 grounds × {seeds} seeds, 820 rows/s"),
        &synth_logs(false, seeds),
        &quadruped,
    );
    evaluate(
        "synthetic trots at 20 Hz, 30 % drops (120 s)",
        &synth_logs(true, seeds),
        &quadruped,
    );
}
