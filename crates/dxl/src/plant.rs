//! The real robot as a [`Plant`]: goals out by SYNC WRITE, telemetry in by round-robin READs.
//!
//! [`DxlPlant`] is what `terrastride run` drives instead of the simulator; the control loop,
//! the characteristics and the Dual EKF are the same code (`terrastride_gait::plant::drive`).
//!
//! # Each control tick
//!
//! 1. [`Plant::send_goals`]: one SYNC WRITE of Goal Position (register 30) to every servo of
//!    the [`ServoMap`], `8 + 3n` bytes (62 bytes, 0.62 ms at 1 Mbit/s, for 18 servos), no
//!    replies. The first call also switches every servo's torque on (a second SYNC WRITE, of
//!    Torque Enable), so torque comes on only once a goal is in place: the caller starts from
//!    the pose it read.
//! 2. [`Plant::receive`] until the tick's end: READ the 8-byte telemetry block (Present
//!    Position … Present Temperature) of one servo after another, round robin — the AX-12A has
//!    no SYNC READ — for as long as the tick has time left (a READ takes the instruction's and
//!    the reply's wire time plus the servos' return delay: 0.72 ms at 1 Mbit/s with the
//!    factory 500 µs delay). Each reply becomes a [`ServoSample`] stamped with its arrival on
//!    the plant clock, its load and position converted to the joint's sense by the
//!    [`ServoMap`]. A READ is tried once ([`DxlPlantConfig::retries`]): a lost sample costs a
//!    sample, never the phase (each sample's phase comes from its own timestamp), and retrying
//!    would starve the other servos.
//!
//! Two clocks, both seconds since [`DxlPlant::new`]: samples are stamped with the host's
//! monotonic clock at their arrival, and the plant clock ([`Plant::time_s`]) is the end of the
//! last `receive`, the tick the loop asked for, as a simulator's clock is. `receive` returns
//! when the host clock reaches `until_s` (it sleeps out a remainder too short for one more
//! READ), or at once if the loop is already late. So the loop's tick times are exact
//! multiples of its period whatever the host's scheduling, and a log replayed through the
//! same loop ticks at the same times: replay gives the same estimates as the live run.
//!
//! # Faults
//!
//! Timeouts and corrupted replies are counted per servo and the loop goes on. What calls for
//! a safe stop is recorded in [`PlantHealth::stop_reason`] (shared through
//! [`DxlPlant::health`], so a controller can watch it while the loop owns the plant):
//!
//! - a reply with an error flag in [`DxlPlantConfig::stop_on`] (overload, overheating, input
//!   voltage by default): the servo has shut its torque off or is about to;
//! - a servo silent (no valid reply) for longer than [`DxlPlantConfig::max_silence`].
//!
//! The plant never stops by itself; the caller holds the stance and calls
//! [`DxlPlant::torque_off`] (what `terrastride run` does). Should the plant be dropped with
//! the torque on (an early return, a panic unwinding), its `Drop` switches the torque off.
//!
//! A READ started near the end of a tick to a servo that does not answer waits out the bus's
//! timeout margin (10 ms by default), so the tick overruns; such ticks are counted in
//! [`PlantHealth::late_ticks`], and the next `receive` returns at once to catch up.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use terrastride_core::telemetry::{JointRole, ServoSample};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry};
use terrastride_gait::robot::ServoMap;
use thiserror::Error;

use crate::ax12;
use crate::bus::{Bus, BusConfig, BusError, Transport};
use crate::protocol::{StatusError, SyncWrite};

/// How the plant runs the bus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DxlPlantConfig {
    /// Attempts per telemetry READ beyond the first (default 0).
    pub retries: u8,
    /// A servo without a valid reply for this long asks for a safe stop (default 3 s).
    pub max_silence: Duration,
    /// Error flags that ask for a safe stop (default overload, overheating, input voltage).
    pub stop_on: StatusError,
}

impl Default for DxlPlantConfig {
    fn default() -> Self {
        DxlPlantConfig {
            retries: 0,
            max_silence: Duration::from_secs(3),
            stop_on: StatusError::OVERLOAD | StatusError::OVERHEATING | StatusError::INPUT_VOLTAGE,
        }
    }
}

