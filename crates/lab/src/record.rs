//! MCAP logs of a trial, written through the Foxglove SDK, and replay from them.
//!
//! # What a log holds
//! | topic | encoding | per | content |
//! | --- | --- | --- | --- |
//! | `/terrastride/header` | JSON | trial | format version, kind, terrain, seed, the [`AdaptSpec`] |
//! | `/telemetry/servo` | JSON | tick | `{tick, now_s, samples}`: every `terrastride_core::telemetry::ServoSample` that arrived |
//! | `/telemetry/bus_current` | JSON | tick | `{tick, now_s, samples}`: bus current readings, A |
//! | `/ground_truth` | JSON | tick | `{tick, now_s, samples}`: body pose, velocity, feet (slip, sinkage), current |
//! | `/gait/goals` | JSON | tick | joint goals sent, rad |
//! | `/gait/cycle` | JSON | cycle | the [`CycleRecord`]: walked L_H/S_L, characteristics with intervals, energy, the Dual EKF's update |
//! | `/tf` | `foxglove.FrameTransforms` (protobuf) | 20 Hz | world → base_link → each leg's coxa → femur → tibia → foot |
//!
//! Log times are plant time in nanoseconds. The three telemetry topics carry *exactly* what
//! the control loop received each tick (JSON numbers round-trip `f64` exactly), so
//! [`replay`] runs the same trial code over a [`ReplayPlant`] and reproduces every cycle
//! record bit for bit. Foxglove shows the robot walking in its 3D panel from `/tf`, and plots
//! any field of the JSON topics.
//!
//! A truncated or corrupted file gives a [`ReplayError`] naming the damage and how many
//! ticks and cycles were read before it; [`read_log`] returns those intact records.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::messages::{FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3};
use foxglove::{
    Channel, ChannelBuilder, Context, McapWriter, McapWriterHandle, PartialMetadata, RawChannel,
    Schema,
};
use serde::{Deserialize, Serialize};
use terrastride_core::telemetry::ServoSample;
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::plant::{CurrentSample, GroundTruthSample, JointGoals, Plant, Telemetry};
use terrastride_gait::robot::RobotDescription;

use crate::adapt::{AdaptReport, AdaptSpec, Stage, TrialObserver, run_trial};

/// Format version of the header.
pub const LOG_VERSION: u32 = 1;

/// The first message of a log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    /// Always `"terrastride"`.
    pub format: String,
    /// [`LOG_VERSION`].
    pub version: u32,
    /// `"adapt"` (replayable) or `"walk"` (a fixed gait, for viewing).
    pub kind: String,
    /// Terrain name.
    pub terrain: String,
    /// Simulator seed (informative; replay does not simulate).
    pub seed: u64,
    /// The trial's settings (`adapt` logs).
    pub spec: Option<AdaptSpec>,
    /// The gait walked (`walk` logs).
    pub params: Option<terrastride_gait::cpg::GaitParams>,
}

impl LogHeader {
    /// A header of this build's format for a log of `kind` (`"adapt"` or `"walk"`); set
    /// `spec` or `params` on it.
    pub fn new(kind: &str, terrain: &str, seed: u64) -> Self {
        LogHeader {
            format: "terrastride".into(),
            version: LOG_VERSION,
            kind: kind.into(),
            terrain: terrain.into(),
            seed,
            spec: None,
            params: None,
        }
    }
}

#[derive(Serialize, Deserialize)]
struct TickMsg<T> {
    tick: u64,
    now_s: f64,
    samples: Vec<T>,
}

#[derive(Serialize, Deserialize)]
struct CycleMsg {
    stage: Stage,
    record: CycleRecord,
}

/// Why a log could not be written.
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {message}")]
pub struct RecordError {
    /// The file.
    pub path: PathBuf,
    /// What failed.
    pub message: String,
}

