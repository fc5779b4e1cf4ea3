//! ROS 2 bags: `sensor_msgs/msg/JointState` in a rosbag2 MCAP file, streamed into the same
//! [`Reading`]s as a CSV log, through the same robot map.
//!
//! A rosbag2 bag is a directory (`metadata.yaml` and one or more `.mcap` files, read in turn
//! in name order) or an `.mcap` file itself; its MCAP header's profile is `ros2`. Chunks may
//! be zstd- or lz4-compressed. [`BagLog`] reads it with the MCAP
//! crate's streaming reader (one chunk in memory at a time, each chunk's CRC checked before any
//! of its messages is used) and decodes each `JointState` message from CDR by hand
//! ([`decode_joint_state`]: the message is five fields, and a CDR reader crate would bring
//! a type system with it).
//!
//! * **Names**: a message's `name[i]` is a joint of the map (`[[joints]] name`); names the
//!   map does not have are counted (`unknown_joint_rows`) and listed.
//! * **Signals**: `position[i]` is the joint's `position` signal, `effort[i]` its `load`,
//!   each through the map's conversion (ROS gives rad and N·m, so `unit = "rad"` and
//!   `"N·m"`; a current in `effort` takes the torque constant as `scale`). `velocity` is not
//!   used. A bag has no goals: the reference must be a `position` signal.
//! * **Odometry**: where the map carries the body's speed (a joint with a `speed` signal),
//!   the bag's `nav_msgs/msg/Odometry` topic (the one asked for, or the only one) gives it:
//!   the planar speed `√(vx² + vy²)` of `twist.twist.linear`, m/s, in the child frame as
//!   REP 105 has it, through the map's conversion (`unit = "m/s"`). Its times are checked
//!   apart from the JointState's, as a second logger's would be.
//! * **Foot contacts**: a joint of the map with a `contact` signal and no load (a foot) has
//!   its contact in the JointState's `effort` under its name; or, where its contact signal
//!   names a `topic`, in that `geometry_msgs/msg/WrenchStamped` topic as the force's
//!   magnitude `|f|`, N.
//! * **Time**: the message's `header.stamp`, or its log time when the stamp is zero, in
//!   integer nanoseconds, then seconds: so the same samples written as a CSV with a time
//!   column in `ns` give the same readings, bit for bit. Time going back is handled as in a
//!   CSV (`cleaning.max_backward_s`), and so are held repeats.
//!
//! Errors name the file, and the message's index and topic or the MCAP reader's finding.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::map::{RobotMap, Signal};
use crate::messages::{MessageReadings, TimeBackwards};
use crate::reader::{ReadCounters, Reading};

/// The ROS 2 type this module reads.
pub const JOINT_STATE_TYPE: &str = "sensor_msgs/msg/JointState";

/// The ROS 2 type of a foot's force sensor this module reads for a contact signal.
pub const WRENCH_TYPE: &str = "geometry_msgs/msg/WrenchStamped";

/// The ROS 2 odometry type this module reads for the body's speed.
pub const ODOMETRY_TYPE: &str = "nav_msgs/msg/Odometry";

/// Which topics of a bag to read: `None` takes the bag's only topic of the type.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BagTopics<'a> {
    /// The `sensor_msgs/msg/JointState` topic.
    pub joint_states: Option<&'a str>,
    /// The `nav_msgs/msg/Odometry` topic, read where the map carries the body's speed.
    pub odometry: Option<&'a str>,
}

/// The part of a decoded `nav_msgs/msg/Odometry` this module uses.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OdometryMsg {
    /// `header.stamp`, ns.
    pub stamp_ns: i64,
    /// `twist.twist.linear` x, y, z, m/s (in the child frame).
    pub linear_mps: [f64; 3],
}

impl OdometryMsg {
    /// The planar speed `√(vx² + vy²)`, m/s.
    pub fn planar_speed_mps(&self) -> f64 {
        self.linear_mps[0].hypot(self.linear_mps[1])
    }
}

