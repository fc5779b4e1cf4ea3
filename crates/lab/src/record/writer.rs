//! [`Recorder`]: logs a trial as it runs, once, to the channels of a Foxglove context whose
//! sinks are the [`Outputs`]: an MCAP file and (feature `live`) a WebSocket server.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::messages::{FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3};
use foxglove::{
    Channel, ChannelBuilder, Context, FoxgloveError, McapWriter, McapWriterHandle, PartialMetadata,
    RawChannel, Schema,
};
use serde::Serialize;
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::cpg::TripodCpg;
use terrastride_gait::plant::{GroundTruthSample, JointGoals, Telemetry};
use terrastride_gait::robot::RobotDescription;

#[cfg(feature = "live")]
use super::live;
use super::{CycleMsg, LIVE_AVAILABLE, LogHeader, Outputs, PhaseMsg, TickMsg, TrialMsg};
use crate::experiments::{SweepObserver, SweepTrial, TrialStart};
use crate::trial::{CpgSnapshot, Stage, TrialObserver};

/// Why a log could not be written or served.
#[derive(Debug, thiserror::Error)]
#[error("{target}")]
pub struct RecordError {
    /// What was being written: `recording FILE` or `serving live on HOST:PORT`.
    pub target: String,
    /// What failed.
    #[source]
    pub source: RecordFailure,
}