/// The plant's failures (the bus's own, and goals of the wrong shape).
#[derive(Debug, Error)]
pub enum DxlPlantError {
    /// The bus failed in a way the loop cannot go on from (the port is gone).
    #[error(transparent)]
    Bus(#[from] BusError),
    /// Goals for another number of legs than the servo map has.
    #[error("goals for {got} legs, the robot has {expected}")]
    GoalShape {
        /// Legs in the goals.
        got: usize,
        /// Legs in the map.
        expected: usize,
    },
}

/// One servo's health as the plant saw it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ChannelHealth {
    /// Dynamixel ID.
    pub id: u8,
    /// Samples delivered to the controller.
    pub samples: u64,
    /// READs that got no reply.
    pub timeouts: u64,
    /// READs whose replies were all corrupted.
    pub corrupted: u64,
    /// Replies that carried an error flag.
    pub flagged: u64,
    /// Flags seen, OR-ed.
    pub flags_seen: u8,
    /// Longest time without a valid reply, s.
    pub longest_silence_s: f64,
    /// Plant time of the last sample, s.
    pub last_sample_s: Option<f64>,
}

/// What the plant has seen of the servos, shared with whoever watches it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlantHealth {
    /// Per servo, in joint order.
    pub channels: Vec<ChannelHealth>,
    /// Why the plant asks for a safe stop (the first reason), with the plant time.
    pub stop_reason: Option<(f64, String)>,
    /// Control ticks whose goals went out.
    pub goal_writes: u64,
    /// `receive` calls that returned more than 2 ms after the tick's end (host clock).
    pub late_ticks: u64,
    /// The largest such overrun, s.
    pub worst_overrun_s: f64,
}

/// What [`DxlPlant::torque_off`] could confirm, by reading Torque Enable back.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TorqueOffReport {
    /// Servos that read back torque off.
    pub off: Vec<u8>,
    /// Servos that read back torque still on.
    pub still_on: Vec<u8>,
    /// Servos that did not answer the read-back.
    pub unconfirmed: Vec<u8>,
}

impl TorqueOffReport {
    /// Every servo confirmed off.
    pub fn all_off(&self) -> bool {
        self.still_on.is_empty() && self.unconfirmed.is_empty()
    }
}

/// A PhantomX (or any robot of a [`ServoMap`]) on a Dynamixel bus.
pub struct DxlPlant<T: Transport> {
    bus: Bus<T>,
    map: ServoMap,
    config: DxlPlantConfig,
    start: Instant,
    /// End of the last `receive`, s.
    clock_s: f64,
    next: usize,
    torque_on: bool,
    /// Plant time from which each channel's current silence is counted.
    silent_since: Vec<f64>,
    /// Per channel: after a timeout, not polled again before this host time, s, and the
    /// pause that set it (doubling while the servo stays silent).
    backoff: Vec<(f64, f64)>,
    /// The time a successful READ takes on this transport, s: a running mean of the measured
    /// round trips, at least the wire's.
    read_s: f64,
    health: Arc<Mutex<PlantHealth>>,
}

/// The first pause before a silent servo is polled again, s (two control ticks).
const FIRST_BACKOFF_S: f64 = 0.02;
/// The longest pause, s: a silent servo is still asked four times a second, so its silence
/// is measured to a quarter second against `max_silence`.
const MAX_BACKOFF_S: f64 = 0.25;

impl<T: Transport> DxlPlant<T> {
    /// A plant on `bus` for the servos of `map`; its clock starts now. Nothing is sent.
    pub fn new(mut bus: Bus<T>, map: ServoMap, config: DxlPlantConfig) -> Self {
        let mut bus_config: BusConfig = *bus.config();
        bus_config.retries = config.retries;
        bus.set_config(bus_config);
        let channels = map
            .channels()
            .iter()
            .map(|c| ChannelHealth {
                id: c.id,
                ..ChannelHealth::default()
            })
            .collect();
        let n = map.channels().len();
        DxlPlant {
            bus,
            map,
            config,
            start: Instant::now(),
            clock_s: 0.0,
            next: 0,
            backoff: vec![(0.0, 0.0); n],
            read_s: 0.0,
            torque_on: false,
            silent_since: vec![0.0; n],
            health: Arc::new(Mutex::new(PlantHealth {
                channels,
                ..PlantHealth::default()
            })),
        }
    }

    /// The shared health record (poll it from the loop's callbacks).
    pub fn health(&self) -> Arc<Mutex<PlantHealth>> {
        Arc::clone(&self.health)
    }

    /// The bus, for its statistics.
    pub fn bus(&self) -> &Bus<T> {
        &self.bus
    }