/// Records larger than this are refused as damage (a JointState of 1 000 joints is 30 kB).
const MAX_RECORD_BYTES: usize = 64 << 20;

pub use crate::messages::JointStateMsg;

/// A message that is not a valid CDR `JointState`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// Fewer bytes than the field needs.
    #[error("ends at byte {len}, a field needs {need} bytes from byte {at}")]
    Truncated {
        /// Where the field starts.
        at: usize,
        /// Bytes it needs.
        need: usize,
        /// The message's length.
        len: usize,
    },
    /// Not a plain CDR encapsulation (`00 00` big-endian, `00 01` little-endian).
    #[error("encapsulation {0:#06x} is not plain CDR")]
    Encapsulation(u16),
    /// A string without its terminating NUL, or not UTF-8.
    #[error("the string at byte {0} is not NUL-terminated UTF-8")]
    BadString(usize),
    /// A sequence longer than the message could hold.
    #[error("a sequence of {count} at byte {at} cannot fit in the message")]
    TooLong {
        /// Where its length is.
        at: usize,
        /// The length read.
        count: u32,
    },
    /// `position`, `velocity` or `effort` neither empty nor as long as `name`.
    #[error("{field} has {len} values for {names} names")]
    Length {
        /// Which field.
        field: &'static str,
        /// Its length.
        len: usize,
        /// Names.
        names: usize,
    },
}

struct Cdr<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    /// A reader after the 4-byte encapsulation header (plain CDR, either byte order).
    fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < 4 {
            return Err(CdrError::Truncated {
                at: 0,
                need: 4,
                len: data.len(),
            });
        }
        let little = match u16::from_be_bytes([data[0], data[1]]) {
            0x0000 => false,
            0x0001 => true,
            k => return Err(CdrError::Encapsulation(k)),
        };
        Ok(Self {
            data,
            pos: 4,
            little,
        })
    }

    /// Alignment is counted from the end of the 4-byte encapsulation header.
    fn align(&mut self, n: usize) {
        let rel = self.pos - 4;
        self.pos += (n - rel % n) % n;
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(CdrError::Truncated {
                at: self.pos,
                need: n,
                len: self.data.len(),
            });
        };
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u32(&mut self) -> Result<u32, CdrError> {
        self.align(4);
        let b: [u8; 4] = self.take(4)?.try_into().unwrap_or([0; 4]);
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn f64(&mut self) -> Result<f64, CdrError> {
        let b: [u8; 8] = self.take(8)?.try_into().unwrap_or([0; 8]);
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    fn count(&mut self, element_bytes: usize) -> Result<usize, CdrError> {
        let at = self.pos;
        let count = self.u32()?;
        let room = (self.data.len() - self.pos) / element_bytes.max(1);
        if count as usize > room {
            return Err(CdrError::TooLong { at, count });
        }
        Ok(count as usize)
    }

    fn string(&mut self) -> Result<String, CdrError> {
        let at = self.pos;
        let n = self.count(1)?;
        let bytes = self.take(n)?;
        match bytes.split_last() {
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_string)
                .map_err(|_| CdrError::BadString(at)),
            _ => Err(CdrError::BadString(at)),
        }
    }

    fn f64s(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.count(8)?;
        if n > 0 {
            self.align(8);
        }
        (0..n).map(|_| self.f64()).collect()
    }
}

/// Decode a CDR-serialised `sensor_msgs/msg/JointState` (with its 4-byte encapsulation
/// header), as ROS 2 writes it.
pub fn decode_joint_state(data: &[u8]) -> Result<JointStateMsg, CdrError> {
    let mut c = Cdr::new(data)?;
    let sec = c.u32()? as i32;
    let nanosec = c.u32()?;
    let frame_id = c.string()?;
    let n = c.count(5)?; // a name takes at least 5 bytes (length and NUL)
    let name = (0..n).map(|_| c.string()).collect::<Result<Vec<_>, _>>()?;
    let position = c.f64s()?;
    let velocity = c.f64s()?;
    let effort = c.f64s()?;
    let msg = JointStateMsg {
        stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nanosec),
        frame_id,
        name,
        position,
        velocity,
        effort,
    };
    msg.check_lengths().map_err(|m| CdrError::Length {
        field: m.field,
        len: m.len,
        names: m.names,
    })?;
    Ok(msg)
}

