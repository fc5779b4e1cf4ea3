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
//! phase detector's history (64 Ki samples), the ring of plot, stance and load-shape samples
//! (2¹⁷ entries) and the plot buffers, whatever the log's length; only the list of cycle
//! periods (8 bytes per gait cycle) and the run summary's robot values (24 bytes per cycle,
//! at most 2¹⁷ per characteristic) grow.

use std::collections::VecDeque;
use std::io::Read;

use serde::Serialize;
use terrastride_core::binner::{
    BinnerConfig, BinnerCounters, BinnerError, CycleCharacteristics, PhaseBinner,
};
use terrastride_core::phase::{ClosedCycle, LegSections, RecoveredPhase, RecoveredPhaseCounters};
use terrastride_core::telemetry::{JointRole, ServoSample};

use crate::map::{RobotMap, Signal};
use crate::reader::{CsvLog, LogError, ReadCounters, Reading};
use crate::rosbag::{BagError, BagLog, BagTopics};
use crate::runs::{RunAccumulator, RunSummary, distance_walked_m};

/// Points per plotted joint in the phase plot (reservoir sample).
pub const PLOT_POINTS: usize = 4000;
/// Width of the phase bins of the mean-load line, degrees.
pub const PLOT_BIN_DEG: f64 = 5.0;
/// Length of the time-domain panel, s from the first sample.
pub const PLOT_TIME_WINDOW_S: f64 = 20.0;
/// Plot, stance and load-shape samples held until their cycle closes: at least this many,
/// and at least twice the map's `ring_capacity` (it grows as needed, up to that).
const PLOT_RING: usize = 1 << 17;
/// Width of the phase bins of the stance profile, degrees.
pub const STANCE_BIN_DEG: f64 = 5.0;
/// The stance shares a stance estimate may find (walking gaits: a trot about 0.5–0.6, a
/// tripod 0.5, a wave gait 0.83).
pub const STANCE_SHARE_RANGE: (f64, f64) = (0.25, 0.9);

/// One closed gait cycle of the replay.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayCycle {
    /// The reference cycle this report's index belongs to, when it was detected. A leg
    /// cycle whose reference cycle was rejected or lost in a gap is reported without one; a
    /// leg offset from the reference may still have whole sections of it in the neighbouring
    /// accepted cycle, and only those give values.
    pub reference: Option<ClosedCycle>,
    /// The characteristics (per leg and robot, 95 % intervals, sample counts).
    pub characteristics: CycleCharacteristics,
    /// Distance walked over the reference cycle, m, where the map has the body's speed and
    /// its samples cover the cycle (see [`crate::runs::Walked`]).
    pub distance_m: Option<f64>,
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The log.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The ROS 2 bag.
    #[error(transparent)]
    Bag(#[from] BagError),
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
    /// Cycle reports emitted (including those without a reference cycle).
    pub reports: u64,
    /// The run's mean of each characteristic with a 95 % interval, per leg and robot.
    pub run: RunSummary,
    /// Every loaded joint's load shape per section over the run (signed mean, RMS, peak).
    pub shapes: Vec<JointShape>,
    /// Plot, stance, load-shape and speed samples evicted before their cycle closed (a cycle
    /// longer than the ring holds: raise `replay.ring_capacity`); they are in no profile and
    /// no distance.
    pub held_evicted: u64,
    /// Per leg (map order): the sections the characteristics were binned with.
    pub sections: Vec<NamedSections>,
    /// Per leg (map order): where its foot was found to lift off and touch down, from its
    /// contact signal, or from its femur-role load where the log has no contact samples;
    /// `None` where neither covers three quarters of the leg's phase.
    pub stance: Vec<Option<StanceEstimate>>,
}

/// A leg's sections, by name.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NamedSections {
    /// Leg name.
    pub leg: String,
    /// Lift-off and touchdown, degrees of the leg's phase.
    #[serde(flatten)]
    pub sections: LegSections,
}

/// Where a stance signal puts a leg's lift-off and touchdown.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StanceEstimate {
    /// Leg name.
    pub leg: String,
    /// The joint whose signal was used.
    pub joint: String,
    /// `contact` or `load` (the femur role's load: it bears the body's weight on the ground).
    pub signal: Signal,
    /// Where the signal leaves its stance level, degrees of the leg's phase in `[0, 360)`.
    pub lift_off_deg: f64,
    /// Where it reaches its stance level, degrees of the leg's phase in `[0, 360)`.
    pub touchdown_deg: f64,
    /// Share of the cycle on the ground.
    pub stance_share: f64,
    /// Share of the profile's variance over the phase that a stance level and a swing level
    /// explain (0–1; a contact flag gives nearly 1, a load about 0.5–0.8; below 0.4 the
    /// signal is not two-level and the estimate is weak).
    pub explained: f64,
    /// Samples behind the profile.
    pub samples: u64,
}

