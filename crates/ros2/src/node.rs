//! The terrain node, sans-IO: ROS 2 messages in, one [`NodeOutput`] per closed gait cycle
//! out. Nothing here reads a clock or a socket: the DDS loop (`dds::run_node`, feature
//! `dds`) hands in each message with its receipt time, and so do the tests.
//!
//! * **Joint states → characteristics.** A `sensor_msgs/JointState` goes through the logs
//!   crate's [`MessageReadings`] (names through the robot map, units, held repeats) and the
//!   streaming [`Replay`] (phase recovered from the measured reference joint, sections,
//!   binning, the three characteristics of the paper's §3.2 with 95 % intervals): the very
//!   path `terrastride replay` takes through a bag, so the node's figures equal a replay of
//!   the same samples.
//! * **Adaptation** (`--adapt torque|cot`, [`AdaptSettings`]). The robot walks the initial
//!   gait first (published from the first cycle's report; the initial cycles are those begun
//!   after that); after [`AdaptSettings::initial_cycles`] of them the Dual EKF (paper
//!   §3.3–3.4) starts on L_H and S_L, one update per closed cycle, and every cycle's
//!   recommendation is published as a [`GaitParameters`] for the robot's controller to walk.
//!   *Which gait a cycle walked* is not in a JointState, so the node keeps the times it sent
//!   each recommendation (robot clock: the newest joint-state stamp then) and takes a cycle
//!   to have walked the newest one sent before every leg began that cycle: a leg with
//!   offset `o` and lift-off `l` begins reference cycle `k` a share
//!   `lead = ((o − l) mod 360°) / 360°` of a period early (the binner's step offset; ½ for a
//!   tripod's second group), and a controller latches a new gait at its legs' lift-offs. A cycle during whose leg starts a recommendation arrived mixed
//!   two gaits and is not fed to the filter (counted as `mixed_cycles`). So that as few as
//!   possible do, a recommendation computed inside that window of the coming cycle,
//!   `(s − lead·T − margin, s]`, is held back until just after its reference start `s` and
//!   published then ([`TerrainNode::take_due_gaits`]): it governs the cycle after. A cycle
//!   closes some 0.7 s after its end on the PhantomX (its last leg's sections), so most
//!   recommendations are held back about a quarter cycle; cycle `k`'s figures are walked from
//!   cycle `k + 3`.
//!   *Cost of transport per cycle* (`cot`): `c_T = V·Ī / (m·g·v)` (paper Eq. 2) over the part
//!   of the cycle in which every leg walks that cycle's gait, `[start, start + (1 − lead)·T)`,
//!   from `sensor_msgs/BatteryState` (|current|, voltage) and `nav_msgs/Odometry` (planar
//!   speed, REP 105's child frame), as the simulator's controller measures it.
//!   *Bounds*: the filter keeps its gait inside them; the message is clamped to them as
//!   well, so no recommendation ever leaves them.
//! * **Robustness.** A message that cannot be used (undecodable, lengths that do not match
//!   its names, a zero stamp, a non-finite odometry) is counted as `malformed` and skipped; a
//!   non-finite joint value is a NaN cell of the read counters, a battery without a measured
//!   current or voltage `battery_unmeasured`; a message stamped before its topic's newest is
//!   `out_of_order`, and one [`CLOCK_RESET_S`] behind it a restarted clock: the node starts
//!   afresh (`clock_resets`), rather than wait for the old clock to come back. When joint states stop for longer than
//!   [`NodeSettings::silence_s`], [`TerrainNode::idle`] reports it once, with a `STALE`
//!   diagnostic and the gait held (`adapting = false`, the nominal gait without dither).

use std::collections::VecDeque;

use serde::Serialize;
use terrastride_core::binner::{CycleCharacteristics, Estimate};
use terrastride_core::characteristics::{Characteristic, PerCharacteristic};
use terrastride_core::cot::cost_of_transport;
use terrastride_core::dual_ekf::{ConfigError, CycleObservation, DualEkf, Measurement, Objective};
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_logs::map::{RobotMap, Signal};
use terrastride_logs::messages::{JointStateFields, MessageReadings};
use terrastride_logs::reader::Reading;
use terrastride_logs::replay::{Replay, ReplayCycle, ReplayError};

use crate::msgs::{
    self, BatteryState, DiagnosticArray, DiagnosticStatus, GaitParameters, Header, JointState,
    KeyValue, LegCharacteristics, Odometry, TerrainCharacteristics, Time,
};

/// A recommendation is taken to reach the robot's controller this long after it is sent, s
/// (a DDS hop on one host or a LAN is well under it).
pub const DELIVERY_MARGIN_S: f64 = 0.05;

/// A recommendation held back from a cycle's leg starts is published this long after the
/// reference start, s.
const SAFE_AFTER_START_S: f64 = 0.01;

/// The step frequency is the inverse of the median period of the last this many cycles.
const FREQUENCY_CYCLES: usize = 8;

