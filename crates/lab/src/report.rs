//! The `reproduce` report: our Table 2 and Table 3 beside the paper's, the gap to the
//! optimum, the adaptation checked against three targets, and Figures 3, 5, 6 and the
//! adaptation trajectories. Every sentence that states a result is generated from the run's
//! numbers; the explanations of where ours differs from the paper are given only where the
//! run shows the difference they explain.
//!
//! The report is built once as a small document model ([`Block`]s) and rendered twice: to
//! Markdown (`report.md`) and to a standalone HTML page (`report.html`, figures inlined as
//! SVG) — so the two never disagree.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use terrastride_core::characteristics::Characteristic;

use terrastride_sim::engine::Engine;
use terrastride_sim::hexapod::SimConfig;
use terrastride_sim::terrain::Terrain;

use crate::adapt::{AdaptReport, ObjectiveKind};
use crate::engines::{AgreementReport, EngineFigures};
use crate::experiments::{CharacteriseReport, Sweep, TerrainClass, Trend};
use crate::figures::{Figure, Panel, Series, SeriesKind};
use crate::reproduce::ReproduceResults;
use crate::trial::Stage;

/// A piece of the report.
#[derive(Clone, Debug, PartialEq)]
pub enum Block {
    /// Heading of a level (1–3).
    Heading(u8, String),
    /// A paragraph (inline Markdown for emphasis only).
    Para(String),
    /// A bulleted list.
    List(Vec<String>),
    /// A table: header and rows.
    Table(Vec<String>, Vec<Vec<String>>),
    /// A figure by file stem, with caption.
    Figure(String, String),
}

/// The paper's Table 3 (§5.2), per terrain: adapted L_H mm, S_L mm, %c_T.
pub const PAPER_TABLE3: [(&str, f64, f64, f64); 4] = [
    ("mulch", 20.0, 500.0, 58.34),
    ("grass", 48.0, 50.0, 2138.6),
    ("carpet", 20.0, 500.0, 31.1),
    ("concrete", 20.0, 410.0, 33.64),
];

/// The paper's slowest convergence, s (§5.2).
pub const PAPER_MAX_CONVERGENCE_S: f64 = 42.92;

/// The paper's Table 2 (§5.1): (class, sweep, observed outcome).
pub const PAPER_TABLE2: [(TerrainClass, Sweep, &str); 4] = [
    (
        TerrainClass::Even,
        Sweep::LegHeight,
        "Initial decrease in resistance followed by linear increase. Increase in slip negligible.",
    ),
    (
        TerrainClass::Even,
        Sweep::Stride,
        "Resistance and slip values increase linearly.",
    ),
    (
        TerrainClass::Uneven,
        Sweep::LegHeight,
        "Initial negligible difference in resistance, increasing linearly thereafter. Linearly increasing slip.",
    ),
    (
        TerrainClass::Uneven,
        Sweep::Stride,
        "Resistance and slip values increase linearly. Increase in slip at high stride lengths.",
    ),
];

/// The paper's Table 2 as trends: what the paper saw of each characteristic along each sweep
/// on each class of terrain (its sinkage is not reported). "Initial negligible difference,
/// increasing thereafter" counts as an increase.
pub fn paper_trend(class: TerrainClass, sweep: Sweep, c: Characteristic) -> Option<Trend> {
    use Characteristic::{Resistance, Slippage};
    use TerrainClass::{Even, Uneven};
    Some(match (class, sweep, c) {
        (Even, Sweep::LegHeight, Resistance) => Trend::DecreaseThenIncrease,
        (Even, Sweep::LegHeight, Slippage) => Trend::Negligible,
        (Uneven, Sweep::LegHeight, Resistance | Slippage) => Trend::Increase,
        (_, Sweep::Stride, Resistance | Slippage) => Trend::Increase,
        _ => return None,
    })
}

/// Our trend of `c` along `sweep` on one terrain.
fn trend_of(c: &CharacteriseReport, sweep: Sweep, k: Characteristic) -> Option<Trend> {
    c.trends
        .iter()
        .find(|(sw, ch, _)| *sw == sweep && *ch == k)
        .and_then(|x| x.2)
}

