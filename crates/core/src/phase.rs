//! Time-invariant gait phase (paper §3.1).
//!
//! The gait phase maps every timestamp onto one period of the reference joint's motion, so
//! that data taken at different speeds, at 20 Hz, or with gaps, lands on the same part of the
//! leg's movement. Definitions used throughout terrastride:
//!
//! * **Reference joint**: the front-left coxa (leg 0, [`JointRole::Coxa`]).
//! * **Cycle start**: the support→lift transition of the reference leg, i.e. the instant its
//!   coxa turns from the backward (support) sweep to the forward (swing) sweep. On the coxa
//!   angle wave that is an extremum; which one depends on the joint's sign convention
//!   ([`SweepDirection`]).
//! * **Phase**: a cycle index `k` (an `i64`) and an angle in degrees in `[0, 360)`; within
//!   cycle `k`, which runs from `start_k` to `start_{k+1}`, a timestamp `t` (seconds) has the
//!   phase `360 · (t − start_k) / (start_{k+1} − start_k)` ([`GaitPhase`]).
//! * **Leg phase**: the reference phase plus the leg's offset in the gait (tripod: 0° or 180°),
//!   wrapped into the right cycle: reference `(k, 200°)` + 180° is leg phase `(k + 1, 20°)`.
//!   Offsets are taken in `[0°, 360°)`, so a leg's cycle `k` has always ended by the time the
//!   reference cycle `k` has ended.
//! * **Sections** of a leg's own phase ([`Section`]): lift `[0°, 90°)`, lower `[90°, 180°)`,
//!   support `[180°, 360°)` in the paper; a robot whose foot lifts off and touches down
//!   elsewhere in the cycle states where ([`LegSections`]), and the swing is split in half
//!   between lift and lower.
//!
//! Two sources of the reference phase are provided:
//!
//! * [`CpgPhase`] — when terrastride's own CPG generated the goals, it knows the phase
//!   exactly. The controller records a piecewise-linear phase (time, phase, frequency per
//!   segment, so the frequency may change every cycle) and any sample is phased from its own
//!   timestamp, however late or out of order it arrives.
//! * [`RecoveredPhase`] — for logs and foreign robots the phase is recovered from the
//!   reference joint's wave: its goal position (noise-free, periodic by construction, as the
//!   paper does) or, when only measured positions exist, the measured position (noisy). It is
//!   a sans-IO streaming detector: push `(time, value)` samples, pop closed cycles
//!   `[start, end)`. Samples are phased once their cycle has closed; an estimate for the open
//!   cycle, by the previous period, is available too.
//!
//! Units: time in seconds on the controller's clock, phase in degrees, frequency in Hz. The
//! wave may be in any unit (radians by default, which only matters for
//! [`RecoveredPhaseConfig::hysteresis_min`]).
//!
//! ```
//! use terrastride_core::phase::{
//!     CpgPhase, GaitPhase, RecoveredPhase, RecoveredPhaseConfig, Section, SweepDirection,
//! };
//!
//! // Phase known from the CPG: 1 Hz for two cycles, then 1.25 Hz.
//! let mut cpg = CpgPhase::new(16);
//! cpg.push_segment(0.0, GaitPhase::ZERO, 1.0).unwrap();
//! cpg.push_segment(2.0, GaitPhase::new(2, 0.0).unwrap(), 1.25).unwrap();
//! let p = cpg.phase_at(2.2).unwrap(); // a quarter cycle after t = 2 s
//! assert_eq!(p.cycle(), 2);
//! assert!((p.deg() - 90.0).abs() < 1e-9);
//! assert_eq!(p.section(), Section::Lower);
//! // The other tripod is half a cycle ahead: it is in its support section.
//! let other = p.leg_phase(180.0).unwrap();
//! assert_eq!((other.cycle(), other.section()), (2, Section::Support));
//!
//! // Phase recovered from the reference coxa's goal wave (minimum = start of the forward
//! // sweep when the forward sweep increases the angle), sampled at 50 Hz.
//! let mut rec = RecoveredPhase::new(RecoveredPhaseConfig {
//!     forward: SweepDirection::Increasing,
//!     ..RecoveredPhaseConfig::default()
//! });
//! let mut cycles = Vec::new();
//! for i in 0..400 {
//!     let t = i as f64 / 50.0;
//!     rec.push(t, -0.3 * (2.0 * std::f64::consts::PI * t).cos());
//!     while let Some(c) = rec.pop_closed() {
//!         cycles.push(c);
//!     }
//! }
//! // Turning points at t = 1, 2, 3, … s (t = 0 has no sample before it, so no cycle 0 there).
//! assert!(cycles.len() >= 5);
//! for c in &cycles {
//!     assert!((c.start_s - c.start_s.round()).abs() < 1e-3);
//!     assert!((c.period_s() - 1.0).abs() < 1e-3);
//! }
//! let mid = cycles[1].phase_of(cycles[1].start_s + 0.25).unwrap();
//! assert!((mid.deg() - 90.0).abs() < 0.1);
//! ```
//!
//! [`JointRole::Coxa`]: crate::telemetry::JointRole::Coxa

use alloc::collections::VecDeque;
use alloc::vec::Vec;
use core::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::math::Float;

/// Degrees in one gait cycle.
pub const DEG_PER_CYCLE: f64 = 360.0;

/// Leg offset of the second tripod of an alternating tripod gait, degrees (the first is 0°).
pub const TRIPOD_SECOND_OFFSET_DEG: f64 = 180.0;

// ---------------------------------------------------------------------------------------------
// Sections
// ---------------------------------------------------------------------------------------------

/// A section of a leg's own gait phase (paper Fig. 2 and §3.1).
///
/// lift `[0°, 90°)`, lower `[90°, 180°)`, support `[180°, 360°)`. Lift and lower together are
/// the swing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Section {
    /// `[0°, 90°)`: the foot leaves the ground and rises.
    Lift,
    /// `[90°, 180°)`: the foot descends towards the ground.
    Lower,
    /// `[180°, 360°)`: the foot is on the ground and the body moves over it.
    Support,
}

impl Section {
    /// All sections, in index order.
    pub const ALL: [Section; 3] = [Section::Lift, Section::Lower, Section::Support];

    /// Index in [`Section::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Section::Lift => 0,
            Section::Lower => 1,
            Section::Support => 2,
        }
    }

    /// Lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Section::Lift => "lift",
            Section::Lower => "lower",
            Section::Support => "support",
        }
    }

    /// The section's phase range `[start, end)` in degrees.
    pub const fn range_deg(self) -> (f64, f64) {
        match self {
            Section::Lift => (0.0, 90.0),
            Section::Lower => (90.0, 180.0),
            Section::Support => (180.0, 360.0),
        }
    }

    /// The section of a leg phase in degrees; any finite angle is first wrapped into
    /// `[0, 360)` (so −10° is support). `None` for a non-finite angle.
    pub fn of(leg_phase_deg: f64) -> Option<Section> {
        let (_, deg) = wrap_deg(leg_phase_deg)?;
        Some(Self::of_wrapped(deg))
    }

    fn of_wrapped(deg: f64) -> Section {
        Self::of_step(deg, 180.0)
    }

    /// The section at `step_deg` in `[0, 360)` from lift-off, for a swing of `swing_deg`.
    pub(crate) fn of_step(step_deg: f64, swing_deg: f64) -> Section {
        if step_deg < 0.5 * swing_deg {
            Section::Lift
        } else if step_deg < swing_deg {
            Section::Lower
        } else {
            Section::Support
        }
    }
}