/// A joint-state stamp this far behind the newest is a restarted clock (a robot rebooted, a
/// simulation or a bag started again), not a late message: the node starts afresh, s.
pub const CLOCK_RESET_S: f64 = 5.0;

/// Odometry and battery samples older than this behind the newest are let go, s (the cost of
/// transport reads the last closed cycle's).
const SIDE_HORIZON_S: f64 = 10.0;

/// What the node is set to do.
#[derive(Clone, Debug)]
pub struct NodeSettings {
    /// The robot map: joint names, roles, legs and offsets, the reference joint (its
    /// `position`: a JointState carries no goal).
    pub map: RobotMap,
    /// Recommend a gait, or only characterise.
    pub adapt: Option<AdaptSettings>,
    /// Joint states missing this long (receipt time) are reported as a stopped input, s.
    pub silence_s: f64,
    /// `header.frame_id` of what the node publishes.
    pub frame_id: String,
}

/// How the node adapts the gait.
#[derive(Clone, Debug, PartialEq)]
pub struct AdaptSettings {
    /// `torque` (the paper's sum of characteristics, each weighted by the inverse of its mean
    /// over the initial cycles) or `cot` (the measured cost of transport).
    pub objective: ObjectiveChoice,
    /// The gait bounds (L_H and S_L are adapted inside them).
    pub bounds: GaitBounds,
    /// The gait the robot walks before the first recommendation.
    pub initial: GaitParams,
    /// The robot's mass, kg (for the cost of transport).
    pub mass_kg: f64,
    /// Cycles measured at the initial gait before the filter starts (at least 1).
    pub initial_cycles: u32,
}

/// The adaptation's objective.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectiveChoice {
    /// The paper's: the normalised sum of the three characteristics.
    Torque,
    /// The measured cost of transport of every cycle.
    Cot,
}

impl ObjectiveChoice {
    /// Lower-case name, as on the command line and in [`GaitParameters::objective`].
    pub fn name(self) -> &'static str {
        match self {
            ObjectiveChoice::Torque => "torque",
            ObjectiveChoice::Cot => "cot",
        }
    }
}

/// The node could not start.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The map's reference is a goal.
    #[error(
        "the map's reference is {joint:?}'s goal, but a JointState carries measured positions only: set [reference] signal = \"position\" (or --reference {joint}:position)"
    )]
    GoalReference {
        /// The reference joint.
        joint: String,
    },
    /// The map's binning settings.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The adaptation's settings.
    #[error("adaptation settings: {0}")]
    Adapt(#[from] ConfigError),
    /// A setting out of range.
    #[error("{name} = {value}: {why}")]
    Setting {
        /// Which.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
}

/// What the node counted, for its diagnostics and its exit summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct NodeCounters {
    /// JointState messages received.
    pub joint_states: u64,
    /// Odometry messages received.
    pub odometry: u64,
    /// BatteryState messages received.
    pub battery: u64,
    /// Messages that could not be used (undecodable, lengths not matching the names, a zero
    /// stamp, non-finite figures), skipped.
    pub malformed: u64,
    /// Messages stamped before their topic's newest, skipped.
    pub out_of_order: u64,
    /// Cycles published.
    pub cycles: u64,
    /// Cycles that mixed two recommended gaits, not fed to the filter.
    pub mixed_cycles: u64,
    /// Recommendations published.
    pub gaits: u64,
    /// Times the joint states stopped for longer than the silence timeout.
    pub silences: u64,
    /// Times the robot's clock restarted (a stamp [`CLOCK_RESET_S`] behind the newest): the
    /// node started afresh each time.
    pub clock_resets: u64,
    /// Battery messages without a measured current or voltage (NaN, as the message allows),
    /// skipped.
    pub battery_unmeasured: u64,
}

/// What the node publishes for one closed cycle.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeOutput {
    /// `/terrastride/characteristics`.
    pub characteristics: TerrainCharacteristics,
    /// `/terrastride/gait`, when adapting: the gait in force while the initial gait is
    /// measured, then a new recommendation when it may be published at once (else it comes
    /// later from [`TerrainNode::take_due_gaits`]).
    pub gait: Option<GaitParameters>,
    /// `/diagnostics`.
    pub diagnostics: DiagnosticArray,
}

/// The node's answer to silence on its input.
#[derive(Clone, Debug, PartialEq)]
pub struct Silence {
    /// How long nothing arrived, s.
    pub silent_for_s: f64,
    /// The gait held, when adapting.
    pub gait: Option<GaitParameters>,
    /// A `STALE` status.
    pub diagnostics: DiagnosticArray,
}

/// The terrain node. See the [module documentation](self).
pub struct TerrainNode {
    settings: NodeSettings,
    readings: MessageReadings,
    replay: Replay,
    buf: Vec<Reading>,
    cycles: Vec<ReplayCycle>,
    counters: NodeCounters,
    adapter: Option<Adapter>,
    /// Newest joint-state stamp, s (robot clock).
    now_s: Option<f64>,
    /// Newest receipt time of a joint state, s (the caller's clock), and whether the silence
    /// after it was reported.
    last_receipt_s: Option<f64>,
    silent: bool,
    /// Recommendations due but not yet taken ([`TerrainNode::take_due_gaits`]).
    due: Vec<GaitParameters>,
    periods_s: VecDeque<f64>,
    /// The odometry's planar speed, m/s.
    speed: Series<f64>,
    /// The battery's `(|current| A, voltage V)`.
    battery: Series<(f64, f64)>,
}

