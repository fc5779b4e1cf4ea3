//! `terrastride engines`: the same walks and adaptation on rapier and on MuJoCo, side by side.

use std::io::Write;

use anyhow::bail;
use terrastride_core::characteristics::Characteristic;
use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};
use terrastride_lab::engines::{AgreementReport, AgreementSpec, EngineFigures, agreement};
use terrastride_lab::sim::Engine;

use crate::experiments::{bar, follow, print_or_pipe};

/// Walk the same gait on both engines, terrain by terrain, and adapt on each.
#[derive(clap::Args, Debug)]
pub struct EnginesArgs {
    /// Built-in terrains, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        default_value = "concrete,carpet,grass,mulch"
    )]
    terrains: String,
    /// Leg height of the walk, mm.
    #[arg(long, value_name = "MM", default_value_t = 30.0)]
    leg_height: f64,
    /// Stride of the walk, mm.
    #[arg(long, value_name = "MM", default_value_t = 120.0)]
    stride: f64,
    /// Walking time, s.
    #[arg(long, value_name = "S", default_value_t = 20.0)]
    duration: f64,
    /// Seed of both engines' runs.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    /// Skip the adaptation trials (`adapt --objective cot` on each engine).
    #[arg(long)]
    no_adapt: bool,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Run `engines`.
pub fn run(args: &EnginesArgs) -> anyhow::Result<()> {
    if !Engine::Mujoco.is_available() {
        bail!(
            "engines: this build has no MuJoCo; build with `--features mujoco` after \
             `scripts/mujoco.sh` (README, \"A second physics engine\")"
        );
    }
    if !(args.duration.is_finite() && args.duration >= 2.0 && args.duration <= 600.0) {
        bail!("--duration must be in [2, 600] s, got {}", args.duration);
    }
    let terrains: Vec<String> = args
        .terrains
        .split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    if terrains.is_empty() {
        bail!("--terrains: no terrain given");
    }
    let params = terrastride_gait::cpg::GaitParams {
        leg_height_m: args.leg_height * 1e-3,
        stride_m: args.stride * 1e-3,
        frequency_hz: 1.0,
    };
    crate::experiments::check_gait(
        &terrastride_gait::robot::RobotDescription::phantomx(),
        &params,
    )?;
    let spec = AgreementSpec {
        terrains,
        seed: args.seed,
        params,
        duration_s: args.duration,
        adapt: (!args.no_adapt).then(|| AdaptSpec::new(ObjectiveKind::Cot)),
    };
    let b = bar(
        1,
        "walking on both engines {bar:40} {pos}/{len} runs, eta {eta}",
    );
    let report = agreement(&spec, &follow(&b))?;
    b.finish_and_clear();
    let mut out = std::io::stdout().lock();
    print_or_pipe(if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)
    } else {
        print_report(&mut out, &report)
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("—".into(), |x| format!("{x:.digits$}"))
}

fn pct_abs(v: Option<f64>) -> String {
    v.map_or("—".into(), |x| format!("{x:.1} %"))
}

fn pct(v: Option<f64>) -> String {
    v.map_or("—".into(), |x| format!("{x:+.1} %"))
}