/// Where a leg's foot lifts off and touches down, in degrees of the leg's own gait phase
/// (reference phase + the leg's offset), and so where its three sections lie.
///
/// With swing `w = (touchdown − lift_off) mod 360` and step phase `d = (leg phase −
/// lift_off) mod 360`: lift is `d ∈ [0, w/2)`, lower `[w/2, w)`, support `[w, 360)` — lift
/// and lower split the swing in half, as the paper's 90°/90° split does for its 180° swing.
/// [`LegSections::PAPER`] (lift-off 0°, touchdown 180°) gives the paper's sections exactly
/// (§3.1, Fig. 2: lift `[0°, 90°)`, lower `[90°, 180°)`, support `[180°, 360°)`).
///
/// A robot whose foot leaves the ground before the reference's turning point has a negative
/// lift-off (taken mod 360: −90° is 270°); a stance share `s` starting at touchdown `t` has
/// lift-off `t + 360·s`, see [`LegSections::from_stance`].
///
/// ```
/// use terrastride_core::phase::{LegSections, Section};
///
/// // A trot whose foot lifts off 90° before the turning point, with a 60 % stance.
/// let s = LegSections::from_stance(-90.0, 0.6).unwrap();
/// assert!((s.swing_deg() - 144.0).abs() < 1e-9);
/// assert_eq!(s.section_of(280.0), Some(Section::Lift)); // 10° into the swing
/// assert_eq!(s.section_of(0.0), Some(Section::Lower)); // 90° into the 144° swing
/// assert_eq!(s.section_of(60.0), Some(Section::Support));
/// assert_eq!(LegSections::PAPER.section_of(95.0), Some(Section::Lower));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LegSections {
    /// Lift-off (start of the lift section), degrees of the leg's phase; any finite value,
    /// taken mod 360.
    pub lift_off_deg: f64,
    /// Touchdown (start of the support section), degrees of the leg's phase; any finite
    /// value, taken mod 360.
    pub touchdown_deg: f64,
}

/// Sections that cannot be used.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SectionsError {
    /// Lift-off or touchdown is NaN or infinite.
    #[error("lift-off {lift_off_deg}° and touchdown {touchdown_deg}° must be finite")]
    NotFinite {
        /// As given.
        lift_off_deg: f64,
        /// As given.
        touchdown_deg: f64,
    },
    /// The swing or the support would be shorter than [`LegSections::MIN_SECTION_DEG`].
    #[error(
        "lift-off {lift_off_deg}° and touchdown {touchdown_deg}° leave a swing of {swing_deg}°: \
         swing and support each need at least {min}°",
        min = LegSections::MIN_SECTION_DEG
    )]
    TooShort {
        /// As given.
        lift_off_deg: f64,
        /// As given.
        touchdown_deg: f64,
        /// `(touchdown − lift_off) mod 360`.
        swing_deg: f64,
    },
    /// A stance share outside `(0, 1)`.
    #[error("stance share {0} is not in (0, 1)")]
    StanceShare(f64),
}

impl LegSections {
    /// The paper's sections: lift-off at 0°, touchdown at 180°.
    pub const PAPER: LegSections = LegSections {
        lift_off_deg: 0.0,
        touchdown_deg: 180.0,
    };

    /// Swing and support are each at least this long, degrees.
    pub const MIN_SECTION_DEG: f64 = 2.0;

    /// Validated sections from lift-off and touchdown (degrees of the leg's phase).
    pub fn new(lift_off_deg: f64, touchdown_deg: f64) -> Result<Self, SectionsError> {
        let s = Self {
            lift_off_deg,
            touchdown_deg,
        };
        s.validate().map(|()| s)
    }

    /// Sections from the lift-off and the share of the cycle the foot is on the ground.
    pub fn from_stance(lift_off_deg: f64, stance_share: f64) -> Result<Self, SectionsError> {
        if !(stance_share > 0.0 && stance_share < 1.0) {
            return Err(SectionsError::StanceShare(stance_share));
        }
        Self::new(
            lift_off_deg,
            lift_off_deg + DEG_PER_CYCLE * (1.0 - stance_share),
        )
    }

    /// Whether both angles are finite and swing and support are long enough.
    pub fn validate(&self) -> Result<(), SectionsError> {
        let not_finite = SectionsError::NotFinite {
            lift_off_deg: self.lift_off_deg,
            touchdown_deg: self.touchdown_deg,
        };
        let (_, swing_deg) = wrap_deg(self.touchdown_deg - self.lift_off_deg).ok_or(not_finite)?;
        if !self.lift_off_deg.is_finite() {
            return Err(not_finite);
        }
        let min = Self::MIN_SECTION_DEG;
        if swing_deg < min || swing_deg > DEG_PER_CYCLE - min {
            return Err(SectionsError::TooShort {
                lift_off_deg: self.lift_off_deg,
                touchdown_deg: self.touchdown_deg,
                swing_deg,
            });
        }
        Ok(())
    }

    /// The swing's length `(touchdown − lift_off) mod 360`, degrees (NaN if not finite).
    pub fn swing_deg(&self) -> f64 {
        wrap_deg(self.touchdown_deg - self.lift_off_deg).map_or(f64::NAN, |(_, d)| d)
    }

    /// The stance share, `1 − swing/360`.
    pub fn stance_share(&self) -> f64 {
        1.0 - self.swing_deg() / DEG_PER_CYCLE
    }

    /// Lift-off in `[0, 360)`.
    pub fn lift_off_wrapped_deg(&self) -> f64 {
        wrap_deg(self.lift_off_deg).map_or(f64::NAN, |(_, d)| d)
    }

    /// The section of a leg phase in degrees (any finite angle); `None` if not finite.
    pub fn section_of(&self, leg_phase_deg: f64) -> Option<Section> {
        let (_, d) = wrap_deg(leg_phase_deg - self.lift_off_deg)?;
        Some(Section::of_step(d, self.swing_deg()))
    }

    /// A section's range in the leg's phase, `[start, end)` degrees with `start` in `[0,
    /// 360)` and `end > start` (it may pass 360 when the section wraps).
    pub fn range_deg(&self, section: Section) -> (f64, f64) {
        let (l, w) = (self.lift_off_wrapped_deg(), self.swing_deg());
        let (a, b) = match section {
            Section::Lift => (0.0, w / 2.0),
            Section::Lower => (w / 2.0, w),
            Section::Support => (w, DEG_PER_CYCLE),
        };
        let start = wrap_deg(l + a).map_or(f64::NAN, |(_, d)| d);
        (start, start + (b - a))
    }
}

impl Default for LegSections {
    fn default() -> Self {
        Self::PAPER
    }
}

/// Split a finite angle in degrees into whole cycles and a remainder in `[0, 360)`.
fn wrap_deg(deg: f64) -> Option<(i64, f64)> {
    if !deg.is_finite() {
        return None;
    }
    let k = Float::floor(deg / DEG_PER_CYCLE);
    let mut r = deg - k * DEG_PER_CYCLE;
    let mut k = k as i64; // saturating for absurd angles
    if r >= DEG_PER_CYCLE {
        r -= DEG_PER_CYCLE;
        k = k.saturating_add(1);
    }
    if !(0.0..DEG_PER_CYCLE).contains(&r) {
        // Rounding at the edges of huge angles; the remainder is meaningless there anyway.
        r = 0.0;
    }
    Some((k, r))
}

// ---------------------------------------------------------------------------------------------
// Phase value
// ---------------------------------------------------------------------------------------------

/// A gait phase: cycle index and angle in degrees, always normalised to `[0, 360)`.
///
/// Ordering is by cycle, then angle. The fields are private so that the angle can never be
/// non-finite or out of range; construct with [`GaitPhase::new`] or [`GaitPhase::from_turns`].
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd, Serialize)]
pub struct GaitPhase {
    cycle: i64,
    deg: f64,
}

impl GaitPhase {
    /// Cycle 0, 0°.
    pub const ZERO: GaitPhase = GaitPhase { cycle: 0, deg: 0.0 };

    /// Cycle `cycle` advanced by `deg` degrees (any finite value; whole turns move the cycle).
    /// `None` if `deg` is not finite.
    pub fn new(cycle: i64, deg: f64) -> Option<Self> {
        let (k, deg) = wrap_deg(deg)?;
        Some(Self {
            cycle: cycle.saturating_add(k),
            deg,
        })
    }

    /// From a continuous phase in turns (cycles): `2.25` is cycle 2 at 90°.
    pub fn from_turns(turns: f64) -> Option<Self> {
        if !turns.is_finite() {
            return None;
        }
        let k = Float::floor(turns);
        Self::new(k as i64, (turns - k) * DEG_PER_CYCLE)
    }

    /// The cycle index.
    pub const fn cycle(self) -> i64 {
        self.cycle
    }

    /// The angle within the cycle, degrees in `[0, 360)`.
    pub const fn deg(self) -> f64 {
        self.deg
    }

