//! Phase binning and per-cycle characteristics (paper §3.1–3.2).
//!
//! [`PhaseBinner`] sorts servo samples by leg, joint role and section of the leg's own gait
//! phase ([`Section`]: in the paper lift `[0°, 90°)`, lower `[90°, 180°)`, support `[180°,
//! 360°)`; for another robot or gait wherever its [`LegSections`] put lift-off and
//! touchdown, [`BinnerConfig::leg_sections`]), keeps a
//! running count, mean and variance of `|load|` (Welford) in each bin without allocating per
//! sample, and at the close of every gait cycle turns them into the paper's characteristics,
//! per leg and for the robot:
//!
//! | characteristic | joint | sections | value | unit |
//! | --- | --- | --- | --- | --- |
//! | resistance | coxa | lift + lower | mean \|load\| | N·m |
//! | sinkage | femur | lower + support | mean \|load\| | N·m |
//! | slippage | coxa | support | 1 / mean \|load\| | 1/(N·m) |
//!
//! "Mean" is the mean of all samples recorded in the sections (paper §3.2: "the mean average
//! of all the torque data recorded during the relevant section"), i.e. the sections' samples
//! are pooled. The robot's value is the mean over the legs that have a value.
//!
//! Every value is an [`Estimate`] carrying its sample count, standard error and a 95 %
//! interval: for a mean, `mean ± t₀.₉₇₅(n−1) · s/√n` (Student t, s the sample standard
//! deviation); for slippage, the mean's interval mapped through `1/x` (exact, since `1/x` is
//! monotonic), with the standard error by the delta method (`se/mean²`); for the robot, the
//! mean of the legs' values with `se = √(Σ seᵢ²)/L` and Welch–Satterthwaite degrees of freedom.
//! Lower bounds are clamped at 0 (all three are non-negative). The intervals assume the
//! samples in a bin are independent draws, which holds when the sampling instants are spread
//! over the section; they describe the uncertainty of this cycle's value, not terrain
//! variation between cycles.
//!
//! A characteristic has **no value** (`None`, never zero) in a cycle when any of its sections
//! has fewer than [`BinnerConfig::min_samples_per_section`] samples. A mean |load| below
//! [`BinnerConfig::slippage_floor_nm`] is taken as the floor for slippage, so that a foot that
//! reads zero load gives a large, finite slippage instead of infinity.
//!
//! Leg cycles: a sample's leg phase is the reference phase plus the leg's offset in
//! `[0°, 360°)` ([`GaitPhase::leg_phase`]), and it is binned into that *leg* cycle. Leg cycle
//! `k` has ended by the end of reference cycle `k`, so closing reference cycle `k` emits every
//! leg's cycle `k` (for a leg at 180° its lift and lower happened in the second half of
//! reference cycle `k − 1`). Up to four leg cycles are open at a time. With sections other
//! than the paper's, a leg cycle runs from the leg's lift-off to its next lift-off: its phase
//! is the reference phase plus `(offset − lift_off) mod 360`, so the same holds.
//!
//! Two ways to feed it:
//!
//! * **Phase known at arrival** (the CPG's phase, [`CpgPhase`]): [`PhaseBinner::push`] each
//!   sample with the reference phase at its own timestamp, and call
//!   [`PhaseBinner::close_through`] once the reference phase has passed the end of a cycle by
//!   the telemetry latency (later samples of a closed cycle are rejected as `late`).
//! * **Phase recovered from the wave** ([`RecoveredPhase`]): [`PhaseBinner::buffer`] each
//!   sample into a ring preallocated at construction
//!   ([`BinnerConfig::ring_capacity`] samples), and hand every [`ClosedCycle`] to
//!   [`PhaseBinner::cycle_closed`], which phases and bins the buffered samples of `[start,
//!   end)`, counts older ones as `unphased`, keeps newer ones, and closes the cycle. When the
//!   ring is full the **oldest** buffered sample is evicted and counted as `overflow` (the
//!   newest data is the likeliest to be phased; an old sample still buffered is one whose
//!   cycle never closed).
//!
//! Samples with a non-finite time or load, an absurd load (above
//! [`BinnerConfig::max_abs_load_nm`]), an unknown leg, or a timestamp equal to (duplicate) or
//! older than (out of order) the last accepted sample of the same servo are counted and
//! skipped; nothing panics and nothing reaches the statistics that could make them non-finite.
//! The counters always satisfy `pushed = binned + pending + rejected.total()`
//! ([`BinnerCounters`]).
//!
//! ```
//! use terrastride_core::binner::{BinnerConfig, PhaseBinner};
//! use terrastride_core::phase::{CpgPhase, GaitPhase};
//! use terrastride_core::telemetry::{JointRole, ServoSample};
//!
//! // Two legs in opposite tripods, a 1 Hz CPG, telemetry at 20 Hz.
//! let mut binner = PhaseBinner::new(BinnerConfig::new(vec![0.0, 180.0])).unwrap();
//! let mut cpg = CpgPhase::new(8);
//! cpg.push_segment(0.0, GaitPhase::ZERO, 1.0).unwrap();
//! let mut reports = Vec::new();
//! for i in 0..80 {
//!     let t = i as f64 / 20.0;
//!     let phase = cpg.phase_at(t);
//!     for leg in 0..2u8 {
//!         let leg_deg = phase.unwrap().leg_phase([0.0, 180.0][leg as usize]).unwrap().deg();
//!         // Coxa: 0.2 N·m in swing, −0.5 N·m (pushing back) in support; femur 0.3 N·m.
//!         let coxa = if leg_deg < 180.0 { 0.2 } else { -0.5 };
//!         for (joint, load_nm) in [(JointRole::Coxa, coxa), (JointRole::Femur, 0.3)] {
//!             let s = ServoSample { time_s: t, leg, joint, load_nm, position_rad: 0.0 };
//!             binner.push(&s, phase).unwrap();
//!         }
//!     }
//!     // Close every cycle that ended more than 0.1 s ago.
//!     if let Some(p) = cpg.phase_at(t - 0.1) {
//!         reports.extend(binner.close_through(p.cycle() - 1));
//!     }
//! }
//! let c1 = &reports[1]; // cycle 1: both legs complete
//! let r = c1.robot.resistance.unwrap();
//! assert!((r.value - 0.2).abs() < 1e-12 && r.legs == 2);
//! assert!((c1.robot.slippage.unwrap().value - 2.0).abs() < 1e-12); // 1 / 0.5 N·m
//! assert_eq!(c1.legs[0].sinkage.unwrap().samples, 15); // lower + support at 20 Hz
//! // Cycle 0 of the 180° leg began before the record: its swing has no samples.
//! assert!(reports[0].legs[1].resistance.is_none());
//! let n = binner.counters();
//! assert_eq!(n.pushed, n.binned + n.pending + n.rejected.total());
//! ```
//!
//! [`CpgPhase`]: crate::phase::CpgPhase
//! [`RecoveredPhase`]: crate::phase::RecoveredPhase

