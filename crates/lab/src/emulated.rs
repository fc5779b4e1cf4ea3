//! The simulator behind an emulated Dynamixel bus: [`SimServoBackend`] answers the
//! `terrastride-dxl` emulator's questions about its 18 AX-12A servos from the [`Hexapod`]'s
//! physics, so that a host talking Protocol 1.0 to a pseudo-terminal drives the simulated
//! robot and reads the loads of its legs. It is the one place the simulator and the servo bus
//! meet, so it lives above both.
//!
//! # Clock
//! The emulator asks with `t_s`, seconds of wall clock since it started. Simulated time is
//! that clock: before answering, the backend steps the physics (at [`SimConfig::dt_s`]) until
//! it reaches `t_s` to within half a step, however far that is, so a slow machine answers
//! late rather than wrongly. How far the physics trailed the clock at worst, how long stepping
//! took and the resulting real-time factor are kept in the [`SimSnapshot`].
//!
//! The emulator only asks when the host writes goals or reads present registers, so an idle
//! bus would freeze the robot and the next read would first have to simulate the whole idle
//! time. [`SimServoBackend::paced`] adds a thread that keeps the physics up with the wall
//! clock in the background (in 5 ms slices, so the bus waits at most one slice for it).
//!
//! # The servos
//! The robot description's [`ServoMap`] names each joint's servo (the Trossen PhantomX
//! numbering: LF coxa, femur, tibia are IDs 1, 3, 5) and its mounting direction. A Goal
//! Position register value `u` sets the joint's goal to the angle `offset + direction · (u −
//! 512) · rad_per_unit` with the robot's own `rad_per_unit` (the simulator's), so bus and
//! simulator agree to the unit. A servo reports, in its own sense of rotation:
//!
//! * Present Position: the true joint angle in register units (unrounded; the emulator
//!   rounds), as radians from the clockwise end of the range in the `terrastride-dxl`
//!   convention (units × [`ax12::POSITION_UNIT_RAD`]);
//! * Present Speed: the joint speed, rad/s;
//! * Present Load: the output torque `τ_stall·d − b·ω` of the simulator's servo model, N·m
//!   (0 with the torque off);
//! * Present Voltage: the robot's supply voltage; Present Temperature: 35 °C.
//!
//! Torque Enable 0 or Torque Limit 0 leaves the joint limp ([`Hexapod::set_joint_drive`]: no
//! drive, no back-EMF braking; bearing damping, gear friction and rotor inertia remain); a
//! Torque Limit below 1023 clamps the PWM duty to limit / 1023.
//!
//! # Not modelled
//! * Moving Speed and the Compliance Margin and Slope registers: the simulator's servo keeps
//!   the description's margin, slope and punch and moves as fast as its drive allows.
//! * The overload flag: `overloaded` is always false (a servo held at its torque limit by an
//!   obstacle keeps pushing; the emulator's injected overload fault still works).
//! * Heating: the temperature stays at 35 °C.
//!
//! # Before the first command
//! Until the bus writes anything to a servo, its joint holds the simulator's neutral stance
//! with full torque, as if the robot had been set up already; the robot stands. The
//! emulator's control tables, however, start as a factory AX-12A's (Goal Position 512, Torque
//! Enable 0), and the first write to any of a servo's goal registers hands the backend the
//! whole table: enabling torque alone sends the joint to the register centre (the joint angle
//! of its horn offset: coxa 0°, femur −14°, knee +48° on the PhantomX), and
//! writing goals with Torque Enable still 0 leaves it limp. A host should write the goal
//! positions it wants and enable torque, as it would on a robot.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;
use terrastride_dxl::ax12;
use terrastride_dxl::emulator::{ServoBackend, ServoCommand, ServoState};
use terrastride_gait::plant::{Plant, Telemetry};
use terrastride_gait::robot::{ServoChannel, ServoMap};

use terrastride_sim::hexapod::Hexapod;
#[cfg(doc)]
use terrastride_sim::hexapod::SimConfig;

/// Present Temperature every servo reports, °C.
pub const TEMPERATURE_C: f64 = 35.0;

/// Longest stretch of simulated time the background pacer steps while holding the physics,
/// s: a bus request waits at most this long (divided by the real-time factor) for it.
pub const PACE_SLICE_S: f64 = 0.005;