    /// The continuous phase in turns, `cycle + deg / 360` (loses precision beyond ~2⁴⁰ cycles).
    pub fn turns(self) -> f64 {
        self.cycle as f64 + self.deg / DEG_PER_CYCLE
    }

    /// The section this phase falls in (meaningful for a leg's own phase).
    pub fn section(self) -> Section {
        Section::of_wrapped(self.deg)
    }

    /// This phase advanced by `deg` degrees (negative goes back), wrapping into the right cycle.
    pub fn advanced_by_deg(self, deg: f64) -> Option<Self> {
        if !deg.is_finite() {
            return None;
        }
        // Whole turns of the advance first, so that huge advances keep the angle precise.
        let (k, r) = wrap_deg(deg)?;
        Self::new(self.cycle.saturating_add(k), self.deg + r)
    }

    /// A leg's phase from the reference phase and the leg's gait offset in degrees (tripod:
    /// 0° or [`TRIPOD_SECOND_OFFSET_DEG`]). Offsets are meant to be in `[0, 360)`; others wrap.
    pub fn leg_phase(self, offset_deg: f64) -> Option<Self> {
        self.advanced_by_deg(offset_deg)
    }

    /// Turns from `earlier` to `self` (negative if `earlier` is later).
    pub fn turns_since(self, earlier: GaitPhase) -> f64 {
        (self.cycle as i128 - earlier.cycle as i128) as f64
            + (self.deg - earlier.deg) / DEG_PER_CYCLE
    }
}

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// Errors of the phase sources.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PhaseError {
    /// A time or frequency was NaN or infinite.
    #[error("non-finite {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A CPG segment starts before the previous one.
    #[error("CPG segment starts at {start_s} s, before the previous one at {previous_s} s")]
    TimeBackwards {
        /// The new segment's start, s.
        start_s: f64,
        /// The previous segment's start, s.
        previous_s: f64,
    },
    /// A CPG segment's phase is behind where the previous segment had got to by then.
    #[error("CPG phase goes backwards by {by_deg}° at {start_s} s")]
    PhaseBackwards {
        /// The new segment's start, s.
        start_s: f64,
        /// How far back, degrees.
        by_deg: f64,
    },
    /// A CPG frequency below zero.
    #[error("negative CPG frequency {frequency_hz} Hz")]
    NegativeFrequency {
        /// The frequency, Hz.
        frequency_hz: f64,
    },
}

// ---------------------------------------------------------------------------------------------
// CPG phase
// ---------------------------------------------------------------------------------------------

/// One piece of the CPG's phase record: from `start_s` on, the phase advances from `phase` at
/// `frequency_hz` cycles per second, until the next segment starts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CpgSegment {
    /// Start of the segment, seconds.
    pub start_s: f64,
    /// Reference phase at `start_s`.
    pub phase: GaitPhase,
    /// Gait frequency in the segment, Hz (≥ 0; 0 holds the phase).
    pub frequency_hz: f64,
}

impl CpgSegment {
    fn phase_at(&self, time_s: f64) -> Option<GaitPhase> {
        self.phase
            .advanced_by_deg(DEG_PER_CYCLE * self.frequency_hz * (time_s - self.start_s))
    }
}

/// The reference phase as the CPG generated it: a bounded, piecewise-linear record.
///
/// The controller calls [`CpgPhase::push_segment`] whenever the frequency changes (at the
/// latest once per cycle, with the phase it actually used), and every telemetry sample is
/// phased by its *own* timestamp with [`CpgPhase::phase_at`], so late and out-of-order samples
/// get the right phase. After the last segment the phase is extrapolated at its frequency;
/// before the oldest retained segment there is no phase (`None`). Memory is bounded by the
/// capacity given at construction (oldest segments are forgotten first).
#[derive(Clone, Debug)]
pub struct CpgPhase {
    segments: VecDeque<CpgSegment>,
    capacity: usize,
}

impl CpgPhase {
    /// An empty record keeping at most `capacity` segments (at least 2).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Self {
            segments: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    /// Record that from `start_s` on, the phase advances from `phase` at `frequency_hz`.
    ///
    /// A segment starting at the same time as the last one replaces it. The phase must not go
    /// backwards relative to where the previous segment had reached (by more than 10⁻⁶°); a
    /// forward jump is accepted (the controller skipped part of a cycle).
    pub fn push_segment(
        &mut self,
        start_s: f64,
        phase: GaitPhase,
        frequency_hz: f64,
    ) -> Result<(), PhaseError> {
        if !start_s.is_finite() {
            return Err(PhaseError::NonFinite { what: "start time" });
        }
        if !frequency_hz.is_finite() {
            return Err(PhaseError::NonFinite { what: "frequency" });
        }
        if frequency_hz < 0.0 {
            return Err(PhaseError::NegativeFrequency { frequency_hz });
        }
        let seg = CpgSegment {
            start_s,
            phase,
            frequency_hz,
        };
        if let Some(last) = self.segments.back().copied() {
            if start_s < last.start_s {
                return Err(PhaseError::TimeBackwards {
                    start_s,
                    previous_s: last.start_s,
                });
            }
            // Compare with the segment this one continues (the one before `last` if replacing).
            let prev = if start_s == last.start_s {
                self.segments.len().checked_sub(2).map(|i| self.segments[i])
            } else {
                Some(last)
            };
            if let Some(prev) = prev {
                if let Some(reached) = prev.phase_at(start_s) {
                    let back_deg = -phase.turns_since(reached) * DEG_PER_CYCLE;
                    if back_deg > 1e-6 {
                        return Err(PhaseError::PhaseBackwards {
                            start_s,
                            by_deg: back_deg,
                        });
                    }
                }
            }
            if start_s == last.start_s {
                self.segments.pop_back();
            }
        }
        if self.segments.len() == self.capacity {
            self.segments.pop_front();
        }
        self.segments.push_back(seg);
        Ok(())
    }

    /// The reference phase at `time_s`, or `None` before the oldest retained segment (or for a
    /// non-finite time).
    pub fn phase_at(&self, time_s: f64) -> Option<GaitPhase> {
        if !time_s.is_finite() {
            return None;
        }
        let i = self.segments.partition_point(|s| s.start_s <= time_s);
        let seg = self.segments.get(i.checked_sub(1)?)?;
        seg.phase_at(time_s)
    }

    /// When the reference phase reached the start of `cycle` (0° of that cycle), if the
    /// retained record covers it; a cycle start skipped by a forward phase jump is dated at
    /// the jump. After the last segment this is a forecast at its frequency.
    pub fn cycle_start_s(&self, cycle: i64) -> Option<f64> {
        let target = GaitPhase { cycle, deg: 0.0 };
        for (i, seg) in self.segments.iter().enumerate() {
            let ahead = target.turns_since(seg.phase);
            if ahead < 0.0 {
                // Reached before this segment: only possible through a forward jump at its
                // start (earlier segments would have found it), or before the record.
                return if i == 0 { None } else { Some(seg.start_s) };
            }
            let end = self
                .segments
                .get(i + 1)
                .map_or(f64::INFINITY, |n| n.start_s);
            if seg.frequency_hz > 0.0 {
                let t = seg.start_s + ahead / seg.frequency_hz;
                if t < end && t.is_finite() {
                    return Some(t);
                }
            }
        }
        None
    }

    /// The retained segments, oldest first.
    pub fn segments(&self) -> impl Iterator<Item = &CpgSegment> {
        self.segments.iter()
    }

    /// The most recent segment.
    pub fn last_segment(&self) -> Option<&CpgSegment> {
        self.segments.back()
    }
}

// ---------------------------------------------------------------------------------------------
// Recovered phase
// ---------------------------------------------------------------------------------------------

/// Which way the reference coxa's value moves during the forward (swing) sweep.
///
/// The cycle starts where the coxa turns from its backward to its forward sweep: a minimum of
/// the wave if the forward sweep increases the value, a maximum if it decreases it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SweepDirection {
    /// The forward sweep increases the value: cycles start at minima.
    Increasing,
    /// The forward sweep decreases the value: cycles start at maxima.
    Decreasing,
}

