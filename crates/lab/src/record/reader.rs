//! [`read_log`]: a terrastride MCAP log back into its ticks, cycle records and sweep trials.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use terrastride_core::telemetry::ServoSample;
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::plant::{CurrentSample, GroundTruthSample, Telemetry};

use super::{CycleMsg, LogHeader, TickMsg, TrialMsg};
use crate::experiments::{SweepTrial, TrialStart};
use crate::trial::Stage;

/// Why a log could not be read or replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The file is damaged; what was before the damage is in `ticks` and `cycles`.
    #[error("{path}: damaged after {ticks} ticks and {cycles} cycle records")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Complete ticks read before the damage.
        ticks: usize,
        /// Cycle records read before the damage.
        cycles: usize,
        /// What the MCAP reader found.
        #[source]
        source: mcap::McapError,
    },
    /// A message did not parse.
    #[error("{path}: message {index} on {topic} does not parse")]
    Message {
        /// The file.
        path: PathBuf,
        /// Index of the message in the file.
        index: usize,
        /// Its topic.
        topic: String,
        /// What was wrong.
        #[source]
        source: serde_json::Error,
    },
    /// The log has no header: not a terrastride log.
    #[error("{path}: no /terrastride/header message, so not a terrastride log")]
    NoHeader {
        /// The file.
        path: PathBuf,
    },
    /// The header is of another format or version.
    #[error(
        "{path}: header says format {format:?} version {version} kind {kind:?}; this build \
         replays terrastride version {supported} adapt, characterise and run logs"
    )]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// The header's format.
        format: String,
        /// The header's version.
        version: u32,
        /// The header's kind.
        kind: String,
        /// The version this build reads.
        supported: u32,
    },
    /// A log of a kind that has no trial to re-run.
    #[error(
        "{path}: a {kind:?} log; replay re-runs `adapt`, `characterise` and `run` logs (a \
         `walk` log is for viewing in Foxglove)"
    )]
    NotReplayable {
        /// The file.
        path: PathBuf,
        /// The header's kind.
        kind: String,
    },
    /// A sweep trial's announcement points past the end of the log.
    #[error(
        "{path}: trial {trial} starts at tick {first_tick} and cycle record {first_cycle}, \
         beyond the {ticks} ticks and {cycles} cycle records in the log"
    )]
    TrialOutOfLog {
        /// The file.
        path: PathBuf,
        /// The trial's index.
        trial: u32,
        /// Its first tick.
        first_tick: usize,
        /// Its first cycle record.
        first_cycle: usize,
        /// Ticks in the log.
        ticks: usize,
        /// Cycle records in the log.
        cycles: usize,
    },
    /// The replayed trial failed.
    #[error("replaying {path}")]
    Trial {
        /// The file.
        path: PathBuf,
        /// The failure.
        #[source]
        source: crate::LabError,
    },
}

/// What a log holds, read back.
#[derive(Clone, Debug, Default)]
pub struct TrialLog {
    /// The header.
    pub header: Option<LogHeader>,
    /// `(tick end time, telemetry)` in tick order (over all trials of a sweep).
    pub ticks: Vec<(f64, Telemetry)>,
    /// The recorded cycle records, with their stage (over all trials of a sweep).
    pub cycles: Vec<(Stage, CycleRecord)>,
    /// The trials of a `characterise` log, in order.
    pub trials: Vec<LoggedTrial>,
    /// Their measurements as logged at the end of each trial.
    pub results: Vec<SweepTrial>,
}

/// A trial of a sweep in a log.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedTrial {
    /// How it was walked.
    pub start: TrialStart,
    /// Its first tick: an index into [`TrialLog::ticks`].
    pub first_tick: usize,
    /// Its first cycle record: an index into [`TrialLog::cycles`].
    pub first_cycle: usize,
}

#[derive(Default)]
struct PartialTick {
    now_s: f64,
    servo: Option<Vec<ServoSample>>,
    current: Option<Vec<CurrentSample>>,
    truth: Option<Vec<GroundTruthSample>>,
}