use alloc::collections::VecDeque;
use alloc::vec;
use alloc::vec::Vec;

use serde::{Deserialize, Serialize};

use crate::characteristics::{Characteristic, PerCharacteristic};
use crate::math::Float;
use crate::phase::{ClosedCycle, GaitPhase, LegSections, Section, SectionsError};
use crate::telemetry::{JointRole, ServoSample};

/// Leg cycles open at a time.
const SLOTS: usize = 4;
const ROLES: usize = 3;
const SECTIONS: usize = 3;
const BINS_PER_LEG: usize = ROLES * SECTIONS;

// ---------------------------------------------------------------------------------------------
// Running statistics
// ---------------------------------------------------------------------------------------------

/// Count, mean and variance of a stream (Welford's algorithm; merge by Chan et al.).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunningStats {
    count: u64,
    mean: f64,
    m2: f64,
}

impl RunningStats {
    /// No samples.
    pub const EMPTY: RunningStats = RunningStats {
        count: 0,
        mean: 0.0,
        m2: 0.0,
    };

    /// Add a sample (the caller guarantees it is finite).
    pub fn push(&mut self, x: f64) {
        self.count += 1;
        let d = x - self.mean;
        self.mean += d / self.count as f64;
        self.m2 += d * (x - self.mean);
    }

    /// The statistics of both streams together.
    pub fn merged(&self, other: &RunningStats) -> RunningStats {
        if self.count == 0 {
            return *other;
        }
        if other.count == 0 {
            return *self;
        }
        let n = self.count + other.count;
        let (na, nb, nf) = (self.count as f64, other.count as f64, n as f64);
        let d = other.mean - self.mean;
        RunningStats {
            count: n,
            mean: self.mean + d * nb / nf,
            m2: self.m2 + other.m2 + d * d * na * nb / nf,
        }
    }

    /// Number of samples.
    pub const fn count(&self) -> u64 {
        self.count
    }

    /// Mean (0 when empty).
    pub const fn mean(&self) -> f64 {
        self.mean
    }

    /// Sample variance (`n − 1` denominator); `None` with fewer than two samples.
    pub fn variance(&self) -> Option<f64> {
        (self.count >= 2).then(|| (self.m2 / (self.count - 1) as f64).max(0.0))
    }
}

// ---------------------------------------------------------------------------------------------
// Output
// ---------------------------------------------------------------------------------------------