/// Ground truth of the robot behind the bus, and how the physics keeps up with the clock.
///
/// Published after every advance of the physics; read it with [`SimBusHandle::snapshot`].
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SimSnapshot {
    /// Simulated time, s (the emulator's clock, to within half a physics step).
    pub sim_time_s: f64,
    /// Body origin in the world frame, m.
    pub body_position_in_world_m: [f64; 3],
    /// Body heading (yaw about world z), rad.
    pub body_yaw_rad: f64,
    /// Heading change since the backend was made, rad, in (−π, π].
    pub heading_change_rad: f64,
    /// Body displacement along world x since the backend was made, m (forward at start).
    pub distance_x_m: f64,
    /// Smallest body "up" z-component since the backend was made (1 upright, < 0 upside
    /// down).
    pub min_up_z: f64,
    /// Mean bus current since the backend was made, A (the instantaneous current before the
    /// first step).
    pub mean_bus_current_a: f64,
    /// Physics steps taken since the backend was made.
    pub steps: u64,
    /// Wall-clock time spent stepping the physics, s.
    pub stepping_wall_s: f64,
    /// Simulated time stepped per second of stepping, the physics' real-time factor (0
    /// before the first step). Above 1 the physics keeps up with the bus.
    pub real_time_factor: f64,
    /// Largest lag of the physics behind the clock found before stepping, s: behind the
    /// emulator's `t_s` on a bus request, or behind the wall clock in the pacer.
    pub worst_lag_s: f64,
    /// Commands (goal or torque writes) the backend was given.
    pub commands: u64,
    /// State requests (reads of present registers) the backend answered.
    pub state_reads: u64,
    /// Why the physics stopped, if it did (a diverged integration); the servos then keep
    /// reporting their last state.
    pub error: Option<String>,
}

struct Core {
    hexapod: Hexapod,
    map: ServoMap,
    /// Joint index of each Dynamixel ID.
    joint_of_id: Vec<Option<usize>>,
    scratch: Telemetry,
    start_x_m: f64,
    start_yaw_rad: f64,
    supply_v: f64,
    stepping: Duration,
    stepped_s: f64,
    worst_lag_s: f64,
    commands: u64,
    state_reads: u64,
    error: Option<String>,
    /// The emulator's latest `t_s` and when it came (the pacer's clock).
    last_request: Option<(f64, Instant)>,
}

impl Core {
    fn half_step(&self) -> f64 {
        0.5 * self.hexapod.config().dt_s
    }

    /// Steps the physics to `t_s` (to within half a step), recording the lag found.
    fn advance_to(&mut self, t_s: f64) {
        if self.error.is_some() || !t_s.is_finite() {
            return;
        }
        let lag = t_s - self.hexapod.time_s();
        if lag <= self.half_step() {
            return;
        }
        self.worst_lag_s = self.worst_lag_s.max(lag);
        let started = Instant::now();
        let before = self.hexapod.time_s();
        let result = self.hexapod.receive(t_s, &mut self.scratch);
        self.scratch.clear();
        self.stepping += started.elapsed();
        self.stepped_s += self.hexapod.time_s() - before;
        if let Err(e) = result {
            self.error = Some(e.to_string());
        }
    }

    fn joint(&self, id: u8) -> Option<(usize, ServoChannel)> {
        let k = (*self.joint_of_id.get(usize::from(id))?)?;
        Some((k, *self.map.channels().get(k)?))
    }

    fn command(&mut self, id: u8, command: &ServoCommand) {
        self.commands += 1;
        let Some((k, ch)) = self.joint(id) else {
            return;
        };
        let angle = self.map.units_to_angle(&ch, f64::from(command.goal.raw()));
        let units = self.hexapod.servo_model().angle_to_units(angle);
        let enabled = command.torque_enabled && command.torque_limit.raw() > 0;
        // `k` comes from the robot's own map, so both calls find the joint.
        let _ = self.hexapod.set_joint_goal_units(k, units);
        let _ = self
            .hexapod
            .set_joint_drive(k, enabled, command.torque_limit.fraction());
    }

    fn state(&mut self, id: u8) -> ServoState {
        self.state_reads += 1;
        let reading = self.joint(id).and_then(|(k, ch)| {
            let j = self.hexapod.joint_state(k)?;
            let sense = f64::from(ch.direction);
            let units = self.map.angle_to_fractional_units(&ch, j.angle_rad);
            Some((units, sense * j.speed_rad_s, sense * j.torque_nm))
        });
        // An ID the robot has no joint for sits at the centre, idle.
        let (units, speed_rad_s, load_nm) =
            reading.unwrap_or((f64::from(ax12::POSITION_CENTER), 0.0, 0.0));
        ServoState {
            position_rad: units * ax12::POSITION_UNIT_RAD,
            speed_rad_s,
            load_nm,
            voltage_v: self.supply_v,
            temperature_c: TEMPERATURE_C,
            overloaded: false,
        }
    }

