//! Stop requests from outside the process. SIGINT (Ctrl-C), SIGTERM (`kill`, `systemctl
//! stop`, `timeout`, a container's stop) and SIGHUP (the terminal closed, an SSH session
//! dropped) all ask for the same safe stop: without a handler the last two would kill the
//! process on the spot, leaving a robot's servos holding torque. Each signal is counted, and
//! Ctrl-C presses on their own, so a second Ctrl-C can escalate (torque off at once); the last
//! signal is named in the report.

use std::sync::Arc;
use std::sync::atomic::{AtomicI32, AtomicUsize, Ordering};

use anyhow::{Context, Result};
use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use signal_hook::iterator::Signals;
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::cpg::TripodCpg;
use terrastride_gait::plant::{JointGoals, Telemetry};
use terrastride_lab::experiments::{SweepObserver, SweepTrial, TrialStart};
use terrastride_lab::trial::{Stage, TrialObserver};

/// The signals that ask for a stop, counted as they arrive.
#[derive(Clone)]
pub struct StopSignals {
    count: Arc<AtomicUsize>,
    interrupts: Arc<AtomicUsize>,
    last: Arc<AtomicI32>,
}

impl StopSignals {
    /// Catch SIGINT, SIGTERM and SIGHUP from now on (a thread counts them).
    pub fn install() -> Result<Self> {
        let mut signals = Signals::new([SIGINT, SIGTERM, SIGHUP])
            .context("installing the handler of SIGINT, SIGTERM and SIGHUP")?;
        let stop = StopSignals {
            count: Arc::new(AtomicUsize::new(0)),
            interrupts: Arc::new(AtomicUsize::new(0)),
            last: Arc::new(AtomicI32::new(0)),
        };
        let seen = stop.clone();
        std::thread::Builder::new()
            .name("stop-signals".into())
            .spawn(move || {
                for sig in signals.forever() {
                    seen.last.store(sig, Ordering::SeqCst);
                    if sig == SIGINT {
                        seen.interrupts.fetch_add(1, Ordering::SeqCst);
                    }
                    seen.count.fetch_add(1, Ordering::SeqCst);
                }
            })
            .context("starting the signal thread")?;
        Ok(stop)
    }

    /// Stop signals received so far.
    pub fn count(&self) -> usize {
        self.count.load(Ordering::SeqCst)
    }

    /// Ctrl-C presses (SIGINT) received so far.
    pub fn interrupts(&self) -> usize {
        self.interrupts.load(Ordering::SeqCst)
    }

    /// Why the last signal asked to stop, in words (`None` before any).
    pub fn reason(&self) -> Option<&'static str> {
        match self.last.load(Ordering::SeqCst) {
            0 => None,
            SIGINT => Some("interrupted (Ctrl-C)"),
            SIGTERM => Some("terminated (SIGTERM)"),
            SIGHUP => Some("hung up (SIGHUP: the terminal or session closed)"),
            _ => Some("stopped by a signal"),
        }
    }
}

/// A run that stopped safely before its planned end (a signal, a servo fault): its report is
/// printed, and the process exits with [`STOPPED_EARLY_EXIT_CODE`].
#[derive(Debug, thiserror::Error)]
#[error("stopped before the planned end: {reason}")]
pub struct StoppedEarly {
    /// Why.
    pub reason: String,
}

/// The exit status of a run that stopped safely before its planned end.
pub const STOPPED_EARLY_EXIT_CODE: u8 = 3;

/// An observer (a recorder, a live server) that also ends the trial on a stop signal, so that
/// its outputs are closed cleanly (the MCAP file complete, the server stopped) rather than
/// cut off when the process is killed.
pub struct StopOnSignal<'a, O: ?Sized> {
    /// The observer shown everything.
    pub inner: &'a mut O,
    /// The signals that end the trial.
    pub signals: StopSignals,
}

impl<O: TrialObserver + ?Sized> TrialObserver for StopOnSignal<'_, O> {
    fn tick(&mut self, now_s: f64, goals: &JointGoals, telemetry: &Telemetry) {
        self.inner.tick(now_s, goals, telemetry);
    }
    fn gait_phase(&mut self, now_s: f64, cpg: &TripodCpg) {
        self.inner.gait_phase(now_s, cpg);
    }
    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        self.inner.cycle(record, stage);
    }
    fn stop_requested(&mut self) -> Option<String> {
        if self.signals.count() > 0 {
            return self.signals.reason().map(str::to_string);
        }
        self.inner.stop_requested()
    }
    fn gait_requested(&mut self) -> Option<terrastride_gait::cpg::GaitParams> {
        self.inner.gait_requested()
    }
}

impl<O: SweepObserver + ?Sized> SweepObserver for StopOnSignal<'_, O> {
    fn begin_trial(&mut self, trial: &TrialStart) {
        self.inner.begin_trial(trial);
    }
    fn end_trial(&mut self, trial: &SweepTrial) {
        self.inner.end_trial(trial);
    }
}

/// The error of a trial that a stop signal ended, as the command line reports it (its outputs
/// closed, exit status [`STOPPED_EARLY_EXIT_CODE`]); other errors pass through.
pub fn stopped_early(e: terrastride_lab::LabError) -> anyhow::Error {
    match e {
        terrastride_lab::LabError::Stopped { reason } => StoppedEarly { reason }.into(),
        other => other.into(),
    }
}