/// A decoded `geometry_msgs/msg/WrenchStamped`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WrenchMsg {
    /// `header.stamp`, ns.
    pub stamp_ns: i64,
    /// `wrench.force`, N.
    pub force_n: [f64; 3],
    /// `wrench.torque`, N·m.
    pub torque_nm: [f64; 3],
}

/// Decode a CDR-serialised `geometry_msgs/msg/WrenchStamped`: header (stamp, frame_id),
/// force 3 × f64, torque 3 × f64.
pub fn decode_wrench(data: &[u8]) -> Result<WrenchMsg, CdrError> {
    let mut c = Cdr::new(data)?;
    let sec = c.u32()? as i32;
    let nanosec = c.u32()?;
    c.string()?;
    c.align(8);
    Ok(WrenchMsg {
        stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nanosec),
        force_n: [c.f64()?, c.f64()?, c.f64()?],
        torque_nm: [c.f64()?, c.f64()?, c.f64()?],
    })
}

/// Decode a CDR-serialised `nav_msgs/msg/Odometry` (with its encapsulation header): its
/// stamp and twist's linear velocity. The layout: header (stamp, frame_id), child_frame_id,
/// pose (position 3 × f64, orientation 4 × f64, covariance 36 × f64), twist (linear 3 × f64,
/// angular 3 × f64, covariance 36 × f64).
pub fn decode_odometry(data: &[u8]) -> Result<OdometryMsg, CdrError> {
    let mut c = Cdr::new(data)?;
    let sec = c.u32()? as i32;
    let nanosec = c.u32()?;
    c.string()?;
    c.string()?;
    c.align(8);
    for _ in 0..3 + 4 + 36 {
        c.f64()?;
    }
    let linear_mps = [c.f64()?, c.f64()?, c.f64()?];
    for _ in 0..3 + 36 {
        c.f64()?;
    }
    Ok(OdometryMsg {
        stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nanosec),
        linear_mps,
    })
}