    fn snapshot(&self) -> SimSnapshot {
        let h = &self.hexapod;
        let stats = h.stats();
        let p = h.body_position_in_world();
        let yaw = h.body_yaw();
        let mut heading_change_rad = (yaw - self.start_yaw_rad).rem_euclid(core::f64::consts::TAU);
        if heading_change_rad > core::f64::consts::PI {
            heading_change_rad -= core::f64::consts::TAU;
        }
        let wall = self.stepping.as_secs_f64();
        SimSnapshot {
            sim_time_s: h.time_s(),
            body_position_in_world_m: p,
            body_yaw_rad: yaw,
            heading_change_rad,
            distance_x_m: p[0] - self.start_x_m,
            min_up_z: stats.min_up_z,
            mean_bus_current_a: if stats.duration_s > 0.0 {
                stats.charge_as / stats.duration_s
            } else {
                h.bus_current_a()
            },
            steps: stats.steps,
            stepping_wall_s: wall,
            real_time_factor: if wall > 0.0 {
                self.stepped_s / wall
            } else {
                0.0
            },
            worst_lag_s: self.worst_lag_s,
            commands: self.commands,
            state_reads: self.state_reads,
            error: self.error.clone(),
        }
    }
}

struct Inner {
    core: Mutex<Core>,
    snapshot: Mutex<SimSnapshot>,
    stop: AtomicBool,
}