/// `a, b and c`.
fn and_list(names: &[String]) -> String {
    match names {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

/// Whether the built-in terrain `name` has a loose or vegetated layer above its ground.
fn has_layer(name: &str) -> bool {
    Terrain::builtin(name).is_ok_and(|t| t.patches.iter().any(|(_, s)| s.layer.is_some()))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn worst(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

fn sweep_name(s: Sweep) -> &'static str {
    match s {
        Sweep::LegHeight => "increased L_H",
        Sweep::Stride => "increased S_L",
    }
}

/// Per-terrain, per-objective statistics of the adaptation trials.
#[derive(Clone, Debug, PartialEq)]
pub struct AdaptStats {
    /// Terrain.
    pub terrain: String,
    /// Objective.
    pub objective: ObjectiveKind,
    /// Trials.
    pub n: usize,
    /// Median and worst %c_T.
    pub percent_cot: (f64, f64),
    /// Median and worst convergence time, s (a trial that did not converge counts as its
    /// full adaptation time).
    pub convergence_s: (f64, f64),
    /// Median and worst convergence in gait cycles (filter updates; a trial that did not
    /// converge counts with all its updates).
    pub convergence_cycles: (f64, f64),
    /// Trials that converged.
    pub converged: usize,
    /// Median and worst gap of the adapted c_T over the optimum's, percent.
    pub gap_percent: (f64, f64),
    /// Median adapted L_H and S_L, mm; median adapted current, A.
    pub adapted: (f64, f64, f64),
    /// Median initial current, A.
    pub initial_current_a: f64,
}

fn convergence_or_full(r: &AdaptReport) -> f64 {
    r.convergence_time_s.unwrap_or(r.adaptation_time_s)
}

/// Statistics of every (terrain, objective).
pub fn adapt_stats(results: &ReproduceResults) -> Vec<AdaptStats> {
    let mut out = Vec::new();
    for terrain in &results.spec.terrains {
        let opt = results
            .optimum
            .iter()
            .find(|o| &o.terrain == terrain)
            .map(|o| o.best.cost_of_transport);
        for objective in ObjectiveKind::ALL {
            let trials: Vec<&AdaptReport> = results
                .adapt
                .iter()
                .filter(|(t, _, r)| t == terrain && r.objective == objective)
                .map(|(_, _, r)| r)
                .collect();
            if trials.is_empty() {
                continue;
            }
            let pct: Vec<f64> = trials.iter().map(|r| r.percent_cot).collect();
            let conv: Vec<f64> = trials.iter().map(|r| convergence_or_full(r)).collect();
            let conv_cycles: Vec<f64> = trials
                .iter()
                .map(|r| f64::from(r.convergence_cycles.unwrap_or(r.adapt_cycles)))
                .collect();
            let gap: Vec<f64> = trials
                .iter()
                .map(|r| {
                    opt.map_or(f64::NAN, |o| {
                        100.0 * (r.adapted.cost_of_transport / o - 1.0)
                    })
                })
                .collect();
            let mut lh: Vec<f64> = trials.iter().map(|r| r.adapted.leg_height_mm).collect();
            let mut sl: Vec<f64> = trials.iter().map(|r| r.adapted.stride_mm).collect();
            let mut ia: Vec<f64> = trials.iter().map(|r| r.adapted.current_a).collect();
            let mut ii: Vec<f64> = trials.iter().map(|r| r.initial.current_a).collect();
            out.push(AdaptStats {
                terrain: terrain.clone(),
                objective,
                n: trials.len(),
                percent_cot: (median(&mut pct.clone()), worst(&pct)),
                convergence_s: (median(&mut conv.clone()), worst(&conv)),
                convergence_cycles: (median(&mut conv_cycles.clone()), worst(&conv_cycles)),
                converged: trials.iter().filter(|r| r.converged).count(),
                gap_percent: (median(&mut gap.clone()), worst(&gap)),
                adapted: (median(&mut lh), median(&mut sl), median(&mut ia)),
                initial_current_a: median(&mut ii),
            });
        }
    }
    out
}

fn f1(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "—".to_string()
    }
}

fn f3(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        "—".to_string()
    }
}

/// Build the report's blocks and its figures.
pub fn build(results: &ReproduceResults) -> (Vec<Block>, Vec<Figure>) {
    let mut b = Vec::new();
    let stats = adapt_stats(results);
    let s = &results.spec;
    b.push(Block::Heading(1, "terrastride reproduce: terrain characterisation and gait adaptation on the simulated PhantomX".into()));
    let sim = SimConfig::default();
    let tele = sim.telemetry;
    b.push(Block::Para(format!(
        "Williamson, Kottege & Moghadam, ACRA 2016, §4–5, on the built-in simulator ({}, {:.1} ms step, AX-12A servo model, telemetry at {:.0} Hz per servo with {:.0} % drops and a {:.0} ms gap every {:.0} s). Terrains: {}. Adaptation trials: seeds {:?}, both objectives; initial gait L_H {:.0} mm, S_L {:.0} mm at {:.1} Hz; windows of {} (initial) and {} (adapted) cycles; {}–{} adaptation cycles. Simulated {:.0} s in {:.0} s of wall-clock time.",
        match s.engine {
            Engine::Rapier => "the articulated body on rapier3d, one multibody",
            Engine::Mujoco => "the articulated body on MuJoCo",
        },
        sim.dt_s * 1e3,
        tele.rate_hz,
        tele.drop_probability * 100.0,
        tele.gap_duration_s * 1e3,
        tele.gap_period_s,
        s.terrains.join(", "),
        s.seeds,
        s.adapt.initial.leg_height_m * 1e3,
        s.adapt.initial.stride_m * 1e3,
        s.adapt.initial.frequency_hz,
        s.adapt.initial_cycles,
        s.adapt.adapted_cycles,
        s.adapt.min_adapt_cycles,
        s.adapt.max_adapt_cycles,
        results.simulated_s,
        results.wall_s
    )));

    // The adaptation against its targets.
    b.push(Block::Heading(
        2,
        "Adaptation against its targets: %c_T below 100 %, convergence within the paper's slowest, c_T within 10 % of the best fixed gait".into(),
    ));
    let mut checks = Vec::new();
    for st in &stats {
        checks.push(vec![
            st.terrain.clone(),
            st.objective.name().into(),
            format!("{} / {}", f1(st.percent_cot.0), f1(st.percent_cot.1)),
            yes(st.percent_cot.1 < 100.0),
            format!(
                "{} / {} ({:.0} / {:.0} cycles; {} of {} converged)",
                f1(st.convergence_s.0),
                f1(st.convergence_s.1),
                st.convergence_cycles.0,
                st.convergence_cycles.1,
                st.converged,
                st.n
            ),
            yes(st.convergence_s.1 <= PAPER_MAX_CONVERGENCE_S && st.converged == st.n),
            format!("{} / {}", f1(st.gap_percent.0), f1(st.gap_percent.1)),
            yes(st.gap_percent.1 <= 10.0),
        ]);
    }
    b.push(Block::Table(
        vec![
            "terrain".into(),
            "objective".into(),
            "%c_T median / worst".into(),
            "< 100 %".into(),
            "convergence s (cycles), median / worst".into(),
            "≤ 42.92 s".into(),
            "c_T over optimum %, median / worst".into(),
            "≤ 10 %".into(),
        ],
        checks,
    ));
    let torque_short: Vec<String> = stats
        .iter()
        .filter(|st| {
            st.objective == ObjectiveKind::Torque
                && (st.percent_cot.1 >= 100.0 || st.gap_percent.1 > 10.0)
        })
        .map(|st| st.terrain.clone())
        .collect();
    if !torque_short.is_empty() {
        b.push(Block::Para(format!(
            "**Where the `torque` objective falls short ({}), and why.** It minimises the characteristics (the paper's objective; each weighted by the inverse of its initial mean), not energy per metre. Resistance and sinkage fall with shorter, lower strides and slippage falls with longer ones, so the torque optimum trades stride for torque; a shorter stride walks slower, and current does not fall in proportion, so the cost of transport rises. This is the paper's own grass result (%c_T 2138 %): a gait that suits the torques is not one that suits the cost of transport. The `cot` objective models the measured c_T and does not have this failure.",
            torque_short.join(", ")
        )));
    }
    b.push(Block::Para("A trial that did not converge counts with its full adaptation time. The gap is the adapted window's measured c_T over the best fixed gait's (`optimum`, same seed of terrain, same measurement), worst over seeds.".into()));

    // Table 3.
    b.push(Block::Heading(
        2,
        "Table 3: adaptation, ours beside the paper's".into(),
    ));
    let mut rows = Vec::new();
    for &(t, lh, sl, pct) in &PAPER_TABLE3 {
        for st in stats.iter().filter(|x| x.terrain == t) {
            rows.push(vec![
                t.to_string(),
                st.objective.name().into(),
                format!("{:.1} ({lh:.0})", st.adapted.0),
                format!("{:.1} ({sl:.0})", st.adapted.1),
                format!("{} ({pct})", f1(st.percent_cot.0)),
                format!("{} / {}", f3(st.initial_current_a), f3(st.adapted.2)),
                format!("{} / {}", f1(st.convergence_s.0), f1(st.convergence_s.1)),
            ]);
        }
    }
    b.push(Block::Table(
        vec![
            "terrain".into(),
            "objective".into(),
            "adapted L_H mm (paper)".into(),
            "adapted S_L mm (paper)".into(),
            "%c_T median (paper)".into(),
            "current initial / adapted A".into(),
            "convergence s median / worst".into(),
        ],
        rows,
    ));
    let currents: Vec<f64> = stats.iter().map(|st| st.initial_current_a).collect();
    let stride_top = results
        .optimum
        .iter()
        .flat_map(|o| o.points.iter().map(|p| p.stride_mm))
        .fold(f64::NAN, f64::max);
    b.push(Block::Para(format!(
        "Medians over seeds. Our PhantomX legs reach S_L ≤ {} mm where the paper's reached 500 mm, and our robot drew {}–{} A in the initial windows where the paper's drew about 5.8 A, so absolute strides and currents differ; %c_T is a ratio within a trial and comparable.",
        f1(stride_top),
        f3(currents.iter().copied().fold(f64::INFINITY, f64::min)),
        f3(currents.iter().copied().fold(f64::NEG_INFINITY, f64::max)),
    )));

    // Optimum.
    b.push(Block::Heading(
        2,
        "The optimum fixed gait per terrain".into(),
    ));
    let mut rows = Vec::new();
    for o in &results.optimum {
        rows.push(vec![
            o.terrain.clone(),
            format!("{:.1}", o.best.leg_height_mm),
            format!("{:.1}", o.best.stride_mm),
            f3(o.best.cost_of_transport),
            f3(o.best.current_a),
            f3(o.best.speed_mps),
            o.points.len().to_string(),
        ]);
    }
    b.push(Block::Table(
        vec![
            "terrain".into(),
            "L_H mm".into(),
            "S_L mm".into(),
            "c_T".into(),
            "current A".into(),
            "speed m/s".into(),
            "gaits walked".into(),
        ],
        rows,
    ));
    b.push(Block::Para(format!("A 4 × 4 grid (L_H 20–50 mm, S_L 40–100 % of the {:.1} mm top) of fixed-gait walks, then ±5 mm / ±10 % around the best; {} measured cycles each, after one cycle from standing.", results.optimum.first().map_or(f64::NAN, |o| o.points.iter().map(|p| p.stride_mm).fold(0.0, f64::max)), s.optimum_cycles)));
    // A gait whose walk failed is not in the search: say which, and why.
    for o in &results.optimum {
        for f in &o.failed {
            b.push(Block::Para(format!(
                "On {}, the walk at L_H {:.1} mm, S_L {:.1} mm failed and is left out of the search: {}.",
                o.terrain, f.leg_height_mm, f.stride_mm, f.reason
            )));
        }
    }

    // Table 2.
    b.push(Block::Heading(
        2,
        "Table 2: characterisation trends, ours beside the paper's".into(),
    ));
    let mut rows = Vec::new();
    for &(class, sweep, paper) in &PAPER_TABLE2 {
        for c in results.characterise.iter().filter(|c| c.class == class) {
            let tr = |k: Characteristic| {
                c.trends
                    .iter()
                    .find(|(sw, ch, _)| *sw == sweep && *ch == k)
                    .and_then(|x| x.2)
                    .map_or("—", |t| t.describe())
            };
            rows.push(vec![
                class.name().to_string(),
                sweep_name(sweep).into(),
                c.terrain.clone(),
                tr(Characteristic::Resistance).into(),
                tr(Characteristic::Slippage).into(),
                tr(Characteristic::Sinkage).into(),
                paper.into(),
            ]);
        }
    }
    b.push(Block::Table(
        vec![
            "class".into(),
            "sweep".into(),
            "terrain".into(),
            "resistance".into(),
            "slippage".into(),
            "sinkage".into(),
            "paper (class)".into(),
        ],
        rows,
    ));
    b.push(Block::Para(format!("A trend is a change of more than {:.0} % of the sweep's mean between its ends (or an interior extreme beyond that from both ends). A terrain's class follows its relief: uneven where the ground has a height field or holes.", 100.0 * crate::experiments::TREND_THRESHOLD)));
    b.push(Block::List(table2_findings(&results.characterise)));
    let mut rows = Vec::new();
    for c in &results.characterise {
        for t in &c.trials {
            let cell = |k: Characteristic| {
                t.report.summary.get(k).map_or("—".to_string(), |s| {
                    format!(
                        "{:.4} ± {:.4} ({} cycles, {} samples)",
                        s.mean, s.sd, s.cycles, s.samples
                    )
                })
            };
            rows.push(vec![
                c.terrain.clone(),
                format!(
                    "L_H {:.0}, S_L {:.0}",
                    t.report.window.leg_height_mm, t.report.window.stride_mm
                ),
                cell(Characteristic::Resistance),
                cell(Characteristic::Slippage),
                cell(Characteristic::Sinkage),
                f3(t.report.window.current_a),
                f3(t.report.window.speed_mps),
                f3(t.report.window.cost_of_transport),
            ]);
        }
    }
    b.push(Block::Heading(3, "Every characterisation trial".into()));
    b.push(Block::Table(
        vec![
            "terrain".into(),
            "gait mm".into(),
            "resistance N·m".into(),
            "slippage 1/(N·m)".into(),
            "sinkage N·m".into(),
            "current A".into(),
            "speed m/s".into(),
            "c_T".into(),
        ],
        rows,
    ));

    // Terrain changes.
    if let Some(c) = &results.change_course {
        b.push(Block::Heading(
            2,
            "Terrain changes (beyond the paper)".into(),
        ));
        b.push(Block::Para(format!(
            "Adapting (`cot`) along a {} course, {:.0} m patches: once converged, a change is declared when two consecutive cycles put resistance or sinkage more than max({:.0}σ, {:.2}) from the post-convergence baseline in log space; the filter then restarts from the current gait. {} detection(s) in all.",
            c.spec.patches.join(" → "),
            c.spec.patch_m,
            c.spec.threshold_sd,
            c.spec.threshold_log,
            c.detections.len()
        )));
        let mut rows = Vec::new();
        for p in &c.patches {
            let since = |t: Option<f64>| match (t, p.entered_s) {
                (Some(t), Some(e)) => format!("{:.1}", t - e),
                _ => "—".into(),
            };
            rows.push(vec![
                p.terrain.clone(),
                p.entered_s.map_or("never".into(), |t| format!("{t:.1}")),
                since(p.detected_s),
                since(p.converged_s),
                p.adapted_mm
                    .map_or("—".into(), |m| format!("{:.1} / {:.1}", m[0], m[1])),
            ]);
        }
        b.push(Block::Table(
            vec![
                "patch".into(),
                "entered at s".into(),
                "detected after s".into(),
                "(re-)converged after s".into(),
                "adapted L_H / S_L mm".into(),
            ],
            rows,
        ));
    }

    if let Some(e) = &results.engines {
        b.extend(engines_blocks(e));
    }

    // Figures.
    let figs = figures(results);
    b.push(Block::Heading(2, "Figures".into()));
    for f in &figs {
        b.push(Block::Figure(f.name.clone(), f.caption.clone()));
    }
    (b, figs)
}

/// The report's section on both engines side by side: the walks' figures with MuJoCo's
/// difference, the criteria and which findings hold on both.
pub fn engines_blocks(e: &AgreementReport) -> Vec<Block> {
    let mut b = Vec::new();
    b.push(Block::Heading(
        2,
        "Two physics engines: rapier and MuJoCo".into(),
    ));
    b.push(Block::Para(format!(
        "The same gait (L_H {:.0} mm, S_L {:.0} mm, {:.1} Hz) walked for {:.0} s on every terrain with seed {} on both engines, and `adapt --objective cot` on each. Both share the robot, the servos, the electrical model and the foot–terrain law; only the articulated dynamics differ. Δ: MuJoCo relative to rapier.",
        e.params.leg_height_m * 1e3,
        e.params.stride_m * 1e3,
        e.params.frequency_hz,
        e.duration_s,
        e.seed
    )));
    let opt = |v: Option<f64>, d: usize| v.map_or("—".into(), |x| format!("{x:.d$}"));
    let pct = |v: Option<f64>| v.map_or("—".into(), |x| format!("{x:+.1} %"));
    let adapted = |f: &EngineFigures| {
        f.adapted.map_or("—".into(), |a| {
            format!("{:.1} / {:.1}", a.leg_height_mm, a.stride_mm)
        })
    };
    let mut rows = Vec::new();
    for t in &e.terrains {
        for f in [&t.rapier, &t.mujoco] {
            rows.push(vec![
                t.terrain.clone(),
                f.engine.name().into(),
                format!("{:.3}", f.distance_m),
                opt(f.mean_current_a, 3),
                opt(f.cost_of_transport, 3),
                opt(f.resistance_nm, 4),
                opt(f.slippage_per_nm, 2),
                opt(f.sinkage_nm, 4),
                adapted(f),
            ]);
        }
        rows.push(vec![
            String::new(),
            "Δ".into(),
            pct(t.relative_pct(|f| Some(f.distance_m))),
            pct(t.relative_pct(|f| f.mean_current_a)),
            pct(t.relative_pct(|f| f.cost_of_transport)),
            pct(t.relative_pct(|f| f.resistance_nm)),
            pct(t.relative_pct(|f| f.slippage_per_nm)),
            pct(t.relative_pct(|f| f.sinkage_nm)),
            String::new(),
        ]);
    }
    b.push(Block::Table(
        [
            "terrain",
            "engine",
            "distance m",
            "current A",
            "c_T",
            "resistance N·m",
            "slippage 1/(N·m)",
            "sinkage N·m",
            "adapted L_H / S_L mm",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    ));
    let mut items: Vec<String> = e
        .criteria
        .iter()
        .map(|c| {
            format!(
                "{}: worst {} against a limit of {:.0} % — {}.",
                c.quantity,
                match (&c.worst_pct, &c.worst_terrain) {
                    (Some(w), Some(t)) => format!("{w:.1} % ({t})"),
                    _ => "no figure".into(),
                },
                c.limit_pct,
                if c.met {
                    "met".to_string()
                } else if c.missing.is_empty() {
                    "**not met**".to_string()
                } else {
                    format!("**not met** (no figure on {})", c.missing.join(", "))
                }
            )
        })
        .collect();
    items.push(format!(
        "Terrains by resistance: rapier {}; MuJoCo {} ({}).",
        e.resistance_order[0].join(" < "),
        e.resistance_order[1].join(" < "),
        if e.same_resistance_order() {
            "the same order"
        } else {
            "**a different order**"
        }
    ));
    for f in &e.findings {
        items.push(format!(
            "{}: {}.",
            f.claim,
            match (f.rapier, f.mujoco) {
                (true, true) => "holds on both",
                (true, false) => "holds on rapier, **not on MuJoCo**",
                (false, true) => "holds on MuJoCo, **not on rapier**",
                (false, false) => "holds on neither",
            }
        ));
    }
    b.push(Block::List(items));
    b
}

/// What the characterisation found, beside the paper's Table 2: which trends agree, which do
/// not, and for the differences the run shows, the mechanism of our plant that explains them.
fn table2_findings(reports: &[CharacteriseReport]) -> Vec<String> {
    let mut out = Vec::new();
    let (mut agree, mut total) = (0, 0);
    let mut differ = Vec::new();
    for c in reports {
        for sweep in [Sweep::LegHeight, Sweep::Stride] {
            for k in [Characteristic::Resistance, Characteristic::Slippage] {
                let (Some(paper), Some(ours)) =
                    (paper_trend(c.class, sweep, k), trend_of(c, sweep, k))
                else {
                    continue;
                };
                total += 1;
                if paper == ours {
                    agree += 1;
                } else {
                    differ.push(format!(
                        "{} {} with {} on {} ({}; the paper: {})",
                        k.name(),
                        ours.describe(),
                        sweep_name(sweep).trim_start_matches("increased "),
                        c.terrain,
                        c.class.name(),
                        paper.describe()
                    ));
                }
            }
        }
    }
    out.push(format!(
        "{agree} of {total} resistance and slippage trends agree with the paper's for the terrain's class.{}",
        if differ.is_empty() {
            String::new()
        } else {
            format!(" The others: {}.", differ.join("; "))
        }
    ));
    let with = |sweep: Sweep, k: Characteristic, t: Trend| -> Vec<String> {
        reports
            .iter()
            .filter(|c| trend_of(c, sweep, k) == Some(t))
            .map(|c| c.terrain.clone())
            .collect()
    };
    let falling = with(
        Sweep::LegHeight,
        Characteristic::Resistance,
        Trend::Decrease,
    );
    if !falling.is_empty() && falling.iter().all(|t| has_layer(t)) {
        out.push(format!(
            "Resistance falls with leg height on {}: each has a layer above its ground (a pile, stems or loose material) whose drag on the swinging leg drops as the foot clears more of it, faster than any inertial coupling of the vertical motion grows up to 50 mm. The paper's rise at high L_H comes from the inertia of a heavier, faster-lifting leg, which our servo model does not reproduce.",
            and_list(&falling)
        ));
    }
    let even_rising: Vec<String> =
        with(Sweep::LegHeight, Characteristic::Slippage, Trend::Increase)
            .into_iter()
            .filter(|t| {
                reports
                    .iter()
                    .any(|c| &c.terrain == t && c.class == TerrainClass::Even)
            })
            .collect();
    if !even_rising.is_empty() {
        out.push(format!(
            "Slippage rises with leg height on {}, where the paper's change is negligible: L_H changes only the swing, so the support tripod's coxa load (whose inverse is slippage) changes only through the swinging legs, and a higher lift folds the leg (femur up, foot drawn in), shortening its reach and so the inertia the support coxas react as it swings forward.",
            and_list(&even_rising)
        ));
    }
    let stride_falling = with(Sweep::Stride, Characteristic::Slippage, Trend::Decrease);
    if !stride_falling.is_empty() {
        out.push(format!(
            "Slippage falls as S_L rises on {}: slippage is 1 / mean |coxa load| in support (paper §3.2), and a longer stride loads the support coxa more. The paper reports slip rising with S_L at its much longer strides (300–400 mm), where its feet lost traction; our strides stop at the PhantomX's reach.",
            and_list(&stride_falling)
        ));
    }
    let mean_slippage = |name: &str| {
        reports.iter().find(|c| c.terrain == name).and_then(|c| {
            let v: Vec<f64> = c
                .trials
                .iter()
                .filter_map(|t| t.report.summary.slippage.map(|s| s.mean))
                .collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        })
    };
    if let (Some(grass), Some(concrete)) = (mean_slippage("grass"), mean_slippage("concrete"))
        && grass <= concrete
    {
        out.push(format!(
            "Grass's slippage characteristic ({grass:.3} 1/(N·m) over its sweep) does not exceed concrete's ({concrete:.3}) although its feet slip more (ground truth, BENCHMARKS.md): the support tripod reacts the stems' drag on the swinging tripod, which raises its coxa load more than slipping lowers it."
        ));
    }
    out
}

fn yes(ok: bool) -> String {
    if ok { "yes".into() } else { "**no**".into() }
}

fn terrain_color(name: &str) -> usize {
    match name {
        "concrete" => 0,
        "carpet" => 1,
        "grass" => 2,
        "mulch" => 3,
        _ => 4,
    }
}

/// The report's figures.
pub fn figures(results: &ReproduceResults) -> Vec<Figure> {
    let mut figs = Vec::new();
    // Figure 3.
    let c = &results.course;
    let mut time_series = Vec::new();
    let mut phase_series = Vec::new();
    for (i, name) in c.patches.iter().enumerate() {
        let pts: Vec<&crate::reproduce::CourseSample> =
            c.samples.iter().filter(|s| s.patch == i).collect();
        time_series.push(Series {
            label: name.clone(),
            points: pts.iter().map(|s| (s.time_s, s.coxa_load_nm)).collect(),
            kind: SeriesKind::Line,
            color: terrain_color(name),
        });
        phase_series.push(Series {
            label: name.clone(),
            points: pts.iter().map(|s| (s.phase_deg, s.coxa_load_nm)).collect(),
            kind: SeriesKind::Scatter,
            color: terrain_color(name),
        });
    }
    figs.push(Figure {
        name: "fig3_coxa_torque".into(),
        caption: format!(
            "Figure 3: front-left coxa load across a {} course (L_H {:.0} mm, S_L {:.0} mm), in the time domain (top) and the gait-phase domain (bottom; lift 0–90°, lower 90–180°, support 180–360°). Telemetry gaps show as missing phases, not as missing terrain.",
            c.patches.join(" → "),
            c.params.leg_height_m * 1e3,
            c.params.stride_m * 1e3
        ),
        grid: (2, 1),
        panels: vec![
            Panel {
                title: "Coxa load, time domain".into(),
                x_label: "time (s)".into(),
                y_label: "coxa load (N·m)".into(),
                series: time_series,
            },
            Panel {
                title: "Coxa load, gait-phase domain".into(),
                x_label: "gait phase (°)".into(),
                y_label: "coxa load (N·m)".into(),
                series: phase_series,
            },
        ],
    });
    // Figure 5: distribution of per-cycle resistance over all characterisation walks.
    let mut hist = Vec::new();
    let all: Vec<(String, Vec<f64>)> = results
        .characterise
        .iter()
        .map(|c| {
            (
                c.terrain.clone(),
                c.trials
                    .iter()
                    .flat_map(|t| t.report.cycles.iter())
                    .filter_map(|p| p.characteristics.resistance)
                    .collect(),
            )
        })
        .collect();
    let hi = all
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .fold(0.0_f64, f64::max);
    let bins = 24;
    let w = (hi / bins as f64).max(1e-6);
    for (name, v) in &all {
        let mut counts = vec![0usize; bins + 1];
        for x in v {
            counts[((x / w) as usize).min(bins)] += 1;
        }
        let n = v.len().max(1) as f64;
        hist.push(Series {
            label: name.clone(),
            points: counts
                .iter()
                .enumerate()
                .map(|(i, &k)| ((i as f64 + 0.5) * w, k as f64 / n))
                .collect(),
            kind: SeriesKind::Line,
            color: terrain_color(name),
        });
    }
    figs.push(Figure {
        name: "fig5_resistance_distribution".into(),
        caption: "Figure 5: distribution of the per-cycle resistance over all characterisation walks, per terrain (fraction of cycles per bin).".into(),
        grid: (1, 1),
        panels: vec![Panel {
            title: "Resistance per cycle, all characterisation walks".into(),
            x_label: "resistance (N·m)".into(),
            y_label: "fraction of cycles".into(),
            series: hist,
        }],
    });
    // Figure 6: resistance and slippage against L_H and S_L.
    let mut panels = Vec::new();
    for (k, unit) in [
        (Characteristic::Resistance, "N·m"),
        (Characteristic::Slippage, "1/(N·m)"),
    ] {
        for sweep in [Sweep::LegHeight, Sweep::Stride] {
            let series = results
                .characterise
                .iter()
                .map(|c| Series {
                    label: c.terrain.clone(),
                    points: c
                        .trials
                        .iter()
                        .filter(|t| t.sweep == sweep)
                        .filter_map(|t| t.report.summary.get(k).map(|s| (t.value_mm, s.mean)))
                        .collect(),
                    kind: SeriesKind::Line,
                    color: terrain_color(&c.terrain),
                })
                .collect();
            let (x, fixed) = match sweep {
                Sweep::LegHeight => (
                    "leg height L_H (mm)",
                    format!("S_L {:.0} mm", results.spec.characterise.fixed_stride_mm),
                ),
                Sweep::Stride => (
                    "stride length S_L (mm)",
                    format!(
                        "L_H {:.0} mm",
                        results.spec.characterise.fixed_leg_height_mm
                    ),
                ),
            };
            panels.push(Panel {
                title: format!(
                    "{} vs {} ({fixed})",
                    k.name(),
                    x.split(' ').next().unwrap_or(x)
                ),
                x_label: x.into(),
                y_label: format!("{} ({unit})", k.name()),
                series,
            });
        }
    }
    figs.push(Figure {
        name: "fig6_resistance_slip".into(),
        caption: "Figure 6: robot-mean resistance and slippage per terrain against leg height (constant stride) and stride length (constant leg height), means over the measured cycles.".into(),
        grid: (2, 2),
        panels,
    });
    // The terrain-change course.
    if let Some(c) = &results.change_course {
        let series =
            |label: &str, color: usize, f: &dyn Fn(&crate::course::CoursePoint) -> Option<f64>| {
                Series {
                    label: label.into(),
                    points: c
                        .trajectory
                        .iter()
                        .filter_map(|p| f(p).map(|y| (p.time_s, y)))
                        .collect(),
                    kind: SeriesKind::Line,
                    color,
                }
            };
        let marks: Vec<Series> = c
            .patches
            .iter()
            .filter_map(|p| p.entered_s.map(|t| (t, p.terrain.clone())))
            .skip(1)
            .map(|(t, name)| Series {
                label: format!("onto {name}"),
                points: vec![(t, 0.0), (t, 0.3)],
                kind: SeriesKind::Line,
                color: terrain_color(&name),
            })
            .collect();
        let mut top = vec![
            series("resistance", 7, &|p| p.resistance),
            series("sinkage", 4, &|p| p.sinkage),
        ];
        top.extend(marks);
        figs.push(Figure {
            name: "terrain_change".into(),
            caption: format!(
                "Terrain changes: resistance and sinkage per cycle (top, with the moments the body crossed onto each patch) and the walked gait (bottom) along the {} course while adapting.",
                c.spec.patches.join(" → ")
            ),
            grid: (2, 1),
            panels: vec![
                Panel {
                    title: "Characteristics per cycle".into(),
                    x_label: "time (s)".into(),
                    y_label: "N·m".into(),
                    series: top,
                },
                Panel {
                    title: "Gait walked".into(),
                    x_label: "time (s)".into(),
                    y_label: "mm".into(),
                    series: vec![
                        series("L_H", 0, &|p| Some(p.leg_height_mm)),
                        series("S_L / 4", 5, &|p| Some(p.stride_mm / 4.0)),
                    ],
                },
            ],
        });
    }
    // Adaptation trajectories: first seed, per objective.
    for objective in ObjectiveKind::ALL {
        let seed = results.spec.seeds.first().copied().unwrap_or(1);
        let mut lh = Vec::new();
        let mut sl = Vec::new();
        let mut cot = Vec::new();
        for (t, s, r) in &results.adapt {
            if *s != seed || r.objective != objective {
                continue;
            }
            let pts = |f: &dyn Fn(&crate::trial::TrajectoryPoint) -> Option<f64>| {
                r.trajectory
                    .iter()
                    .filter_map(|p| f(p).map(|y| (p.time_s, y)))
                    .collect::<Vec<_>>()
            };
            lh.push(Series {
                label: t.clone(),
                points: pts(&|p| Some(p.leg_height_mm)),
                kind: SeriesKind::Line,
                color: terrain_color(t),
            });
            sl.push(Series {
                label: t.clone(),
                points: pts(&|p| Some(p.stride_mm)),
                kind: SeriesKind::Line,
                color: terrain_color(t),
            });
            cot.push(Series {
                label: t.clone(),
                points: pts(&|p| {
                    if p.stage == Stage::Initial && p.cycle < 1 {
                        None
                    } else {
                        p.cost_of_transport
                    }
                }),
                kind: SeriesKind::Line,
                color: terrain_color(t),
            });
        }
        figs.push(Figure {
            name: format!("adaptation_{}", objective.name()),
            caption: format!(
                "Adaptation trajectories, objective `{}`, seed {seed}: walked L_H and S_L (dither included) and the per-cycle cost of transport against time, per terrain. Each trial walks the initial gait, adapts, then walks the adapted gait.",
                objective.name()
            ),
            grid: (3, 1),
            panels: vec![
                Panel {
                    title: "Leg height walked".into(),
                    x_label: "time (s)".into(),
                    y_label: "L_H (mm)".into(),
                    series: lh,
                },
                Panel {
                    title: "Stride length walked".into(),
                    x_label: "time (s)".into(),
                    y_label: "S_L (mm)".into(),
                    series: sl,
                },
                Panel {
                    title: "Cost of transport per cycle".into(),
                    x_label: "time (s)".into(),
                    y_label: "c_T (dimensionless)".into(),
                    series: cot,
                },
            ],
        });
    }
    figs
}

fn md_escape(s: &str) -> String {
    s.replace('|', "\\|")
}

/// Render to Markdown (figures as `![caption](NAME.svg)`).
pub fn to_markdown(blocks: &[Block]) -> String {
    let mut o = String::new();
    for b in blocks {
        match b {
            Block::Heading(l, t) => {
                let _ = writeln!(o, "{} {t}\n", "#".repeat(usize::from(*l)));
            }
            Block::Para(t) => {
                let _ = writeln!(o, "{t}\n");
            }
            Block::List(items) => {
                for i in items {
                    let _ = writeln!(o, "- {i}");
                }
                o.push('\n');
            }
            Block::Table(h, rows) => {
                let _ = writeln!(
                    o,
                    "| {} |",
                    h.iter()
                        .map(|x| md_escape(x))
                        .collect::<Vec<_>>()
                        .join(" | ")
                );
                let _ = writeln!(o, "|{}|", vec![" --- "; h.len()].join("|"));
                for r in rows {
                    let _ = writeln!(
                        o,
                        "| {} |",
                        r.iter()
                            .map(|x| md_escape(x))
                            .collect::<Vec<_>>()
                            .join(" | ")
                    );
                }
                o.push('\n');
            }
            Block::Figure(name, caption) => {
                let _ = writeln!(
                    o,
                    "![{}]({name}.svg)\n\n*{caption}* ([PNG]({name}.png))\n",
                    name
                );
            }
        }
    }
    o
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn html_inline(s: &str) -> String {
    // Only **bold** and `code` are used in the report's text.
    let mut out = String::new();
    let esc = html_escape(s);
    let mut bold = false;
    let mut code = false;
    let mut chars = esc.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '*' && chars.peek() == Some(&'*') {
            chars.next();
            out.push_str(if bold { "</b>" } else { "<b>" });
            bold = !bold;
        } else if c == '`' {
            out.push_str(if code { "</code>" } else { "<code>" });
            code = !code;
        } else {
            out.push(c);
        }
    }
    out
}

/// Render to a standalone HTML page; `svg_of(name)` gives a figure's SVG text to inline.
pub fn to_html(blocks: &[Block], svg_of: &dyn Fn(&str) -> Option<String>) -> String {
    let mut o = String::from(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>terrastride reproduce</title>\n<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}th{background:#f3f3f3}figure{margin:2em 0}figcaption{font-style:italic;max-width:900px}svg{max-width:100%;height:auto}</style></head><body>\n",
    );
    for b in blocks {
        match b {
            Block::Heading(l, t) => {
                let _ = writeln!(o, "<h{l}>{}</h{l}>", html_inline(t));
            }
            Block::Para(t) => {
                let _ = writeln!(o, "<p>{}</p>", html_inline(t));
            }
            Block::List(items) => {
                o.push_str("<ul>");
                for i in items {
                    let _ = write!(o, "<li>{}</li>", html_inline(i));
                }
                o.push_str("</ul>\n");
            }
            Block::Table(h, rows) => {
                o.push_str("<table><tr>");
                for x in h {
                    let _ = write!(o, "<th>{}</th>", html_inline(x));
                }
                o.push_str("</tr>\n");
                for r in rows {
                    o.push_str("<tr>");
                    for x in r {
                        let _ = write!(o, "<td>{}</td>", html_inline(x));
                    }
                    o.push_str("</tr>\n");
                }
                o.push_str("</table>\n");
            }
            Block::Figure(name, caption) => {
                let body = svg_of(name)
                    .map(|s| s.trim_start_matches(|c| c != '<').to_string())
                    .unwrap_or_else(|| format!("<p>(figure {name} missing)</p>"));
                let _ = writeln!(
                    o,
                    "<figure>{body}<figcaption>{}</figcaption></figure>",
                    html_inline(caption)
                );
            }
        }
    }
    o.push_str("</body></html>\n");
    o
}

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("writing {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error(transparent)]
    Figure(#[from] crate::figures::FigureError),
    /// The results could not be serialised.
    #[error("serialising results: {0}")]
    Json(#[from] serde_json::Error),
}

/// Write `report.md`, `report.html`, `results.json` and every figure (SVG + PNG) into `dir`
/// (created if missing). Returns the files written.
pub fn write(results: &ReproduceResults, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ReportError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let (blocks, figs) = build(results);
    let mut written = Vec::new();
    for f in &figs {
        let (svg, png) = crate::figures::write(f, dir)?;
        written.push(svg);
        written.push(png);
    }
    let md = dir.join("report.md");
    std::fs::write(&md, to_markdown(&blocks)).map_err(io(&md))?;
    written.push(md);
    let html = dir.join("report.html");
    let page = to_html(&blocks, &|name| {
        std::fs::read_to_string(dir.join(format!("{name}.svg"))).ok()
    });
    std::fs::write(&html, page).map_err(io(&html))?;
    written.push(html);
    let json = dir.join("results.json");
    std::fs::write(&json, serde_json::to_string_pretty(results)?).map_err(io(&json))?;
    written.push(json);
    Ok(written)
}