/// A bag that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file could not be opened or read.
    #[error("{file}: cannot read")]
    Io {
        /// The file.
        file: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A directory without an `.mcap` file.
    #[error("{file}: a rosbag2 directory with no .mcap file (only the MCAP storage is read)")]
    NoMcap {
        /// The directory.
        file: String,
    },
    /// The MCAP file is damaged (truncated, a bad CRC, a record that does not parse).
    #[error("{file}: damaged after {messages} JointState messages")]
    Damaged {
        /// The file.
        file: String,
        /// Messages read before the damage.
        messages: u64,
        /// What the MCAP reader found.
        #[source]
        source: mcap::McapError,
    },
    /// Not a ROS 2 bag.
    #[error("{file}: MCAP profile {profile:?}, not a ROS 2 bag (\"ros2\")")]
    NotRos2 {
        /// The file.
        file: String,
        /// The profile found.
        profile: String,
    },
    /// No JointState topic (or not the one asked for).
    #[error("{file}: no {JOINT_STATE_TYPE} topic{} (topics: {})", .wanted.as_ref().map_or(String::new(), |t| format!(" {t:?}")), .topics.join(", "))]
    NoJointState {
        /// The file.
        file: String,
        /// The topic asked for.
        wanted: Option<String>,
        /// The topics there are, with their types.
        topics: Vec<String>,
    },
    /// Several JointState topics and none chosen.
    #[error("{file}: {} {JOINT_STATE_TYPE} topics ({}): choose one with --topic", .topics.len(), .topics.join(", "))]
    AmbiguousTopic {
        /// The file.
        file: String,
        /// The JointState topics.
        topics: Vec<String>,
    },
    /// A message that does not decode.
    #[error("{file}: message {index} on {topic} is not a valid {kind}")]
    Message {
        /// The file.
        file: String,
        /// Index of the message among the messages read of its type.
        index: u64,
        /// The topic.
        topic: String,
        /// Its type.
        kind: &'static str,
        /// What was wrong.
        #[source]
        source: CdrError,
    },
    /// The map carries the body's speed, but the bag has no odometry (or not the topic asked
    /// for).
    #[error("{file}: the map carries the body's speed ({joint:?}), but the bag has no {ODOMETRY_TYPE} topic{} (topics: {})", .wanted.as_ref().map_or(String::new(), |t| format!(" {t:?}")), .topics.join(", "))]
    NoOdometry {
        /// The file.
        file: String,
        /// The map's speed joint.
        joint: String,
        /// The topic asked for.
        wanted: Option<String>,
        /// The topics there are.
        topics: Vec<String>,
    },
    /// Several Odometry topics and none chosen.
    #[error("{file}: {} {ODOMETRY_TYPE} topics ({}): choose one with --odom-topic", .topics.len(), .topics.join(", "))]
    AmbiguousOdometry {
        /// The file.
        file: String,
        /// The Odometry topics.
        topics: Vec<String>,
    },
    /// A contact topic of the map that the bag does not have.
    #[error("{file}: the map reads {joint:?}'s contact from {topic:?}, but the bag has no {WRENCH_TYPE} topic of that name (topics: {})", .topics.join(", "))]
    NoContactTopic {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// The topic the map names.
        topic: String,
        /// The topics there are.
        topics: Vec<String>,
    },
    /// An odometry topic asked for, but the map has no speed signal to put it in.
    #[error(
        "an odometry topic was asked for, but the map carries no body speed: add a joint with no leg, role = \"ignore\" and speed = {{ unit = \"m/s\" }}"
    )]
    OdometryWithoutSpeed,
    /// Time went back by more than `cleaning.max_backward_s`.
    #[error(
        "{file}: message {index}: time goes back from {previous_s} s to {time_s} s (more than cleaning.max_backward_s)"
    )]
    TimeBackwards {
        /// The file.
        file: String,
        /// Message index.
        index: u64,
        /// Its time.
        time_s: f64,
        /// The latest time before it.
        previous_s: f64,
    },
    /// The map's reference is a goal, which a JointState does not carry.
    #[error(
        "the map's reference is {joint:?}'s goal, but a JointState carries measured positions only: set [reference] signal = \"position\" (or --reference {joint}:position)"
    )]
    GoalReference {
        /// The reference joint.
        joint: String,
    },
}

/// A rosbag2 bag's `JointState` messages as [`Reading`]s. See the [module
/// documentation](self).
pub struct BagLog {
    input: Box<dyn Read>,
    /// The bag's further `.mcap` files (a split recording), read in turn.
    next_files: std::collections::VecDeque<PathBuf>,
    file: String,
    map: RobotMap,
    reader: LinearReader,
    wanted: Option<String>,
    /// Channel id → (topic, what it is read as).
    channels: HashMap<u16, (String, Channel)>,
    /// Schema id → name.
    schemas: HashMap<u16, String>,
    chosen: Option<String>,
    /// The map's speed joint, where it has one: the odometry is read into it.
    speed_joint: Option<usize>,
    odom_wanted: Option<String>,
    odom_chosen: Option<String>,
    odom_messages: u64,
    /// Contact topics of the map → their joint.
    contact_topics: HashMap<String, usize>,
    wrench_messages: u64,
    wrench_seen: std::collections::HashSet<usize>,
    /// The messages' readings through the map.
    readings: MessageReadings,
    messages: u64,
    header_seen: bool,
}

