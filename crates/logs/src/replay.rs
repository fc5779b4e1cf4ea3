//! Replay a log through the method: recovered gait phase → phase binner → characteristics.
//!
//! [`Replay`] is sans-IO and streaming: push [`Reading`]s in file order, receive every
//! closed cycle's [`ReplayCycle`] through a callback, and [`Replay::finish`] for the
//! [`ReplaySummary`] and the [`PhasePlotData`]. [`replay_csv`] wires it to a [`CsvLog`].
//!
//! * The reference joint's reference signal (goal or measured position, rad) feeds a
//!   [`RecoveredPhase`] (cycles start at the support→lift turning point, as in the paper's
//!   §3.1; the period may drift; gaps restart detection).
//! * Loads of joints with a role are held in the [`PhaseBinner`]'s ring until the cycle
//!   containing their timestamp closes, then binned by leg, role and section of the leg's own
//!   phase (reference phase + the leg's `offset_deg`) into slippage, sinkage and resistance
//!   (paper §3.2) with 95 % intervals and sample counts.
//! * The plotted joints' loads are phased the same way and kept for a Figure-3-style plot:
//!   at most [`PLOT_POINTS`] points per joint by reservoir sampling, the mean load per
//!   [`PLOT_BIN_DEG`]° of phase, and the first [`PLOT_TIME_WINDOW_S`] s as a time series.
//!
//! Memory is bounded by the map's `replay.ring_capacity` (load samples, 40 bytes each), the
//! phase detector's history (64 Ki samples) and the plot buffers, whatever the log's length;
//! only the list of cycle periods grows, by 8 bytes per gait cycle.

use std::collections::VecDeque;
use std::io::Read;

use serde::Serialize;
use terrastride_core::binner::{
    BinnerConfig, BinnerCounters, BinnerError, CycleCharacteristics, PhaseBinner,
};
use terrastride_core::phase::{ClosedCycle, RecoveredPhase, RecoveredPhaseCounters};
use terrastride_core::telemetry::ServoSample;

use crate::map::{RobotMap, Signal};
use crate::reader::{CsvLog, LogError, ReadCounters, Reading};

/// Points per plotted joint in the phase plot (reservoir sample).
pub const PLOT_POINTS: usize = 4000;
/// Width of the phase bins of the mean-load line, degrees.
pub const PLOT_BIN_DEG: f64 = 5.0;
/// Length of the time-domain panel, s from the first sample.
pub const PLOT_TIME_WINDOW_S: f64 = 20.0;
/// Plotted samples held until their cycle closes.
const PLOT_RING: usize = 1 << 16;

/// One closed gait cycle of the replay.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayCycle {
    /// The reference cycle this report's index belongs to, when it was detected (cycles
    /// skipped over a gap are reported without one, with every value `None`).
    pub reference: Option<ClosedCycle>,
    /// The characteristics (per leg and robot, 95 % intervals, sample counts).
    pub characteristics: CycleCharacteristics,
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The log.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The map's binning configuration.
    #[error("map: {0}")]
    Binner(#[from] BinnerError),
}

/// Summary statistics of the cycle periods found, s.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PeriodStats {
    /// Cycles.
    pub count: usize,
    /// Mean period, s.
    pub mean_s: Option<f64>,
    /// Median period, s.
    pub median_s: Option<f64>,
    /// Shortest, s.
    pub min_s: Option<f64>,
    /// Longest, s.
    pub max_s: Option<f64>,
}

/// Everything a replay counted.
#[derive(Clone, Debug, Serialize)]
pub struct ReplaySummary {
    /// Map name.
    pub map: String,
    /// The reader's counters (rows, NaN cells, duplicates, gaps...).
    pub reader: ReadCounters,
    /// Samples of the reference signal pushed to the phase detector.
    pub reference_samples: u64,
    /// The phase detector's counters.
    pub phase: RecoveredPhaseCounters,
    /// The binner's counters (binned, unphased, duplicates...).
    pub binner: BinnerCounters,
    /// Load samples that passed the binner's validity checks (finite, in range, known leg,
    /// not a duplicate or out of order for their servo).
    pub valid_load_samples: u64,
    /// Share of those that got a phase and were binned (0–1).
    pub phased_share: f64,
    /// Reference cycles detected.
    pub cycles: Vec<ClosedCycle>,
    /// Their periods.
    pub periods: PeriodStats,
    /// Cycle reports emitted (including cycles skipped over gaps).
    pub reports: u64,
}

/// Phase-domain plot data of one joint.
#[derive(Clone, Debug, Default, Serialize)]
pub struct JointPlot {
    /// Joint name.
    pub joint: String,
    /// Leg name.
    pub leg: String,
    /// `(leg phase °, load N·m)`, a uniform sample of at most [`PLOT_POINTS`].
    pub points: Vec<(f64, f64)>,
    /// Mean load per [`PLOT_BIN_DEG`] bin, N·m (`None` for an empty bin).
    pub mean_by_phase: Vec<Option<f64>>,
    /// `(time s, load N·m)` over the first [`PLOT_TIME_WINDOW_S`] s.
    pub time_series: Vec<(f64, f64)>,
    /// Phased samples of this joint.
    pub phased: u64,
}