/// One characteristic's value in one cycle, with the evidence behind it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The value: N·m for resistance and sinkage, 1/(N·m) for slippage.
    pub value: f64,
    /// Standard error of `value`, same unit.
    pub std_err: f64,
    /// Lower end of the 95 % interval.
    pub ci95_lo: f64,
    /// Upper end of the 95 % interval.
    pub ci95_hi: f64,
    /// Degrees of freedom behind the interval (`n − 1`, or Welch–Satterthwaite for the robot).
    pub dof: f64,
    /// Samples behind the value (all legs for the robot).
    pub samples: u64,
    /// Legs behind the value (1 per leg).
    pub legs: u8,
}

impl Estimate {
    /// Whether `x` lies in the 95 % interval.
    pub fn covers(&self, x: f64) -> bool {
        x >= self.ci95_lo && x <= self.ci95_hi
    }
}

/// The characteristics of one gait cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleCharacteristics {
    /// Cycle index (each leg's own cycle of this index; see the module docs).
    pub cycle: i64,
    /// The robot's: per characteristic, the mean over the legs that have a value.
    pub robot: PerCharacteristic<Option<Estimate>>,
    /// Per leg, in leg order.
    pub legs: Vec<PerCharacteristic<Option<Estimate>>>,
    /// Samples binned per leg, `[role][section]` ([`JointRole::index`], [`Section::index`]).
    pub section_counts: Vec<[[u32; SECTIONS]; ROLES]>,
    /// All samples binned in this cycle.
    pub samples: u64,
}

// ---------------------------------------------------------------------------------------------
// Configuration, errors, counters
// ---------------------------------------------------------------------------------------------

/// Configuration of a [`PhaseBinner`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BinnerConfig {
    /// Each leg's phase offset in the gait, degrees (tripod: 0 or 180), in leg order; wrapped
    /// into `[0, 360)`. The number of legs is its length (1–255).
    pub leg_offsets_deg: Vec<f64>,
    /// A characteristic needs at least this many samples in each of its sections in the cycle,
    /// else it has no value (default 2; at least 1, and a value needs 2 samples in total for
    /// its interval).
    pub min_samples_per_section: u32,
    /// Loads with a larger magnitude are decoding errors and are rejected, N·m (default 100;
    /// the AX-12A stalls at 1.5 N·m).
    pub max_abs_load_nm: f64,
    /// Slippage is `1 / max(mean |load|, floor)`, N·m (default 10⁻³, below one AX-12A load
    /// step of 1.5/1023 N·m).
    pub slippage_floor_nm: f64,
    /// Capacity of the ring that holds samples until their recovered cycle closes (default
    /// 4096: over 7 s of 18 servos at 30 Hz).
    pub ring_capacity: usize,
    /// Where each leg's foot lifts off and touches down in its own phase, in leg order
    /// (empty, the default: the paper's [`LegSections::PAPER`] for every leg). A leg cycle
    /// runs from lift-off to lift-off, so that one step's lift, lower and support always fall
    /// in the same cycle's report.
    #[serde(default)]
    pub leg_sections: Vec<LegSections>,
    /// Rate-aware minimum (default off): a section needs `min(min_samples_per_section,
    /// ⌊½ · n · share⌋)` samples, where `n` is the joint's samples in that leg cycle (all
    /// three sections) and `share` the section's share of the cycle — so a fast gait logged
    /// slowly still gives a value from the samples there are, with the wider interval of its
    /// few samples, where a fixed minimum would leave almost every cycle without one. A
    /// characteristic always needs two samples in all for its interval.
    #[serde(default)]
    pub rate_aware: bool,
}

impl BinnerConfig {
    /// Defaults for legs with the given gait offsets.
    pub fn new(leg_offsets_deg: Vec<f64>) -> Self {
        Self {
            leg_offsets_deg,
            min_samples_per_section: 2,
            max_abs_load_nm: 100.0,
            slippage_floor_nm: 1e-3,
            ring_capacity: 4096,
            leg_sections: Vec::new(),
            rate_aware: false,
        }
    }
}

/// A configuration the binner cannot work with.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BinnerError {
    /// Leg count outside 1–255.
    #[error("{legs} legs: need 1 to 255")]
    LegCount {
        /// The number given.
        legs: usize,
    },
    /// A leg offset that is NaN or infinite.
    #[error("leg {leg}: offset {offset_deg}° is not finite")]
    LegOffset {
        /// The leg.
        leg: usize,
        /// The offset given.
        offset_deg: f64,
    },
    /// A leg's sections are not usable, or there are not as many as legs.
    #[error("leg {leg}: sections: {source}")]
    Sections {
        /// The leg.
        leg: usize,
        /// Why.
        #[source]
        source: SectionsError,
    },
    /// `leg_sections` is neither empty nor one per leg.
    #[error("{given} leg sections for {legs} legs")]
    SectionsCount {
        /// Sections given.
        given: usize,
        /// Legs.
        legs: usize,
    },
    /// A bound that must be finite and positive is not.
    #[error("{what} must be finite and > 0, got {value}")]
    Bound {
        /// Which one.
        what: &'static str,
        /// The value given.
        value: f64,
    },
}