/// What a channel is read as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Channel {
    Skipped,
    JointState,
    /// The body's speed, into the map's speed joint.
    Odometry(usize),
    /// A foot's force sensor: the contact signal of this joint.
    Wrench(usize),
}

/// A message's time, ns: its `header.stamp`, or its log time where the stamp is zero.
fn stamp_or_log_time(stamp_ns: i64, log_time_ns: u64) -> i64 {
    if stamp_ns != 0 {
        stamp_ns
    } else {
        i64::try_from(log_time_ns).unwrap_or(i64::MAX)
    }
}

/// Whether to read `topic`, one of a type's topics: the one `wanted`, or else the first seen
/// (`chosen` then holds it). A second topic of the type with none wanted is ambiguous: both
/// names.
fn choose_topic(
    wanted: Option<&str>,
    chosen: &mut Option<String>,
    topic: &str,
) -> Result<bool, Vec<String>> {
    if let Some(w) = wanted {
        if w == topic {
            *chosen = Some(topic.to_string());
        }
        return Ok(w == topic);
    }
    match chosen {
        None => {
            *chosen = Some(topic.to_string());
            Ok(true)
        }
        Some(c) if c == topic => Ok(true),
        Some(c) => Err(vec![c.clone(), topic.to_string()]),
    }
}

/// The `.mcap` files of a bag given as a file or a rosbag2 directory: every `.mcap` in the
/// directory in name order, numbers compared as numbers (a split recording's `NAME_0.mcap`,
/// `NAME_1.mcap`, …, `NAME_10.mcap`).
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>, BagError> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let io = |source| BagError::Io {
        file: path.display().to_string(),
        source,
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
        })
        .collect();
    files.sort_by_key(|p| {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let stem = name.trim_end_matches(".mcap").to_string();
        let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        let (head, num) = stem.split_at(stem.len() - digits);
        (
            head.to_string(),
            num.parse::<u64>().unwrap_or(0),
            name.clone(),
        )
    });
    if files.is_empty() {
        return Err(BagError::NoMcap {
            file: path.display().to_string(),
        });
    }
    Ok(files)
}

/// Whether an MCAP file's header names the `ros2` profile (false if it cannot be read).
pub fn is_ros2_mcap(path: &Path) -> bool {
    let Ok(mut f) = std::fs::File::open(path) else {
        return false;
    };
    let mut head = [0u8; 4096];
    let mut n = 0;
    while n < head.len() {
        match f.read(&mut head[n..]) {
            Ok(0) | Err(_) => break,
            Ok(k) => n += k,
        }
    }
    // Magic (8 bytes), then the Header record: opcode 0x01, u64 length, profile string
    // (u32 length + bytes).
    let h = &head[..n];
    h.len() >= 21 && h[..8] == *mcap::MAGIC && h[8] == 0x01 && {
        let len = u32::from_le_bytes([h[17], h[18], h[19], h[20]]) as usize;
        h.get(21..21 + len) == Some(b"ros2".as_slice())
    }
}

/// Streamed: one chunk in memory at a time; a chunk's CRC (when the writer set one) checked
/// before any of its records is handed out.
fn reader_options() -> LinearReaderOptions {
    LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(MAX_RECORD_BYTES)
}

fn open_file(file: &Path) -> Result<Box<dyn Read>, BagError> {
    let f = std::fs::File::open(file).map_err(|source| BagError::Io {
        file: file.display().to_string(),
        source,
    })?;
    Ok(Box::new(std::io::BufReader::with_capacity(1 << 16, f)))
}

impl BagLog {
    /// Open a bag (its `.mcap` file, or its directory with every `.mcap` of a split
    /// recording, read in turn) for `map`; `topics` picks the topics where the bag has several
    /// of a type.
    pub fn open(path: &Path, map: &RobotMap, topics: BagTopics) -> Result<Self, BagError> {
        let mut files: std::collections::VecDeque<PathBuf> = bag_files(path)?.into();
        let first = files.pop_front().ok_or_else(|| BagError::NoMcap {
            file: path.display().to_string(),
        })?;
        let mut log = BagLog::new(
            open_file(&first)?,
            &first.display().to_string(),
            map,
            topics,
        )?;
        log.next_files = files;
        Ok(log)
    }