/// The longest record a log may hold, bytes (a tick's telemetry is a few kilobytes, a chunk a
/// few megabytes); a longer one is damage, not a buffer that grows until memory runs out.
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// Read a log, streaming. On damage returns the [`ReplayError::Damaged`] error *and* the records before
/// it (complete ticks only).
pub fn read_log(path: &Path) -> (TrialLog, Option<ReplayError>) {
    let mut log = TrialLog::default();
    let io_error = |source| ReplayError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(source) => return (log, Some(io_error(source))),
    };
    let mut partial: BTreeMap<u64, PartialTick> = BTreeMap::new();
    let damaged = |log: &TrialLog, source: mcap::McapError| ReplayError::Damaged {
        path: path.to_path_buf(),
        ticks: log.ticks.len(),
        cycles: log.cycles.len(),
        source,
    };
    // Streamed: the reader holds one chunk at a time, whatever the file's size.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            // A chunk's CRC is checked before any of its records is handed out, so a damaged
            // chunk yields nothing rather than records that merely happen to parse.
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    let mut topics: HashMap<u16, String> = HashMap::new();
    let mut schemas: HashSet<u16> = HashSet::new();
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
            source: e,
        })
    }
    // Messages read so far (their index in the file names a message that does not parse).
    let mut index = 0usize;
    while let Some(event) = reader.next_event() {
        let (opcode, data) = match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                match file.read(reader.insert(need)) {
                    Ok(n) => reader.notify_read(n),
                    Err(source) => return (log, Some(io_error(source))),
                }
                continue;
            }
            Ok(LinearReadEvent::Record { opcode, data }) => (opcode, data),
            Err(e) => {
                let d = damaged(&log, e);
                return (log, Some(d));
            }
        };
        let (channel_id, sequence, data) = match mcap::parse_record(opcode, data) {
            Ok(Record::Schema { header, .. }) => {
                schemas.insert(header.id);
                continue;
            }
            Ok(Record::Channel(c)) => {
                // Channel records repeat (in the data and in the summary); they must agree,
                // and name a schema already seen.
                let conflict = topics.get(&c.id).is_some_and(|t| *t != c.topic);
                let error = if conflict {
                    Some(mcap::McapError::ConflictingChannels(c.topic))
                } else if c.schema_id != 0 && !schemas.contains(&c.schema_id) {
                    Some(mcap::McapError::UnknownSchema(c.topic, c.schema_id))
                } else {
                    topics.insert(c.id, c.topic);
                    None
                };
                if let Some(e) = error {
                    let d = damaged(&log, e);
                    return (log, Some(d));
                }
                continue;
            }
            Ok(Record::Message { header, data }) => (header.channel_id, header.sequence, data),
            Ok(_) => continue,
            Err(e) => {
                let d = damaged(&log, e);
                return (log, Some(d));
            }
        };
        let Some(topic) = topics.get(&channel_id) else {
            let d = damaged(&log, mcap::McapError::UnknownChannel(sequence, channel_id));
            return (log, Some(d));
        };
        let topic = topic.as_str();
        let this = index;
        index += 1;
        let index = this;
        let r: Result<(), ReplayError> = (|| {
            match topic {
                "/terrastride/header" => log.header = Some(parse(path, index, topic, &data)?),
                "/terrastride/trial" => {
                    let t: TrialMsg = parse(path, index, topic, &data)?;
                    log.trials.push(LoggedTrial {
                        start: t.trial,
                        first_tick: t.first_tick as usize,
                        first_cycle: t.first_cycle as usize,
                    });
                }
                "/terrastride/trial_result" => log.results.push(parse(path, index, topic, &data)?),
                "/gait/cycle" => {
                    let c: CycleMsg = parse(path, index, topic, &data)?;
                    log.cycles.push((c.stage, c.record));
                }
                "/telemetry/servo" => {
                    let t: TickMsg<ServoSample> = parse(path, index, topic, &data)?;
                    let p = partial.entry(t.tick).or_default();
                    p.now_s = t.now_s;
                    p.servo = Some(t.samples);
                }
                "/telemetry/bus_current" => {
                    let t: TickMsg<CurrentSample> = parse(path, index, topic, &data)?;
                    let p = partial.entry(t.tick).or_default();
                    p.now_s = t.now_s;
                    p.current = Some(t.samples);
                }
                "/ground_truth" => {
                    let t: TickMsg<GroundTruthSample> = parse(path, index, topic, &data)?;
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