/// The mean of a signal per [`STANCE_BIN_DEG`] bin of a leg's phase.
struct StanceProfile {
    leg: usize,
    joint: usize,
    signal: Signal,
    offset_deg: f64,
    sums: Vec<(f64, u64)>,
}

impl StanceProfile {
    /// Lift-off and touchdown from the profile of bin means: the split of the circle into two
    /// arcs that a constant on each fits best (least squares), the arc farther from zero being
    /// the stance (a contact flag or a foot force is larger there; a lift joint's load bears
    /// the body's weight there, whatever its sign, while the swing's load is the leg's own).
    /// Each boundary is then placed where the bin means cross the midpoint of the two arcs'
    /// means (linear between bin centres).
    fn estimate(&self, map: &RobotMap) -> Option<StanceEstimate> {
        let n = self.sums.len();
        let samples: u64 = self.sums.iter().map(|s| s.1).sum();
        let filled = self.sums.iter().filter(|s| s.1 > 0).count();
        if filled * 4 < n * 3 {
            return None; // fewer than three quarters of the bins seen
        }
        // Empty bins take the previous filled bin's mean (circularly).
        let first = self.sums.iter().position(|s| s.1 > 0)?;
        let mut v = vec![0.0; n];
        let mut last = self.sums[first].0 / self.sums[first].1 as f64;
        for k in 0..n {
            let i = (first + k) % n;
            let (sum, c) = self.sums[i];
            if c > 0 {
                last = sum / c as f64;
            }
            v[i] = last;
        }
        if v.iter().any(|x| !x.is_finite()) {
            return None;
        }
        // Prefix sums over two turns, for the sum of any arc.
        let mut prefix = vec![0.0; 2 * n + 1];
        for i in 0..2 * n {
            prefix[i + 1] = prefix[i] + v[i % n];
        }
        let total = prefix[n];
        // Stance arcs of STANCE_SHARE_RANGE, so that a short load peak (the leg accelerating
        // up at lift-off) is never taken for a stance.
        let lo = (STANCE_SHARE_RANGE.0 * n as f64).ceil() as usize;
        let hi = (STANCE_SHARE_RANGE.1 * n as f64).floor() as usize;
        let (mut best, mut best_score) = (None, f64::NEG_INFINITY);
        for start in 0..n {
            for len in lo..=hi {
                let s1 = prefix[start + len] - prefix[start];
                let s2 = total - s1;
                let (l1, l2) = (len as f64, (n - len) as f64);
                let (m_stance, m_swing) = (s1 / l1, s2 / l2);
                // The stance arc is the one farther from zero.
                if m_stance.abs() < m_swing.abs() {
                    continue;
                }
                // Least squares with a constant per arc: maximise Σ len·mean².
                let score = s1 * s1 / l1 + s2 * s2 / l2;
                if score > best_score {
                    best_score = score;
                    best = Some((start, len, m_stance, m_swing));
                }
            }
        }
        let (start, stance_len, m_stance, m_swing) = best?;
        if m_stance == m_swing {
            return None;
        }
        // Share of the profile's variance that the two levels explain.
        let sst = v.iter().map(|x| x * x).sum::<f64>() - total * total / n as f64;
        let explained = if sst > 0.0 {
            ((best_score - total * total / n as f64) / sst).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let mid = 0.5 * (m_stance + m_swing);
        let centre = |i: usize| (i as f64 + 0.5) * STANCE_BIN_DEG;
        // Where the means cross `mid` between bin `i` and the next.
        let crossing = |i: usize| {
            let j = (i + 1) % n;
            let (vi, vj) = (v[i], v[j]);
            let f = if vj != vi {
                (mid - vi) / (vj - vi)
            } else {
                0.5
            };
            (centre(i) + f.clamp(0.0, 1.0) * STANCE_BIN_DEG).rem_euclid(360.0)
        };
        let touchdown_deg = crossing((start + n - 1) % n);
        let lift_off_deg = crossing((start + stance_len - 1) % n);
        let stance_deg = (lift_off_deg - touchdown_deg).rem_euclid(360.0);
        Some(StanceEstimate {
            leg: map.legs[self.leg].name.clone(),
            joint: map.joints[self.joint].name.clone(),
            signal: self.signal,
            lift_off_deg,
            touchdown_deg,
            stance_share: stance_deg / 360.0,
            explained,
            samples,
        })
    }
}

/// Where a held sample goes once its cycle closes.
#[derive(Clone, Copy)]
enum Profiled {
    Plot(usize),
    Stance(usize),
    /// A load sample of this joint, for its load shape.
    Shape(usize),
}

/// The shape of one joint's load over one section of its leg's phase, over the whole run.
///
/// With `xᵢ` the signed loads (N·m) of the section's `n` samples: `signed_mean = Σxᵢ/n`,
/// `rms = √(Σxᵢ²/n)`, `peak = xᵢ` of largest `|xᵢ|` (its sign kept). The paper's
/// characteristics use `mean |x|`, which loses the sign (pushing or pulling) and the spread
/// (`rms² − signed_mean²` is the variance).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct SectionShape {
    /// Samples.
    pub samples: u64,
    /// Signed mean, N·m (`None` without samples).
    pub signed_mean_nm: Option<f64>,
    /// Root mean square, N·m.
    pub rms_nm: Option<f64>,
    /// The sample of largest magnitude, N·m, sign kept.
    pub peak_nm: Option<f64>,
}

