//! Logs of a trial or a sweep through the Foxglove SDK: an MCAP file, a live WebSocket
//! server, or both; and replay from a file.
//!
//! # What a log holds
//! | topic | encoding | per | content |
//! | --- | --- | --- | --- |
//! | `/terrastride/header` | JSON | log | format version, kind (`adapt`, `walk`, `characterise`), terrain, seed, the [`AdaptSpec`], the gait walked or the [`CharacteriseSpec`] |
//! | `/terrastride/trial` | JSON | sweep trial | `characterise` logs: [`TrialStart`] (index, sweep, L_H/S_L, window) and the first tick and cycle record of the trial |
//! | `/terrastride/trial_result` | JSON | sweep trial | `characterise` logs: the trial's [`SweepTrial`](crate::experiments::SweepTrial) measurement |
//! | `/telemetry/servo` | JSON | tick | `{tick, now_s, samples}`: every `terrastride_core::telemetry::ServoSample` that arrived |
//! | `/telemetry/bus_current` | JSON | tick | `{tick, now_s, samples}`: bus current readings, A |
//! | `/ground_truth` | JSON | tick | `{tick, now_s, samples}`: body pose, velocity, feet (slip, sinkage), current |
//! | `/gait/goals` | JSON | tick | joint goals sent, rad |
//! | `/gait/phase` | JSON | tick | the CPG's [`CpgSnapshot`]: reference cycle and phase, every leg's phase, the L_H/S_L/frequency it walks |
//! | `/gait/cycle` | JSON | cycle | the [`CycleRecord`]: walked L_H/S_L, characteristics with intervals, energy, the Dual EKF's update |
//! | `/tf` | `foxglove.FrameTransforms` (protobuf) | 20 Hz | world → base_link → each leg's coxa → femur → tibia → foot |
//!
//! Log times are plant time in nanoseconds. In a `characterise` log every trial is a fresh
//! simulator whose plant time starts at 0; its log times (and `/tf` stamps) are shifted to
//! follow the previous trial's, so Foxglove shows the trials one after another, while the
//! messages' own `now_s` stay plant time. `tick` counts on across trials. The three
//! telemetry topics carry *exactly* what the control loop received each tick (JSON numbers
//! round-trip `f64` exactly), so [`replay`] runs the same trial code over a [`ReplayPlant`]
//! and reproduces every cycle record bit for bit. Foxglove shows the robot walking in its 3D
//! panel from `/tf`, and plots any field of the JSON topics.
//!
//! # Outputs
//! A [`Recorder`] logs every message once, to channels of its own Foxglove `Context`; each
//! output of [`Outputs`] is a sink of that context: the MCAP writer, and (cargo feature
//! `live`) a Foxglove WebSocket server ([`LiveOptions`]) that streams the same channels to
//! the Foxglove app as they are logged. Live streams are paced to real time by default
//! (the recorder sleeps in [`TrialObserver::tick`](crate::trial::TrialObserver::tick) until the wall clock catches up with
//! plant time), or run as fast as the simulation does.
//!
//! A truncated or corrupted file gives a [`ReplayError`] naming the damage and how many
//! ticks and cycles were read before it; [`read_log`] returns those intact records.
//!
//! | module | role |
//! | --- | --- |
//! | this one | the header and the message layouts shared by writer and reader |
//! | `writer` | [`Recorder`]: a [`TrialObserver`](crate::trial::TrialObserver) that logs to the [`Outputs`] |
//! | `live` | (feature `live`) the Foxglove WebSocket server behind [`LiveOptions`] |
//! | `reader` | [`read_log`]: a log file back into ticks, cycles and trials |
//! | `replay` | [`ReplayPlant`] and [`replay`]: a log re-run through the trial code, compared bit for bit |

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::robot::RobotDescription;

use crate::adapt::AdaptSpec;
use crate::experiments::{CharacteriseSpec, TerrainClass, TrialStart};
use crate::trial::{CpgSnapshot, Stage};

#[cfg(feature = "live")]
mod live;
mod reader;
mod replay;
mod writer;

pub use reader::{LoggedTrial, ReplayError, TrialLog, read_log};
pub use replay::{
    CharacteriseReplay, ReplayPlant, ReplayPlantError, ReplayReport, Replayed, RunReplay, replay,
};
pub use writer::{RecordError, RecordFailure, Recorder};

/// Format version of the header.
pub const LOG_VERSION: u32 = 1;

