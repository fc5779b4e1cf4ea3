//! ROS 2 messages into [`Reading`]s, sans-IO: one conversion for a bag read from a file
//! ([`crate::rosbag::BagLog`]) and for messages arriving live over DDS.
//!
//! [`MessageReadings`] takes decoded `sensor_msgs/msg/JointState` messages and the side
//! topics (odometry's planar speed, a foot's force magnitude) with their stamps in integer
//! nanoseconds and gives the readings the map makes of them, cleaned as a CSV's rows are
//! (`[cleaning]`: held repeats, small steps back in time). A stamp further back than
//! `cleaning.max_backward_s` is handed back as [`TimeBackwards`] for the caller to judge: a
//! file is damaged there, a live stream only reordered.

use std::collections::HashMap;

use crate::map::{RobotMap, Signal};
use crate::reader::{ReadCounters, Reading, held_repeat, step_time};

/// A decoded `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointStateMsg {
    /// `header.stamp`, ns since the epoch (or since the robot's clock started).
    pub stamp_ns: i64,
    /// `header.frame_id`.
    pub frame_id: String,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions, rad (may be empty).
    pub position: Vec<f64>,
    /// Velocities, rad/s (may be empty).
    pub velocity: Vec<f64>,
    /// Efforts, N·m (may be empty).
    pub effort: Vec<f64>,
}

/// `position`, `velocity` or `effort` neither empty nor as long as `name`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} has {len} values for {names} names")]
pub struct LengthMismatch {
    /// Which field.
    pub field: &'static str,
    /// Its length.
    pub len: usize,
    /// Names.
    pub names: usize,
}

/// A JointState's arrays, borrowed: what [`MessageReadings::joint_state`] reads, from a
/// decoded bag message or a live one alike, without copying its names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointStateFields<'a> {
    /// Joint names.
    pub name: &'a [String],
    /// Positions, rad (may be empty).
    pub position: &'a [f64],
    /// Velocities, rad/s (may be empty).
    pub velocity: &'a [f64],
    /// Efforts, N·m (may be empty).
    pub effort: &'a [f64],
}

impl JointStateFields<'_> {
    /// `Ok` when `position`, `velocity` and `effort` are each empty or as long as `name`.
    pub fn check_lengths(&self) -> Result<(), LengthMismatch> {
        for (field, v) in [
            ("position", self.position),
            ("velocity", self.velocity),
            ("effort", self.effort),
        ] {
            if !v.is_empty() && v.len() != self.name.len() {
                return Err(LengthMismatch {
                    field,
                    len: v.len(),
                    names: self.name.len(),
                });
            }
        }
        Ok(())
    }
}

impl JointStateMsg {
    /// Its arrays, borrowed.
    pub fn fields(&self) -> JointStateFields<'_> {
        JointStateFields {
            name: &self.name,
            position: &self.position,
            velocity: &self.velocity,
            effort: &self.effort,
        }
    }

    /// `Ok` when `position`, `velocity` and `effort` are each empty or as long as `name`.
    pub fn check_lengths(&self) -> Result<(), LengthMismatch> {
        self.fields().check_lengths()
    }
}

/// A message stamped further back than the map's `cleaning.max_backward_s` allows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeBackwards {
    /// The message's time, s.
    pub time_s: f64,
    /// The latest time already read on its topic, s.
    pub previous_s: f64,
}

/// Which topic's clock a message steps: each topic keeps its own, as a second logger's would.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// The JointState topic.
    JointStates,
    /// The odometry topic.
    Odometry,
    /// A foot's wrench topic, by its joint.
    Wrench(usize),
}

/// Decoded messages into readings through a [`RobotMap`]. See the [module
/// documentation](self).
#[derive(Clone, Debug)]
pub struct MessageReadings {
    map: RobotMap,
    joint_of_name: HashMap<String, usize>,
    counters: ReadCounters,
    last_time: Option<f64>,
    odom_last_time: Option<f64>,
    wrench_last_time: Vec<Option<f64>>,
    /// Per joint and signal: the last delivered value and its time (held repeats).
    last_value: Vec<(f64, f64)>,
}

impl MessageReadings {
    /// A conversion for messages described by `map`.
    pub fn new(map: &RobotMap) -> Self {
        Self {
            joint_of_name: map
                .joints
                .iter()
                .enumerate()
                .map(|(i, j)| (j.name.clone(), i))
                .collect(),
            counters: ReadCounters {
                format: None,
                ..ReadCounters::default()
            },
            last_time: None,
            odom_last_time: None,
            wrench_last_time: vec![None; map.joints.len()],
            last_value: vec![(f64::NAN, f64::NEG_INFINITY); map.joints.len() * Signal::COUNT],
            map: map.clone(),
        }
    }

    /// The map messages are read through.
    pub fn map(&self) -> &RobotMap {
        &self.map
    }