/// Tuning of [`RecoveredPhase`]. The defaults suit a coxa wave in radians at 0.1–5 Hz
/// sampled at 20–200 Hz.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecoveredPhaseConfig {
    /// Sign convention of the wave.
    pub forward: SweepDirection,
    /// Fraction of the period the reference coxa spends in its forward sweep (from the cycle
    /// start to the opposite turning point): ½ for a tripod gait with sinusoidal goals (the
    /// default); the swing fraction, e.g. ⅙, for a wave gait. The turning-point fit uses it
    /// for the curvature on each side; a wrong value biases starts by a fraction of the error
    /// (about ¼ of it when one side of a turning point is lost in a gap).
    pub forward_fraction: f64,
    /// Hysteresis as a fraction of the wave's recent peak-to-peak swing: a turning point is
    /// confirmed once the wave has moved back by this much (default 0.3).
    pub hysteresis_frac: f64,
    /// Samples whose magnitude exceeds this are decoding errors and are skipped (wave units;
    /// default 10, i.e. radians: no coxa turns beyond ±π). Set it for raw position units.
    pub max_abs_value: f64,
    /// Lower bound of the hysteresis in wave units (default 0.02, i.e. radians: about four
    /// AX-12A position steps and several noise standard deviations of a measured coxa).
    pub hysteresis_min: f64,
    /// Shortest acceptable period, s (default 0.2).
    pub min_period_s: f64,
    /// Longest acceptable period, s (default 10). Also the gap after which the detector
    /// restarts when no period is known yet.
    pub max_period_s: f64,
    /// A period more than this factor away from the last accepted one is rejected, unless the
    /// next period confirms it (a real frequency change); default 1.6.
    pub max_period_ratio: f64,
    /// The smaller of a cycle's two half-swings (rise, fall) must be at least this fraction of
    /// the larger (default 0.5); rejects cycles built on a spurious turning point.
    pub min_swing_symmetry: f64,
    /// Half-width of the quick window fitted around a turning point, as a fraction of the
    /// period (default 0.25, at most 0.3; widened by 1.6× then 2× when one side has too few
    /// samples).
    pub fit_half_window: f64,
    /// Samples are held this long (s, by timestamp) to put late arrivals back in order
    /// (default 0.05).
    pub reorder_window_s: f64,
    /// Samples of the wave kept for fitting turning points (default 1024). The full fit
    /// looks a period either side of a turning point, so this should hold two periods of
    /// samples: the default does for periods up to 2.5 s at 200 Hz, 25 s at 20 Hz.
    pub history_capacity: usize,
}

impl Default for RecoveredPhaseConfig {
    fn default() -> Self {
        Self {
            forward: SweepDirection::Increasing,
            forward_fraction: 0.5,
            hysteresis_frac: 0.3,
            max_abs_value: 10.0,
            hysteresis_min: 0.02,
            min_period_s: 0.2,
            max_period_s: 10.0,
            max_period_ratio: 1.6,
            min_swing_symmetry: 0.5,
            fit_half_window: 0.25,
            reorder_window_s: 0.05,
            history_capacity: 1024,
        }
    }
}

/// A closed reference cycle `[start_s, end_s)` with its index.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClosedCycle {
    /// Cycle index.
    pub index: i64,
    /// Start (support→lift transition of the reference leg), s.
    pub start_s: f64,
    /// End = start of the next cycle, s.
    pub end_s: f64,
}

impl ClosedCycle {
    /// Duration, s.
    pub fn period_s(&self) -> f64 {
        self.end_s - self.start_s
    }

    /// Whether `time_s` lies in `[start_s, end_s)`.
    pub fn contains(&self, time_s: f64) -> bool {
        time_s >= self.start_s && time_s < self.end_s
    }

    /// `(index, 360 · (t − start) / (end − start))` for `t` inside the cycle, else `None`.
    pub fn phase_of(&self, time_s: f64) -> Option<GaitPhase> {
        if !self.contains(time_s) || !is_positive(self.end_s - self.start_s) {
            return None;
        }
        let deg = DEG_PER_CYCLE * (time_s - self.start_s) / (self.end_s - self.start_s);
        // Rounding can give exactly 360 just below the end; keep the sample in this cycle.
        GaitPhase::new(self.index, deg.min(BELOW_360))
    }
}

/// The largest angle strictly inside a cycle (`360 − ulp`).
const BELOW_360: f64 = f64::from_bits(DEG_PER_CYCLE.to_bits() - 1);

/// What the [`RecoveredPhase`] detector has seen and done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecoveredPhaseCounters {
    /// Samples pushed.
    pub pushed: u64,
    /// Skipped: time or value NaN or infinite.
    pub non_finite: u64,
    /// Skipped: `|value| > max_abs_value`.
    pub out_of_range: u64,
    /// Skipped: isolated spikes (see [`RecoveredPhase`], step 1).
    pub spikes: u64,
    /// Skipped: same timestamp as a sample already seen.
    pub duplicate: u64,
    /// Skipped: older than samples already processed (beyond the reorder window).
    pub late: u64,
    /// Turning points confirmed (both kinds).
    pub turning_points: u64,
    /// Cycle starts whose sub-sample fit failed and fell back to a 3-point parabola or the
    /// raw sample.
    pub fit_fallbacks: u64,
    /// Cycles closed and emitted.
    pub cycles_closed: u64,
    /// Cycles detected but rejected, all reasons: the four counts below add up to it.
    pub cycles_rejected: u64,
    /// Rejected: the candidate period outside `[min_period_s, max_period_s]`.
    pub rejected_period_bounds: u64,
    /// Rejected: no maximum of the wave between the two minima (no forward sweep).
    pub rejected_no_sweep: u64,
    /// Rejected: the rise and the fall of the sweep differ by more than
    /// `min_swing_symmetry` allows.
    pub rejected_asymmetric: u64,
    /// Rejected: the period jumped by more than `max_period_ratio` from the last accepted one.
    pub rejected_period_jump: u64,
    /// The shortest and longest candidate period rejected for its bounds, s (what the wave
    /// actually did, when the bounds are wrong).
    pub rejected_period_range_s: Option<(f64, f64)>,
    /// Restarts after a gap longer than a period.
    pub restarts: u64,
    /// Closed cycles lost because [`RecoveredPhase::pop_closed`] was not called often enough.
    pub output_overflow: u64,
}

#[derive(Clone, Copy, Debug)]
struct Ext {
    t: f64,
    u: f64,
}

#[derive(Clone, Copy, Debug)]
enum Mode {
    /// No sample since (re)start.
    Empty,
    /// Looking for the first turning point, with both-sided prominence.
    Init {
        max: Ext,
        min: Ext,
        min_before_max: f64,
        max_before_min: f64,
    },
    /// After a maximum: tracking the running minimum.
    SeekMin { cand: Ext },
    /// After a minimum: tracking the running maximum.
    SeekMax { cand: Ext },
}

/// A confirmed minimum (of the normalised wave) awaiting its sub-sample fit.
#[derive(Clone, Copy, Debug)]
struct PendingMin {
    raw: Ext,
    /// The maximum confirmed just before this minimum (same run).
    max_before: Option<Ext>,
    /// The quick fit failed; wait for the full window.
    deferred: bool,
}

/// A refined cycle boundary.
#[derive(Clone, Copy, Debug)]
struct Boundary {
    index: i64,
    t: f64,
    u: f64,
}

const REORDER_CAPACITY: usize = 64;
/// The quick fit window is tried at these multiples of `fit_half_window`.
const FIT_WIDENING: [f64; 3] = [1.0, 1.6, 2.0];
/// Half-width of the full fit window, periods.
const FULL_WINDOW: f64 = 1.0;
/// Longest hole in the samples around a turning point that a quick fit accepts, periods.
const QUICK_MAX_HOLE: f64 = 0.35;
const RECENT_CYCLES: usize = 16;
/// Swings in the median that sets the hysteresis.
const SWINGS: usize = 5;
/// Samples in the spike screen.
const LOOK: usize = 5;
/// A sample this far (in peak-to-peak) from its neighbours and their median is a spike.
const SPIKE_FRAC: f64 = 0.75;
const OUTPUT_CAPACITY: usize = 16;