/// The first message of a log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    /// Always `"terrastride"`.
    pub format: String,
    /// [`LOG_VERSION`].
    pub version: u32,
    /// `"adapt"` or `"characterise"` (replayable), `"walk"` (a fixed gait, for viewing) or
    /// `"run"` (a robot on its bus, `terrastride run`).
    pub kind: String,
    /// Terrain name.
    pub terrain: String,
    /// Simulator seed (informative; replay does not simulate).
    pub seed: u64,
    /// The trial's settings (`adapt` logs).
    pub spec: Option<AdaptSpec>,
    /// The gait walked (`walk` logs).
    pub params: Option<terrastride_gait::cpg::GaitParams>,
    /// The sweep (`characterise` logs; each trial is announced on `/terrastride/trial`).
    #[serde(default)]
    pub sweep: Option<CharacteriseSpec>,
    /// The run's settings (`run` logs, a robot on a Dynamixel bus).
    #[serde(default)]
    pub run: Option<crate::robot::RobotRunSpec>,
    /// The robot description the run used (`run` logs; replay uses it).
    #[serde(default)]
    pub robot: Option<RobotDescription>,
    /// The terrain's class (`characterise` logs; the replayed report's).
    #[serde(default)]
    pub terrain_class: Option<TerrainClass>,
    /// The physics engine of a simulated run (`None`: a robot's, or a log from before
    /// engines were named: rapier).
    #[serde(default)]
    pub engine: Option<terrastride_sim::engine::Engine>,
}

impl LogHeader {
    /// A header of this build's format for a log of `kind` (`"adapt"`, `"walk"` or
    /// `"characterise"`); set `spec`, `params` or `sweep` on it.
    pub fn new(kind: &str, terrain: &str, seed: u64) -> Self {
        LogHeader {
            format: "terrastride".into(),
            version: LOG_VERSION,
            kind: kind.into(),
            terrain: terrain.into(),
            seed,
            spec: None,
            params: None,
            sweep: None,
            run: None,
            robot: None,
            terrain_class: None,
            engine: None,
        }
    }
}

/// `/telemetry/servo`, `/telemetry/bus_current`, `/ground_truth`: what arrived in a tick.
#[derive(Serialize, Deserialize)]
pub(crate) struct TickMsg<T> {
    pub(crate) tick: u64,
    pub(crate) now_s: f64,
    pub(crate) samples: Vec<T>,
}

/// `/gait/cycle`: a closed cycle and its stage.
#[derive(Serialize, Deserialize)]
pub(crate) struct CycleMsg {
    pub(crate) stage: Stage,
    pub(crate) record: CycleRecord,
}

/// `/gait/phase`: the CPG after a tick.
#[derive(Serialize)]
pub(crate) struct PhaseMsg<'a> {
    pub(crate) tick: u64,
    pub(crate) now_s: f64,
    #[serde(flatten)]
    pub(crate) phase: &'a CpgSnapshot,
}

/// `/terrastride/trial`: a sweep trial starts at this tick and cycle record of the log.
#[derive(Serialize, Deserialize)]
pub(crate) struct TrialMsg {
    pub(crate) trial: TrialStart,
    pub(crate) first_tick: u64,
    pub(crate) first_cycle: u64,
}

/// The default port of the live server (Foxglove's).
pub const DEFAULT_LIVE_PORT: u16 = 8765;

/// Whether this build can serve live (cargo feature `live` of terrastride-lab).
pub const LIVE_AVAILABLE: bool = cfg!(feature = "live");

/// How to serve a log live on Foxglove's WebSocket protocol.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveOptions {
    /// Address to bind; `127.0.0.1` (this machine only) by default.
    pub host: String,
    /// TCP port; 0 picks a free one ([`Recorder::live_url`] names it).
    pub port: u16,
    /// Pace the streams to real time (plant time advances with the wall clock); otherwise
    /// stream as fast as the simulation runs.
    pub realtime: bool,
}

impl Default for LiveOptions {
    fn default() -> Self {
        LiveOptions {
            host: "127.0.0.1".into(),
            port: DEFAULT_LIVE_PORT,
            realtime: true,
        }
    }
}

/// Where a [`Recorder`] sends the streams: each is a sink of the same channels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outputs {
    /// Write an MCAP file here (it must not exist).
    pub mcap: Option<PathBuf>,
    /// Serve the streams live.
    pub live: Option<LiveOptions>,
}