/// A side topic's samples `(stamp s, value)`, newest last, the last [`SIDE_HORIZON_S`] of
/// them.
#[derive(Debug)]
struct Series<V> {
    samples: VecDeque<(f64, V)>,
    last_s: Option<f64>,
}

impl<V> Series<V> {
    fn new() -> Self {
        Series {
            samples: VecDeque::new(),
            last_s: None,
        }
    }

    fn clear(&mut self) {
        self.samples.clear();
        self.last_s = None;
    }

    /// Add a sample at `t` s; `false` (and nothing kept) for one before the newest. One
    /// [`CLOCK_RESET_S`] before it is the topic's clock restarting: the old samples go.
    fn push(&mut self, t: f64, v: V) -> bool {
        match self.last_s {
            Some(l) if t < l - CLOCK_RESET_S => self.samples.clear(),
            Some(l) if t < l => return false,
            _ => {}
        }
        self.last_s = Some(t);
        self.samples.push_back((t, v));
        while self
            .samples
            .front()
            .is_some_and(|&(s, _)| s < t - SIDE_HORIZON_S)
        {
            self.samples.pop_front();
        }
        true
    }

    /// The values stamped in `[from, to)`.
    fn within(&self, from: f64, to: f64) -> impl Iterator<Item = &V> {
        self.samples
            .iter()
            .filter(move |(t, _)| *t >= from && *t < to)
            .map(|(_, v)| v)
    }
}

impl TerrainNode {
    /// A node with these settings.
    pub fn new(settings: NodeSettings) -> Result<Self, NodeError> {
        let map = &settings.map;
        if map.reference.signal == Signal::Goal {
            return Err(NodeError::GoalReference {
                joint: map.joints[map.reference.joint].name.clone(),
            });
        }
        if !(settings.silence_s.is_finite() && settings.silence_s > 0.0) {
            return Err(NodeError::Setting {
                name: "silence_s",
                value: settings.silence_s,
                why: "must be a positive number of seconds",
            });
        }
        let adapter = settings
            .adapt
            .as_ref()
            .map(|a| Adapter::new(a.clone(), map))
            .transpose()?;
        Ok(Self {
            readings: MessageReadings::new(map),
            replay: Replay::new(map)?,
            buf: Vec::new(),
            cycles: Vec::new(),
            counters: NodeCounters::default(),
            adapter,
            now_s: None,
            last_receipt_s: None,
            silent: false,
            due: Vec::new(),
            periods_s: VecDeque::new(),
            speed: Series::new(),
            battery: Series::new(),
            settings,
        })
    }

    /// What was counted so far.
    pub fn counters(&self) -> NodeCounters {
        let mut c = self.counters.clone();
        c.out_of_order += self.readings.counters().time_backwards_rows;
        c
    }

    /// The readings' counters (unknown joint names, held repeats, gaps...).
    pub fn read_counters(&self) -> &terrastride_logs::reader::ReadCounters {
        self.readings.counters()
    }

    /// A message on an input topic that could not be decoded.
    pub fn malformed(&mut self) {
        self.counters.malformed += 1;
    }

    /// The gait the node recommends now, when adapting (what the last [`GaitParameters`]
    /// said).
    pub fn recommended(&self) -> Option<&GaitParameters> {
        self.adapter.as_ref().map(|a| &a.last)
    }

    /// One `sensor_msgs/JointState`, received at `receipt_s` (the caller's clock); each
    /// cycle it closes is appended to `out`.
    pub fn joint_state(&mut self, msg: &JointState, receipt_s: f64, out: &mut Vec<NodeOutput>) {
        self.counters.joint_states += 1;
        let stamp_ns = msg.header.stamp.nanos();
        let js = JointStateFields {
            name: &msg.name,
            position: &msg.position,
            velocity: &msg.velocity,
            effort: &msg.effort,
        };
        if stamp_ns == 0 || js.check_lengths().is_err() {
            self.counters.malformed += 1;
            return;
        }
        self.buf.clear();
        match self.readings.joint_state(stamp_ns, js, &mut self.buf) {
            Ok(_) => {}
            Err(b) if b.previous_s - b.time_s > CLOCK_RESET_S => {
                self.restart();
                self.counters.clock_resets += 1;
                self.buf.clear();
                if self
                    .readings
                    .joint_state(stamp_ns, js, &mut self.buf)
                    .is_err()
                {
                    return;
                }
            }
            Err(_) => {
                self.counters.out_of_order += 1;
                return;
            }
        }
        // Only a usable message counts as the input being alive.
        self.last_receipt_s = Some(receipt_s);
        self.silent = false;
        let t = stamp_ns as f64 * 1e-9;
        self.now_s = Some(self.now_s.map_or(t, |n: f64| n.max(t)));
        let cycles = &mut self.cycles;
        for r in &self.buf {
            self.replay.push(r, &mut |c| cycles.push(c));
        }
        let closed = std::mem::take(&mut self.cycles);
        for c in closed {
            out.push(self.cycle(c));
        }
        if let Some(g) = self.due_gait() {
            self.due.push(g);
        }
    }