/// The reference phase recovered from the reference joint's wave (goal or measured position).
///
/// A sans-IO streaming detector with bounded memory:
///
/// 1. **Reordering.** Samples are held for [`RecoveredPhaseConfig::reorder_window_s`] (by
///    timestamp) and released in time order; NaN/∞, out-of-range
///    ([`RecoveredPhaseConfig::max_abs_value`]), duplicate and too-late samples are counted
///    and skipped. An isolated spike — a sample more than ¾ of the peak-to-peak away from
///    both its neighbours and from the median of the two samples either side — is skipped
///    too (a Hampel-type screen; it delays processing by two samples), unless the log has
///    fewer than about 12 samples a cycle, where a turning point looks the same.
/// 2. **Turning points with hysteresis.** The wave is normalised so that cycle starts are
///    minima. A minimum is confirmed once the wave has risen above the running minimum by
///    `max(hysteresis_min, hysteresis_frac · peak-to-peak)`, a maximum symmetrically; the first
///    turning point after a (re)start must be prominent on both sides, so neither the first
///    sample nor a noise wiggle is taken for one. The peak-to-peak is the median of the last
///    five swings (a spike does not inflate it) and follows the range of the last period when
///    a half-swing takes longer than a period (amplitude reduced).
/// 3. **Sub-sample turning point.** Each minimum is refined by a least-squares fit, to the
///    samples around it, of a periodic two-sided template: `c + a·(1 − cos ω₂(t − x₀))` over
///    the forward sweep after `x₀` and `c + a·(1 − cos ω₁(x₀ − t))` over the backward sweep
///    before it, where `π/ω₂` and `π/ω₁` are the sweeps' durations (from the period and
///    [`RecoveredPhaseConfig::forward_fraction`]) and `a ≥ 0`. For given `x₀` it is linear in
///    `(c, a)`; `x₀` is found by a grid and golden-section search within two samples or a
///    tenth of a period of the raw minimum. Near the turning point this is a parabola with
///    each side's curvature, and it is exact for a sinusoid (or half-cosine sweeps of
///    different lengths) however the samples are spread, so drops and gaps on one side do
///    not bias it; it also filters the noise of measured waves. The quick fit uses
///    ±`fit_half_window` periods (per side, scaled by the sweep durations), widened up to
///    ±half a sweep when a side has too few samples, and is accepted only if no hole in the
///    samples around `x₀` is longer than 0.35 periods; otherwise a full fit over ±1 period
///    (the template is periodic, so the sweeps on both sides of a gap place a turning point
///    lost in it). The period used is the last accepted one when the raw one is within 35 %
///    of it (or of a multiple), then the period implied by the fitted minimum, iterated.
///    Fallbacks: a 3-point parabola, then the raw sample.
/// 4. **Cycle validation** (the minimum-period guard): a cycle `[start_k, start_{k+1})` is
///    emitted only if its period is within `[min_period_s, max_period_s]`, within
///    `max_period_ratio` of the last accepted period (or of the previous rejected one, which
///    lets a real frequency step through after one cycle), and its rise and fall are
///    comparable (`min_swing_symmetry`). Boundaries are indexed consecutively whether or not
///    the cycle between them is accepted, except that a rejected span of about `n ≥ 2`
///    periods advances the index by `n` (turning points lost in a gap), so indices keep step
///    with the gait's cycles. A gap longer than a period restarts detection.
///
/// Cycles close about half a period (plus the reorder window) after their end, once the
/// quick fit window is complete, or a period after it when the turning point fell in a gap.
/// Assumptions: one minimum and one maximum per cycle, the turning point
/// locally smooth (for a wave with a sharp corner the fit is biased towards the flatter side).
#[derive(Clone, Debug)]
pub struct RecoveredPhase {
    cfg: RecoveredPhaseConfig,
    sign: f64,
    reorder: Vec<Ext>,
    newest_t: f64,
    last_released: Option<f64>,
    /// The spike screen's five-sample window (the middle one is next to be processed).
    look: VecDeque<Ext>,
    history: VecDeque<Ext>,
    mode: Mode,
    last_max: Option<Ext>,
    last_min: Option<Ext>,
    pending: Option<PendingMin>,
    boundary: Option<Boundary>,
    next_index: i64,
    /// The last few confirmed swings (peak-to-peak); their median sets the hysteresis.
    swings: VecDeque<f64>,
    last_turn_t: f64,
    last_valid_period: Option<f64>,
    ratio_failed_period: Option<f64>,
    /// Fraction of the period spent in the forward sweep (min → max).
    duty: f64,
    recent: VecDeque<ClosedCycle>,
    out: VecDeque<ClosedCycle>,
    counters: RecoveredPhaseCounters,
}

impl RecoveredPhase {
    /// A detector with the given tuning. Out-of-range tuning values are clamped to sane ones.
    pub fn new(cfg: RecoveredPhaseConfig) -> Self {
        let mut cfg = cfg;
        let fix = |x: f64, lo: f64, hi: f64, default: f64| {
            if x.is_finite() {
                x.clamp(lo, hi)
            } else {
                default
            }
        };
        cfg.forward_fraction = fix(cfg.forward_fraction, 0.05, 0.95, 0.5);
        cfg.hysteresis_frac = fix(cfg.hysteresis_frac, 0.01, 0.9, 0.3);
        cfg.hysteresis_min = fix(cfg.hysteresis_min, 0.0, f64::MAX, 0.02);
        cfg.max_abs_value = if cfg.max_abs_value.is_nan() {
            10.0
        } else {
            cfg.max_abs_value
        };
        cfg.min_period_s = fix(cfg.min_period_s, 1e-6, 1e9, 0.2);
        cfg.max_period_s = fix(cfg.max_period_s, cfg.min_period_s, 1e9, 10.0);
        cfg.max_period_ratio = fix(cfg.max_period_ratio, 1.0, 1e9, 1.6);
        cfg.min_swing_symmetry = fix(cfg.min_swing_symmetry, 0.0, 1.0, 0.5);
        cfg.fit_half_window = fix(cfg.fit_half_window, 0.05, 0.3, 0.25);
        cfg.reorder_window_s = fix(cfg.reorder_window_s, 0.0, 1e9, 0.05);
        cfg.history_capacity = cfg.history_capacity.max(16);
        let sign = match cfg.forward {
            SweepDirection::Increasing => 1.0,
            SweepDirection::Decreasing => -1.0,
        };
        Self {
            sign,
            reorder: Vec::with_capacity(REORDER_CAPACITY + 1),
            newest_t: f64::NEG_INFINITY,
            last_released: None,
            look: VecDeque::with_capacity(LOOK),
            history: VecDeque::with_capacity(cfg.history_capacity),
            mode: Mode::Empty,
            last_max: None,
            last_min: None,
            pending: None,
            boundary: None,
            next_index: 0,
            swings: VecDeque::with_capacity(SWINGS),
            last_turn_t: f64::NEG_INFINITY,
            last_valid_period: None,
            ratio_failed_period: None,
            duty: cfg.forward_fraction,
            recent: VecDeque::with_capacity(RECENT_CYCLES),
            out: VecDeque::with_capacity(OUTPUT_CAPACITY),
            counters: RecoveredPhaseCounters::default(),
            cfg,
        }
    }

    /// The tuning in use (after clamping).
    pub fn config(&self) -> &RecoveredPhaseConfig {
        &self.cfg
    }

    /// Push one sample of the reference wave: its timestamp (s) and value (goal or measured
    /// position). Never panics; bad samples are counted and skipped.
    pub fn push(&mut self, time_s: f64, value: f64) {
        self.counters.pushed += 1;
        if !time_s.is_finite() || !value.is_finite() {
            self.counters.non_finite += 1;
            return;
        }
        if Float::abs(value) > self.cfg.max_abs_value {
            self.counters.out_of_range += 1;
            return;
        }
        if let Some(last) = self.last_released {
            if time_s == last {
                self.counters.duplicate += 1;
                return;
            }
            if time_s < last {
                self.counters.late += 1;
                return;
            }
        }
        let i = self.reorder.partition_point(|e| e.t < time_s);
        if self.reorder.get(i).is_some_and(|e| e.t == time_s) {
            self.counters.duplicate += 1;
            return;
        }
        self.reorder.insert(
            i,
            Ext {
                t: time_s,
                u: self.sign * value,
            },
        );
        self.newest_t = self.newest_t.max(time_s);
        while let Some(first) = self.reorder.first().copied() {
            if self.reorder.len() > REORDER_CAPACITY
                || first.t <= self.newest_t - self.cfg.reorder_window_s
            {
                self.reorder.remove(0);
                self.screen(first);
            } else {
                break;
            }
        }
    }