/// Figure-3-style plot data of the plotted joints.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PhasePlotData {
    /// Map name.
    pub robot: String,
    /// Per plotted joint.
    pub joints: Vec<JointPlot>,
}

struct PlotState {
    joint: usize,
    offset_deg: f64,
    plot: JointPlot,
    sums: Vec<(f64, u64)>,
    seen: u64,
}

/// The streaming replay. See the [module documentation](self).
pub struct Replay {
    map: RobotMap,
    phase: RecoveredPhase,
    binner: PhaseBinner,
    reference_samples: u64,
    cycles: Vec<ClosedCycle>,
    reports: u64,
    plots: Vec<PlotState>,
    /// Plot index per joint (`usize::MAX`: not plotted).
    plot_of_joint: Vec<usize>,
    plot_ring: VecDeque<(f64, f64, usize)>,
    first_time_s: Option<f64>,
    rng: u64,
}

impl Replay {
    /// A replay for logs described by `map`.
    pub fn new(map: &RobotMap) -> Result<Self, ReplayError> {
        let mut cfg = BinnerConfig::new(map.leg_offsets_deg());
        cfg.min_samples_per_section = map.min_samples_per_section;
        cfg.ring_capacity = map.ring_capacity;
        let binner = PhaseBinner::new(cfg)?;
        let mut plot_of_joint = vec![usize::MAX; map.joints.len()];
        let plots = map
            .plot
            .iter()
            .enumerate()
            .map(|(i, &j)| {
                plot_of_joint[j] = i;
                let joint = &map.joints[j];
                let leg = &map.legs[joint.leg];
                let bins = (360.0 / PLOT_BIN_DEG).round() as usize;
                PlotState {
                    joint: j,
                    offset_deg: leg.offset_deg,
                    plot: JointPlot {
                        joint: joint.name.clone(),
                        leg: leg.name.clone(),
                        ..JointPlot::default()
                    },
                    sums: vec![(0.0, 0); bins],
                    seen: 0,
                }
            })
            .collect();
        Ok(Self {
            phase: RecoveredPhase::new(map.reference.phase.clone()),
            binner,
            reference_samples: 0,
            cycles: Vec::new(),
            reports: 0,
            plots,
            plot_of_joint,
            plot_ring: VecDeque::with_capacity(PLOT_RING),
            first_time_s: None,
            rng: 0x9E37_79B9_7F4A_7C15,
            map: map.clone(),
        })
    }

    /// Push one reading (file order). Closed cycles are handed to `on_cycle`.
    pub fn push(&mut self, r: &Reading, on_cycle: &mut impl FnMut(ReplayCycle)) {
        let first = *self.first_time_s.get_or_insert(r.time_s);
        let joint = &self.map.joints[r.joint];
        if r.joint == self.map.reference.joint && r.signal == self.map.reference.signal {
            self.reference_samples += 1;
            self.phase.push(r.time_s, r.value);
        }
        if r.signal == Signal::Load {
            if let Some(role) = joint.role {
                let s = ServoSample {
                    time_s: r.time_s,
                    leg: joint.leg as u8,
                    joint: role,
                    load_nm: r.value,
                    position_rad: f64::NAN,
                };
                // Rejections are counted by the binner.
                let _ = self.binner.buffer(&s);
            }
            let p = self.plot_of_joint[r.joint];
            if p != usize::MAX {
                if r.time_s - first <= PLOT_TIME_WINDOW_S {
                    self.plots[p].plot.time_series.push((r.time_s, r.value));
                }
                if self.plot_ring.len() == PLOT_RING {
                    self.plot_ring.pop_front();
                }
                self.plot_ring.push_back((r.time_s, r.value, p));
            }
        }
        self.drain(on_cycle);
    }

    fn drain(&mut self, on_cycle: &mut impl FnMut(ReplayCycle)) {
        while let Some(c) = self.phase.pop_closed() {
            self.cycles.push(c);
            self.phase_plot(&c);
            for characteristics in self.binner.cycle_closed(&c) {
                self.reports += 1;
                let reference = (characteristics.cycle == c.index).then_some(c);
                on_cycle(ReplayCycle {
                    reference,
                    characteristics,
                });
            }
        }
    }