/// Writes a trial to MCAP as it runs; see the module docs.
pub struct McapRecorder {
    path: PathBuf,
    _ctx: Arc<Context>,
    writer: Option<McapWriterHandle<BufWriter<File>>>,
    header: Arc<RawChannel>,
    servo: Arc<RawChannel>,
    current: Arc<RawChannel>,
    truth: Arc<RawChannel>,
    goals: Arc<RawChannel>,
    cycle: Arc<RawChannel>,
    tf: Channel<FrameTransforms>,
    robot: RobotDescription,
    tick: u64,
    last_positions: Vec<[f64; 3]>,
    error: Option<String>,
}

fn json_channel(ctx: &Arc<Context>, topic: &str, name: &str) -> Result<Arc<RawChannel>, String> {
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding("json")
        .schema(Schema::new(
            name,
            "jsonschema",
            br#"{"type":"object"}"#.to_vec(),
        ))
        .build_raw()
        .map_err(|e| e.to_string())
}

fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn quat_z(a: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (0.5 * a).sin(),
        w: (0.5 * a).cos(),
    }
}

fn quat_y(a: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: (0.5 * a).sin(),
        z: 0.0,
        w: (0.5 * a).cos(),
    }
}

impl McapRecorder {
    /// Create `path` (which must not exist) and write the header.
    pub fn create(
        path: &Path,
        header: &LogHeader,
        robot: &RobotDescription,
    ) -> Result<Self, RecordError> {
        let err = |message: String| RecordError {
            path: path.to_path_buf(),
            message,
        };
        let ctx = Context::new();
        let writer = McapWriter::new()
            .context(&ctx)
            .create_new_buffered_file(path)
            .map_err(|e| err(e.to_string()))?;
        let mk = |t: &str, n: &str| json_channel(&ctx, t, n).map_err(err);
        let rec = McapRecorder {
            path: path.to_path_buf(),
            header: mk("/terrastride/header", "terrastride.LogHeader")?,
            servo: mk("/telemetry/servo", "terrastride.ServoSamples")?,
            current: mk("/telemetry/bus_current", "terrastride.CurrentSamples")?,
            truth: mk("/ground_truth", "terrastride.GroundTruth")?,
            goals: mk("/gait/goals", "terrastride.JointGoals")?,
            cycle: mk("/gait/cycle", "terrastride.CycleRecord")?,
            tf: ChannelBuilder::new("/tf")
                .context(&ctx)
                .build::<FrameTransforms>(),
            _ctx: ctx,
            writer: Some(writer),
            robot: robot.clone(),
            tick: 0,
            last_positions: vec![[0.0; 3]; robot.num_legs()],
            error: None,
        };
        let bytes = serde_json::to_vec(header).map_err(|e| err(e.to_string()))?;
        rec.header
            .log_with_meta(&bytes, PartialMetadata::with_log_time(0u64));
        Ok(rec)
    }

    fn log_json<T: Serialize>(&mut self, ch: &Arc<RawChannel>, msg: &T, t: f64) {
        match serde_json::to_vec(msg) {
            Ok(b) => ch.log_with_meta(&b, PartialMetadata::with_log_time(ns(t))),
            Err(e) => {
                self.error.get_or_insert(e.to_string());
            }
        }
    }

    fn transforms(&self, now_s: f64, truth: &GroundTruthSample) -> FrameTransforms {
        let ts = Timestamp::new(
            now_s.max(0.0).floor() as u32,
            ((now_s.max(0.0).fract()) * 1e9) as u32,
        );
        let tf = |parent: String, child: String, t: [f64; 3], r: Quaternion| FrameTransform {
            timestamp: Some(ts),
            parent_frame_id: parent,
            child_frame_id: child,
            translation: Some(Vector3 {
                x: t[0],
                y: t[1],
                z: t[2],
            }),
            rotation: Some(r),
        };
        let q = truth.world_from_body_quat;
        let mut v = vec![tf(
            "world".into(),
            "base_link".into(),
            truth.body_position_in_world_m,
            Quaternion {
                w: q[0],
                x: q[1],
                y: q[2],
                z: q[3],
            },
        )];
        let g = self.robot.leg_geometry();
        for (leg, m) in self.robot.legs.iter().enumerate() {
            let qj = self.last_positions[leg];
            let n = &m.name;
            // Conventions of terrastride_gait::kinematics: femur pitch positive raises the
            // foot (a negative rotation about the leg's y), the tibia hangs at a right angle.
            v.push(tf(
                "base_link".into(),
                format!("{n}_coxa"),
                m.mount_in_body,
                quat_z(m.mount_yaw + qj[0]),
            ));
            v.push(tf(
                format!("{n}_coxa"),
                format!("{n}_femur"),
                [g.coxa_length, 0.0, 0.0],
                quat_y(-qj[1]),
            ));
            v.push(tf(
                format!("{n}_femur"),
                format!("{n}_tibia"),
                [g.femur_length, 0.0, 0.0],
                quat_y(std::f64::consts::FRAC_PI_2 - qj[2]),
            ));
            v.push(tf(
                format!("{n}_tibia"),
                format!("{n}_foot"),
                [g.tibia_length, 0.0, 0.0],
                quat_y(0.0),
            ));
        }
        FrameTransforms { transforms: v }
    }