/// One joint's load shape per section (lift, lower, support), over the run: every joint of the
/// map with a load signal, role or not (abduction and other joints the paper's
/// characteristics ignore included).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointShape {
    /// Joint name.
    pub joint: String,
    /// Its leg.
    pub leg: String,
    /// Its role (`None`: not used by the characteristics).
    pub role: Option<JointRole>,
    /// Per section, in [`Section::ALL`](terrastride_core::phase::Section::ALL) order.
    pub sections: [SectionShape; 3],
}

/// Running sums of one joint × section.
#[derive(Clone, Copy, Default)]
struct ShapeSums {
    n: u64,
    sum: f64,
    sum_sq: f64,
    peak: f64,
}

impl ShapeSums {
    fn push(&mut self, x: f64) {
        self.n += 1;
        self.sum += x;
        self.sum_sq += x * x;
        if x.abs() > self.peak.abs() {
            self.peak = x;
        }
    }

    fn shape(&self) -> SectionShape {
        let n = self.n as f64;
        let some = |v: f64| (self.n > 0).then_some(v);
        SectionShape {
            samples: self.n,
            signed_mean_nm: some(self.sum / n),
            rms_nm: some((self.sum_sq / n).sqrt()),
            peak_nm: some(self.peak),
        }
    }
}

/// Phase-domain plot data of one joint.
#[derive(Clone, Debug, Default, Serialize)]
pub struct JointPlot {
    /// Joint name.
    pub joint: String,
    /// Leg name.
    pub leg: String,
    /// The leg's sections.
    pub sections: LegSections,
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
    /// Stance profile index per joint and signal (`usize::MAX`: none), `[joint][0]` for its
    /// load, `[joint][1]` for its contact.
    stance_of_joint: Vec<[usize; 2]>,
    stance: Vec<StanceProfile>,
    plot_ring: VecDeque<(f64, f64, Profiled)>,
    plot_ring_capacity: usize,
    /// Held samples evicted from the full ring before their cycle closed.
    held_evicted: u64,
    run: RunAccumulator,
    /// Per joint and section (`[joint][section]`), the load shape's sums.
    shapes: Vec<[ShapeSums; 3]>,
    first_time_s: Option<f64>,
    rng: u64,
    /// The body's speed samples `(time s, |v| m/s)` not yet past a closed cycle.
    speed: VecDeque<(f64, f64)>,
}