    /// Read one MCAP file's bytes from `input` (named `file` in errors).
    pub fn new(
        input: Box<dyn Read>,
        file: &str,
        map: &RobotMap,
        topics: BagTopics,
    ) -> Result<Self, BagError> {
        let speed_joint = map.speed_joint();
        if topics.odometry.is_some() && speed_joint.is_none() {
            return Err(BagError::OdometryWithoutSpeed);
        }
        if map.reference.signal == Signal::Goal {
            return Err(BagError::GoalReference {
                joint: map.joints[map.reference.joint].name.clone(),
            });
        }
        let reader = LinearReader::new_with_options(reader_options());
        Ok(Self {
            input,
            next_files: std::collections::VecDeque::new(),
            file: file.to_string(),
            reader,
            wanted: topics.joint_states.map(str::to_string),
            channels: HashMap::new(),
            schemas: HashMap::new(),
            chosen: None,
            speed_joint,
            odom_wanted: topics.odometry.map(str::to_string),
            odom_chosen: None,
            odom_messages: 0,
            contact_topics: map
                .joints
                .iter()
                .enumerate()
                .filter_map(|(i, j)| {
                    let topic = j.signals[Signal::Contact.index()].as_ref()?.topic.clone()?;
                    Some((topic, i))
                })
                .collect(),
            wrench_messages: 0,
            wrench_seen: std::collections::HashSet::new(),
            readings: MessageReadings::new(map),
            messages: 0,
            header_seen: false,
            map: map.clone(),
        })
    }

    /// What was read (messages count as rows).
    pub fn counters(&self) -> &ReadCounters {
        self.readings.counters()
    }

    /// The JointState topic read, once known.
    pub fn topic(&self) -> Option<&str> {
        self.chosen.as_deref()
    }

    fn damaged(&self, source: mcap::McapError) -> BagError {
        BagError::Damaged {
            file: self.file.clone(),
            messages: self.messages,
            source,
        }
    }