/// Why a sample was not binned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rejection {
    /// The timestamp is NaN or infinite.
    NonFiniteTime,
    /// The load is NaN or infinite.
    NonFiniteLoad,
    /// `|load| > max_abs_load_nm`.
    LoadOutOfRange,
    /// The leg index is not configured.
    UnknownLeg,
    /// Same timestamp as the last accepted sample of this servo.
    Duplicate,
    /// Older than the last accepted sample of this servo.
    OutOfOrder,
    /// No phase for the sample's time (none given, or outside any recovered cycle).
    Unphased,
    /// Its leg cycle has already been closed.
    Late,
    /// Its leg cycle is more than four cycles ahead of the oldest open one.
    AheadOfWindow,
    /// Evicted from the full ring before its cycle closed.
    Overflow,
}

/// Rejected samples by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectCounts {
    /// See [`Rejection::NonFiniteTime`].
    pub non_finite_time: u64,
    /// See [`Rejection::NonFiniteLoad`].
    pub non_finite_load: u64,
    /// See [`Rejection::LoadOutOfRange`].
    pub load_out_of_range: u64,
    /// See [`Rejection::UnknownLeg`].
    pub unknown_leg: u64,
    /// See [`Rejection::Duplicate`].
    pub duplicate: u64,
    /// See [`Rejection::OutOfOrder`].
    pub out_of_order: u64,
    /// See [`Rejection::Unphased`].
    pub unphased: u64,
    /// See [`Rejection::Late`].
    pub late: u64,
    /// See [`Rejection::AheadOfWindow`].
    pub ahead_of_window: u64,
    /// See [`Rejection::Overflow`].
    pub overflow: u64,
}

impl RejectCounts {
    /// All rejections.
    pub fn total(&self) -> u64 {
        self.non_finite_time
            + self.non_finite_load
            + self.load_out_of_range
            + self.unknown_leg
            + self.duplicate
            + self.out_of_order
            + self.unphased
            + self.late
            + self.ahead_of_window
            + self.overflow
    }

    /// The count for one reason.
    pub fn get(&self, r: Rejection) -> u64 {
        match r {
            Rejection::NonFiniteTime => self.non_finite_time,
            Rejection::NonFiniteLoad => self.non_finite_load,
            Rejection::LoadOutOfRange => self.load_out_of_range,
            Rejection::UnknownLeg => self.unknown_leg,
            Rejection::Duplicate => self.duplicate,
            Rejection::OutOfOrder => self.out_of_order,
            Rejection::Unphased => self.unphased,
            Rejection::Late => self.late,
            Rejection::AheadOfWindow => self.ahead_of_window,
            Rejection::Overflow => self.overflow,
        }
    }

    fn count(&mut self, r: Rejection) {
        let c = match r {
            Rejection::NonFiniteTime => &mut self.non_finite_time,
            Rejection::NonFiniteLoad => &mut self.non_finite_load,
            Rejection::LoadOutOfRange => &mut self.load_out_of_range,
            Rejection::UnknownLeg => &mut self.unknown_leg,
            Rejection::Duplicate => &mut self.duplicate,
            Rejection::OutOfOrder => &mut self.out_of_order,
            Rejection::Unphased => &mut self.unphased,
            Rejection::Late => &mut self.late,
            Rejection::AheadOfWindow => &mut self.ahead_of_window,
            Rejection::Overflow => &mut self.overflow,
        };
        *c += 1;
    }
}

/// What became of the samples. Invariant: `pushed = binned + pending + rejected.total()`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BinnerCounters {
    /// Samples handed to [`PhaseBinner::push`], [`PhaseBinner::push_leg_phase`] or
    /// [`PhaseBinner::buffer`].
    pub pushed: u64,
    /// Samples in the statistics.
    pub binned: u64,
    /// Samples in the ring, waiting for their cycle to close.
    pub pending: u64,
    /// Samples skipped, by reason.
    pub rejected: RejectCounts,
    /// Cycles handed to [`PhaseBinner::cycle_closed`] with non-finite or empty bounds (ignored).
    pub invalid_cycles: u64,
    /// Cycle reports emitted.
    pub cycles_emitted: u64,
    /// Leg cycles, per characteristic, where its joint had samples but too few in one of
    /// its sections (or fewer than two in all) for a value.
    pub too_few_samples: PerCharacteristic<u64>,
}