    /// Switch every servo's torque off: the robot goes limp. A SYNC WRITE of Torque
    /// Enable = 0, sent three times (it has no reply, and a corrupted packet would leave a
    /// servo on), then Torque Enable read back from every servo (three tries each). The next
    /// [`Plant::send_goals`] switches the torque on again.
    ///
    /// # Errors
    /// I/O errors of the bus.
    pub fn torque_off(&mut self) -> Result<TorqueOffReport, DxlPlantError> {
        for _ in 0..3 {
            self.write_torque(false)?;
        }
        self.torque_on = false;
        let mut config = *self.bus.config();
        let saved = config.retries;
        config.retries = 2;
        self.bus.set_config(config);
        let mut report = TorqueOffReport::default();
        let ids: Vec<u8> = self.map.channels().iter().map(|c| c.id).collect();
        for id in ids {
            match self.bus.read_u8(id, ax12::TORQUE_ENABLE.address) {
                Ok(0) => report.off.push(id),
                Ok(_) => report.still_on.push(id),
                Err(_) => report.unconfirmed.push(id),
            }
        }
        config.retries = saved;
        self.bus.set_config(config);
        Ok(report)
    }

    fn write_torque(&mut self, on: bool) -> Result<(), DxlPlantError> {
        let mut body = SyncWrite::new(ax12::TORQUE_ENABLE.address, 1).map_err(BusError::from)?;
        for c in self.map.channels() {
            body.push(c.id, &[u8::from(on)]).map_err(BusError::from)?;
        }
        self.bus.sync_write(&body)?;
        Ok(())
    }

    /// The host clock, s since [`DxlPlant::new`].
    fn host_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, PlantHealth> {
        self.health.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn request_stop(&self, now_s: f64, why: String) {
        let mut h = self.lock();
        if h.stop_reason.is_none() {
            h.stop_reason = Some((now_s, why));
        }
    }

    /// Time one telemetry READ takes on the wire, with the return delay: the least time worth
    /// starting one in.
    fn read_time(&self) -> Duration {
        let c = self.bus.config();
        c.wire_time(8)
            .saturating_add(c.return_delay)
            .saturating_add(c.wire_time(6 + usize::from(ax12::TELEMETRY_LEN)))
    }

    fn poll_one(&mut self, k: usize, telemetry: &mut Telemetry) -> Result<(), DxlPlantError> {
        let channel = self.map.channels()[k];
        let asked = self.host_s();
        let result = self.bus.read_telemetry(channel.id);
        let now = self.host_s();
        // No back-off before the first goals: the start pose is read then, and every servo
        // must get its tries in the half second that read has.
        if self.torque_on && matches!(result, Err(BusError::Timeout { .. })) {
            let pause = (2.0 * self.backoff[k].1).clamp(FIRST_BACKOFF_S, MAX_BACKOFF_S);
            self.backoff[k] = (now + pause, pause);
        } else {
            self.backoff[k] = (0.0, 0.0);
        }
        match result {
            Ok(r) => {
                // A running mean over about 16 reads of what one takes here.
                let took = now - asked;
                self.read_s = if self.read_s == 0.0 {
                    took
                } else {
                    self.read_s + (took - self.read_s) / 16.0
                };
                let t = r
                    .received_at
                    .saturating_duration_since(self.start)
                    .as_secs_f64();
                telemetry.servo.push(ServoSample {
                    time_s: t,
                    leg: u8::try_from(channel.leg).unwrap_or(u8::MAX),
                    joint: JointRole::ALL[channel.joint],
                    load_nm: self
                        .map
                        .to_joint_sense(&channel, r.telemetry.load.newton_metres()),
                    position_rad: self
                        .map
                        .units_to_angle(&channel, f64::from(r.telemetry.position.raw())),
                });
                let silence = t - self.silent_since[k];
                self.silent_since[k] = t;
                let stop = r.error.intersects(self.config.stop_on);
                {
                    let mut h = self.lock();
                    let c = &mut h.channels[k];
                    c.samples += 1;
                    c.last_sample_s = Some(t);
                    c.longest_silence_s = c.longest_silence_s.max(silence);
                    if !r.error.is_empty() {
                        c.flagged += 1;
                        c.flags_seen |= r.error.bits();
                    }
                }
                if stop {
                    self.request_stop(
                        now,
                        format!(
                            "servo {} (leg {}, {}) reported {}",
                            channel.id,
                            channel.leg,
                            JointRole::ALL[channel.joint].name(),
                            r.error
                        ),
                    );
                }
            }
            Err(BusError::Timeout { .. }) => self.lock().channels[k].timeouts += 1,
            Err(BusError::Corrupted { .. } | BusError::UnexpectedLength { .. }) => {
                self.lock().channels[k].corrupted += 1
            }
            Err(BusError::Conversion { .. }) => self.lock().channels[k].corrupted += 1,
            Err(e) => return Err(e.into()),
        }
        Ok(())
    }

    /// Ask for a stop if any servo has been silent (no valid reply) longer than
    /// `max_silence` at host time `now_s`. Checked for every servo on every `receive`, so a
    /// servo that is not being polled at all is caught too.
    fn check_silence(&mut self, now_s: f64) {
        let limit = self.config.max_silence.as_secs_f64();
        for k in 0..self.map.channels().len() {
            let silence = now_s - self.silent_since[k];
            if silence <= limit {
                continue;
            }
            let channel = self.map.channels()[k];
            {
                let mut h = self.lock();
                let c = &mut h.channels[k];
                c.longest_silence_s = c.longest_silence_s.max(silence);
            }
            self.request_stop(
                now_s,
                format!(
                    "servo {} (leg {}, {}) silent for {silence:.1} s",
                    channel.id,
                    channel.leg,
                    JointRole::ALL[channel.joint].name()
                ),
            );
        }
    }
}

impl<T: Transport> Plant for DxlPlant<T> {
    type Error = DxlPlantError;

