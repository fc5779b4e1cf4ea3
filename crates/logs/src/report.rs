//! Replay output: per-cycle text, CSV rows and a streamed JSON document, written as cycles
//! close (nothing is kept per cycle).
//!
//! CSV (`cycles.csv`): one row per cycle and scope (`robot`, then each leg by name):
//! `cycle,start_s,end_s,period_s,scope,slippage_per_nm,slippage_ci95_lo,slippage_ci95_hi,
//! slippage_samples,sinkage_nm,…,resistance_nm,…,distance_m` — an empty cell where a
//! characteristic has no value in that cycle, and `distance_m` (the metres walked in the
//! reference cycle) empty without a speed signal. Units: seconds, N·m, 1/(N·m), metres.
//!
//! JSON (`replay.json`, or stdout with `--json`): `{"file", "legs": [leg names], "cycles":
//! [ReplayCycle…], "summary": ReplaySummary}`, cycles streamed as they close; a cycle's
//! `legs` entries are in the order of `legs`.

use std::io::Write;

use terrastride_core::binner::Estimate;
use terrastride_core::characteristics::{Characteristic, PerCharacteristic};

use crate::map::{Format, RobotMap};
use crate::replay::{ReplayCycle, ReplaySummary};
use crate::runs::{RunStat, RunSummary};

/// Header of `cycles.csv`.
pub fn csv_header() -> String {
    let mut h = String::from("cycle,start_s,end_s,period_s,scope");
    for c in Characteristic::ALL {
        let unit = if c == Characteristic::Slippage {
            "per_nm"
        } else {
            "nm"
        };
        let n = c.name();
        h.push_str(&format!(",{n}_{unit},{n}_ci95_lo,{n}_ci95_hi,{n}_samples"));
    }
    h.push_str(",distance_m");
    h
}

fn csv_values(v: &PerCharacteristic<Option<Estimate>>) -> String {
    let mut s = String::new();
    for c in Characteristic::ALL {
        match v.get(c) {
            Some(e) => s.push_str(&format!(
                ",{:.6},{:.6},{:.6},{}",
                e.value, e.ci95_lo, e.ci95_hi, e.samples
            )),
            None => s.push_str(",,,,0"),
        }
    }
    s
}

/// Write one cycle's CSV rows (robot, then each leg).
pub fn write_csv_rows(w: &mut impl Write, map: &RobotMap, c: &ReplayCycle) -> std::io::Result<()> {
    let k = &c.characteristics;
    let distance = c.distance_m.map_or(String::new(), |d| format!("{d:.6}"));
    let (start, end, period) = match &c.reference {
        Some(r) => (
            format!("{:.6}", r.start_s),
            format!("{:.6}", r.end_s),
            format!("{:.6}", r.period_s()),
        ),
        None => Default::default(),
    };
    writeln!(
        w,
        "{},{start},{end},{period},robot{},{distance}",
        k.cycle,
        csv_values(&k.robot)
    )?;
    for (leg, v) in k.legs.iter().enumerate() {
        let name = map.legs.get(leg).map_or("?", |l| l.name.as_str());
        writeln!(
            w,
            "{},{start},{end},{period},{name}{},{distance}",
            k.cycle,
            csv_values(v)
        )?;
    }
    Ok(())
}

fn fmt_est(e: &Option<Estimate>) -> String {
    match e {
        Some(e) => format!(
            "{:>8.4} [{:.4}, {:.4}] n={:<4}",
            e.value, e.ci95_lo, e.ci95_hi, e.samples
        ),
        None => format!("{:>8} {:>16} n={:<4}", "—", "", 0),
    }
}

/// The column titles of the text output.
pub fn text_header() -> String {
    format!(
        "{:<12} {:<40} {:<40} {:<40}",
        "cycle/leg", "slippage 1/(N·m) [95 %]", "sinkage N·m [95 %]", "resistance N·m [95 %]"
    )
}

/// Write one cycle as text: a line with its start and period, the robot, each leg.
pub fn write_text(w: &mut impl Write, map: &RobotMap, c: &ReplayCycle) -> std::io::Result<()> {
    let k = &c.characteristics;
    match &c.reference {
        Some(r) => writeln!(
            w,
            "cycle {:<6} start {:.3} s, period {:.3} s{}",
            k.cycle,
            r.start_s,
            r.period_s(),
            c.distance_m
                .map_or(String::new(), |d| format!(", walked {d:.3} m"))
        )?,
        None => writeln!(
            w,
            "cycle {:<6} (no reference cycle: rejected or lost in a gap; values only from sections that fell in its neighbours)",
            k.cycle
        )?,
    }
    let line = |w: &mut dyn Write, name: &str, v: &PerCharacteristic<Option<Estimate>>| {
        writeln!(
            w,
            "  {:<10} {:<40} {:<40} {:<40}",
            name,
            fmt_est(&v.slippage),
            fmt_est(&v.sinkage),
            fmt_est(&v.resistance)
        )
    };
    // A robot value from fewer than every leg says so (the run summary leaves it out).
    let partial: Vec<String> = Characteristic::ALL
        .iter()
        .filter_map(|&ch| {
            k.robot
                .get(ch)
                .filter(|e| usize::from(e.legs) < map.legs.len())
                .map(|e| format!("{} from {} of {} legs", ch.name(), e.legs, map.legs.len()))
        })
        .collect();
    line(w, "robot", &k.robot)?;
    if !partial.is_empty() {
        writeln!(w, "  {:<10} ({})", "", partial.join("; "))?;
    }
    for (leg, v) in k.legs.iter().enumerate() {
        line(w, map.legs.get(leg).map_or("?", |l| l.name.as_str()), v)?;
    }
    Ok(())
}