// ---------------------------------------------------------------------------------------------
// The binner
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Debug)]
struct Slot {
    cycle: i64,
    used: bool,
    bins: Vec<RunningStats>,
}

/// Per-leg, per-joint, per-section running statistics of |load|, and the characteristics of
/// every closed gait cycle. See the [module documentation](self).
#[derive(Clone, Debug)]
pub struct PhaseBinner {
    cfg: BinnerConfig,
    legs: usize,
    /// Per leg: `(offset − lift_off) mod 360`, the reference-to-step offset, degrees.
    step_offsets_deg: Vec<f64>,
    /// Per leg: the swing's length, degrees.
    swings_deg: Vec<f64>,
    last_time: Vec<f64>,
    slots: Vec<Slot>,
    base: Option<i64>,
    ring: VecDeque<ServoSample>,
    counters: BinnerCounters,
}

impl PhaseBinner {
    /// A binner with all memory allocated up front.
    pub fn new(cfg: BinnerConfig) -> Result<Self, BinnerError> {
        let mut cfg = cfg;
        let legs = cfg.leg_offsets_deg.len();
        if legs == 0 || legs > u8::MAX as usize {
            return Err(BinnerError::LegCount { legs });
        }
        for (leg, o) in cfg.leg_offsets_deg.iter_mut().enumerate() {
            match GaitPhase::new(0, *o) {
                Some(p) => *o = p.deg(),
                None => {
                    return Err(BinnerError::LegOffset {
                        leg,
                        offset_deg: *o,
                    });
                }
            }
        }
        for (what, value) in [
            ("max_abs_load_nm", cfg.max_abs_load_nm),
            ("slippage_floor_nm", cfg.slippage_floor_nm),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(BinnerError::Bound { what, value });
            }
        }
        cfg.min_samples_per_section = cfg.min_samples_per_section.max(1);
        if !cfg.leg_sections.is_empty() && cfg.leg_sections.len() != legs {
            return Err(BinnerError::SectionsCount {
                given: cfg.leg_sections.len(),
                legs,
            });
        }
        let mut step_offsets_deg = Vec::with_capacity(legs);
        let mut swings_deg = Vec::with_capacity(legs);
        for leg in 0..legs {
            let sec = cfg
                .leg_sections
                .get(leg)
                .copied()
                .unwrap_or(LegSections::PAPER);
            sec.validate()
                .map_err(|source| BinnerError::Sections { leg, source })?;
            let step = GaitPhase::new(0, cfg.leg_offsets_deg[leg] - sec.lift_off_deg)
                .map_or(0.0, GaitPhase::deg);
            step_offsets_deg.push(step);
            swings_deg.push(sec.swing_deg());
        }
        let slot = Slot {
            cycle: 0,
            used: false,
            bins: vec![RunningStats::EMPTY; legs * BINS_PER_LEG],
        };
        Ok(Self {
            legs,
            step_offsets_deg,
            swings_deg,
            last_time: vec![f64::NAN; legs * ROLES],
            slots: vec![slot; SLOTS],
            base: None,
            ring: VecDeque::with_capacity(cfg.ring_capacity),
            counters: BinnerCounters::default(),
            cfg,
        })
    }

    /// The configuration in use (offsets wrapped).
    pub fn config(&self) -> &BinnerConfig {
        &self.cfg
    }

    /// Number of legs.
    pub fn legs(&self) -> usize {
        self.legs
    }

    /// The counters (with `pending` up to date).
    pub fn counters(&self) -> BinnerCounters {
        let mut c = self.counters;
        c.pending = self.ring.len() as u64;
        c
    }

    /// The oldest leg cycle still open, once any sample or close has fixed it.
    pub fn oldest_open_cycle(&self) -> Option<i64> {
        self.base
    }

    /// Bin a sample with the *reference* phase at its timestamp (`None`: no phase known, the
    /// sample is counted as unphased). The leg's offset is added here.
    pub fn push(
        &mut self,
        sample: &ServoSample,
        ref_phase: Option<GaitPhase>,
    ) -> Result<(), Rejection> {
        self.counters.pushed += 1;
        let r = self.validate(sample).and_then(|()| {
            let ref_phase = ref_phase.ok_or(Rejection::Unphased)?;
            let offset = self.step_offsets_deg[sample.leg as usize];
            let step = ref_phase.leg_phase(offset).ok_or(Rejection::Unphased)?;
            self.bin(sample, step, ref_phase.cycle())
        });
        self.tally(r)
    }

    /// Bin a sample with the leg's *own* phase at its timestamp (the offset already added).
    pub fn push_leg_phase(
        &mut self,
        sample: &ServoSample,
        leg_phase: Option<GaitPhase>,
    ) -> Result<(), Rejection> {
        self.counters.pushed += 1;
        let r = self.validate(sample).and_then(|()| {
            let leg_phase = leg_phase.ok_or(Rejection::Unphased)?;
            let leg = sample.leg as usize;
            let step = leg_phase
                .advanced_by_deg(self.step_offsets_deg[leg] - self.cfg.leg_offsets_deg[leg])
                .ok_or(Rejection::Unphased)?;
            // The reference cycle is this one or the one before (offsets in [0, 360)).
            self.bin(sample, step, step.cycle().saturating_sub(1))
        });
        self.tally(r)
    }

    /// Hold a sample in the ring until the recovered cycle containing its timestamp closes
    /// ([`PhaseBinner::cycle_closed`]). Invalid samples are rejected at once; when the ring is
    /// full the oldest held sample is evicted and counted as [`Rejection::Overflow`].
    pub fn buffer(&mut self, sample: &ServoSample) -> Result<(), Rejection> {
        self.counters.pushed += 1;
        if let Err(r) = self.validate(sample) {
            return self.tally(Err(r));
        }
        if self.cfg.ring_capacity == 0 {
            return self.tally(Err(Rejection::Overflow));
        }
        if self.ring.len() >= self.cfg.ring_capacity {
            self.ring.pop_front();
            self.counters.rejected.count(Rejection::Overflow);
        }
        self.ring.push_back(*sample);
        Ok(())
    }

    /// A recovered reference cycle has closed: bin the buffered samples in `[start, end)` with
    /// phase `(index, 360·(t − start)/(end − start))`, count older buffered samples as
    /// unphased, keep newer ones, then [`close_through`](PhaseBinner::close_through) the
    /// cycle's index. A cycle with non-finite or empty bounds is counted and ignored.
    pub fn cycle_closed(&mut self, cycle: &ClosedCycle) -> Vec<CycleCharacteristics> {
        if !(cycle.start_s.is_finite() && cycle.end_s.is_finite() && cycle.end_s > cycle.start_s) {
            self.counters.invalid_cycles += 1;
            return Vec::new();
        }
        let mut ring = core::mem::take(&mut self.ring);
        ring.retain(|s| {
            if s.time_s >= cycle.end_s {
                return true;
            }
            let r = match cycle.phase_of(s.time_s) {
                None => Err(Rejection::Unphased),
                Some(ref_phase) => {
                    let offset = self.step_offsets_deg[s.leg as usize];
                    match ref_phase.leg_phase(offset) {
                        Some(lp) => self.bin(s, lp, ref_phase.cycle()),
                        None => Err(Rejection::Unphased),
                    }
                }
            };
            let _ = self.tally(r);
            false
        });
        self.ring = ring;
        self.close_through(cycle.index)
    }

    /// Count every buffered sample as unphased and empty the ring (e.g. at the end of a log).
    pub fn discard_pending(&mut self) {
        for _ in 0..self.ring.len() {
            self.counters.rejected.count(Rejection::Unphased);
        }
        self.ring.clear();
    }

    /// Close every open leg cycle up to and including `cycle` and return their reports,
    /// oldest first, one per cycle that was open (a cycle without samples gives a report
    /// whose values are all `None`). Samples for closed cycles are rejected as late from now
    /// on. Allocates the reports (once per cycle), never per sample.
    pub fn close_through(&mut self, cycle: i64) -> Vec<CycleCharacteristics> {
        // Indices saturate at i64::MAX; that last one can never be closed.
        let cycle = cycle.min(i64::MAX - 1);
        let Some(base) = self.base else {
            self.base = Some(cycle.saturating_add(1));
            return Vec::new();
        };
        if cycle < base {
            return Vec::new();
        }
        let last = cycle.min(base.saturating_add(SLOTS as i64 - 1));
        let mut out = Vec::with_capacity((last - base + 1) as usize);
        let mut c = base;
        loop {
            let i = slot_index(c);
            let report = {
                let slot = &self.slots[i];
                let bins: &[RunningStats] = if slot.used && slot.cycle == c {
                    &slot.bins
                } else {
                    &[]
                };
                self.report(c, bins)
            };
            for (leg, values) in report.legs.iter().enumerate() {
                let counts = &report.section_counts[leg];
                for ch in Characteristic::ALL {
                    let role = match ch {
                        Characteristic::Sinkage => JointRole::Femur,
                        _ => JointRole::Coxa,
                    };
                    let had = counts[role.index()].iter().any(|&n| n > 0);
                    if had && values.get(ch).is_none() {
                        *self.counters.too_few_samples.get_mut(ch) += 1;
                    }
                }
            }
            self.slots[i].used = false;
            out.push(report);
            if c >= last {
                break;
            }
            c += 1;
        }
        self.counters.cycles_emitted += out.len() as u64;
        self.base = Some(cycle.saturating_add(1));
        out
    }

    // -- internals ------------------------------------------------------------------------

    fn tally(&mut self, r: Result<(), Rejection>) -> Result<(), Rejection> {
        match r {
            Ok(()) => self.counters.binned += 1,
            Err(e) => self.counters.rejected.count(e),
        }
        r
    }

    fn validate(&mut self, s: &ServoSample) -> Result<(), Rejection> {
        if !s.time_s.is_finite() {
            return Err(Rejection::NonFiniteTime);
        }
        if !s.load_nm.is_finite() {
            return Err(Rejection::NonFiniteLoad);
        }
        if Float::abs(s.load_nm) > self.cfg.max_abs_load_nm {
            return Err(Rejection::LoadOutOfRange);
        }
        let leg = s.leg as usize;
        if leg >= self.legs {
            return Err(Rejection::UnknownLeg);
        }
        let servo = leg * ROLES + s.joint.index();
        let last = self.last_time[servo];
        if s.time_s == last {
            return Err(Rejection::Duplicate);
        }
        if s.time_s < last {
            return Err(Rejection::OutOfOrder);
        }
        self.last_time[servo] = s.time_s;
        Ok(())
    }

    /// Bin a validated sample into its leg cycle by its step phase (the leg's phase from its
    /// lift-off); `ref_floor` is a reference cycle at or before the leg cycle, used to
    /// (re)start the window.
    fn bin(&mut self, s: &ServoSample, step: GaitPhase, ref_floor: i64) -> Result<(), Rejection> {
        let c = step.cycle();
        let base = *self.base.get_or_insert(ref_floor.min(c));
        if c < base {
            return Err(Rejection::Late);
        }
        if c.saturating_sub(base) >= SLOTS as i64 {
            if self.slots.iter().any(|s| s.used) {
                return Err(Rejection::AheadOfWindow);
            }
            // Nothing open: move the window (the skipped cycles had no samples).
            self.base = Some(ref_floor.min(c));
        }
        let slot = &mut self.slots[slot_index(c)];
        if !slot.used || slot.cycle != c {
            slot.cycle = c;
            slot.used = true;
            slot.bins.fill(RunningStats::EMPTY);
        }
        let bin = s.leg as usize * BINS_PER_LEG
            + s.joint.index() * SECTIONS
            + Section::of_step(step.deg(), self.swings_deg[s.leg as usize]).index();
        slot.bins[bin].push(Float::abs(s.load_nm));
        Ok(())
    }

    fn report(&self, cycle: i64, bins: &[RunningStats]) -> CycleCharacteristics {
        let get = |leg: usize, role: JointRole, sec: Section| -> RunningStats {
            bins.get(leg * BINS_PER_LEG + role.index() * SECTIONS + sec.index())
                .copied()
                .unwrap_or(RunningStats::EMPTY)
        };
        let min = u64::from(self.cfg.min_samples_per_section);
        let required = |leg: usize, role: JointRole, sec: Section| -> u64 {
            if !self.cfg.rate_aware {
                return min;
            }
            let n: u64 = Section::ALL
                .iter()
                .map(|&s| get(leg, role, s).count())
                .sum();
            let swing = self.swings_deg[leg] / 360.0;
            let share = match sec {
                Section::Lift | Section::Lower => 0.5 * swing,
                Section::Support => 1.0 - swing,
            };
            min.min(Float::floor(0.5 * n as f64 * share) as u64)
        };
        let pooled = |leg: usize, role: JointRole, secs: &[Section]| -> Option<RunningStats> {
            let mut acc = RunningStats::EMPTY;
            for &sec in secs {
                let st = get(leg, role, sec);
                if st.count() < required(leg, role, sec) {
                    return None;
                }
                acc = acc.merged(&st);
            }
            (acc.count() >= 2).then_some(acc)
        };
        let floor = self.cfg.slippage_floor_nm;
        let mut legs = Vec::with_capacity(self.legs);
        let mut section_counts = Vec::with_capacity(self.legs);
        let mut samples = 0u64;
        for leg in 0..self.legs {
            let mut counts = [[0u32; SECTIONS]; ROLES];
            for role in JointRole::ALL {
                for sec in Section::ALL {
                    let n = get(leg, role, sec).count();
                    samples += n;
                    counts[role.index()][sec.index()] = u32::try_from(n).unwrap_or(u32::MAX);
                }
            }
            section_counts.push(counts);
            legs.push(PerCharacteristic::from_fn(|c| match c {
                Characteristic::Resistance => {
                    pooled(leg, JointRole::Coxa, &[Section::Lift, Section::Lower])
                        .and_then(mean_estimate)
                }
                Characteristic::Sinkage => {
                    pooled(leg, JointRole::Femur, &[Section::Lower, Section::Support])
                        .and_then(mean_estimate)
                }
                Characteristic::Slippage => pooled(leg, JointRole::Coxa, &[Section::Support])
                    .and_then(mean_estimate)
                    .map(|m| inverse_estimate(m, floor)),
            }));
        }
        let robot =
            PerCharacteristic::from_fn(|c| robot_estimate(legs.iter().filter_map(|l| *l.get(c))));
        CycleCharacteristics {
            cycle,
            robot,
            legs,
            section_counts,
            samples,
        }
    }
}