    fn phase_plot(&mut self, c: &ClosedCycle) {
        while let Some(&(t, load, p)) = self.plot_ring.front() {
            if t >= c.end_s {
                break;
            }
            self.plot_ring.pop_front();
            let Some(leg_phase) = c
                .phase_of(t)
                .and_then(|ph| ph.leg_phase(self.plots[p].offset_deg))
            else {
                continue;
            };
            let deg = leg_phase.deg();
            let st = &mut self.plots[p];
            st.seen += 1;
            st.plot.phased += 1;
            let bin = ((deg / PLOT_BIN_DEG) as usize).min(st.sums.len() - 1);
            st.sums[bin].0 += load;
            st.sums[bin].1 += 1;
            // Reservoir sampling (Algorithm R) with a xorshift generator: deterministic.
            if st.plot.points.len() < PLOT_POINTS {
                st.plot.points.push((deg, load));
            } else {
                self.rng ^= self.rng << 13;
                self.rng ^= self.rng >> 7;
                self.rng ^= self.rng << 17;
                let k = (self.rng % st.seen) as usize;
                if k < PLOT_POINTS {
                    st.plot.points[k] = (deg, load);
                }
            }
        }
    }

    /// End of the log: flush the phase detector, emit the last cycles, count what is left
    /// unphased, and summarise.
    pub fn finish(
        mut self,
        reader: ReadCounters,
        on_cycle: &mut impl FnMut(ReplayCycle),
    ) -> (ReplaySummary, PhasePlotData) {
        self.phase.flush();
        self.drain(on_cycle);
        self.binner.discard_pending();
        let b = self.binner.counters();
        let r = &b.rejected;
        let invalid = r.non_finite_time
            + r.non_finite_load
            + r.load_out_of_range
            + r.unknown_leg
            + r.duplicate
            + r.out_of_order;
        let valid = b.pushed.saturating_sub(invalid);
        let mut periods: Vec<f64> = self.cycles.iter().map(ClosedCycle::period_s).collect();
        periods.sort_by(f64::total_cmp);
        let n = periods.len();
        let stats = PeriodStats {
            count: n,
            mean_s: (n > 0).then(|| periods.iter().sum::<f64>() / n as f64),
            median_s: (n > 0).then(|| {
                if n % 2 == 1 {
                    periods[n / 2]
                } else {
                    0.5 * (periods[n / 2 - 1] + periods[n / 2])
                }
            }),
            min_s: periods.first().copied(),
            max_s: periods.last().copied(),
        };
        let summary = ReplaySummary {
            map: self.map.name.clone(),
            reader,
            reference_samples: self.reference_samples,
            phase: self.phase.counters(),
            binner: b,
            valid_load_samples: valid,
            phased_share: if valid > 0 {
                b.binned as f64 / valid as f64
            } else {
                0.0
            },
            cycles: self.cycles,
            periods: stats,
            reports: self.reports,
        };
        let joints = self
            .plots
            .into_iter()
            .map(|mut st| {
                st.plot.mean_by_phase = st
                    .sums
                    .iter()
                    .map(|&(s, n)| (n > 0).then(|| s / n as f64))
                    .collect();
                debug_assert!(st.joint < self.map.joints.len());
                st.plot
            })
            .collect();
        (
            summary,
            PhasePlotData {
                robot: self.map.name.clone(),
                joints,
            },
        )
    }
}

/// Replay a CSV log: read it row by row through `map`, hand every closed cycle to
/// `on_cycle`, and return the summary and the plot data. `file` names the source in errors.
///
/// ```
/// use terrastride_logs::map::RobotMap;
/// use terrastride_logs::replay::replay_csv;
/// use terrastride_logs::synth::{SynthConfig, SynthLog};
///
/// // 30 s of a synthetic trotting quadruped, 1.0 s period, 200 Hz, wide format.
/// let cfg = SynthConfig { duration_s: 30.0, rate_hz: 200.0, ..SynthConfig::default() };
/// let log = SynthLog::new(cfg);
/// let map = RobotMap::quadruped();
/// let mut cycles = Vec::new();
/// let (summary, _plot) = replay_csv(log, "synthetic.csv", &map, |c| cycles.push(c)).unwrap();
/// assert!(summary.phased_share > 0.9);
/// let median = summary.periods.median_s.unwrap();
/// assert!((median - 1.0).abs() < 0.01);
/// // Resistance of the robot (mean |hip load| in swing): the generator's 0.4 N·m.
/// let r = cycles[5].characteristics.robot.resistance.unwrap();
/// assert!((r.value - 0.4).abs() < 0.05, "{}", r.value);
/// ```
pub fn replay_csv<R: Read>(
    input: R,
    file: &str,
    map: &RobotMap,
    mut on_cycle: impl FnMut(ReplayCycle),
) -> Result<(ReplaySummary, PhasePlotData), ReplayError> {
    let mut log = CsvLog::new(input, file, map)?;
    let mut replay = Replay::new(map)?;
    let mut row = Vec::with_capacity(map.joints.len() * 3);
    while log.next_row(&mut row)? {
        for r in &row {
            replay.push(r, &mut on_cycle);
        }
    }
    Ok(replay.finish(log.counters().clone(), &mut on_cycle))
}