    fn time_s(&self) -> f64 {
        self.clock_s
    }

    fn send_goals(&mut self, goals: &JointGoals) -> Result<(), DxlPlantError> {
        let legs = self.map.channels().len() / 3;
        if goals.positions_rad.len() != legs {
            return Err(DxlPlantError::GoalShape {
                got: goals.positions_rad.len(),
                expected: legs,
            });
        }
        let mut body = SyncWrite::new(ax12::GOAL_POSITION.address, 2).map_err(BusError::from)?;
        for c in self.map.channels() {
            let angle = goals.positions_rad[c.leg][c.joint];
            let units = self
                .map
                .angle_to_units(c, angle)
                .min(ax12::RAW_MAX)
                .to_le_bytes();
            body.push(c.id, &units).map_err(BusError::from)?;
        }
        self.bus.sync_write(&body)?;
        if !self.torque_on {
            self.write_torque(true)?;
            self.torque_on = true;
        }
        self.lock().goal_writes += 1;
        Ok(())
    }

    /// Poll the servos round robin until plant time `until_s`. The first READ of a call needs
    /// only the wire time to fit before `until_s` (so polling never stops, however slow the
    /// adapter); each further one needs the measured time of one ([`DxlPlant`]'s running
    /// mean). A servo that timed out while walking is left out for a pause that doubles while
    /// it stays silent (20 ms to 250 ms): each timeout costs the tick a full reply window, so
    /// polling a silent servo every round would overrun tick after tick. Every servo's silence
    /// is checked against `max_silence` before returning.
    fn receive(&mut self, until_s: f64, telemetry: &mut Telemetry) -> Result<(), DxlPlantError> {
        let n = self.map.channels().len();
        let wire_s = self.read_time().as_secs_f64();
        if !until_s.is_finite() {
            return Ok(());
        }
        self.clock_s = self.clock_s.max(until_s);
        let mut polled = false;
        loop {
            let now = self.host_s();
            let remaining = until_s - now;
            if remaining <= 0.0 {
                if remaining < -0.002 {
                    let mut h = self.lock();
                    h.late_ticks += 1;
                    h.worst_overrun_s = h.worst_overrun_s.max(-remaining);
                }
                self.check_silence(now);
                return Ok(());
            }
            let needed_s = if polled {
                self.read_s.max(wire_s)
            } else {
                wire_s
            };
            let due = (0..n)
                .map(|i| (self.next + i) % n)
                .find(|&k| self.backoff[k].0 <= now);
            let Some(k) = due.filter(|_| remaining >= needed_s) else {
                std::thread::sleep(Duration::from_secs_f64(remaining.min(0.005)));
                continue;
            };
            self.next = (k + 1) % n;
            self.poll_one(k, telemetry)?;
            polled = true;
        }
    }
}

impl<T: Transport> Drop for DxlPlant<T> {
    fn drop(&mut self) {
        if self.torque_on {
            // Best effort: a plant dropped with the torque on (an error path, a panic) goes
            // limp rather than holding its last goal with nobody watching.
            let mut body = match SyncWrite::new(ax12::TORQUE_ENABLE.address, 1) {
                Ok(b) => b,
                Err(_) => return,
            };
            for c in self.map.channels() {
                if body.push(c.id, &[0]).is_err() {
                    return;
                }
            }
            let _ = self.bus.sync_write(&body);
        }
    }
}