    /// Flush and close the file; reports the first error met while recording.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        let err = |message: String| RecordError {
            path: self.path.clone(),
            message,
        };
        if let Some(w) = self.writer.take() {
            w.close().map_err(|e| err(e.to_string()))?;
        }
        match self.error.take() {
            Some(e) => Err(err(e)),
            None => Ok(self.path.clone()),
        }
    }
}

impl TrialObserver for McapRecorder {
    fn tick(&mut self, now_s: f64, goals: &JointGoals, t: &Telemetry) {
        let tick = self.tick;
        self.tick += 1;
        for s in &t.servo {
            if let Some(q) = self.last_positions.get_mut(usize::from(s.leg)) {
                q[s.joint.index()] = s.position_rad;
            }
        }
        let (servo, current, truth, goal_ch) = (
            self.servo.clone(),
            self.current.clone(),
            self.truth.clone(),
            self.goals.clone(),
        );
        self.log_json(
            &servo,
            &TickMsg {
                tick,
                now_s,
                samples: t.servo.clone(),
            },
            now_s,
        );
        self.log_json(
            &current,
            &TickMsg {
                tick,
                now_s,
                samples: t.bus_current.clone(),
            },
            now_s,
        );
        self.log_json(
            &truth,
            &TickMsg {
                tick,
                now_s,
                samples: t.ground_truth.clone(),
            },
            now_s,
        );
        self.log_json(&goal_ch, goals, now_s);
        // Frame transforms at 20 Hz: enough for the 3D panel, a fifth of the size.
        if tick.is_multiple_of(5)
            && let Some(g) = t.ground_truth.last()
        {
            let tf = self.transforms(now_s, g);
            self.tf
                .log_with_meta(&tf, PartialMetadata::with_log_time(ns(now_s)));
        }
    }

    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        let ch = self.cycle.clone();
        let msg = CycleMsg {
            stage,
            record: record.clone(),
        };
        self.log_json(&ch, &msg, record.closed_at_s);
    }
}

/// Why a log could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is damaged; what was before the damage is in `ticks` and `cycles`.
    #[error("{path}: damaged after {ticks} ticks and {cycles} cycle records: {message}")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Complete ticks read before the damage.
        ticks: usize,
        /// Cycle records read before the damage.
        cycles: usize,
        /// What the MCAP reader said.
        message: String,
    },
    /// A message did not parse.
    #[error("{path}: message {index} on {topic}: {message}")]
    Message {
        /// The file.
        path: PathBuf,
        /// Index of the message in the file.
        index: usize,
        /// Its topic.
        topic: String,
        /// What was wrong.
        message: String,
    },
    /// The log is not a terrastride trial log.
    #[error("{path}: {message}")]
    NotATrial {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The replayed trial failed.
    #[error("replaying {path}: {source}")]
    Trial {
        /// The file.
        path: PathBuf,
        /// The failure.
        source: crate::LabError,
    },
}

/// What a log holds, read back.
#[derive(Clone, Debug, Default)]
pub struct TrialLog {
    /// The header.
    pub header: Option<LogHeader>,
    /// `(tick end time, telemetry)` in tick order.
    pub ticks: Vec<(f64, Telemetry)>,
    /// The recorded cycle records, with their stage.
    pub cycles: Vec<(Stage, CycleRecord)>,
}