    /// Recommendations that became due since the last call (held back from a cycle's leg
    /// starts, see the module documentation), to publish on the gait topic.
    pub fn take_due_gaits(&mut self) -> std::vec::Drain<'_, GaitParameters> {
        self.due.drain(..)
    }

    fn due_gait(&mut self) -> Option<GaitParameters> {
        let now_s = self.now_s?;
        let frame_id = self.settings.frame_id.clone();
        let g = self.adapter.as_mut()?.due(now_s)?;
        self.counters.gaits += 1;
        Some(GaitParameters {
            header: Header {
                stamp: Time::from_secs_f64(now_s),
                frame_id,
            },
            ..g
        })
    }

    /// Start afresh after the robot's clock restarted: readings, phase, binning, the side
    /// samples and the adaptation (its schedule's times are of the old clock).
    fn restart(&mut self) {
        let map = &self.settings.map;
        self.readings = MessageReadings::new(map);
        // `new` built both from the same map already.
        if let Ok(r) = Replay::new(map) {
            self.replay = r;
        }
        if let Some(a) = &self.settings.adapt
            && let Ok(adapter) = Adapter::new(a.clone(), map)
        {
            self.adapter = Some(adapter);
        }
        self.now_s = None;
        self.periods_s.clear();
        self.speed.clear();
        self.battery.clear();
        self.due.clear();
    }

    /// One `nav_msgs/Odometry`: the body's planar speed for the cost of transport (and the
    /// map's `speed` signal, where it has one).
    pub fn odometry(&mut self, msg: &Odometry) {
        self.counters.odometry += 1;
        let stamp_ns = msg.header.stamp.nanos();
        let v = msg.twist.twist.linear;
        let speed = v.x.hypot(v.y);
        if stamp_ns == 0 || !speed.is_finite() {
            self.counters.malformed += 1;
            return;
        }
        if !self.speed.push(stamp_ns as f64 * 1e-9, speed) {
            self.counters.out_of_order += 1;
            return;
        }
        if let Some(joint) = self.settings.map.speed_joint() {
            self.buf.clear();
            if self
                .readings
                .side_reading(joint, Signal::Speed, stamp_ns, speed, &mut self.buf)
                .is_err()
            {
                self.counters.out_of_order += 1;
                return;
            }
            let cycles = &mut self.cycles;
            for r in &self.buf {
                self.replay.push(r, &mut |c| cycles.push(c));
            }
        }
    }

    /// One `sensor_msgs/BatteryState`: the bus's current and voltage for the cost of
    /// transport.
    pub fn battery(&mut self, msg: &BatteryState) {
        self.counters.battery += 1;
        let stamp_ns = msg.header.stamp.nanos();
        let (current, voltage) = (f64::from(msg.current).abs(), f64::from(msg.voltage));
        if stamp_ns == 0 {
            self.counters.malformed += 1;
            return;
        }
        if !current.is_finite() || !voltage.is_finite() {
            self.counters.battery_unmeasured += 1;
            return;
        }
        if !self
            .battery
            .push(stamp_ns as f64 * 1e-9, (current, voltage))
        {
            self.counters.out_of_order += 1;
        }
    }

    /// Time has passed on the caller's clock without a message: once the joint states have
    /// been silent for [`NodeSettings::silence_s`], the silence is reported (once until they
    /// resume), and the gait is held.
    pub fn idle(&mut self, now_receipt_s: f64) -> Option<Silence> {
        let last = self.last_receipt_s?;
        let silent_for_s = now_receipt_s - last;
        if self.silent || silent_for_s < self.settings.silence_s {
            return None;
        }
        self.silent = true;
        self.counters.silences += 1;
        let stamp = Time::from_secs_f64(self.now_s.unwrap_or(0.0));
        let header = self.header(stamp);
        // The robot's clock when the hold goes out, as well as the node can tell: the newest
        // stamp and the silence since, on the node's clock.
        let at_s = self.now_s.map_or(f64::NEG_INFINITY, |t| t + silent_for_s);
        let gait = self.adapter.as_mut().map(|a| {
            a.hold(at_s);
            let mut g = a.last.clone();
            g.header = header.clone();
            g
        });
        let status = DiagnosticStatus {
            level: DiagnosticStatus::STALE,
            name: "terrastride: terrain".to_string(),
            message: format!("no joint states for {silent_for_s:.1} s; gait held"),
            hardware_id: self.settings.map.name.clone(),
            values: self.counter_values(),
        };
        Some(Silence {
            silent_for_s,
            gait,
            diagnostics: DiagnosticArray {
                header: self.header(stamp),
                status: vec![status],
            },
        })
    }

    fn header(&self, stamp: Time) -> Header {
        Header {
            stamp,
            frame_id: self.settings.frame_id.clone(),
        }
    }

    fn cycle(&mut self, c: ReplayCycle) -> NodeOutput {
        self.counters.cycles += 1;
        let map = &self.settings.map;
        let (start_s, period_s) = c
            .reference
            .map_or((f64::NAN, f64::NAN), |r| (r.start_s, r.period_s()));
        if period_s.is_finite() {
            self.periods_s.push_back(period_s);
            if self.periods_s.len() > FREQUENCY_CYCLES {
                self.periods_s.pop_front();
            }
        }
        let end_s = start_s + period_s;
        let stamp = Time::from_secs_f64(if end_s.is_finite() {
            end_s
        } else {
            self.now_s.unwrap_or(0.0)
        });
        let characteristics = TerrainCharacteristics {
            header: self.header(stamp),
            cycle: c.characteristics.cycle,
            reference_detected: c.reference.is_some(),
            cycle_start_s: start_s,
            period_s,
            distance_m: c.distance_m.unwrap_or(f64::NAN),
            robot: leg_message(
                "robot",
                &c.characteristics.robot,
                &c.characteristics.section_counts.iter().collect::<Vec<_>>(),
            ),
            legs: map
                .legs
                .iter()
                .zip(&c.characteristics.legs)
                .enumerate()
                .map(|(i, (l, v))| {
                    let counts: Vec<_> = c
                        .characteristics
                        .section_counts
                        .get(i)
                        .into_iter()
                        .collect();
                    leg_message(&l.name, v, &counts)
                })
                .collect(),
        };
        let frequency_hz = median(self.periods_s.iter().copied()).map_or(f64::NAN, |p| 1.0 / p);
        let frame_id = self.settings.frame_id.clone();
        let gait = if let Some(reference) = c.reference
            && let Some(adapter) = self.adapter.as_mut()
        {
            let cot = adapter.wants_cot().then(|| {
                let lead = adapter.lead_turns;
                let to = reference.start_s + (1.0 - lead) * reference.period_s();
                cycle_cot(
                    &self.battery,
                    &self.speed,
                    reference.start_s,
                    to,
                    adapter.settings.mass_kg,
                )
            });
            let now_s = self.now_s.unwrap_or(reference.end_s);
            let mixed = adapter.update(
                &c.characteristics,
                reference.start_s,
                period_s,
                cot.flatten(),
                now_s,
            );
            if mixed {
                self.counters.mixed_cycles += 1;
            }
            adapter.last.step_frequency_hz = frequency_hz;
            if let Some((_, g)) = adapter.pending.as_mut() {
                g.step_frequency_hz = frequency_hz;
            }
            // Before adapting, the gait in force is published each cycle as it is; after, a
            // new recommendation as soon as it is safe (now, or at `due_gait`).
            let g = if adapter.ekf.is_none() {
                // The initial gait is in force from its first publication: a robot that
                // walked something else until then has those cycles left out.
                if adapter.sent[0].0 == f64::NEG_INFINITY {
                    adapter.sent[0].0 = now_s;
                }
                Some(adapter.last.clone())
            } else {
                adapter.due(now_s)
            };
            g.map(|mut g| {
                g.header = Header {
                    stamp: Time::from_secs_f64(now_s),
                    frame_id,
                };
                self.counters.gaits += 1;
                g
            })
        } else {
            None
        };
        let diagnostics = self.diagnostics(&characteristics, gait.as_ref());
        NodeOutput {
            characteristics,
            gait,
            diagnostics,
        }
    }

    fn counter_values(&self) -> Vec<KeyValue> {
        let c = self.counters();
        [
            ("joint_states", c.joint_states),
            ("odometry", c.odometry),
            ("battery", c.battery),
            ("malformed", c.malformed),
            ("out_of_order", c.out_of_order),
            ("cycles", c.cycles),
            ("mixed_cycles", c.mixed_cycles),
            ("silences", c.silences),
            ("clock_resets", c.clock_resets),
            ("battery_unmeasured", c.battery_unmeasured),
        ]
        .into_iter()
        .map(|(k, v)| KeyValue {
            key: k.to_string(),
            value: v.to_string(),
        })
        .collect()
    }

    /// The same figures as a `diagnostic_msgs/DiagnosticArray`, for `ros2 topic echo`, rqt
    /// and Foxglove without terrastride's messages built.
    fn diagnostics(
        &self,
        t: &TerrainCharacteristics,
        gait: Option<&GaitParameters>,
    ) -> DiagnosticArray {
        let kv = |k: String, v: String| KeyValue { key: k, value: v };
        let value = |c: &msgs::Characteristic| {
            if c.valid {
                format!(
                    "{:.6} [{:.6}, {:.6}] n={}",
                    c.value, c.ci95_low, c.ci95_high, c.samples
                )
            } else {
                format!("none (n={})", c.samples)
            }
        };
        let mut terrain = DiagnosticStatus {
            level: DiagnosticStatus::OK,
            name: "terrastride: terrain".to_string(),
            message: format!(
                "cycle {}: slippage {} 1/(N·m), sinkage {} N·m, resistance {} N·m",
                t.cycle,
                short(&t.robot.slippage),
                short(&t.robot.sinkage),
                short(&t.robot.resistance)
            ),
            hardware_id: self.settings.map.name.clone(),
            values: vec![
                kv("cycle".into(), t.cycle.to_string()),
                kv("period_s".into(), format!("{:.4}", t.period_s)),
                kv("distance_m".into(), format!("{:.4}", t.distance_m)),
            ],
        };
        if !t.reference_detected {
            terrain.level = DiagnosticStatus::WARN;
        }
        for l in std::iter::once(&t.robot).chain(&t.legs) {
            terrain
                .values
                .push(kv(format!("{}.slippage_per_nm", l.leg), value(&l.slippage)));
            terrain
                .values
                .push(kv(format!("{}.sinkage_nm", l.leg), value(&l.sinkage)));
            terrain
                .values
                .push(kv(format!("{}.resistance_nm", l.leg), value(&l.resistance)));
        }
        terrain.values.extend(self.counter_values());
        let mut status = vec![terrain];
        if let Some(g) = gait {
            status.push(DiagnosticStatus {
                level: DiagnosticStatus::OK,
                name: "terrastride: gait".to_string(),
                message: format!(
                    "{}: L_H {:.1} mm, S_L {:.1} mm{}",
                    g.objective,
                    g.nominal_leg_height_m * 1e3,
                    g.nominal_stride_length_m * 1e3,
                    if g.converged { ", converged" } else { "" }
                ),
                hardware_id: self.settings.map.name.clone(),
                values: vec![
                    kv("leg_height_m".into(), format!("{:.5}", g.leg_height_m)),
                    kv(
                        "stride_length_m".into(),
                        format!("{:.5}", g.stride_length_m),
                    ),
                    kv(
                        "step_frequency_hz".into(),
                        format!("{:.4}", g.step_frequency_hz),
                    ),
                    kv(
                        "nominal_leg_height_m".into(),
                        format!("{:.5}", g.nominal_leg_height_m),
                    ),
                    kv(
                        "nominal_stride_length_m".into(),
                        format!("{:.5}", g.nominal_stride_length_m),
                    ),
                    kv("converged".into(), g.converged.to_string()),
                    kv("adapting".into(), g.adapting.to_string()),
                ],
            });
        }
        DiagnosticArray {
            header: t.header.clone(),
            status,
        }
    }
}