/// Write the summary as text.
pub fn write_summary_text(w: &mut impl Write, s: &ReplaySummary) -> std::io::Result<()> {
    let r = &s.reader;
    writeln!(w, "map             {}", s.map)?;
    writeln!(
        w,
        "rows            {} ({} readings; {} format), time {:.3}–{:.3} s",
        r.rows,
        r.readings,
        r.format.map_or("unknown", Format::name),
        r.first_time_s.unwrap_or(f64::NAN),
        r.last_time_s.unwrap_or(f64::NAN)
    )?;
    writeln!(
        w,
        "messy rows      {} duplicate rows, {} time-backwards rows, {} rows without time, {} gaps > gap_s (longest {:.3} s)",
        r.duplicate_rows, r.time_backwards_rows, r.bad_time_rows, r.gaps, r.longest_gap_s
    )?;
    writeln!(
        w,
        "messy cells     {} NaN/missing, {} empty, {} held repeats ({} dropped)",
        r.nan_cells, r.empty_cells, r.held_repeats, r.held_repeats_dropped
    )?;
    if r.unknown_joint_rows + r.unknown_kind_rows + r.unmapped_signal_rows > 0 {
        writeln!(
            w,
            "unknown         {} rows of unknown joints, {} of unknown kinds, {} of unmapped signals: {:?}",
            r.unknown_joint_rows, r.unknown_kind_rows, r.unmapped_signal_rows, r.unknown_names
        )?;
    }
    if !r.ignored_columns.is_empty() {
        writeln!(w, "ignored columns {}", r.ignored_columns.join(", "))?;
    }
    let p = &s.phase;
    writeln!(
        w,
        "reference       {} samples; {} cycles accepted, {} rejected ({} outside the period bounds, {} period jumps, {} lopsided or missing sweeps), {} restarts after gaps; skipped {} duplicate, {} spikes, {} late",
        s.reference_samples,
        p.cycles_closed,
        p.cycles_rejected,
        p.rejected_period_bounds,
        p.rejected_period_jump,
        p.rejected_asymmetric + p.rejected_no_sweep,
        p.restarts,
        p.duplicate,
        p.spikes,
        p.late
    )?;
    let f = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.4}"));
    writeln!(
        w,
        "cycle periods   {} cycles: median {} s, mean {} s, min {} s, max {} s",
        s.periods.count,
        f(s.periods.median_s),
        f(s.periods.mean_s),
        f(s.periods.min_s),
        f(s.periods.max_s)
    )?;
    let b = &s.binner;
    writeln!(
        w,
        "phased          {:.1} % of {} valid load samples binned ({} unphased, {} late, {} ring overflow; {} duplicates, {} out of order rejected)",
        100.0 * s.phased_share,
        s.valid_load_samples,
        b.rejected.unphased,
        b.rejected.late,
        b.rejected.overflow,
        b.rejected.duplicate,
        b.rejected.out_of_order
    )?;
    if s.held_evicted > 0 {
        writeln!(
            w,
            "warning         {} plot, stance and load-shape samples evicted before their cycle closed: the cycles are longer than the ring holds (raise [replay] ring_capacity)",
            s.held_evicted
        )?;
    }
    write_run_text(w, &s.run)?;
    if !s.shapes.is_empty() {
        writeln!(
            w,
            "load shape      per joint and section over the run: signed mean / RMS / peak, N·m (lift | lower | support)"
        )?;
        for j in &s.shapes {
            let cells: Vec<String> = j
                .sections
                .iter()
                .map(|sec| match (sec.signed_mean_nm, sec.rms_nm, sec.peak_nm) {
                    (Some(m), Some(r), Some(p)) => format!("{m:+.3} / {r:.3} / {p:+.3}"),
                    _ => "—".into(),
                })
                .collect();
            writeln!(w, "  {:<14} {}", j.joint, cells.join(" | "))?;
        }
    }
    let few = &b.too_few_samples;
    writeln!(
        w,
        "too few samples {} leg cycles without slippage, {} without sinkage, {} without resistance (their joint had samples, but too few in a section)",
        few.slippage, few.sinkage, few.resistance
    )?;
    let sections: Vec<String> = s
        .sections
        .iter()
        .map(|n| {
            format!(
                "{} lift-off {:.1}°, touchdown {:.1}° (stance {:.0} %)",
                n.leg,
                n.sections.lift_off_wrapped_deg(),
                n.sections.touchdown_deg.rem_euclid(360.0),
                100.0 * n.sections.stance_share()
            )
        })
        .collect();
    writeln!(w, "sections        {}", sections.join("; "))?;
    let found: Vec<String> = s
        .sections
        .iter()
        .zip(&s.stance)
        .map(|(n, e)| match e {
            Some(e) => format!(
                "{} lift-off {:.1}°, touchdown {:.1}° (stance {:.0} %, from {} {}, {:.0} % of its variance)",
                e.leg,
                e.lift_off_deg,
                e.touchdown_deg,
                100.0 * e.stance_share,
                e.joint,
                e.signal.name(),
                100.0 * e.explained
            ),
            None => format!("{} —", n.leg),
        })
        .collect();
    writeln!(w, "stance in log   {}", found.join("; "))?;
    Ok(())
}