#[derive(Default)]
struct PartialTick {
    now_s: f64,
    servo: Option<Vec<ServoSample>>,
    current: Option<Vec<CurrentSample>>,
    truth: Option<Vec<GroundTruthSample>>,
}

/// Read a log. On damage returns the [`ReplayError::Damaged`] error *and* the records before
/// it (complete ticks only).
pub fn read_log(path: &Path) -> (TrialLog, Option<ReplayError>) {
    let mut log = TrialLog::default();
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(source) => {
            return (
                log,
                Some(ReplayError::Io {
                    path: path.to_path_buf(),
                    source,
                }),
            );
        }
    };
    let mut partial: BTreeMap<u64, PartialTick> = BTreeMap::new();
    let damaged = |log: &TrialLog, message: String| ReplayError::Damaged {
        path: path.to_path_buf(),
        ticks: log.ticks.len(),
        cycles: log.cycles.len(),
        message,
    };
    let stream = match mcap::MessageStream::new_with_options(
        &bytes,
        mcap::read::Options::ValidateChunkCrcs.into(),
    ) {
        Ok(s) => s,
        Err(e) => {
            let d = damaged(&log, e.to_string());
            return (log, Some(d));
        }
    };
    fn parse<T: serde::de::DeserializeOwned>(
        path: &Path,
        index: usize,
        topic: &str,
        data: &[u8],
    ) -> Result<T, ReplayError> {
        serde_json::from_slice(data).map_err(|e| ReplayError::Message {
            path: path.to_path_buf(),
            index,
            topic: topic.to_string(),
            message: e.to_string(),
        })
    }
    for (index, m) in stream.enumerate() {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                let d = damaged(&log, e.to_string());
                return (log, Some(d));
            }
        };
        let topic = m.channel.topic.as_str();
        let r: Result<(), ReplayError> = (|| {
            match topic {
                "/terrastride/header" => log.header = Some(parse(path, index, topic, &m.data)?),
                "/gait/cycle" => {
                    let c: CycleMsg = parse(path, index, topic, &m.data)?;
                    log.cycles.push((c.stage, c.record));
                }
                "/telemetry/servo" => {
                    let t: TickMsg<ServoSample> = parse(path, index, topic, &m.data)?;
                    let p = partial.entry(t.tick).or_default();
                    p.now_s = t.now_s;
                    p.servo = Some(t.samples);
                }
                "/telemetry/bus_current" => {
                    let t: TickMsg<CurrentSample> = parse(path, index, topic, &m.data)?;
                    let p = partial.entry(t.tick).or_default();
                    p.now_s = t.now_s;
                    p.current = Some(t.samples);
                }
                "/ground_truth" => {
                    let t: TickMsg<GroundTruthSample> = parse(path, index, topic, &m.data)?;
                    let p = partial.entry(t.tick).or_default();
                    p.now_s = t.now_s;
                    p.truth = Some(t.samples);
                }
                _ => {}
            }
            Ok(())
        })();
        if let Err(e) = r {
            return (log, Some(e));
        }
        // Move complete ticks, in order.
        while let Some(entry) = partial.first_entry() {
            let p = entry.get();
            if p.servo.is_some() && p.current.is_some() && p.truth.is_some() {
                let p = entry.remove();
                log.ticks.push((
                    p.now_s,
                    Telemetry {
                        servo: p.servo.unwrap_or_default(),
                        bus_current: p.current.unwrap_or_default(),
                        ground_truth: p.truth.unwrap_or_default(),
                    },
                ));
            } else {
                break;
            }
        }
    }
    (log, None)
}

/// A plant that replays recorded telemetry tick by tick (goals are ignored).
pub struct ReplayPlant {
    ticks: std::vec::IntoIter<(f64, Telemetry)>,
    time_s: f64,
}