impl Replay {
    /// A replay for logs described by `map`.
    pub fn new(map: &RobotMap) -> Result<Self, ReplayError> {
        let mut cfg = BinnerConfig::new(map.leg_offsets_deg());
        cfg.min_samples_per_section = map.min_samples_per_section;
        cfg.ring_capacity = map.ring_capacity;
        cfg.leg_sections = map.leg_sections();
        cfg.rate_aware = map.rate_aware;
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
                        sections: leg.sections,
                        ..JointPlot::default()
                    },
                    sums: vec![(0.0, 0); bins],
                    seen: 0,
                }
            })
            .collect();
        // The stance signals of each leg: its contact signal and its femur role's load; the
        // contact's profile is used when it has samples, else the load's.
        let mut stance_of_joint = vec![[usize::MAX; 2]; map.joints.len()];
        let mut stance = Vec::new();
        let bins = (360.0 / STANCE_BIN_DEG).round() as usize;
        for (leg, l) in map.legs.iter().enumerate() {
            let on_leg = |j: &&crate::map::JointMap| j.leg == leg;
            let contact = map
                .joints
                .iter()
                .enumerate()
                .find(|(_, j)| on_leg(j) && j.signals[Signal::Contact.index()].is_some());
            let femur = map
                .joints
                .iter()
                .enumerate()
                .find(|(_, j)| on_leg(j) && j.role == Some(JointRole::Femur));
            for (found, signal, slot) in [(contact, Signal::Contact, 1), (femur, Signal::Load, 0)] {
                let Some((joint, _)) = found else { continue };
                stance_of_joint[joint][slot] = stance.len();
                stance.push(StanceProfile {
                    leg,
                    joint,
                    signal,
                    offset_deg: l.offset_deg,
                    sums: vec![(0.0, 0); bins],
                });
            }
        }
        Ok(Self {
            shapes: vec![[ShapeSums::default(); 3]; map.joints.len()],
            run: RunAccumulator::new(map),
            stance_of_joint,
            stance,
            phase: RecoveredPhase::new(map.reference.phase.clone()),
            binner,
            reference_samples: 0,
            cycles: Vec::new(),
            reports: 0,
            plots,
            plot_of_joint,
            plot_ring: VecDeque::new(),
            plot_ring_capacity: PLOT_RING.max(2 * map.ring_capacity),
            held_evicted: 0,
            first_time_s: None,
            rng: 0x9E37_79B9_7F4A_7C15,
            speed: VecDeque::new(),
            map: map.clone(),
        })
    }

    /// Push one reading (file order). Closed cycles are handed to `on_cycle`.
    pub fn push(&mut self, r: &Reading, on_cycle: &mut impl FnMut(ReplayCycle)) {
        let first = *self.first_time_s.get_or_insert(r.time_s);
        let (joint_leg, joint_role) = {
            let j = &self.map.joints[r.joint];
            (j.leg, j.role)
        };
        if r.joint == self.map.reference.joint && r.signal == self.map.reference.signal {
            self.reference_samples += 1;
            self.phase.push(r.time_s, r.value);
        }
        let stance_slot = match r.signal {
            Signal::Load => self.stance_of_joint[r.joint][0],
            Signal::Contact => self.stance_of_joint[r.joint][1],
            _ => usize::MAX,
        };
        if stance_slot != usize::MAX && r.value.is_finite() {
            // A contact signal counts as on the ground where it is above zero (the map's
            // `zero` sets a force sensor's threshold), so the profile is the share of samples
            // on the ground: its mid-level crossing is the median touchdown and lift-off over
            // the cycles, whatever the force's shape.
            let v = match r.signal {
                Signal::Contact => f64::from(u8::from(r.value > 0.0)),
                _ => r.value,
            };
            self.hold(r.time_s, v, Profiled::Stance(stance_slot));
        }
        if r.signal == Signal::Speed && r.value.is_finite() {
            if self.speed.len() >= self.plot_ring_capacity {
                self.speed.pop_front();
                self.held_evicted += 1;
            }
            self.speed.push_back((r.time_s, r.value.abs()));
        }
        if r.signal == Signal::Load {
            if let Some(role) = joint_role {
                let s = ServoSample {
                    time_s: r.time_s,
                    leg: joint_leg as u8,
                    joint: role,
                    load_nm: r.value,
                    position_rad: f64::NAN,
                };
                // Rejections are counted by the binner.
                let _ = self.binner.buffer(&s);
            }
            if r.value.is_finite() {
                self.hold(r.time_s, r.value, Profiled::Shape(r.joint));
            }
            let p = self.plot_of_joint[r.joint];
            if p != usize::MAX {
                if r.time_s - first <= PLOT_TIME_WINDOW_S {
                    self.plots[p].plot.time_series.push((r.time_s, r.value));
                }
                self.hold(r.time_s, r.value, Profiled::Plot(p));
            }
        }
        self.drain(on_cycle);
    }

    /// Hold a sample for the phase plot or a stance profile until its cycle closes.
    fn hold(&mut self, time_s: f64, value: f64, to: Profiled) {
        if self.plot_ring.len() >= self.plot_ring_capacity {
            self.plot_ring.pop_front();
            self.held_evicted += 1;
        }
        self.plot_ring.push_back((time_s, value, to));
    }

    fn drain(&mut self, on_cycle: &mut impl FnMut(ReplayCycle)) {
        while let Some(c) = self.phase.pop_closed() {
            self.cycles.push(c);
            self.phase_plot(&c);
            let walked = distance_walked_m(
                self.speed.iter(),
                c.start_s,
                c.end_s,
                self.map.cleaning.gap_s,
            );
            // Keep the last sample before the cycle's end: the next cycle interpolates from it.
            while self.speed.len() > 1 && self.speed[1].0 <= c.end_s {
                self.speed.pop_front();
            }
            for characteristics in self.binner.cycle_closed(&c) {
                self.reports += 1;
                let reference = (characteristics.cycle == c.index).then_some(c);
                let cycle = ReplayCycle {
                    distance_m: reference.and(walked),
                    reference,
                    characteristics,
                };
                if cycle.reference.is_some() {
                    self.run.push(&cycle.characteristics);
                    if let Some(d) = cycle.distance_m {
                        self.run.push_walked(&cycle.characteristics, d);
                    }
                }
                on_cycle(cycle);
            }
        }
    }

    fn phase_plot(&mut self, c: &ClosedCycle) {
        while let Some(&(t, load, to)) = self.plot_ring.front() {
            if t >= c.end_s {
                break;
            }
            self.plot_ring.pop_front();
            let p = match to {
                Profiled::Plot(p) => p,
                Profiled::Stance(i) => {
                    let st = &mut self.stance[i];
                    if let Some(lp) = c.phase_of(t).and_then(|ph| ph.leg_phase(st.offset_deg)) {
                        let bin = ((lp.deg() / STANCE_BIN_DEG) as usize).min(st.sums.len() - 1);
                        st.sums[bin].0 += load;
                        st.sums[bin].1 += 1;
                    }
                    continue;
                }
                Profiled::Shape(j) => {
                    let leg = &self.map.legs[self.map.joints[j].leg];
                    let section = c
                        .phase_of(t)
                        .and_then(|ph| ph.leg_phase(leg.offset_deg))
                        .and_then(|lp| leg.sections.section_of(lp.deg()));
                    if let Some(sec) = section {
                        self.shapes[j][sec.index()].push(load);
                    }
                    continue;
                }
            };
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
            run: self.run.finish(),
            held_evicted: self.held_evicted,
            shapes: self
                .map
                .joints
                .iter()
                .zip(&self.shapes)
                .filter(|(j, _)| j.signals[Signal::Load.index()].is_some())
                .map(|(j, sums)| JointShape {
                    joint: j.name.clone(),
                    leg: self.map.legs[j.leg].name.clone(),
                    role: j.role,
                    sections: [sums[0].shape(), sums[1].shape(), sums[2].shape()],
                })
                .collect(),
            sections: self
                .map
                .legs
                .iter()
                .map(|l| NamedSections {
                    leg: l.name.clone(),
                    sections: l.sections,
                })
                .collect(),
            stance: {
                // Profiles are in leg order, each leg's contact before its load.
                let mut per_leg: Vec<Option<StanceEstimate>> = vec![None; self.map.legs.len()];
                for p in &self.stance {
                    if per_leg[p.leg].is_none() {
                        per_leg[p.leg] = p.estimate(&self.map);
                    }
                }
                per_leg
            },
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
    let replay = drive(map, |row| log.next_row(row), &mut on_cycle)?;
    Ok(replay.finish(log.counters().clone(), &mut on_cycle))
}

/// Push every row a reader gives (`next_row` fills it, `Ok(false)` at the end) through a new
/// replay for `map`.
fn drive<E>(
    map: &RobotMap,
    mut next_row: impl FnMut(&mut Vec<Reading>) -> Result<bool, E>,
    on_cycle: &mut impl FnMut(ReplayCycle),
) -> Result<Replay, ReplayError>
where
    ReplayError: From<E>,
{
    let mut replay = Replay::new(map)?;
    let mut row = Vec::with_capacity(map.joints.len() * Signal::COUNT);
    while next_row(&mut row)? {
        for r in &row {
            replay.push(r, on_cycle);
        }
    }
    Ok(replay)
}

/// Replay a ROS 2 bag ([`crate::rosbag`]): its `JointState` messages (and its odometry,
/// where the map carries the body's speed) on the `topics` chosen, or the bag's only ones of
/// their types, through `map`, every closed cycle to `on_cycle`; the summary and the plot
/// data. The same samples as a CSV give the same cycles.
pub fn replay_bag(
    path: &std::path::Path,
    map: &RobotMap,
    topics: BagTopics,
    mut on_cycle: impl FnMut(ReplayCycle),
) -> Result<(ReplaySummary, PhasePlotData), ReplayError> {
    let mut log = BagLog::open(path, map, topics)?;
    let replay = drive(map, |row| log.next_row(row), &mut on_cycle)?;
    Ok(replay.finish(log.counters().clone(), &mut on_cycle))
}