/// What failed while recording or serving.
#[derive(Debug, thiserror::Error)]
pub enum RecordFailure {
    /// Serving live was asked of a build without the `live` feature.
    #[error(
        "this terrastride was built without the `live` feature; build it with \
         `cargo build --release --features live` (or run `cargo run --release \
         --features live -- …`)"
    )]
    LiveUnavailable,
    /// The Foxglove SDK (the MCAP writer, a channel, the WebSocket server).
    #[error(transparent)]
    Foxglove(#[from] FoxgloveError),
    /// A message did not serialise.
    #[error("a message did not serialise to JSON")]
    Json(#[from] serde_json::Error),
}

/// Sleeps until the wall clock has caught up with log time.
struct Pacer {
    start: Option<(Instant, f64)>,
}

impl Pacer {
    fn pace(&mut self, t_s: f64) {
        let Some((wall0, t0)) = self.start else {
            self.start = Some((Instant::now(), t_s));
            return;
        };
        let due = wall0 + Duration::from_secs_f64((t_s - t0).max(0.0));
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

/// Logs a trial (or a sweep of trials) as it runs to the [`Outputs`]; see the module docs.
pub struct Recorder {
    target: String,
    path: Option<PathBuf>,
    ctx: Arc<Context>,
    writer: Option<McapWriterHandle<BufWriter<File>>>,
    #[cfg(feature = "live")]
    live: Option<live::LiveServer>,
    pacer: Option<Pacer>,
    header: Arc<RawChannel>,
    header_json: Option<Vec<u8>>,
    servo: Arc<RawChannel>,
    current: Arc<RawChannel>,
    truth: Arc<RawChannel>,
    goals: Arc<RawChannel>,
    phase: Arc<RawChannel>,
    cycle: Arc<RawChannel>,
    tf: Channel<FrameTransforms>,
    trial: Option<(Arc<RawChannel>, Arc<RawChannel>)>,
    robot: RobotDescription,
    tick: u64,
    cycles: u64,
    offset_s: f64,
    end_s: f64,
    last_positions: Vec<[f64; 3]>,
    error: Option<RecordFailure>,
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
) -> Result<Arc<RawChannel>, FoxgloveError> {
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding("json")
        .schema(Schema::new(
            name,
            "jsonschema",
            br#"{"type":"object"}"#.to_vec(),
        ))
        .build_raw()
}

/// `/terrastride/trial` and `/terrastride/trial_result`.
fn trial_channels(ctx: &Arc<Context>) -> Result<(Arc<RawChannel>, Arc<RawChannel>), FoxgloveError> {
    Ok((
        json_channel(ctx, "/terrastride/trial", "terrastride.TrialStart")?,
        json_channel(ctx, "/terrastride/trial_result", "terrastride.SweepTrial")?,
    ))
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

impl Recorder {
    /// Create an MCAP file at `path` (which must not exist) for a log headed `header`.
    pub fn create(
        path: &Path,
        header: &LogHeader,
        robot: &RobotDescription,
    ) -> Result<Self, RecordError> {
        let outputs = Outputs {
            mcap: Some(path.to_path_buf()),
            live: None,
        };
        Recorder::new(header, robot, &outputs)
    }

    /// Open the `outputs` for a log headed `header` (logged with the first tick or trial, so
    /// that a live client that subscribed while [`Recorder::wait_for_subscriber`] waited gets
    /// it too). Serving live needs this crate's `live` feature; without it, asking for it
    /// is an error saying how to build with it.
    pub fn new(
        header: &LogHeader,
        robot: &RobotDescription,
        outputs: &Outputs,
    ) -> Result<Self, RecordError> {
        let mut targets = Vec::new();
        if let Some(p) = &outputs.mcap {
            targets.push(format!("recording {}", p.display()));
        }
        if let Some(l) = &outputs.live {
            targets.push(format!("serving live on {}:{}", l.host, l.port));
        }
        let target = if targets.is_empty() {
            "recording".to_string()
        } else {
            targets.join(" and ")
        };
        let err = |source: RecordFailure| RecordError {
            target: target.clone(),
            source,
        };
        if outputs.live.is_some() && !LIVE_AVAILABLE {
            return Err(err(RecordFailure::LiveUnavailable));
        }
        let ctx = Context::new();
        let writer = outputs
            .mcap
            .as_deref()
            .map(|path| {
                // Uncompressed chunks, as the log format has always been: the workspace's
                // MCAP crate can compress (the ROS 2 bag reader needs zstd and lz4), and its
                // default would otherwise change what `--record` writes.
                McapWriter::with_options(foxglove::McapWriteOptions::new().compression(None))
                    .context(&ctx)
                    .create_new_buffered_file(path)
            })
            .transpose()
            .map_err(|e| err(e.into()))?;
        let mk = |t: &str, n: &str| json_channel(&ctx, t, n).map_err(|e| err(e.into()));
        let rec = Recorder {
            header: mk("/terrastride/header", "terrastride.LogHeader")?,
            servo: mk("/telemetry/servo", "terrastride.ServoSamples")?,
            current: mk("/telemetry/bus_current", "terrastride.CurrentSamples")?,
            truth: mk("/ground_truth", "terrastride.GroundTruth")?,
            goals: mk("/gait/goals", "terrastride.JointGoals")?,
            phase: mk("/gait/phase", "terrastride.GaitPhase")?,
            cycle: mk("/gait/cycle", "terrastride.CycleRecord")?,
            tf: ChannelBuilder::new("/tf")
                .context(&ctx)
                .build::<FrameTransforms>(),
            header_json: Some(serde_json::to_vec(header).map_err(|e| err(e.into()))?),
            // A sweep's trial topics from the start, so a live client can subscribe to them
            // before the first trial (other logs create them if a trial begins).
            trial: header
                .sweep
                .is_some()
                .then(|| trial_channels(&ctx))
                .transpose()
                .map_err(|e| err(e.into()))?,
            #[cfg(feature = "live")]
            live: outputs
                .live
                .as_ref()
                .map(|l| live::LiveServer::start(&ctx, l))
                .transpose()
                .map_err(|e| err(e.into()))?,
            pacer: outputs
                .live
                .as_ref()
                .filter(|l| l.realtime)
                .map(|_| Pacer { start: None }),
            ctx,
            writer,
            path: outputs.mcap.clone(),
            target: target.clone(),
            robot: robot.clone(),
            tick: 0,
            cycles: 0,
            offset_s: 0.0,
            end_s: 0.0,
            last_positions: vec![[0.0; 3]; robot.num_legs()],
            error: None,
        };
        Ok(rec)
    }

    /// The live server's address (`ws://HOST:PORT`, the port it bound), if serving live.
    pub fn live_url(&self) -> Option<String> {
        #[cfg(feature = "live")]
        if let Some(l) = &self.live {
            return Some(l.url.clone());
        }
        None
    }

    /// Block until a live client has subscribed to a channel (returns at once when not
    /// serving live).
    pub fn wait_for_subscriber(&self) {
        #[cfg(feature = "live")]
        if let Some(l) = &self.live {
            l.wait_for_subscriber();
        }
    }

    fn log_header(&mut self) {
        if let Some(b) = self.header_json.take() {
            self.header
                .log_with_meta(&b, PartialMetadata::with_log_time(0u64));
        }
    }

    /// Log time of plant time `t`, s, in the current trial.
    fn log_time(&mut self, t: f64) -> f64 {
        let t = self.offset_s + t;
        self.end_s = self.end_s.max(t);
        t
    }

    fn log_json<T: Serialize>(&mut self, ch: &Arc<RawChannel>, msg: &T, t: f64) {
        match serde_json::to_vec(msg) {
            Ok(b) => ch.log_with_meta(&b, PartialMetadata::with_log_time(ns(t))),
            Err(e) => {
                self.error.get_or_insert(e.into());
            }
        }
    }

    fn transforms(&self, t_s: f64, truth: &GroundTruthSample) -> FrameTransforms {
        let ts = Timestamp::new(
            t_s.max(0.0).floor() as u32,
            ((t_s.max(0.0).fract()) * 1e9) as u32,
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

    /// Flush and close the file and stop the live server; reports the first error met
    /// while recording. Returns the MCAP file written, if any.
    pub fn finish(mut self) -> Result<Option<PathBuf>, RecordError> {
        self.log_header();
        let err = |source: RecordFailure| RecordError {
            target: self.target.clone(),
            source,
        };
        #[cfg(feature = "live")]
        if let Some(l) = &mut self.live {
            l.stop();
        }
        if let Some(w) = self.writer.take() {
            w.close().map_err(|e| err(e.into()))?;
        }
        match self.error.take() {
            Some(e) => Err(err(e)),
            None => Ok(self.path.clone()),
        }
    }
}

impl TrialObserver for Recorder {
    fn tick(&mut self, now_s: f64, goals: &JointGoals, t: &Telemetry) {
        self.log_header();
        let at = self.log_time(now_s);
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
            at,
        );
        self.log_json(
            &current,
            &TickMsg {
                tick,
                now_s,
                samples: t.bus_current.clone(),
            },
            at,
        );
        self.log_json(
            &truth,
            &TickMsg {
                tick,
                now_s,
                samples: t.ground_truth.clone(),
            },
            at,
        );
        self.log_json(&goal_ch, goals, at);
        // Frame transforms at 20 Hz: enough for the 3D panel, a fifth of the size.
        if tick.is_multiple_of(5)
            && let Some(g) = t.ground_truth.last()
        {
            let tf = self.transforms(at, g);
            self.tf
                .log_with_meta(&tf, PartialMetadata::with_log_time(ns(at)));
        }
        if let Some(p) = &mut self.pacer {
            p.pace(at);
        }
    }

    fn gait_phase(&mut self, now_s: f64, cpg: &TripodCpg) {
        let at = self.log_time(now_s);
        let ch = self.phase.clone();
        let msg = PhaseMsg {
            tick: self.tick.saturating_sub(1),
            now_s,
            phase: &CpgSnapshot::of(cpg),
        };
        self.log_json(&ch, &msg, at);
    }

    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        let ch = self.cycle.clone();
        let msg = CycleMsg {
            stage,
            record: record.clone(),
        };
        let at = self.log_time(record.closed_at_s);
        self.log_json(&ch, &msg, at);
        self.cycles += 1;
    }
}

impl SweepObserver for Recorder {
    fn begin_trial(&mut self, trial: &TrialStart) {
        self.log_header();
        // A fresh plant: its time starts again at 0, after everything logged so far.
        self.offset_s = self.end_s;
        if self.trial.is_none() {
            match trial_channels(&self.ctx) {
                Ok(c) => self.trial = Some(c),
                Err(e) => {
                    self.error.get_or_insert(e.into());
                    return;
                }
            }
        }
        if let Some((ch, _)) = self.trial.clone() {
            let msg = TrialMsg {
                trial: trial.clone(),
                first_tick: self.tick,
                first_cycle: self.cycles,
            };
            let at = self.log_time(0.0);
            self.log_json(&ch, &msg, at);
        }
    }

    fn end_trial(&mut self, trial: &SweepTrial) {
        if let Some((_, ch)) = self.trial.clone() {
            let at = self.end_s;
            self.log_json(&ch, trial, at);
        }
    }
}