/// The log ran out or went out of step with the loop.
#[derive(Debug, thiserror::Error)]
pub enum ReplayPlantError {
    /// No more ticks.
    #[error("the log ends at {0:.3} s, before the trial did")]
    Exhausted(f64),
    /// The loop asked for a time the log does not have next.
    #[error("the loop asked for {asked:.6} s but the next logged tick ends at {logged:.6} s")]
    OutOfStep {
        /// Requested.
        asked: f64,
        /// Logged.
        logged: f64,
    },
}

impl ReplayPlant {
    /// Replay `ticks`.
    pub fn new(ticks: Vec<(f64, Telemetry)>) -> Self {
        ReplayPlant {
            ticks: ticks.into_iter(),
            time_s: 0.0,
        }
    }
}

impl Plant for ReplayPlant {
    type Error = ReplayPlantError;

    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn send_goals(&mut self, _goals: &JointGoals) -> Result<(), ReplayPlantError> {
        Ok(())
    }

    fn receive(&mut self, until_s: f64, telemetry: &mut Telemetry) -> Result<(), ReplayPlantError> {
        let Some((end, t)) = self.ticks.next() else {
            return Err(ReplayPlantError::Exhausted(self.time_s));
        };
        // The simulator stops within half a step of the asked time.
        if (end - until_s).abs() > 1e-3 {
            return Err(ReplayPlantError::OutOfStep {
                asked: until_s,
                logged: end,
            });
        }
        self.time_s = end;
        telemetry.servo.extend(t.servo);
        telemetry.bus_current.extend(t.bus_current);
        telemetry.ground_truth.extend(t.ground_truth);
        Ok(())
    }
}

/// A replay and its comparison with the log.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayReport {
    /// The header of the log.
    pub header: LogHeader,
    /// The trial as replayed.
    pub report: AdaptReport,
    /// Cycle records in the log.
    pub logged_cycles: usize,
    /// Of those, replayed bit-identically (every field, every float).
    pub identical_cycles: usize,
    /// The first cycle that differs, if any.
    pub first_difference: Option<i64>,
}

struct Collect(Vec<(Stage, CycleRecord)>);
impl TrialObserver for Collect {
    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        self.0.push((stage, record.clone()));
    }
}

/// Replay an `adapt` log through the trial code and compare every cycle with the log.
pub fn replay(path: &Path) -> Result<ReplayReport, ReplayError> {
    let (log, damage) = read_log(path);
    if let Some(e) = damage {
        return Err(e);
    }
    let header = log.header.clone().ok_or_else(|| ReplayError::NotATrial {
        path: path.to_path_buf(),
        message: "no /terrastride/header message".to_string(),
    })?;
    let spec = match (&header.spec, header.kind.as_str()) {
        (Some(s), "adapt") => s.clone(),
        _ => {
            return Err(ReplayError::NotATrial {
                path: path.to_path_buf(),
                message: format!(
                    "a {:?} log; replay re-runs `adapt` logs (a `walk` log is for viewing in Foxglove)",
                    header.kind
                ),
            });
        }
    };
    if header.format != "terrastride" || header.version != LOG_VERSION {
        return Err(ReplayError::NotATrial {
            path: path.to_path_buf(),
            message: format!(
                "header says format {:?} version {} kind {:?}; this build replays terrastride version {LOG_VERSION} adapt logs",
                header.format, header.version, header.kind
            ),
        });
    }
    let robot = RobotDescription::phantomx();
    let mut plant = ReplayPlant::new(log.ticks);
    let mut seen = Collect(Vec::new());
    let report = run_trial(&mut plant, &robot, &spec, &mut seen, |_| {}).map_err(|source| {
        ReplayError::Trial {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let mut identical = 0;
    let mut first_difference = None;
    for (i, logged) in log.cycles.iter().enumerate() {
        match seen.0.get(i) {
            Some(r) if r == logged => identical += 1,
            _ => {
                first_difference.get_or_insert(logged.1.cycle);
            }
        }
    }
    if seen.0.len() != log.cycles.len() && first_difference.is_none() {
        first_difference = Some(seen.0.get(log.cycles.len()).map_or(-1, |r| r.1.cycle));
    }
    Ok(ReplayReport {
        header,
        report,
        logged_cycles: log.cycles.len(),
        identical_cycles: identical,
        first_difference,
    })
}