/// A JSON document `{"file": …, "legs": [...], "cycles": [...], "summary": {...}}` written as
/// cycles close.
pub struct JsonStream<W: Write> {
    out: W,
    first: bool,
}

impl<W: Write> JsonStream<W> {
    /// Start the document: the file's name and the legs (in the order of every cycle's
    /// per-leg entries).
    pub fn new(mut out: W, file: &str, legs: &[String]) -> std::io::Result<Self> {
        write!(
            out,
            "{{\"file\":{},\"legs\":{},\"cycles\":[",
            serde_json::to_string(file).map_err(std::io::Error::other)?,
            serde_json::to_string(legs).map_err(std::io::Error::other)?
        )?;
        Ok(Self { out, first: true })
    }

    /// One cycle.
    pub fn cycle(&mut self, c: &ReplayCycle) -> std::io::Result<()> {
        if !self.first {
            self.out.write_all(b",")?;
        }
        self.first = false;
        serde_json::to_writer(&mut self.out, c).map_err(std::io::Error::other)
    }

    /// Close the cycles and end the document with an `error` object instead of a summary, so
    /// that what was written stays valid JSON when the replay fails part way.
    pub fn fail(mut self, message: &str) -> std::io::Result<W> {
        self.out.write_all(b"],\"error\":{\"message\":")?;
        serde_json::to_writer(&mut self.out, message).map_err(std::io::Error::other)?;
        self.out.write_all(b"}}\n")?;
        self.out.flush()?;
        Ok(self.out)
    }

    /// Close the cycles, write the summary and finish.
    pub fn finish(mut self, s: &ReplaySummary) -> std::io::Result<W> {
        self.out.write_all(b"],\"summary\":")?;
        serde_json::to_writer(&mut self.out, s).map_err(std::io::Error::other)?;
        self.out.write_all(b"}\n")?;
        self.out.flush()?;
        Ok(self.out)
    }
}

fn fmt_run(v: &Option<RunStat>) -> String {
    match v {
        Some(r) => format!(
            "{:.4} [{:.4}, {:.4}] {} cycles",
            r.mean, r.ci95_lo, r.ci95_hi, r.cycles
        ),
        None => "—".into(),
    }
}

/// The run summary as text: a line per scope (robot, then each leg), each characteristic's
/// mean over the cycles with its 95 % interval and cycle count.
pub fn write_run_text(w: &mut impl Write, r: &RunSummary) -> std::io::Result<()> {
    writeln!(
        w,
        "run ({} cycles)  mean over cycles [95 % interval]: slippage (1/(N·m)), sinkage (N·m), resistance (N·m)",
        r.cycles
    )?;
    let p = &r.robot_partial_cycles;
    writeln!(
        w,
        "  {:<10} {} | {} | {}   (every leg; left out for a missing leg: {}, {}, {})",
        "robot",
        fmt_run(&r.robot.slippage),
        fmt_run(&r.robot.sinkage),
        fmt_run(&r.robot.resistance),
        p.slippage,
        p.sinkage,
        p.resistance
    )?;
    for l in &r.legs {
        writeln!(
            w,
            "  {:<10} {} | {} | {}",
            l.leg,
            fmt_run(&l.values.slippage),
            fmt_run(&l.values.sinkage),
            fmt_run(&l.values.resistance)
        )?;
    }
    if let Some(wk) = &r.walked {
        writeln!(
            w,
            "walked {:.3} m in {} cycles with speed samples ({:.4} m a cycle; {} standing); per metre walked: slippage (1/(N·m)/m), sinkage (N·m/m), resistance (N·m/m)",
            wk.distance_m, wk.cycles, wk.mean_stride_m, wk.standing_cycles
        )?;
        writeln!(
            w,
            "  {:<10} {} | {} | {}",
            "robot",
            fmt_run(&wk.per_metre.slippage),
            fmt_run(&wk.per_metre.sinkage),
            fmt_run(&wk.per_metre.resistance)
        )?;
    }
    Ok(())
}