fn short(c: &msgs::Characteristic) -> String {
    if c.valid {
        format!("{:.4}", c.value)
    } else {
        "none".to_string()
    }
}

/// One estimate as a message (NaN where the cycle gave none).
fn characteristic_message(e: Option<&Estimate>, samples: u64) -> msgs::Characteristic {
    match e {
        Some(e) => msgs::Characteristic {
            valid: true,
            value: e.value,
            ci95_low: e.ci95_lo,
            ci95_high: e.ci95_hi,
            samples: e.samples,
        },
        None => msgs::Characteristic {
            valid: false,
            value: f64::NAN,
            ci95_low: f64::NAN,
            ci95_high: f64::NAN,
            samples,
        },
    }
}

/// The load samples a characteristic is made of in one leg's `[role][section]` counts
/// (paper §3.2: slippage the coxa in support, sinkage the femur in lower and support,
/// resistance the coxa in lift and lower).
fn samples_of(counts: &[[u32; 3]; 3], c: Characteristic) -> u64 {
    use terrastride_core::phase::Section;
    use terrastride_core::telemetry::JointRole;
    let (role, sections): (JointRole, &[Section]) = match c {
        Characteristic::Slippage => (JointRole::Coxa, &[Section::Support]),
        Characteristic::Sinkage => (JointRole::Femur, &[Section::Lower, Section::Support]),
        Characteristic::Resistance => (JointRole::Coxa, &[Section::Lift, Section::Lower]),
    };
    sections
        .iter()
        .map(|s| u64::from(counts[role.index()][s.index()]))
        .sum()
}