    /// Process the samples still held for reordering (e.g. at the end of a log).
    pub fn flush(&mut self) {
        let held = core::mem::take(&mut self.reorder);
        for e in &held {
            self.screen(*e);
        }
        self.reorder = held;
        self.reorder.clear();
        // The last samples of the spike screen have no successors to be checked against.
        while self.look.len() > 2 {
            let e = self.look.remove(2).unwrap_or(Ext { t: 0.0, u: 0.0 });
            self.process(e);
        }
        if let Some(p) = self.pending.take() {
            self.refine_and_close(p);
        }
    }

    /// The next closed cycle, oldest first.
    pub fn pop_closed(&mut self) -> Option<ClosedCycle> {
        self.out.pop_front()
    }

    /// The phase of `time_s` if it lies in one of the recently closed cycles (the last 16).
    pub fn phase_of(&self, time_s: f64) -> Option<GaitPhase> {
        self.recent.iter().rev().find_map(|c| c.phase_of(time_s))
    }

    /// An estimate of the phase of `time_s` at or after the last detected cycle start, by the
    /// last accepted period (the open cycle; past 360° it runs on into the next cycle indices).
    /// Exact for times in recently closed cycles. `None` before anything is known.
    pub fn estimate_phase(&self, time_s: f64) -> Option<GaitPhase> {
        if let Some(p) = self.phase_of(time_s) {
            return Some(p);
        }
        let b = self.boundary?;
        let period = self.last_valid_period?;
        if !time_s.is_finite() || time_s < b.t {
            return None;
        }
        GaitPhase::new(b.index, DEG_PER_CYCLE * (time_s - b.t) / period)
    }

    /// The last accepted period, s.
    pub fn period_s(&self) -> Option<f64> {
        self.last_valid_period
    }

    /// Counters.
    pub fn counters(&self) -> RecoveredPhaseCounters {
        self.counters
    }

    // -- internals ------------------------------------------------------------------------

    fn delta(&self) -> f64 {
        self.cfg
            .hysteresis_min
            .max(self.cfg.hysteresis_frac * self.p2p().unwrap_or(0.0))
    }

    fn period_guess(&self) -> f64 {
        self.last_valid_period.unwrap_or(self.cfg.max_period_s)
    }

    fn restart(&mut self) {
        if let Some(p) = self.pending.take() {
            self.refine_and_close(p);
        }
        self.counters.restarts += 1;
        self.mode = Mode::Empty;
        self.last_max = None;
        self.last_min = None;
        self.boundary = None;
        self.swings.clear();
        self.ratio_failed_period = None;
    }

    /// Spike screen (a Hampel-type test on five consecutive samples): the middle one is a
    /// spike, skipped and counted, if it is more than `SPIKE_FRAC` of the peak-to-peak away
    /// from both its neighbours and from the median of the four samples around it. A sample
    /// next to a gap stays close to the neighbour on its own side and passes. Off once a
    /// period is known if the window's shortest interval is over a twelfth of it: too few
    /// samples a cycle to tell a spike from the wave.
    fn screen(&mut self, s: Ext) {
        self.look.push_back(s);
        let n = self.look.len();
        if n <= 2 {
            // The first two samples have no predecessors to be checked against.
            self.process(s);
            return;
        }
        if n < LOOK {
            return;
        }
        let w = [
            self.look[0],
            self.look[1],
            self.look[2],
            self.look[3],
            self.look[4],
        ];
        let mid = w[2].u;
        // With fewer than 12 samples a cycle a turning point differs from its neighbours as
        // much as a spike would: the screen is off (rate-aware), so a sparse log keeps its
        // turning points.
        // Judged from the shortest of the window's intervals, so that a gap does not turn the
        // screen off; and only once a period is known.
        let sparse = self.last_valid_period.is_some_and(|period| {
            let dt = (0..4)
                .map(|i| w[i + 1].t - w[i].t)
                .fold(f64::INFINITY, f64::min);
            12.0 * dt > period
        });
        let spike = !sparse
            && self.p2p().is_some_and(|p2p| {
                let thr = self.cfg.hysteresis_min.max(SPIKE_FRAC * p2p);
                let mut around = [w[0].u, w[1].u, w[3].u, w[4].u];
                around.sort_unstable_by(f64::total_cmp);
                let median = 0.5 * (around[1] + around[2]);
                Float::abs(mid - w[1].u) > thr
                    && Float::abs(mid - w[3].u) > thr
                    && Float::abs(mid - median) > thr
            });
        if spike {
            self.counters.spikes += 1;
            self.look.remove(2);
        } else {
            self.look.pop_front();
            self.process(w[2]);
        }
    }

    fn process(&mut self, s: Ext) {
        if let Some(prev) = self.last_released {
            if s.t - prev > self.period_guess() {
                self.restart();
            }
        }
        self.last_released = Some(s.t);
        if self.history.len() == self.cfg.history_capacity {
            self.history.pop_front();
        }
        self.history.push_back(s);

        match self.mode {
            Mode::Empty => {
                self.mode = Mode::Init {
                    max: s,
                    min: s,
                    min_before_max: s.u,
                    max_before_min: s.u,
                };
            }
            Mode::Init {
                mut max,
                mut min,
                mut min_before_max,
                mut max_before_min,
            } => {
                if s.u > max.u {
                    max = s;
                    min_before_max = min.u;
                }
                if s.u < min.u {
                    min = s;
                    max_before_min = max.u;
                }
                let d = self
                    .cfg
                    .hysteresis_min
                    .max(self.cfg.hysteresis_frac * (max.u - min.u));
                let max_ok = s.u < max.u - d && max.u - min_before_max >= d;
                let min_ok = s.u > min.u + d && max_before_min - min.u >= d;
                self.mode = Mode::Init {
                    max,
                    min,
                    min_before_max,
                    max_before_min,
                };
                let range = max.u - min.u;
                match (max_ok, min_ok) {
                    (true, true) if min.t < max.t => self.confirm_min(min, range),
                    (true, _) => self.confirm_max(max, range),
                    (false, true) => self.confirm_min(min, range),
                    (false, false) => {}
                }
            }
            Mode::SeekMin { mut cand } => {
                self.decay_p2p(s.t);
                if s.u < cand.u {
                    cand = s;
                    self.mode = Mode::SeekMin { cand };
                } else if s.u > cand.u + self.delta() {
                    let swing = self.last_max.map_or(0.0, |m| m.u - cand.u);
                    self.confirm_min(cand, swing);
                }
            }
            Mode::SeekMax { mut cand } => {
                self.decay_p2p(s.t);
                if s.u > cand.u {
                    cand = s;
                    self.mode = Mode::SeekMax { cand };
                } else if s.u < cand.u - self.delta() {
                    let swing = self.last_min.map_or(0.0, |m| cand.u - m.u);
                    self.confirm_max(cand, swing);
                }
            }
        }

        if let Some(mut p) = self.pending {
            if let Some(period) = self.fit_period(&p) {
                // Quick fit once its widest window (a half-sweep past the minimum) is in;
                // if the turning point is lost in a gap, wait for the full window.
                let quick_at =
                    p.raw.t + 2.0 * self.cfg.fit_half_window * FIT_WIDENING[2] * self.duty * period;
                let full_at = p.raw.t + FULL_WINDOW * period;
                if !p.deferred && s.t >= quick_at {
                    match self.fit(&p, period, false) {
                        Some(f) => {
                            self.pending = None;
                            self.close(p, Some(f));
                        }
                        None => {
                            p.deferred = true;
                            self.pending = Some(p);
                        }
                    }
                } else if p.deferred && s.t >= full_at {
                    self.pending = None;
                    let f = self.fit(&p, period, true);
                    self.close(p, f);
                }
            }
        }
    }

    /// Median of the recent swings (robust to a spike or two).
    fn p2p(&self) -> Option<f64> {
        let n = self.swings.len();
        if n == 0 {
            return None;
        }
        let mut v = [0.0f64; SWINGS];
        for (d, s) in v.iter_mut().zip(self.swings.iter()) {
            *d = *s;
        }
        v[..n].sort_unstable_by(f64::total_cmp);
        Some(v[n / 2])
    }