fn slot_index(cycle: i64) -> usize {
    cycle.rem_euclid(SLOTS as i64) as usize
}

/// Mean with a Student-t 95 % interval; `None` with fewer than two samples.
fn mean_estimate(st: RunningStats) -> Option<Estimate> {
    let var = st.variance()?;
    let n = st.count() as f64;
    let se = Float::sqrt(var / n);
    let dof = n - 1.0;
    let h = t975(dof) * se;
    let mean = st.mean();
    Some(Estimate {
        value: mean,
        std_err: se,
        ci95_lo: (mean - h).max(0.0),
        ci95_hi: mean + h,
        dof,
        samples: st.count(),
        legs: 1,
    })
}

/// `1 / max(mean, floor)`, its interval mapped through the (monotonic) inverse, and the
/// delta-method standard error.
fn inverse_estimate(m: Estimate, floor: f64) -> Estimate {
    let v = m.value.max(floor);
    Estimate {
        value: 1.0 / v,
        std_err: m.std_err / (v * v),
        ci95_lo: 1.0 / m.ci95_hi.max(floor),
        ci95_hi: 1.0 / m.ci95_lo.max(floor),
        ..m
    }
}

/// Mean over legs, with `se = √(Σ seᵢ²)/L` and Welch–Satterthwaite degrees of freedom.
fn robot_estimate(legs: impl Iterator<Item = Estimate>) -> Option<Estimate> {
    let (mut l, mut sum, mut var_sum, mut welch_den, mut dof_sum, mut samples) =
        (0u32, 0.0, 0.0, 0.0, 0.0, 0u64);
    for e in legs {
        l += 1;
        sum += e.value;
        let v = e.std_err * e.std_err;
        var_sum += v;
        welch_den += v * v / e.dof.max(1.0);
        dof_sum += e.dof;
        samples += e.samples;
    }
    if l == 0 {
        return None;
    }
    let lf = f64::from(l);
    let value = sum / lf;
    let se = Float::sqrt(var_sum) / lf;
    let dof = if welch_den > 0.0 {
        (var_sum * var_sum / welch_den).clamp(1.0, dof_sum.max(1.0))
    } else {
        dof_sum.max(1.0)
    };
    let h = t975(dof) * se;
    Some(Estimate {
        value,
        std_err: se,
        ci95_lo: (value - h).max(0.0),
        ci95_hi: value + h,
        dof,
        samples,
        legs: u8::try_from(l).unwrap_or(u8::MAX),
    })
}

/// Two-sided 95 % quantile of Student's t with `dof` degrees of freedom (table for 1–30,
/// interpolated in 1/dof; Cornish–Fisher expansion beyond, error < 10⁻⁴).
pub fn t975(dof: f64) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    let nu = if dof.is_nan() { 1.0 } else { dof.max(1.0) };
    if nu <= 30.0 {
        let lo = Float::floor(nu);
        let i = lo as usize;
        if nu == lo {
            return TABLE[i - 1];
        }
        // Interpolate linearly in 1/ν between the neighbouring table entries.
        let (a, b) = (
            TABLE[i - 1],
            if i < 30 {
                TABLE[i]
            } else {
                cornish_fisher(31.0)
            },
        );
        let (x, xa, xb) = (1.0 / nu, 1.0 / lo, 1.0 / (lo + 1.0));
        return a + (b - a) * (x - xa) / (xb - xa);
    }
    cornish_fisher(nu)
}

fn cornish_fisher(nu: f64) -> f64 {
    let z = 1.959_963_984_540_054_f64;
    let (z3, z5, z7) = (z * z * z, z * z * z * z * z, z * z * z * z * z * z * z);
    z + (z3 + z) / (4.0 * nu)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * nu * nu)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * nu * nu * nu)
}