fn print_report(out: &mut impl Write, r: &AgreementReport) -> std::io::Result<()> {
    writeln!(
        out,
        "engines: L_H {:.0} mm, S_L {:.0} mm, {:.2} Hz, {:.0} s, seed {}; rapier against MuJoCo \
         (Δ: MuJoCo relative to rapier)",
        r.params.leg_height_m * 1e3,
        r.params.stride_m * 1e3,
        r.params.frequency_hz,
        r.duration_s,
        r.seed
    )?;
    writeln!(
        out,
        "{:<9} {:<7} {:>10} {:>9} {:>10} {:>7} {:>13} {:>16} {:>11} {:>6}",
        "terrain",
        "engine",
        "distance",
        "heading",
        "current",
        "c_T",
        "resistance",
        "slippage",
        "sinkage",
        "RTF"
    )?;
    for t in &r.terrains {
        for f in [&t.rapier, &t.mujoco] {
            row(out, &t.terrain, f)?;
        }
        writeln!(
            out,
            "{:<9} {:<7} {:>10} {:>9} {:>10} {:>7} {:>13} {:>16} {:>11}",
            "",
            "Δ",
            pct(t.relative_pct(|f| Some(f.distance_m))),
            format!(
                "{:+.2}°",
                t.mujoco.heading_drift_deg - t.rapier.heading_drift_deg
            ),
            pct(t.relative_pct(|f| f.mean_current_a)),
            pct(t.relative_pct(|f| f.cost_of_transport)),
            pct(t.relative_pct(|f| f.resistance_nm)),
            pct(t.relative_pct(|f| f.slippage_per_nm)),
            pct(t.relative_pct(|f| f.sinkage_nm)),
        )?;
    }
    writeln!(
        out,
        "\nper cycle, median over the cycles of |Δ| (the cycles themselves: --json, per_cycle)"
    )?;
    for t in &r.terrains {
        let m = |c| pct_abs(t.per_cycle_median_pct(c));
        writeln!(
            out,
            "  {:<9} slippage {:>8}  sinkage {:>8}  resistance {:>8}  ({} cycles)",
            t.terrain,
            m(Characteristic::Slippage),
            m(Characteristic::Sinkage),
            m(Characteristic::Resistance),
            t.rapier.per_cycle.len().min(t.mujoco.per_cycle.len())
        )?;
    }
    let any_adapted = r.terrains.iter().any(|t| t.rapier.adapted.is_some());
    if any_adapted {
        writeln!(
            out,
            "\nadapt --objective cot on each engine (adapted window)"
        )?;
        writeln!(
            out,
            "{:<9} {:<7} {:>8} {:>8} {:>7} {:>7} {:>10}",
            "terrain", "engine", "L_H mm", "S_L mm", "c_T", "%c_T", "converged"
        )?;
        for t in &r.terrains {
            for f in [&t.rapier, &t.mujoco] {
                if let Some(a) = f.adapted {
                    writeln!(
                        out,
                        "{:<9} {:<7} {:>8.1} {:>8.1} {:>7.3} {:>6.1} % {:>10}",
                        t.terrain,
                        f.engine.name(),
                        a.leg_height_mm,
                        a.stride_mm,
                        a.cost_of_transport,
                        a.percent_cot,
                        if a.converged { "yes" } else { "no" }
                    )?;
                }
            }
        }
    }
    writeln!(
        out,
        "\nterrains by resistance, least first: rapier {}; MuJoCo {} ({})",
        r.resistance_order[0].join(" < "),
        r.resistance_order[1].join(" < "),
        if r.same_resistance_order() {
            "the same order"
        } else {
            "a different order"
        }
    )?;
    writeln!(
        out,
        "\nagreement, MuJoCo against rapier (adapted gaits: % of the bounds' range)"
    )?;
    for c in &r.criteria {
        writeln!(
            out,
            "  {:<20} worst {:>8} {:<10} limit {:>4.0} %  {}",
            c.quantity,
            c.worst_pct.map_or("—".into(), |w| format!("{w:.1} %")),
            c.worst_terrain
                .as_deref()
                .map_or(String::new(), |t| format!("({t})")),
            c.limit_pct,
            if c.met { "met" } else { "NOT met" }
        )?;
    }
    let yes = |b: bool| if b { "yes" } else { "no" };
    writeln!(out, "\n{:<66} {:>6} {:>6}", "finding", "rapier", "MuJoCo")?;
    for f in &r.findings {
        writeln!(
            out,
            "  {:<64} {:>6} {:>6}",
            f.claim,
            yes(f.rapier),
            yes(f.mujoco)
        )?;
    }
    Ok(())
}

fn row(out: &mut impl Write, terrain: &str, f: &EngineFigures) -> std::io::Result<()> {
    writeln!(
        out,
        "{:<9} {:<7} {:>8.3} m {:>8.2}° {:>8} A {:>7} {:>9} N·m {:>10} /(N·m) {:>7} N·m {:>5.1}×",
        terrain,
        f.engine.name(),
        f.distance_m,
        f.heading_drift_deg,
        opt(f.mean_current_a, 3),
        opt(f.cost_of_transport, 3),
        opt(f.resistance_nm, 4),
        opt(f.slippage_per_nm, 4),
        opt(f.sinkage_nm, 4),
        f.real_time_factor
    )
}