    fn push_swing(&mut self, swing: f64) {
        if self.swings.len() == SWINGS {
            self.swings.pop_front();
        }
        self.swings.push_back(swing.max(0.0));
    }

    /// When a half-swing takes longer than a period, the amplitude has shrunk (or a spike
    /// inflated the estimate): let the peak-to-peak follow the range of the last period.
    fn decay_p2p(&mut self, now: f64) {
        let period = self.period_guess();
        if now - self.last_turn_t <= period {
            return;
        }
        let (lo, hi) = self
            .history
            .iter()
            .rev()
            .take_while(|e| e.t >= now - period)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), e| {
                (lo.min(e.u), hi.max(e.u))
            });
        let range = hi - lo;
        if range.is_finite() && self.p2p().is_some_and(|p| range < p) {
            self.swings.clear();
            self.swings.push_back(range);
        }
    }

    fn confirm_max(&mut self, ext: Ext, swing: f64) {
        self.counters.turning_points += 1;
        self.push_swing(swing);
        self.last_turn_t = ext.t;
        self.last_max = Some(ext);
        let cand = self.extreme_after(ext.t, false).unwrap_or(ext);
        self.mode = Mode::SeekMin { cand };
    }

    fn confirm_min(&mut self, ext: Ext, swing: f64) {
        self.counters.turning_points += 1;
        self.push_swing(swing);
        self.last_turn_t = ext.t;
        if let Some(p) = self.pending.take() {
            self.refine_and_close(p);
        }
        self.pending = Some(PendingMin {
            raw: ext,
            max_before: self.last_max,
            deferred: false,
        });
        self.last_min = Some(ext);
        let cand = self.extreme_after(ext.t, true).unwrap_or(ext);
        self.mode = Mode::SeekMax { cand };
    }

    /// The largest (`max = true`) or smallest sample of the history after `t`.
    fn extreme_after(&self, t: f64, max: bool) -> Option<Ext> {
        self.history
            .iter()
            .rev()
            .take_while(|e| e.t > t)
            .fold(None, |best: Option<Ext>, e| match best {
                Some(b) if (max && b.u >= e.u) || (!max && b.u <= e.u) => Some(b),
                _ => Some(*e),
            })
    }

    /// The period to fit a pending minimum with: the cycle it closes, else twice the half-swing
    /// before it, else twice the half-swing after it.
    fn pending_period(&self, p: &PendingMin) -> Option<f64> {
        let guess = if let Some(b) = self.boundary {
            Some(p.raw.t - b.t)
        } else if let Some(m) = p.max_before {
            Some(2.0 * (p.raw.t - m.t))
        } else {
            self.last_max
                .filter(|m| m.t > p.raw.t)
                .map(|m| 2.0 * (m.t - p.raw.t))
        }?;
        (guess.is_finite() && guess > 0.0)
            .then(|| guess.clamp(self.cfg.min_period_s, self.cfg.max_period_s))
    }

    /// The period to fit with: from the raw minimum, but the last accepted period when the raw
    /// one is within 35 % of it or of a multiple of it (cycles lost in a gap); the second value
    /// is that multiple.
    fn fit_period(&self, p: &PendingMin) -> Option<f64> {
        self.fit_period_and_cycles(p).map(|(period, _)| period)
    }

    fn fit_period_and_cycles(&self, p: &PendingMin) -> Option<(f64, f64)> {
        let raw = self.pending_period(p)?;
        if let Some(last) = self.last_valid_period {
            let n = Float::round(raw / last).max(1.0);
            if Float::abs(raw / (n * last) - 1.0) < 0.35 {
                return Some((last, n));
            }
        }
        Some((raw, 1.0))
    }

    /// Fit the pending minimum (quick windows, then if `full` the full window), refitting with
    /// the period implied by the fitted minimum until it settles.
    fn fit(&self, p: &PendingMin, period: f64, full: bool) -> Option<(f64, f64)> {
        let cycles = self.fit_period_and_cycles(p).map_or(1.0, |(_, n)| n);
        let mut period = period;
        let mut fitted = None;
        for _ in 0..3 {
            let (tl, tr) = ((1.0 - self.duty) * period, self.duty * period);
            let Some((t, u)) = self.fit_min(p.raw, tl, tr, false).or_else(|| {
                if full {
                    self.fit_min(p.raw, tl, tr, true)
                } else {
                    None
                }
            }) else {
                break;
            };
            fitted = Some((t, u.min(p.raw.u)));
            let Some(b) = self.boundary else { break };
            let next = ((t - b.t) / cycles).clamp(self.cfg.min_period_s, self.cfg.max_period_s);
            if Float::abs(next - period) < 1e-4 * period {
                break;
            }
            period = next;
        }
        fitted
    }

    /// Fit whatever is available and close (forced: a new minimum, a restart, a flush).
    fn refine_and_close(&mut self, p: PendingMin) {
        let f = self
            .fit_period(&p)
            .and_then(|period| self.fit(&p, period, true));
        self.close(p, f);
    }

    /// Place the boundary at the fitted minimum (or a fallback) and emit the cycle it closes.
    fn close(&mut self, p: PendingMin, fitted: Option<(f64, f64)>) {
        let (t_ref, u_ref) = match fitted {
            Some(f) => f,
            None => {
                self.counters.fit_fallbacks += 1;
                (self.parabola_min(p.raw).unwrap_or(p.raw.t), p.raw.u)
            }
        };
        let index = match self.boundary {
            Some(b) => {
                let end = t_ref;
                if self.validate(b, p, end, u_ref) {
                    let c = ClosedCycle {
                        index: b.index,
                        start_s: b.t,
                        end_s: end,
                    };
                    self.counters.cycles_closed += 1;
                    if self.recent.len() == RECENT_CYCLES {
                        self.recent.pop_front();
                    }
                    self.recent.push_back(c);
                    if self.out.len() == OUTPUT_CAPACITY {
                        self.out.pop_front();
                        self.counters.output_overflow += 1;
                    }
                    self.out.push_back(c);
                    b.index.saturating_add(1)
                } else {
                    self.counters.cycles_rejected += 1;
                    b.index.saturating_add(self.missed_cycles(end - b.t))
                }
            }
            None => self.next_index,
        };
        self.boundary = Some(Boundary {
            index,
            t: t_ref,
            u: u_ref,
        });
        self.next_index = index.saturating_add(1);
    }

    /// How many cycles a rejected span of `period` seconds most likely held: `n` if it is
    /// within ±0.2 of `n ≥ 2` accepted periods (turning points lost in a gap), else 1. Keeps
    /// the indices in step with the gait's cycles.
    fn missed_cycles(&self, period: f64) -> i64 {
        let Some(last) = self.last_valid_period else {
            return 1;
        };
        let ratio = period / last;
        let n = Float::round(ratio);
        if (2.0..1e6).contains(&n) && Float::abs(ratio - n) < 0.2 {
            n as i64
        } else {
            1
        }
    }

    fn validate(&mut self, start: Boundary, end: PendingMin, end_t: f64, end_u: f64) -> bool {
        let period = end_t - start.t;
        if !(period >= self.cfg.min_period_s && period <= self.cfg.max_period_s) {
            self.counters.rejected_period_bounds += 1;
            if period.is_finite() {
                let r = self
                    .counters
                    .rejected_period_range_s
                    .get_or_insert((period, period));
                *r = (r.0.min(period), r.1.max(period));
            }
            return false;
        }
        let Some(mx) = end.max_before.filter(|m| m.t > start.t && m.t < end.raw.t) else {
            self.counters.rejected_no_sweep += 1;
            return false;
        };
        let rise = mx.u - start.u;
        let fall = mx.u - end_u;
        if !(rise > 0.0 && fall > 0.0)
            || rise.min(fall) < self.cfg.min_swing_symmetry * rise.max(fall)
        {
            self.counters.rejected_asymmetric += 1;
            return false;
        }
        let r = self.cfg.max_period_ratio;
        let within = |a: f64, b: f64| a <= b * r && b <= a * r;
        let ok = match self.last_valid_period {
            None => true,
            Some(last) if within(period, last) => true,
            Some(_) => match self.ratio_failed_period {
                Some(prev) if within(period, prev) => true,
                _ => {
                    self.ratio_failed_period = Some(period);
                    self.counters.rejected_period_jump += 1;
                    false
                }
            },
        };
        if ok {
            self.last_valid_period = Some(period);
            self.ratio_failed_period = None;
        }
        ok
    }

    /// Two-sided fit around the raw minimum `t₀`: `u = c + a·(1 − cos ω₁(t − x₀))` before
    /// `x₀` and `c + a·(1 − cos ω₂(t − x₀))` after it, with `ω₁ = π / t_left` and
    /// `ω₂ = π / t_right` (the durations of the backward sweep ending at the minimum and of
    /// the forward sweep starting there). Linear in `(c, a)` for a given `x₀`, which is
    /// found by a grid then golden-section search of the residual sum of squares. For a
    /// sinusoid this is an exact sinusoid fit; for a wave whose sweeps differ in duration it
    /// keeps each side's own curvature. The time and value of the fitted minimum, if well
    /// posed.
    fn fit_min(&self, raw: Ext, t_left: f64, t_right: f64, full: bool) -> Option<(f64, f64)> {
        let h = 2.0 * self.cfg.fit_half_window;
        let period = t_left + t_right;
        let reach = 0.1 * period;
        let widenings: &[f64] = if full { &[0.0] } else { &FIT_WIDENING };
        for &widen in widenings {
            let (wl, wr) = if full {
                // Full: a period either side, so that a turning point lost in a gap is fitted
                // from the sweeps on both sides of the gap (the template is periodic).
                (FULL_WINDOW * period, FULL_WINDOW * period)
            } else {
                (h * widen * t_left, h * widen * t_right)
            };
            // The history is in time order: the window is a contiguous range.
            let first = self.history.partition_point(|e| e.t < raw.t - wl);
            let end = self.history.partition_point(|e| e.t <= raw.t + wr);
            let (mut left, mut right) = (0usize, 0usize);
            for e in self.history.range(first..end) {
                let dt = e.t - raw.t;
                if dt < 0.0 && dt >= -wl {
                    left += 1;
                } else if dt > 0.0 && dt <= wr {
                    right += 1;
                }
            }
            // Two samples either side of the raw minimum in the narrow window, one in the wider
            // ones; the full window fits even one side if it holds five samples.
            let enough = if full {
                (left >= 1 && right >= 1) || left >= 5 || right >= 5
            } else if widen == 1.0 {
                left >= 2 && right >= 2
            } else {
                left >= 1 && right >= 1
            };
            if left + right + 1 < 5 || !enough {
                continue;
            }
            let window = || self.history.range(first..end);
            let (w1, w2) = (PI / t_left, PI / t_right);
            // For a given x₀ the model is linear in (c, a): solve the 2×2 normal equations and
            // return the residual sum of squares.
            let fit_at = |x0: f64| -> (f64, f64) {
                // The periodic template: forward sweep 0 → 2 over t_right from x₀, backward
                // sweep 2 → 0 over t_left before it.
                let g = |t: f64| {
                    let x = (t - x0).rem_euclid_period(period);
                    let arg = if x < t_right {
                        x * w2
                    } else {
                        (period - x) * w1
                    };
                    1.0 - Float::cos(arg)
                };
                let (mut n, mut sg, mut sgg, mut su, mut sgu) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for e in window() {
                    let gi = g(e.t);
                    n += 1.0;
                    sg += gi;
                    sgg += gi * gi;
                    su += e.u;
                    sgu += gi * e.u;
                }
                let det = n * sgg - sg * sg;
                if !is_positive(det - 1e-12 * n * sgg.max(1e-300)) {
                    return (f64::INFINITY, f64::NAN);
                }
                // The template must keep its orientation (a > 0: a minimum at x₀); otherwise
                // the constrained optimum is the flat fit a = 0.
                let a = ((n * sgu - sg * su) / det).max(0.0);
                let c = (su - a * sg) / n;
                let cost = window()
                    .map(|e| {
                        let r = e.u - c - a * g(e.t);
                        r * r
                    })
                    .sum();
                (cost, c)
            };
            let sse = |x0: f64| fit_at(x0).0;
            // Search x₀ near the raw minimum: within two samples or a tenth of a period of it
            // (wherever the noise-free minimum can be), and well inside the window.
            let span = 0.6 * wl.min(wr);
            let i = self.history.partition_point(|e| e.t < raw.t);
            let near = |k: Option<usize>, default: f64| {
                k.and_then(|k| self.history.get(k)).map_or(default, |e| e.t)
            };
            let lo = (raw.t - span).max(near(i.checked_sub(2), raw.t).min(raw.t - reach));
            let hi = (raw.t + span).min(near(Some(i + 2), raw.t).max(raw.t + reach));
            // The fit must explain at least half of the variance in the window.
            let (count, sum) = window().fold((0.0, 0.0), |(n, s), e| (n + 1.0, s + e.u));
            let mean = sum / count;
            let flat_cost: f64 = window().map(|e| (e.u - mean) * (e.u - mean)).sum::<f64>() * 0.5;
            const GRID: usize = 24;
            let step = (hi - lo) / GRID as f64;
            if !is_positive(step) {
                continue;
            }
            let (mut best, mut best_cost) = (raw.t, f64::INFINITY);
            for k in 0..=GRID {
                let x = lo + step * k as f64;
                let c = sse(x);
                if c < best_cost {
                    (best, best_cost) = (x, c);
                }
            }
            if !best_cost.is_finite() {
                continue;
            }
            // Golden section in the grid cell either side of the best grid point.
            let (mut a, mut b) = (best - step, best + step);
            let g = 0.618_033_988_749_894_9; // (√5 − 1) / 2
            let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
            let (mut f1, mut f2) = (sse(x1), sse(x2));
            for _ in 0..30 {
                if f1 <= f2 {
                    (b, x2, f2) = (x2, x1, f1);
                    x1 = b - g * (b - a);
                    f1 = sse(x1);
                } else {
                    (a, x1, f1) = (x1, x2, f2);
                    x2 = a + g * (b - a);
                    f2 = sse(x2);
                }
            }
            let x0 = 0.5 * (a + b);
            // A minimum at the edge of the search range is not a minimum of the fit.
            if x0 > lo + 0.5 * step && x0 < hi - 0.5 * step && x0.is_finite() {
                let (cost, c) = fit_at(x0);
                // Quick fits must see data near the turning point: the hole in the samples
                // around x₀ no longer than QUICK_MAX_HOLE periods.
                let j = self.history.partition_point(|e| e.t <= x0);
                let before = j
                    .checked_sub(1)
                    .and_then(|k| self.history.get(k))
                    .map(|e| e.t);
                let after = self.history.get(j).map(|e| e.t);
                let hole_ok = full
                    || matches!((before, after), (Some(b), Some(a)) if a - b <= QUICK_MAX_HOLE * period);
                if c.is_finite() && cost < flat_cost && hole_ok {
                    return Some((x0, c));
                }
            }
        }
        None
    }

    /// Vertex of the parabola through the raw minimum and its neighbours in the history.
    fn parabola_min(&self, raw: Ext) -> Option<f64> {
        let i = self.history.partition_point(|e| e.t < raw.t);
        if self.history.get(i)?.t != raw.t {
            return None;
        }
        let p0 = *self.history.get(i.checked_sub(1)?)?;
        let p2 = *self.history.get(i + 1)?;
        let (x0, x2) = (p0.t - raw.t, p2.t - raw.t);
        // u = A x² + B x + u1 through (x0, u0), (0, u1), (x2, u2).
        let (d0, d2) = ((p0.u - raw.u) / x0, (p2.u - raw.u) / x2);
        let a = (d2 - d0) / (x2 - x0);
        let b = d0 - a * x0;
        if !is_positive(a) {
            return None;
        }
        let v = -b / (2.0 * a);
        (v > x0 && v < x2 && v.is_finite()).then_some(raw.t + v)
    }
}

/// `x > 0`, false for NaN.
fn is_positive(x: f64) -> bool {
    x > 0.0
}

/// `x mod p` into `[0, p)` without `std`.
trait RemEuclidPeriod {
    fn rem_euclid_period(self, p: f64) -> f64;
}

impl RemEuclidPeriod for f64 {
    fn rem_euclid_period(self, p: f64) -> f64 {
        let r = self - p * Float::floor(self / p);
        if r >= p || r < 0.0 { 0.0 } else { r }
    }
}