fn leg_message(
    leg: &str,
    v: &PerCharacteristic<Option<Estimate>>,
    counts: &[&[[u32; 3]; 3]],
) -> LegCharacteristics {
    let m = |c: Characteristic| {
        let n = counts.iter().map(|k| samples_of(k, c)).sum();
        characteristic_message(v.get(c).as_ref(), n)
    };
    LegCharacteristics {
        leg: leg.to_string(),
        slippage: m(Characteristic::Slippage),
        sinkage: m(Characteristic::Sinkage),
        resistance: m(Characteristic::Resistance),
    }
}

fn median(v: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = v.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The cost of transport over `[from, to)`: mean |current| and voltage of the battery
/// samples in it, speed the mean of the odometry's in it; `None` where either has no sample
/// there or the robot did not move.
fn cycle_cot(
    battery: &Series<(f64, f64)>,
    speed: &Series<f64>,
    from: f64,
    to: f64,
    mass_kg: f64,
) -> Option<f64> {
    let mean = |it: &mut dyn Iterator<Item = f64>| {
        let (n, sum) = it.fold((0u32, 0.0), |(n, s), x| (n + 1, s + x));
        (n > 0).then(|| sum / f64::from(n))
    };
    let current = mean(&mut battery.within(from, to).map(|&(i, _)| i))?;
    let voltage = mean(&mut battery.within(from, to).map(|&(_, v)| v))?;
    let speed = mean(&mut speed.within(from, to).copied())?;
    cost_of_transport(voltage, current, mass_kg, speed).ok()
}

/// The Dual EKF and the schedule of what was recommended when.
struct Adapter {
    settings: AdaptSettings,
    /// The largest share of a period by which a leg begins a reference cycle early.
    lead_turns: f64,
    ekf: Option<DualEkf>,
    /// `(robot time sent s, L_H mm, S_L mm)`, oldest first; the initial gait at −∞.
    sent: Vec<(f64, [f64; 2])>,
    /// Robot characteristics of the initial cycles (for the torque weights).
    initial: Vec<PerCharacteristic<Option<f64>>>,
    /// The recommendation in force (the last published).
    last: GaitParameters,
    /// The next recommendation and when it may be published (robot time, s).
    pending: Option<(f64, GaitParameters)>,
    /// The node's cycle whose update first passed the convergence test.
    converged_at: Option<i64>,
}

impl Adapter {
    fn new(settings: AdaptSettings, map: &RobotMap) -> Result<Self, NodeError> {
        settings
            .bounds
            .check(&settings.initial)
            .map_err(|_| NodeError::Setting {
                name: "initial gait",
                value: settings.initial.leg_height_m,
                why: "must lie inside the gait bounds",
            })?;
        if !(settings.mass_kg.is_finite() && settings.mass_kg > 0.0) {
            return Err(NodeError::Setting {
                name: "mass_kg",
                value: settings.mass_kg,
                why: "must be a positive mass in kg",
            });
        }
        // Validate the filter's configuration now, not at the first update.
        settings.bounds.dual_ekf_config(Objective::Cot)?;
        // A leg's cycle starts at its lift-off: `(offset − lift-off) mod 360°` of a period
        // before the reference's (the binner's step offset).
        let lead_turns = map
            .legs
            .iter()
            .map(|l| (l.offset_deg - l.sections.lift_off_deg).rem_euclid(360.0) / 360.0)
            .fold(0.0, f64::max);
        let b = settings.bounds;
        let initial_mm = [
            settings.initial.leg_height_m * 1e3,
            settings.initial.stride_m * 1e3,
        ];
        let last = GaitParameters {
            header: Header::default(),
            cycle: -1,
            objective: settings.objective.name().to_string(),
            leg_height_m: settings.initial.leg_height_m,
            stride_length_m: settings.initial.stride_m,
            step_frequency_hz: settings.initial.frequency_hz,
            leg_height_min_m: b.leg_height_m[0],
            leg_height_max_m: b.leg_height_m[1],
            stride_length_min_m: b.stride_m[0],
            stride_length_max_m: b.stride_m[1],
            nominal_leg_height_m: settings.initial.leg_height_m,
            nominal_stride_length_m: settings.initial.stride_m,
            converged: false,
            converged_at_cycle: -1,
            adapting: false,
        };
        Ok(Self {
            lead_turns,
            ekf: None,
            sent: vec![(f64::NEG_INFINITY, initial_mm)],
            initial: Vec::new(),
            last,
            pending: None,
            converged_at: None,
            settings,
        })
    }

    fn wants_cot(&self) -> bool {
        self.settings.objective == ObjectiveChoice::Cot
    }

    /// The gait every leg walked in the cycle starting at `start_s` with period `period_s`,
    /// or `None` if a recommendation arrived while its legs were starting it.
    fn walked(&self, start_s: f64, period_s: f64) -> Option<[f64; 2]> {
        let first_leg_start = start_s - self.lead_turns * period_s - DELIVERY_MARGIN_S;
        let last_leg_start = start_s;
        let latched = self
            .sent
            .iter()
            .rev()
            .find(|(t, _)| *t <= first_leg_start)?;
        let arrived_during = self
            .sent
            .iter()
            .any(|(t, _)| *t > first_leg_start && *t <= last_leg_start);
        (!arrived_during).then_some(latched.1)
    }

    /// Feed a closed cycle; `true` if it mixed two gaits.
    fn update(
        &mut self,
        c: &CycleCharacteristics,
        start_s: f64,
        period_s: f64,
        cot: Option<f64>,
        now_s: f64,
    ) -> bool {
        let robot = c.robot.map(|_, e| e.map(|e| e.value));
        if self.ekf.is_none() {
            // Measuring the initial gait (cycle 0 starts from wherever the robot was).
            if self.sent.len() == 1 && self.walked(start_s, period_s).is_some() {
                self.initial.push(robot);
            }
            if self.initial.len() >= self.settings.initial_cycles.max(1) as usize {
                self.start();
            }
            return false;
        }
        let Some(walked_mm) = self.walked(start_s, period_s) else {
            return true;
        };
        let Some(ekf) = self.ekf.as_mut() else {
            return false;
        };
        let characteristics = PerCharacteristic::from_fn(|k| {
            robot.get(k).map(|value| Measurement { value, sigma: None })
        });
        let update = ekf.step(&CycleObservation {
            walked_mm: &walked_mm,
            characteristics,
            cot: cot.map(|value| Measurement { value, sigma: None }),
        });
        let b = self.settings.bounds;
        let clamp = |v_mm: f64, [lo, hi]: [f64; 2]| (v_mm * 1e-3).clamp(lo, hi);
        let command = [
            clamp(update.command_mm[0], b.leg_height_m),
            clamp(update.command_mm[1], b.stride_m),
        ];
        let mut next = self.last.clone();
        next.cycle = c.cycle;
        next.leg_height_m = command[0];
        next.stride_length_m = command[1];
        next.nominal_leg_height_m = clamp(update.nominal_mm[0], b.leg_height_m);
        next.nominal_stride_length_m = clamp(update.nominal_mm[1], b.stride_m);
        next.converged = update.converged;
        if update.converged_at_cycle.is_some() && self.converged_at.is_none() {
            self.converged_at = Some(c.cycle);
        }
        next.converged_at_cycle = self.converged_at.unwrap_or(-1);
        next.adapting = true;
        self.pending = Some((self.safe_time(now_s, start_s, period_s), next));
        false
    }

    /// The first moment from `now_s` at which a recommendation reaches every leg before
    /// the same cycle start, given the cycle starting at `start_s` with period `period_s`:
    /// `now_s` itself, or just after the next reference start when `now_s` falls where some
    /// legs would latch it for the coming cycle and others not, `(s − lead·T − margin, s]`.
    fn safe_time(&self, now_s: f64, start_s: f64, period_s: f64) -> f64 {
        // Where legs start over more of the period than is left, there is no moment that
        // reaches them all before one cycle start (a wave gait at a short period): publish
        // now, and the filter leaves out the cycles that mix.
        if !(period_s.is_finite() && period_s > 0.0)
            || (self.lead_turns * period_s + DELIVERY_MARGIN_S + SAFE_AFTER_START_S) >= period_s
        {
            return now_s;
        }
        let k = ((now_s - start_s) / period_s).ceil();
        let next_start = start_s + k * period_s;
        if now_s > next_start - self.lead_turns * period_s - DELIVERY_MARGIN_S {
            next_start + SAFE_AFTER_START_S
        } else {
            now_s
        }
    }

    /// The pending recommendation, if it is due at `now_s`: it is then the one in force
    /// (the schedule records it as sent now).
    fn due(&mut self, now_s: f64) -> Option<GaitParameters> {
        if self.pending.as_ref().is_none_or(|(due, _)| now_s < *due) {
            return None;
        }
        let (_, g) = self.pending.take()?;
        self.sent
            .push((now_s, [g.leg_height_m * 1e3, g.stride_length_m * 1e3]));
        // Only the schedule's recent part can still be looked up.
        if self.sent.len() > 64 {
            self.sent.drain(..self.sent.len() - 64);
        }
        self.last = g;
        Some(self.last.clone())
    }

    fn start(&mut self) {
        let objective = match self.settings.objective {
            ObjectiveChoice::Cot => Objective::Cot,
            ObjectiveChoice::Torque => Objective::Torque {
                weights: PerCharacteristic::from_fn(|k| {
                    let v: Vec<f64> = self.initial.iter().filter_map(|c| *c.get(k)).collect();
                    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
                    if m.is_finite() && m > 0.0 {
                        1.0 / m
                    } else {
                        1.0
                    }
                }),
            },
        };
        let initial_mm = self.sent[0].1;
        // Validated in `new` for the same bounds; only the weights differ, and they are
        // finite and positive.
        if let Ok(cfg) = self.settings.bounds.dual_ekf_config(objective)
            && let Ok(ekf) = DualEkf::new(cfg, &initial_mm)
        {
            self.ekf = Some(ekf);
            self.last.adapting = true;
        }
    }

    /// The input stopped: walk the nominal gait, without dither, until it resumes; sent at
    /// `at_s` on the robot's clock.
    fn hold(&mut self, at_s: f64) {
        self.pending = None;
        if self.ekf.is_none() {
            // Still measuring the initial gait: nothing was recommended to hold.
            self.last.adapting = false;
            return;
        }
        self.last.leg_height_m = self.last.nominal_leg_height_m;
        self.last.stride_length_m = self.last.nominal_stride_length_m;
        self.last.adapting = false;
        let mm = [
            self.last.leg_height_m * 1e3,
            self.last.stride_length_m * 1e3,
        ];
        // The hold is a recommendation like any other for the walked-gait schedule (never
        // before the one it replaces).
        let t = self.sent.last().map_or(at_s, |s| s.0.max(at_s));
        self.sent.push((t, mm));
    }
}