    /// What was read (messages count as rows).
    pub fn counters(&self) -> &ReadCounters {
        &self.counters
    }

    /// Step a topic's clock to `t` (s) as a CSV's time column steps: `Ok(false)` to skip a
    /// message a little back in time (counted), an error for one further back.
    fn step(&mut self, clock: Clock, t: f64) -> Result<bool, TimeBackwards> {
        let last = match clock {
            Clock::JointStates => &mut self.last_time,
            Clock::Odometry => &mut self.odom_last_time,
            Clock::Wrench(joint) => &mut self.wrench_last_time[joint],
        };
        step_time(last, t, &self.map.cleaning, &mut self.counters).map_err(|previous_s| {
            TimeBackwards {
                time_s: t,
                previous_s,
            }
        })
    }

    /// A reading of a topic other than the JointState's (odometry's planar speed, m/s, into
    /// a `speed` signal; a foot's force magnitude, N, into a `contact` signal): its time
    /// checked against its own topic's, converted through the map. `Ok(false)` if it gave
    /// none.
    pub fn side_reading(
        &mut self,
        joint: usize,
        signal: Signal,
        stamp_ns: i64,
        raw: f64,
        out: &mut Vec<Reading>,
    ) -> Result<bool, TimeBackwards> {
        self.counters.rows += 1;
        let t = stamp_ns as f64 * 1e-9;
        let clock = match signal {
            Signal::Speed => Clock::Odometry,
            _ => Clock::Wrench(joint),
        };
        if !self.step(clock, t)? {
            return Ok(false);
        }
        let Some(s) = &self.map.joints[joint].signals[signal.index()] else {
            return Ok(false);
        };
        let Some(value) = s.conversion.apply(raw).filter(|v| v.is_finite()) else {
            self.counters.nan_cells += 1;
            return Ok(false);
        };
        let slot = joint * Signal::COUNT + signal.index();
        if !held_repeat(
            &mut self.last_value[slot],
            &self.map.cleaning,
            &mut self.counters,
            t,
            value,
        ) {
            return Ok(false);
        }
        out.push(Reading {
            time_s: t,
            joint,
            signal,
            value,
        });
        self.counters.readings += 1;
        Ok(true)
    }

    /// One JointState message, stamped `stamp_ns`, into readings appended to `out` in map
    /// joint order and signal order (load, then position), as a wide CSV row gives them.
    /// `Ok(false)` if the message gave none.
    ///
    /// A message's `name[i]` is a joint of the map; names the map does not have are counted
    /// (`unknown_joint_rows`) and listed. `effort[i]` is the joint's `load` (or, for a joint
    /// with a contact signal of no topic and no load, a foot, its `contact`), `position[i]`
    /// its `position`, each through the map's conversion. `velocity` is not used.
    pub fn joint_state(
        &mut self,
        stamp_ns: i64,
        msg: JointStateFields<'_>,
        out: &mut Vec<Reading>,
    ) -> Result<bool, TimeBackwards> {
        self.counters.rows += 1;
        // Integer nanoseconds to seconds as a CSV's `ns` time column does.
        let t = stamp_ns as f64 * 1e-9;
        if !self.step(Clock::JointStates, t)? {
            return Ok(false);
        }
        let start = out.len();
        for (i, name) in msg.name.iter().enumerate() {
            let Some(&joint) = self.joint_of_name.get(name) else {
                self.counters.unknown_joint_rows += 1;
                self.counters.note_unknown_name(name);
                continue;
            };
            let j = &self.map.joints[joint];
            let effort_signal = if j.signals[Signal::Load.index()].is_none()
                && j.signals[Signal::Contact.index()]
                    .as_ref()
                    .is_some_and(|c| c.topic.is_none())
            {
                Signal::Contact
            } else {
                Signal::Load
            };
            for (signal, values) in [
                (effort_signal, msg.effort),
                (Signal::Position, msg.position),
            ] {
                let Some(&raw) = values.get(i) else { continue };
                let Some(s) = &self.map.joints[joint].signals[signal.index()] else {
                    self.counters.unmapped_signal_rows += 1;
                    continue;
                };
                if !raw.is_finite() {
                    self.counters.nan_cells += 1;
                    continue;
                }
                let Some(value) = s.conversion.apply(raw) else {
                    self.counters.nan_cells += 1;
                    continue;
                };
                let slot = joint * Signal::COUNT + signal.index();
                if held_repeat(
                    &mut self.last_value[slot],
                    &self.map.cleaning,
                    &mut self.counters,
                    t,
                    value,
                ) {
                    out.push(Reading {
                        time_s: t,
                        joint,
                        signal,
                        value,
                    });
                }
            }
        }
        // Map order, then signal order, as a wide CSV row.
        out[start..].sort_by_key(|r| (r.joint, r.signal.index()));
        let added = out.len() - start;
        self.counters.readings += added as u64;
        Ok(added > 0)
    }
}
