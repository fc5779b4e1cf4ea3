//! A trial's telemetry and goals as a long-format CSV log ([`CsvRecorder`]), readable by
//! `terrastride replay FILE.csv --map builtin:phantomx` (the logs crate's reader): what
//! `terrastride walk --csv` writes.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use terrastride_gait::plant::{GroundTruthSample, JointGoals, Telemetry};
use terrastride_gait::robot::RobotDescription;
use terrastride_logs::writer::LongCsvWriter;

use crate::trial::TrialObserver;

/// A CSV log could not be written.
#[derive(Debug, thiserror::Error)]
#[error("writing {path}")]
pub struct CsvLogError {
    /// The file (`-` for a writer that is not a file).
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

/// A [`TrialObserver`] that writes every servo sample, every goal sent and, when the plant
/// has ground truth, each foot's normal force, as long-format CSV rows, in time order: goals
/// stamped before the end of their tick (a settle tick's,
/// sent at its start) before its telemetry, the loop's goals (sent at the end of a tick)
/// after it.
pub struct CsvRecorder<W: Write> {
    path: PathBuf,
    writer: LongCsvWriter<W>,
    error: Option<std::io::Error>,
    forces: Vec<f64>,
}

impl CsvRecorder<BufWriter<File>> {
    /// Create `path` (it must not exist: a log is never overwritten) for `robot`'s legs.
    pub fn create(path: &Path, robot: &RobotDescription) -> Result<Self, CsvLogError> {
        let err = |source| CsvLogError {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create_new(path).map_err(err)?;
        CsvRecorder::new(BufWriter::new(file), path, robot).map_err(err)
    }
}

impl<W: Write> CsvRecorder<W> {
    /// A recorder writing to `out` (named `path` in errors) for `robot`'s legs; writes the
    /// header at once.
    pub fn new(out: W, path: &Path, robot: &RobotDescription) -> std::io::Result<Self> {
        let legs = robot.legs.iter().map(|l| l.name.clone()).collect();
        Ok(CsvRecorder {
            path: path.to_path_buf(),
            writer: LongCsvWriter::new(out, legs)?,
            error: None,
            forces: Vec::new(),
        })
    }

    fn record(&mut self, now_s: f64, goals: &JointGoals, t: &Telemetry) -> std::io::Result<()> {
        let goals_first = goals.time_s < now_s;
        if goals_first {
            self.writer.goals(goals.time_s, &goals.positions_rad)?;
        }
        // Servo samples and ground-truth samples merged by time (each in time order), so
        // that the log's time never goes back.
        let mut truth = t.ground_truth.iter().peekable();
        for s in &t.servo {
            while let Some(g) = truth.next_if(|g| g.time_s <= s.time_s) {
                self.feet(g)?;
            }
            self.writer.servo(s)?;
        }
        for g in truth {
            self.feet(g)?;
        }
        if !goals_first {
            self.writer.goals(goals.time_s, &goals.positions_rad)?;
        }
        Ok(())
    }

    fn feet(&mut self, g: &GroundTruthSample) -> std::io::Result<()> {
        self.forces.clear();
        self.forces.extend(g.feet.iter().map(|f| f.normal_force_n));
        self.writer.feet(g.time_s, &self.forces)
    }

    /// Flush and return the writer, or the first write error met while recording.
    pub fn finish(self) -> Result<W, CsvLogError> {
        let err = |source| CsvLogError {
            path: self.path.clone(),
            source,
        };
        if let Some(e) = self.error {
            return Err(err(e));
        }
        self.writer.finish().map_err(err)
    }
}

impl<W: Write> TrialObserver for CsvRecorder<W> {
    fn tick(&mut self, now_s: f64, goals: &JointGoals, telemetry: &Telemetry) {
        if self.error.is_none()
            && let Err(e) = self.record(now_s, goals, telemetry)
        {
            self.error = Some(e);
        }
    }
}