    /// The next message's readings into `out` (cleared first), in map joint order and
    /// signal order (load, then position), as a wide CSV row gives them. `Ok(false)` at the
    /// end of the bag.
    pub fn next_row(&mut self, out: &mut Vec<Reading>) -> Result<bool, BagError> {
        out.clear();
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.finish()?;
                    // A split recording: the next file, with its own header and channels.
                    let Some(next) = self.next_files.pop_front() else {
                        return Ok(false);
                    };
                    self.input = open_file(&next)?;
                    self.file = next.display().to_string();
                    self.reader = LinearReader::new_with_options(reader_options());
                    self.channels.clear();
                    self.schemas.clear();
                    self.header_seen = false;
                    continue;
                }
                Some(e) => e,
            };
            let (opcode, data) = match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = self
                        .input
                        .read(self.reader.insert(need))
                        .map_err(|source| BagError::Io {
                            file: self.file.clone(),
                            source,
                        })?;
                    self.reader.notify_read(n);
                    continue;
                }
                Ok(LinearReadEvent::Record { opcode, data }) => (opcode, data),
                Err(e) => return Err(self.damaged(e)),
            };
            // Owned, so that the reader's buffer is free for the next read (a JointState is
            // small).
            let record = match mcap::parse_record(opcode, data) {
                Ok(r) => r.into_owned(),
                Err(e) => return Err(self.damaged(e)),
            };
            match record {
                Record::Header(h) => {
                    self.header_seen = true;
                    if h.profile != "ros2" {
                        return Err(BagError::NotRos2 {
                            file: self.file.clone(),
                            profile: h.profile,
                        });
                    }
                }
                Record::Schema { header, .. } => {
                    self.schemas.insert(header.id, header.name);
                }
                Record::Channel(c) => {
                    if let Some((t, _)) = self.channels.get(&c.id) {
                        if *t != c.topic {
                            return Err(self.damaged(mcap::McapError::ConflictingChannels(c.topic)));
                        }
                        continue;
                    }
                    let Some(schema) = self.schemas.get(&c.schema_id) else {
                        return Err(
                            self.damaged(mcap::McapError::UnknownSchema(c.topic, c.schema_id))
                        );
                    };
                    let cdr = c.message_encoding == "cdr";
                    let (is_js, is_odom) = (schema == JOINT_STATE_TYPE, schema == ODOMETRY_TYPE);
                    let wrench_joint = (cdr && schema == WRENCH_TYPE)
                        .then(|| self.contact_topics.get(&c.topic).copied())
                        .flatten();
                    let read = if let Some(joint) = wrench_joint {
                        self.wrench_seen.insert(joint);
                        Channel::Wrench(joint)
                    } else if cdr && is_js && self.choose(&c.topic)? {
                        Channel::JointState
                    } else if let Some(joint) = self.speed_joint.filter(|_| cdr && is_odom)
                        && self.choose_odometry(&c.topic)?
                    {
                        Channel::Odometry(joint)
                    } else {
                        Channel::Skipped
                    };
                    self.channels.insert(c.id, (c.topic, read));
                }
                Record::Message { header, data } => {
                    let Some(&(_, read)) = self.channels.get(&header.channel_id) else {
                        return Err(self.damaged(mcap::McapError::UnknownChannel(
                            header.sequence,
                            header.channel_id,
                        )));
                    };
                    match read {
                        Channel::Skipped => continue,
                        Channel::Odometry(joint) => {
                            if self.odometry(joint, header.log_time, &data, out)? {
                                return Ok(true);
                            }
                            continue;
                        }
                        Channel::Wrench(joint) => {
                            if self.wrench(joint, header.log_time, &data, out)? {
                                return Ok(true);
                            }
                            continue;
                        }
                        Channel::JointState => {}
                    }
                    let index = self.messages;
                    self.messages += 1;
                    // The channels read are all on the chosen topic.
                    let msg = decode_joint_state(&data).map_err(|source| BagError::Message {
                        file: self.file.clone(),
                        index,
                        topic: self.chosen.clone().unwrap_or_default(),
                        kind: JOINT_STATE_TYPE,
                        source,
                    })?;
                    let stamp_ns = stamp_or_log_time(msg.stamp_ns, header.log_time);
                    if self.message(index, stamp_ns, &msg, out)? {
                        return Ok(true);
                    }
                }
                _ => {}
            }
        }
    }

    /// Whether to read this JointState topic (the one asked for, or the only one).
    fn choose(&mut self, topic: &str) -> Result<bool, BagError> {
        choose_topic(self.wanted.as_deref(), &mut self.chosen, topic).map_err(|topics| {
            BagError::AmbiguousTopic {
                file: self.file.clone(),
                topics,
            }
        })
    }

    /// Whether to read this Odometry topic (the one asked for, or the only one).
    fn choose_odometry(&mut self, topic: &str) -> Result<bool, BagError> {
        choose_topic(self.odom_wanted.as_deref(), &mut self.odom_chosen, topic).map_err(|topics| {
            BagError::AmbiguousOdometry {
                file: self.file.clone(),
                topics,
            }
        })
    }

    /// One Odometry message into the speed reading; `Ok(false)` if it gave none.
    fn odometry(
        &mut self,
        joint: usize,
        log_time_ns: u64,
        data: &[u8],
        out: &mut Vec<Reading>,
    ) -> Result<bool, BagError> {
        let index = self.odom_messages;
        self.odom_messages += 1;
        let msg = decode_odometry(data).map_err(|source| BagError::Message {
            file: self.file.clone(),
            index,
            topic: self.odom_chosen.clone().unwrap_or_default(),
            kind: ODOMETRY_TYPE,
            source,
        })?;
        let stamp_ns = stamp_or_log_time(msg.stamp_ns, log_time_ns);
        self.side_reading(
            joint,
            Signal::Speed,
            index,
            stamp_ns,
            msg.planar_speed_mps(),
            out,
        )
    }

    /// One WrenchStamped message into `joint`'s contact reading (|force|, N); `Ok(false)` if
    /// it gave none.
    fn wrench(
        &mut self,
        joint: usize,
        log_time_ns: u64,
        data: &[u8],
        out: &mut Vec<Reading>,
    ) -> Result<bool, BagError> {
        let index = self.wrench_messages;
        self.wrench_messages += 1;
        let topic = || {
            self.map.joints[joint].signals[Signal::Contact.index()]
                .as_ref()
                .and_then(|s| s.topic.clone())
                .unwrap_or_default()
        };
        let msg = decode_wrench(data).map_err(|source| BagError::Message {
            file: self.file.clone(),
            index,
            topic: topic(),
            kind: WRENCH_TYPE,
            source,
        })?;
        let stamp_ns = stamp_or_log_time(msg.stamp_ns, log_time_ns);
        let [fx, fy, fz] = msg.force_n;
        let raw = (fx * fx + fy * fy + fz * fz).sqrt();
        self.side_reading(joint, Signal::Contact, index, stamp_ns, raw, out)
    }

    /// A reading of a topic other than the JointState's, a time too far back an error
    /// naming the message.
    fn side_reading(
        &mut self,
        joint: usize,
        signal: Signal,
        index: u64,
        stamp_ns: i64,
        raw: f64,
        out: &mut Vec<Reading>,
    ) -> Result<bool, BagError> {
        self.readings
            .side_reading(joint, signal, stamp_ns, raw, out)
            .map_err(|b| self.backwards(index, b))
    }

    fn backwards(&self, index: u64, b: TimeBackwards) -> BagError {
        BagError::TimeBackwards {
            file: self.file.clone(),
            index,
            time_s: b.time_s,
            previous_s: b.previous_s,
        }
    }

    /// At the end: a bag without the JointState topic is an error, not zero rows.
    fn finish(&self) -> Result<(), BagError> {
        if !self.header_seen {
            return Err(BagError::NotRos2 {
                file: self.file.clone(),
                profile: String::new(),
            });
        }
        if self.chosen.is_none() {
            let topics = self
                .channels
                .values()
                .map(|(t, _)| t.clone())
                .collect::<Vec<_>>();
            return Err(BagError::NoJointState {
                file: self.file.clone(),
                wanted: self.wanted.clone(),
                topics,
            });
        }
        if let Some((topic, &joint)) = self
            .contact_topics
            .iter()
            .find(|(_, j)| !self.wrench_seen.contains(j))
        {
            return Err(BagError::NoContactTopic {
                file: self.file.clone(),
                joint: self.map.joints[joint].name.clone(),
                topic: topic.clone(),
                topics: self.channels.values().map(|(t, _)| t.clone()).collect(),
            });
        }
        if let Some(joint) = self.speed_joint
            && self.odom_chosen.is_none()
        {
            return Err(BagError::NoOdometry {
                file: self.file.clone(),
                joint: self.map.joints[joint].name.clone(),
                wanted: self.odom_wanted.clone(),
                topics: self.channels.values().map(|(t, _)| t.clone()).collect(),
            });
        }
        Ok(())
    }

    /// One message into readings; `Ok(false)` if the message gave none.
    fn message(
        &mut self,
        index: u64,
        stamp_ns: i64,
        msg: &JointStateMsg,
        out: &mut Vec<Reading>,
    ) -> Result<bool, BagError> {
        self.readings
            .joint_state(stamp_ns, msg.fields(), out)
            .map_err(|b| self.backwards(index, b))
    }
}