impl Inner {
    fn publish(&self, core: &Core) {
        *lock(&self.snapshot) = core.snapshot();
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A [`ServoBackend`] whose servos are the joints of a simulated [`Hexapod`]; hand it to
/// `terrastride_dxl::emulator::Emulator::spawn_pty`. See the [module docs](self) for what a
/// servo reports and what is not modelled.
pub struct SimServoBackend {
    inner: Arc<Inner>,
    pacer: Option<JoinHandle<()>>,
}

/// A cloneable view of a [`SimServoBackend`] that another thread keeps while the emulator
/// owns the backend: the ground truth of the robot the bus is driving.
#[derive(Clone)]
pub struct SimBusHandle {
    inner: Arc<Inner>,
}

impl SimBusHandle {
    /// The latest ground truth (never waits for the physics).
    pub fn snapshot(&self) -> SimSnapshot {
        lock(&self.inner.snapshot).clone()
    }

    /// Runs `f` on the simulated robot. The bus and the pacer wait meanwhile, so keep it
    /// short.
    pub fn with_hexapod<R>(&self, f: impl FnOnce(&Hexapod) -> R) -> R {
        f(&lock(&self.inner.core).hexapod)
    }
}

impl SimServoBackend {
    /// The servos of `hexapod`'s robot ([`RobotDescription::servo_map`]), standing in its
    /// current pose (for a new [`Hexapod`], the neutral stance at time 0). The run statistics
    /// (minimum up-z, mean current, steps) restart here, and distance and heading change are
    /// counted from here. The physics steps only when the bus asks, unless
    /// [`SimServoBackend::paced`].
    ///
    /// The emulator's clock starts at 0 when it starts, so `hexapod` should be at time 0 (a
    /// robot already at time `t` stands still until the clock passes `t`).
    ///
    /// It runs with [`UpsetLimits::OFF`](terrastride_sim::hexapod::UpsetLimits::OFF): a robot
    /// on a bus may be switched limp and fall, and the emulator goes on.
    ///
    /// [`RobotDescription::servo_map`]: terrastride_gait::robot::RobotDescription::servo_map
    pub fn new(mut hexapod: Hexapod) -> Self {
        hexapod.reset_stats();
        // A robot on a bus may be switched limp and fall: the emulator goes on simulating it
        // (with no collision shape on the body, a collapsed robot sinks through the floor),
        // and what it reports is the servos', not a gait's.
        hexapod.set_upset_limits(terrastride_sim::hexapod::UpsetLimits::OFF);
        let map = hexapod.robot().servo_map();
        let mut joint_of_id = vec![None; 256];
        for (k, ch) in map.channels().iter().enumerate() {
            joint_of_id[usize::from(ch.id)] = Some(k);
        }
        let core = Core {
            start_x_m: hexapod.body_position_in_world()[0],
            start_yaw_rad: hexapod.body_yaw(),
            supply_v: hexapod.robot().servo.supply_voltage,
            hexapod,
            map,
            joint_of_id,
            scratch: Telemetry::default(),
            stepping: Duration::ZERO,
            stepped_s: 0.0,
            worst_lag_s: 0.0,
            commands: 0,
            state_reads: 0,
            error: None,
            last_request: None,
        };
        let snapshot = core.snapshot();
        SimServoBackend {
            inner: Arc::new(Inner {
                core: Mutex::new(core),
                snapshot: Mutex::new(snapshot),
                stop: AtomicBool::new(false),
            }),
            pacer: None,
        }
    }

    /// Keeps the physics up with the wall clock from now on, in a background thread that
    /// stops with the backend (when the emulator is shut down or dropped): the robot stands
    /// (or falls) in real time whether or not the host polls, and a request after an idle
    /// spell does not have to simulate it first. Until the emulator's first request, the
    /// clock is taken to have started now, so hand the backend to the emulator at once (the
    /// physics is then at most a fraction of a millisecond ahead, and follows the emulator's
    /// clock from its first request on). If the machine is slower than real time, the
    /// physics falls behind and requests catch it up.
    ///
    /// # Errors
    /// The thread could not be started.
    pub fn paced(mut self) -> std::io::Result<Self> {
        if self.pacer.is_none() {
            let inner = self.inner.clone();
            let epoch = Instant::now();
            self.pacer = Some(
                std::thread::Builder::new()
                    .name("sim-bus-pacer".into())
                    .spawn(move || pace(&inner, epoch))?,
            );
        }
        Ok(self)
    }

    /// A handle on the ground truth, to keep when the backend goes to the emulator.
    pub fn handle(&self) -> SimBusHandle {
        SimBusHandle {
            inner: self.inner.clone(),
        }
    }

    /// The servo map (IDs, directions, register ↔ angle).
    pub fn map(&self) -> ServoMap {
        lock(&self.inner.core).map.clone()
    }

    /// Steps to `t_s`, runs `f`, publishes the snapshot.
    fn at<R>(&self, t_s: f64, f: impl FnOnce(&mut Core) -> R) -> R {
        let mut core = lock(&self.inner.core);
        core.last_request = Some((t_s, Instant::now()));
        core.advance_to(t_s);
        let r = f(&mut core);
        self.inner.publish(&core);
        r
    }
}

/// The pacer: steps the physics in slices of [`PACE_SLICE_S`] toward the emulator's clock
/// (its last `t_s` plus the wall time since), letting go of the physics between slices.
fn pace(inner: &Inner, epoch: Instant) {
    while !inner.stop.load(Ordering::Relaxed) {
        let stepped = {
            let mut core = lock(&inner.core);
            let clock = match core.last_request {
                Some((t_s, at)) => t_s + at.elapsed().as_secs_f64(),
                None => epoch.elapsed().as_secs_f64(),
            };
            let now = core.hexapod.time_s();
            if core.error.is_none() && clock > now + core.half_step() {
                core.advance_to(clock.min(now + PACE_SLICE_S));
                // Record the lag to the clock, not to the slice's end.
                core.worst_lag_s = core.worst_lag_s.max(clock - now);
                inner.publish(&core);
                true
            } else {
                false
            }
        };
        // A short sleep after a slice lets a waiting bus request take the physics.
        std::thread::sleep(if stepped {
            Duration::from_micros(100)
        } else {
            Duration::from_millis(1)
        });
    }
}

impl ServoBackend for SimServoBackend {
    /// Steps to `t_s` with the goals in force, then sets servo `id`'s joint goal and drive.
    /// IDs the robot has no joint for are ignored.
    fn command(&mut self, id: u8, command: &ServoCommand, t_s: f64) {
        self.at(t_s, |core| core.command(id, command));
    }

    /// Steps to `t_s` and reports servo `id`'s joint in the servo's own sense.
    fn state(&mut self, id: u8, t_s: f64) -> ServoState {
        self.at(t_s, |core| core.state(id))
    }
}

impl Drop for SimServoBackend {
    fn drop(&mut self) {
        self.inner.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.pacer.take() {
            let _ = t.join();
        }
    }
}
