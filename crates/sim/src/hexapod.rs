//! The simulated hexapod: rapier multibody, our servos, our contact, telemetry, ground truth.
//!
//! # Mechanics
//! The body and the 18 leg links are rapier rigid bodies without colliders; mass properties
//! are set directly from the robot description (body: uniform box; coxa and femur: rods along
//! the link; tibia: rod plus the foot sphere at its end). They form one reduced-coordinate
//! multibody (6 free-floating DoF + 18 revolute joints; [`JointModel`] has experimental
//! alternatives). Per joint DoF the multibody carries
//! the servo's reflected rotor inertia (armature), its back-EMF slope plus bearing damping
//! (implicit viscous damping) and gear friction (implicit Coulomb joint friction); the
//! remaining servo torque `τ_stall · duty` and the contact forces are applied explicitly as
//! external torques and forces each step. Gravity is −9.81 m/s² along world z. A joint's
//! drive can be capped or cut, as a bus's Torque Limit and Torque Enable do
//! ([`Hexapod::set_joint_drive`]); its goal can be set as a register value
//! ([`Hexapod::set_joint_goal_units`]).
//!
//! # Frames
//! World: x forward at start, y left, z up; the ground's undisturbed datum is z = 0. Body:
//! as in the robot description. Each link's rigid-body frame is aligned with the body frame
//! when all joint angles are zero, so a joint's axis has the same coordinates in its parent's
//! and child's frames; link geometry is rotated by the leg's mount yaw inside those frames.
//!
//! # Telemetry
//! See [`TelemetryConfig`]: each servo is polled round-robin at `rate_hz` (jittered), status
//! packets arrive after `latency_s`, a fraction is dropped at random, and none arrive during
//! periodic gaps (the paper's microcontroller sending commands). Positions are quantised to
//! the servo's 1024 units and loads to the AX-12A Present Load register (10 bits + direction),
//! filled with the output torque (or the PWM drive, [`LoadReading`]) as a fraction of stall.
//! Ground truth (pose, velocity, per-foot slip and sinkage, bus current) is sampled at
//! `ground_truth_period_s`; the bus current also at `current_period_s` as an averaging
//! current sensor would: each reading is the mean current since the previous one (1 mA
//! resolution). The instantaneous current of the servo model chatters from step to step (the
//! P controller's duty flips around the compliance margin), so point samples at 100 Hz alias:
//! their mean jumped between 1.7 A and 3.0 A on the same steady walk as the sampling instant
//! drifted by one physics step.

use terrastride_core::telemetry::{JointRole, ServoSample};
use terrastride_gait::plant::{
    CurrentSample, FootTruth, GroundTruthSample, JointGoals, Plant, Telemetry,
};
use terrastride_gait::robot::RobotDescription;

use crate::contact::{FootContact, Ground};
pub use crate::engine::JointModel;
use crate::engine::{self, Dynamics, Engine, JointDissipation, Stance, StepConfig};
use crate::error::{SimError, UnstableContact};
use crate::rng::Rng;
use crate::servo::ServoModel;
use crate::terrain::Terrain;

/// Servo telemetry as the bus delivers it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetryConfig {
    /// Polling rate per servo, Hz (the paper's bus: 20–30 Hz).
    pub rate_hz: f64,
    /// Probability that a status packet is lost.
    pub drop_probability: f64,
    /// Period of the gaps during which no packet arrives, s (0: no gaps).
    pub gap_period_s: f64,
    /// Duration of each gap, s.
    pub gap_duration_s: f64,
    /// Standard deviation of the poll-time jitter, s.
    pub jitter_s: f64,
    /// Delay from sampling to arrival, s (return delay + transfer).
    pub latency_s: f64,
}

impl TelemetryConfig {
    /// The paper's bus: 25 Hz, 10 % drops, a 100 ms gap every 2 s, 2 ms jitter, 1.5 ms latency.
    pub fn paper() -> Self {
        TelemetryConfig {
            rate_hz: 25.0,
            drop_probability: 0.10,
            gap_period_s: 2.0,
            gap_duration_s: 0.1,
            jitter_s: 0.002,
            latency_s: 0.0015,
        }
    }

    /// Lossless telemetry at `rate_hz` (no drops, gaps or jitter).
    pub fn lossless(rate_hz: f64) -> Self {
        TelemetryConfig {
            rate_hz,
            drop_probability: 0.0,
            gap_period_s: 0.0,
            gap_duration_s: 0.0,
            jitter_s: 0.0,
            latency_s: 0.0,
        }
    }
}

/// What the simulated Present Load register reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoadReading {
    /// The output torque `τ_stall·d − b·ω` as a fraction of the stall torque: the load the
    /// joint actually carries, as the paper reads the register (default).
    Torque,
    /// The PWM drive `d` itself, which a real AX-12A's register follows more closely (a servo
    /// moving freely reads the drive it needs against its own back-EMF).
    Duty,
}

/// Electrical parameters beyond the servos'.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElectricalConfig {
    /// Current of the controller board and other electronics on the same supply, A.
    pub electronics_current_a: f64,
}

/// Simulation settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// Physics step, s (default 1 ms, the fastest step that passes the accuracy test).
    pub dt_s: f64,
    /// Rapier solver iterations per step (rapier's substeps: each one rebuilds the multibody
    /// mass matrices).
    pub solver_iterations: usize,
    /// Rapier's internal Gauss–Seidel iterations per solver iteration (cheap: the mass
    /// matrices are not rebuilt). Default 1.
    pub pgs_iterations: usize,
    /// Seed of every random element (terrain relief, telemetry drops and jitter).
    pub seed: u64,
    /// Servo telemetry.
    pub telemetry: TelemetryConfig,
    /// Electrical model.
    pub electrical: ElectricalConfig,
    /// Coulomb gear friction at each servo output, N·m.
    pub gear_friction_nm: f64,
    /// Ground-truth sampling period, s.
    pub ground_truth_period_s: f64,
    /// Bus-current sensor period, s.
    pub current_period_s: f64,
    /// Probability that a goal packet is lost on the way to the servos.
    pub goal_drop_probability: f64,
    /// What the Present Load reading reports.
    pub load_reading: LoadReading,
    /// The physics engine of the articulated body.
    pub engine: Engine,
    /// Joint representation on rapier (MuJoCo has one: a kinematic tree).
    pub joints: JointModel,
    /// When a walk stops being a walk: the plant stops with an error past these.
    pub upset: UpsetLimits,
}

/// The limits past which the plant refuses to go on: a robot that tipped over or left the
/// ground is not walking, and nothing measured from it is a gait's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpsetLimits {
    /// Largest tilt of the body from upright, degrees (`acos` of the body z axis's world z).
    pub max_tilt_deg: f64,
    /// Longest time with no foot on the ground, s.
    pub max_airborne_s: f64,
    /// Deepest the body's centre may go below the ground surface, m (the body has no
    /// collision shape: below the surface, the robot has collapsed through the floor).
    pub max_body_depth_m: f64,
}

impl Default for UpsetLimits {
    /// 60° (a walking hexapod stays within a few degrees), 0.5 s (half a 1 Hz cycle: a
    /// tripod always has three feet down) and the body's centre at the surface.
    fn default() -> Self {
        Self {
            max_tilt_deg: 60.0,
            max_airborne_s: 0.5,
            max_body_depth_m: 0.0,
        }
    }
}

impl UpsetLimits {
    /// No limits: the plant goes on whatever the robot does (the emulated servo bus, which
    /// stands in for a robot that may be switched limp and fall).
    pub const OFF: Self = Self {
        max_tilt_deg: 180.0,
        max_airborne_s: f64::INFINITY,
        max_body_depth_m: f64::INFINITY,
    };
}

/// The explicit integration bound the contact law's springs and dampers must keep, with a
/// factor of 2 to spare: `h²k/m + 2hc/m ≤ 2` for a spring `k` and damper `c` on a mass `m`
/// stepped with `h` (symplectic Euler is stable to 4). `m` is one leg's mass: with the servos
/// holding, the foot's contact moves the whole leg. Measured at 1 ms on the PhantomX
/// (0.185 kg a leg, bound 4 at k = 7.4·10⁵ N/m): concrete at 5·10⁵ N/m walks, at 10⁶ it flips.
pub const CONTACT_STABILITY_LIMIT: f64 = 2.0;

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            // 1 ms: within 5 % of the converged reference (0.125 ms) on distance, heading,
            // joint loads and bus current on concrete, grass and mulch; on carpet the femur and
            // tibia loads are 8 and 18 % off, and its sinkage 19 % low (BENCHMARKS.md,
            // "Simulator" and "A second engine").
            dt_s: 1e-3,
            solver_iterations: 1,
            pgs_iterations: 1,
            seed: 0,
            telemetry: TelemetryConfig::paper(),
            electrical: ElectricalConfig {
                electronics_current_a: 0.3,
            },
            gear_friction_nm: 0.02,
            ground_truth_period_s: 0.01,
            current_period_s: 0.01,
            goal_drop_probability: 0.0,
            load_reading: LoadReading::Torque,
            engine: Engine::Rapier,
            joints: JointModel::Multibody,
            upset: UpsetLimits::default(),
        }
    }
}

impl SimConfig {
    fn validate(&self) -> Result<(), SimError> {
        let bad = |field, value, reason| {
            Err(SimError::Config {
                field,
                value,
                reason,
            })
        };
        if !(self.dt_s.is_finite() && self.dt_s > 0.0 && self.dt_s <= 0.01) {
            return bad("dt_s", self.dt_s, "must be in (0, 0.01] s");
        }
        let u = &self.upset;
        if !(u.max_tilt_deg > 0.0 && u.max_tilt_deg <= 180.0) {
            return bad(
                "upset.max_tilt_deg",
                u.max_tilt_deg,
                "must be in (0, 180] degrees",
            );
        }
        if u.max_airborne_s.is_nan() || u.max_airborne_s <= 0.0 {
            return bad("upset.max_airborne_s", u.max_airborne_s, "must be > 0 s");
        }
        if u.max_body_depth_m.is_nan() || u.max_body_depth_m < 0.0 {
            return bad(
                "upset.max_body_depth_m",
                u.max_body_depth_m,
                "must be >= 0 m",
            );
        }
        if self.solver_iterations == 0 || self.solver_iterations > 100 {
            return bad(
                "solver_iterations",
                self.solver_iterations as f64,
                "must be in [1, 100]",
            );
        }
        if self.pgs_iterations == 0 || self.pgs_iterations > 100 {
            return bad(
                "pgs_iterations",
                self.pgs_iterations as f64,
                "must be in [1, 100]",
            );
        }
        let t = &self.telemetry;
        if !(t.rate_hz.is_finite() && t.rate_hz > 0.0 && t.rate_hz <= 2000.0) {
            return bad("telemetry.rate_hz", t.rate_hz, "must be in (0, 2000] Hz");
        }
        if !(0.0..=1.0).contains(&t.drop_probability) {
            return bad(
                "telemetry.drop_probability",
                t.drop_probability,
                "must be in [0, 1]",
            );
        }
        let non_negative = [t.gap_period_s, t.gap_duration_s, t.jitter_s, t.latency_s]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0);
        if !non_negative {
            return bad(
                "telemetry.gap_period_s",
                t.gap_period_s,
                "gap period, gap duration, jitter and latency must be >= 0 s",
            );
        }
        if !(self.ground_truth_period_s > 0.0 && self.current_period_s > 0.0) {
            return bad(
                "ground_truth_period_s",
                self.ground_truth_period_s,
                "sampling periods must be > 0 s",
            );
        }
        if !(self.gear_friction_nm >= 0.0 && self.gear_friction_nm.is_finite()) {
            return bad(
                "gear_friction_nm",
                self.gear_friction_nm,
                "must be >= 0 N·m",
            );
        }
        if !(0.0..=1.0).contains(&self.goal_drop_probability) {
            return bad(
                "goal_drop_probability",
                self.goal_drop_probability,
                "must be in [0, 1]",
            );
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug)]
struct Joint {
    goal_units: u16,
    duty: f64,
    angle: f64,
    omega: f64,
    /// Largest |duty| the drive may apply (1 unless a torque limit is set).
    max_duty: f64,
    /// No drive at all (torque off): no PWM, no back-EMF braking.
    limp: bool,
    /// Whether the engine holds this joint's damping and gear friction (else explicit).
    implicit_dissipation: bool,
}

/// One joint's servo as the simulator has it at the end of the last step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointState {
    /// Joint angle, rad (true, unquantised; 0 at the register centre).
    pub angle_rad: f64,
    /// Joint angular speed, rad/s.
    pub speed_rad_s: f64,
    /// PWM duty of the last step, −1…1.
    pub duty: f64,
    /// Output torque `τ_stall·d − b·ω`, N·m (0 for a limp joint: no drive, no back-EMF).
    pub torque_nm: f64,
    /// Goal register value, units.
    pub goal_units: u16,
    /// Largest |duty| the drive may apply, 0…1 (see [`Hexapod::set_joint_drive`]).
    pub max_duty: f64,
    /// Whether the joint has no drive at all (torque off).
    pub limp: bool,
}

#[derive(Clone, Copy, Debug)]
struct PendingSample {
    sample: ServoSample,
}

/// Telemetry counters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TelemetryCounters {
    /// Polls attempted.
    pub polled: u64,
    /// Packets delivered.
    pub delivered: u64,
    /// Lost at random.
    pub dropped: u64,
    /// Lost in a gap.
    pub in_gap: u64,
}

/// Running energy and motion statistics since the last [`Hexapod::reset_stats`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunStats {
    /// Simulated time covered, s.
    pub duration_s: f64,
    /// ∫ bus current dt, A·s.
    pub charge_as: f64,
    /// Smallest body "up" z-component seen (1 upright, < 0 upside down).
    pub min_up_z: f64,
    /// Lowest body height seen, m.
    pub min_body_z: f64,
    /// Σ over legs of ∫ |joint torque| dt, per joint role (coxa, femur, tibia), N·m·s.
    pub abs_torque_integral: [f64; 3],
    /// Physics steps taken.
    pub steps: u64,
}

/// The simulated PhantomX (or any description) on a terrain: a [`Plant`].
pub struct Hexapod {
    robot: RobotDescription,
    config: SimConfig,
    servo: ServoModel,
    joint_damping: f64,
    dynamics: Box<dyn Dynamics>,
    joints: Vec<Joint>,
    /// Each joint's (angle, speed) as the engine last read them.
    motion: Vec<(f64, f64)>,
    /// Joint damping without the motor's back-EMF (a limp joint's), N·m·s/rad.
    bearing_damping: f64,
    foot_radius: f64,
    ground: Ground,
    feet: Vec<FootContact>,
    foot_results: Vec<crate::contact::ContactResult>,
    /// When a foot last pressed on the ground, s (the start counts as one).
    last_foot_contact_s: f64,
    time_s: f64,
    step: u64,
    rng_telemetry: Rng,
    rng_goals: Rng,
    next_poll_s: Vec<f64>,
    pending: Vec<PendingSample>,
    counters: TelemetryCounters,
    next_gt_s: f64,
    next_current_s: f64,
    /// Charge and time since the last current reading, A·s and s.
    current_window: (f64, f64),
    /// Current readings emitted (their schedule is `k · current_period_s`, not a running sum).
    current_readings: u64,
    /// Ground-truth samples emitted.
    truth_samples: u64,
    bus_current_a: f64,
    stats: RunStats,
}

/// Refuse a terrain whose contact springs and dampers the step `dt_s` cannot integrate
/// stably on a leg of `leg_mass_kg` ([`CONTACT_STABILITY_LIMIT`]): the ground's normal
/// spring and damper, the friction's stick spring and damper, and a layer's viscous drag.
pub fn check_contact_stability(
    terrain: &Terrain,
    dt_s: f64,
    leg_mass_kg: f64,
) -> Result<(), SimError> {
    let (h, m) = (dt_s, leg_mass_kg);
    let spring = |k: f64| h * h * k / m;
    let damper = |c: f64| 2.0 * h * c / m;
    let limit = CONTACT_STABILITY_LIMIT;
    for (i, (_, surface)) in terrain.patches.iter().enumerate() {
        let prefix = if terrain.patches.len() > 1 {
            format!("patches[{i}].")
        } else {
            String::new()
        };
        let refuse = |field: &str, value: f64, unit, criterion, ratio, max_value| {
            Err(SimError::UnstableTerrain(Box::new(UnstableContact {
                terrain: terrain.name.clone(),
                field: format!("{prefix}{field}"),
                value,
                unit,
                step_ms: dt_s * 1e3,
                leg_mass_kg: m,
                criterion,
                ratio,
                limit,
                max_value,
            })))
        };
        let pairs = [
            ("ground", surface.ground.stiffness, surface.ground.damping),
            (
                "friction",
                surface.friction.stiffness,
                surface.friction.damping,
            ),
        ];
        for (table, k, c) in pairs {
            let ratio = spring(k) + damper(c);
            if ratio <= limit {
                continue;
            }
            const CRITERION: &str = "h²k/m + 2hc/m";
            // Name the stiffness unless the damper alone is past the bound.
            if damper(c) < limit {
                let max_k = (limit - damper(c)) * m / (h * h);
                return refuse(
                    &format!("{table}.stiffness"),
                    k,
                    "N/m",
                    CRITERION,
                    ratio,
                    max_k,
                );
            }
            let max_c = (limit - spring(k)).max(0.0) * m / (2.0 * h);
            return refuse(
                &format!("{table}.damping"),
                c,
                "N·s/m",
                CRITERION,
                ratio,
                max_c,
            );
        }
        if let Some(layer) = &surface.layer {
            let ratio = damper(layer.viscous);
            if ratio > limit {
                return refuse(
                    "layer.viscous",
                    layer.viscous,
                    "N·s/m",
                    "2hc/m",
                    ratio,
                    limit * m / (2.0 * h),
                );
            }
        }
    }
    Ok(())
}

impl Hexapod {
    /// Build the robot standing in its neutral stance on `terrain`, feet 1 mm above the ground.
    pub fn new(
        robot: &RobotDescription,
        terrain: Terrain,
        config: SimConfig,
    ) -> Result<Self, SimError> {
        config.validate()?;
        check_contact_stability(&terrain, config.dt_s, robot.leg_mass())?;
        let servo = ServoModel::new(&robot.servo, config.gear_friction_nm);
        let ground = Ground::new(terrain, config.seed);
        let geometry = robot.leg_geometry();
        let t = &robot.leg_template;
        let n_legs = robot.num_legs();

        // Neutral joint angles and the body height that puts the lowest foot 1 mm up.
        let mut q_neutral = Vec::with_capacity(n_legs);
        let mut ground_max = f64::NEG_INFINITY;
        for leg in 0..n_legs {
            let p = robot.neutral_foot_in_body(leg);
            let q = geometry
                .inverse(robot.body_to_leg(leg, p))
                .map_err(|source| SimError::Stance { leg, source })?;
            q_neutral.push(q);
            ground_max = ground_max.max(ground.height(p[0], p[1]));
        }
        let body_z0 = ground_max + robot.stance.foot_depth + 0.001;

        let damping = servo.back_emf_damping() + t.joint_damping;
        let stance = Stance { q_neutral, body_z0 };
        let step = StepConfig {
            dt_s: config.dt_s,
            joints: config.joints,
            solver_iterations: config.solver_iterations,
            pgs_iterations: config.pgs_iterations,
        };
        let dynamics = engine::build(
            config.engine,
            robot,
            &step,
            &stance,
            JointDissipation {
                armature: servo.armature,
                damping,
                gear_friction: servo.gear_friction,
            },
        )?;
        let joints: Vec<Joint> = (0..3 * n_legs)
            .map(|k| {
                let angle = stance.q_neutral[k / 3][k % 3];
                Joint {
                    goal_units: servo.angle_to_units(angle),
                    duty: 0.0,
                    angle,
                    omega: 0.0,
                    max_duty: 1.0,
                    limp: false,
                    implicit_dissipation: dynamics.implicit_dissipation(k),
                }
            })
            .collect();

        let n_servos = joints.len();
        let period = 1.0 / config.telemetry.rate_hz;
        let next_poll_s = (0..n_servos)
            .map(|i| period * i as f64 / n_servos as f64)
            .collect();
        let mut sim = Hexapod {
            robot: robot.clone(),
            config,
            servo,
            joint_damping: damping,
            dynamics,
            motion: vec![(0.0, 0.0); joints.len()],
            joints,
            bearing_damping: t.joint_damping,
            foot_radius: t.foot_radius,
            ground,
            feet: vec![FootContact::default(); n_legs],
            foot_results: vec![Default::default(); n_legs],
            last_foot_contact_s: 0.0,
            time_s: 0.0,
            step: 0,
            rng_telemetry: Rng::new(config.seed, 1),
            rng_goals: Rng::new(config.seed, 2),
            next_poll_s,
            pending: Vec::new(),
            counters: TelemetryCounters::default(),
            next_gt_s: 0.0,
            next_current_s: 0.0,
            current_window: (0.0, 0.0),
            current_readings: 0,
            truth_samples: 0,
            bus_current_a: 0.0,
            stats: RunStats::default(),
        };
        sim.read_joints();
        sim.reset_stats();
        Ok(sim)
    }

    /// The robot description.
    pub fn robot(&self) -> &RobotDescription {
        &self.robot
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The ground (terrain, relief, footprints).
    pub fn ground(&self) -> &Ground {
        &self.ground
    }

    /// The servo model.
    pub fn servo_model(&self) -> &ServoModel {
        &self.servo
    }

    /// Telemetry counters since the start.
    pub fn telemetry_counters(&self) -> TelemetryCounters {
        self.counters
    }

    /// Statistics since the last reset.
    pub fn stats(&self) -> RunStats {
        self.stats
    }

    /// Restart the statistics (e.g. after settling).
    pub fn reset_stats(&mut self) {
        let z = self.body_position_in_world()[2];
        self.stats = RunStats {
            min_up_z: 1.0,
            min_body_z: z,
            ..RunStats::default()
        };
    }

    /// Body origin in the world frame, m.
    pub fn body_position_in_world(&self) -> [f64; 3] {
        self.dynamics.body().position
    }

    /// Body heading (yaw about world z), rad.
    pub fn body_yaw(&self) -> f64 {
        self.dynamics.body().yaw
    }

    /// The physics engine integrating the articulated body.
    pub fn engine(&self) -> Engine {
        self.config.engine
    }

    /// Current joint angles per leg, rad (true, unquantised).
    pub fn joint_angles(&self) -> Vec<[f64; 3]> {
        self.joints
            .chunks(3)
            .map(|c| [c[0].angle, c[1].angle, c[2].angle])
            .collect()
    }

    /// Current servo output torques per leg (explicit drive minus back-EMF), N·m.
    pub fn joint_torques(&self) -> Vec<[f64; 3]> {
        self.joints
            .chunks(3)
            .map(|c| {
                let tq = |j: &Joint| self.output_torque(j);
                [tq(&c[0]), tq(&c[1]), tq(&c[2])]
            })
            .collect()
    }

    /// A joint's output torque, N·m: the servo's `τ_stall·d − b·ω`, or nothing for a limp
    /// joint (whose motor is disconnected, so there is no back-EMF either).
    fn output_torque(&self, j: &Joint) -> f64 {
        if j.limp {
            0.0
        } else {
            self.servo.torque(j.duty, j.omega)
        }
    }

    /// Joint `joint`'s servo (joints in order `3 · leg + role`), or `None` past the last.
    pub fn joint_state(&self, joint: usize) -> Option<JointState> {
        self.joints.get(joint).map(|j| JointState {
            angle_rad: j.angle,
            speed_rad_s: j.omega,
            duty: j.duty,
            torque_nm: self.output_torque(j),
            goal_units: j.goal_units,
            max_duty: j.max_duty,
            limp: j.limp,
        })
    }

    /// Sets joint `joint`'s goal register directly (units, 0 … `position_units` − 1 with
    /// the centre at `position_units / 2`, clamped to the range), as a Goal Position write
    /// on a servo bus would. [`Plant::send_goals`] sets all goals at once from angles.
    ///
    /// # Errors
    /// [`SimError::NoJoint`] past the last joint.
    pub fn set_joint_goal_units(&mut self, joint: usize, units: u16) -> Result<(), SimError> {
        let max = self
            .servo
            .position_units
            .saturating_sub(1)
            .min(u32::from(u16::MAX)) as u16;
        let n = self.joints.len();
        let j = self
            .joints
            .get_mut(joint)
            .ok_or(SimError::NoJoint { joint, joints: n })?;
        j.goal_units = units.min(max);
        Ok(())
    }

    /// Sets joint `joint`'s drive, as the AX-12A's Torque Enable and Torque Limit do.
    ///
    /// * `enabled` with `max_duty` in (0, 1]: the servo drives as usual with its PWM duty
    ///   clamped to ±`max_duty` (Torque Limit / 1023), so it holds at most
    ///   `max_duty · τ_stall` at stall.
    /// * not `enabled`, or `max_duty` ≤ 0 (or NaN): the joint is limp. The motor is taken to
    ///   be disconnected (an H-bridge left open), so neither the PWM torque nor the back-EMF
    ///   braking acts: only the bearing damping (`leg_template.joint_damping`), the gear
    ///   friction and the reflected rotor inertia remain. The servo still draws its idle
    ///   current. How a real AX-12A's bridge behaves with torque off is not documented; an
    ///   open bridge is the assumption.
    ///
    /// Every joint starts enabled at full drive.
    ///
    /// # Errors
    /// [`SimError::NoJoint`] past the last joint.
    pub fn set_joint_drive(
        &mut self,
        joint: usize,
        enabled: bool,
        max_duty: f64,
    ) -> Result<(), SimError> {
        let n = self.joints.len();
        let j = self
            .joints
            .get_mut(joint)
            .ok_or(SimError::NoJoint { joint, joints: n })?;
        let limp = !(enabled && max_duty > 0.0);
        j.limp = limp;
        j.max_duty = if limp { 0.0 } else { max_duty.min(1.0) };
        let damping = if limp {
            self.bearing_damping
        } else {
            self.joint_damping
        };
        self.dynamics.set_joint_damping(joint, damping);
        Ok(())
    }

    /// Current bus current, A.
    pub fn bus_current_a(&self) -> f64 {
        self.bus_current_a
    }

    /// Foot tip positions in the world, m.
    pub fn foot_positions_in_world(&self) -> Vec<[f64; 3]> {
        (0..self.feet.len())
            .map(|leg| {
                let c = self.dynamics.foot_centre(leg);
                [c[0], c[1], c[2] - self.foot_radius]
            })
            .collect()
    }

    fn read_joints(&mut self) {
        self.dynamics.read_joints(&mut self.motion);
        for (j, (angle, omega)) in self.joints.iter_mut().zip(&self.motion) {
            j.angle = *angle;
            j.omega = *omega;
        }
    }

    /// Change the limits past which a step is an error ([`SimConfig::upset`]).
    pub fn set_upset_limits(&mut self, limits: UpsetLimits) {
        self.config.upset = limits;
    }

    /// One physics step.
    pub fn step(&mut self) -> Result<(), SimError> {
        let dt = self.config.dt_s;
        self.read_joints();
        self.dynamics.clear_loads();
        // Servos.
        let mut current = self.config.electrical.electronics_current_a;
        for k in 0..self.joints.len() {
            let j = self.joints[k];
            let mut duty = self.servo.duty(j.goal_units, j.angle);
            if j.limp {
                duty = 0.0;
            } else if j.max_duty < 1.0 {
                duty = duty.clamp(-j.max_duty, j.max_duty);
            }
            self.joints[k].duty = duty;
            current += self.servo.supply_current(duty, j.omega);
            let mut tau = self.servo.stall_torque * duty;
            if !j.implicit_dissipation {
                // Implicit in a multibody; explicit here.
                let damping = if j.limp {
                    self.bearing_damping
                } else {
                    self.joint_damping
                };
                tau -= damping * j.omega + self.servo.gear_friction * (j.omega / 0.05).tanh();
            }
            self.dynamics.add_joint_torque(k, tau);
            let role = k % 3;
            self.stats.abs_torque_integral[role] += self.output_torque(&self.joints[k]).abs() * dt;
        }
        self.bus_current_a = current;
        // Feet.
        for leg in 0..self.feet.len() {
            let (centre, vel) = self
                .dynamics
                .foot_centre_and_tip_velocity(leg, self.foot_radius);
            let r = self.ground.foot_force(
                &mut self.feet[leg],
                centre,
                self.foot_radius,
                vel,
                dt,
                self.time_s,
            );
            self.foot_results[leg] = r;
            self.dynamics
                .add_foot_force(leg, r.force_in_world, r.tip_in_world);
        }
        self.dynamics.step();
        self.step += 1;
        // From the step count, not by accumulation: a sum of 1 ms steps drifts until the
        // clock lands one step off the controller's ticks.
        self.time_s = self.step as f64 * dt;
        self.read_joints();

        let body = self.dynamics.body();
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let [px, py, pz] = body.position;
        if !(finite(&body.position) && finite(&body.linvel)) {
            return Err(SimError::Diverged {
                time_s: self.time_s,
            });
        }
        let up = body.up;
        self.stats.min_up_z = self.stats.min_up_z.min(up[2]);
        let limits = self.config.upset;
        if !finite(&up) {
            return Err(SimError::Diverged {
                time_s: self.time_s,
            });
        }
        let tilt_deg = up[2].clamp(-1.0, 1.0).acos().to_degrees();
        if tilt_deg > limits.max_tilt_deg {
            return Err(SimError::TippedOver {
                time_s: self.time_s,
                tilt_deg,
                limit_deg: limits.max_tilt_deg,
            });
        }
        let depth_m = self.ground.height(px, py) - pz;
        if depth_m > limits.max_body_depth_m {
            return Err(SimError::ThroughGround {
                time_s: self.time_s,
                depth_m,
            });
        }
        if self.foot_results.iter().any(|r| r.normal_force > 0.0) {
            self.last_foot_contact_s = self.time_s;
        } else if self.time_s - self.last_foot_contact_s > limits.max_airborne_s {
            return Err(SimError::Airborne {
                time_s: self.time_s,
                airborne_s: self.time_s - self.last_foot_contact_s,
                limit_s: limits.max_airborne_s,
            });
        }
        self.stats.min_body_z = self.stats.min_body_z.min(pz);
        self.stats.duration_s += dt;
        self.stats.charge_as += self.bus_current_a * dt;
        self.stats.steps += 1;
        Ok(())
    }

    fn in_gap(&self, t: f64) -> bool {
        let c = &self.config.telemetry;
        c.gap_period_s > 0.0
            && c.gap_duration_s > 0.0
            && t.rem_euclid(c.gap_period_s) < c.gap_duration_s
    }

    fn poll(&mut self) {
        let period = 1.0 / self.config.telemetry.rate_hz;
        for k in 0..self.joints.len() {
            while self.next_poll_s[k] <= self.time_s {
                let t_poll = self.next_poll_s[k];
                let jitter = self.config.telemetry.jitter_s;
                let dj = if jitter > 0.0 {
                    (self.rng_telemetry.normal() * jitter).clamp(-0.4 * period, 0.4 * period)
                } else {
                    0.0
                };
                self.next_poll_s[k] = t_poll + period + dj;
                self.counters.polled += 1;
                let lost = self.config.telemetry.drop_probability > 0.0
                    && self
                        .rng_telemetry
                        .chance(self.config.telemetry.drop_probability);
                if self.in_gap(t_poll) {
                    self.counters.in_gap += 1;
                    continue;
                }
                if lost {
                    self.counters.dropped += 1;
                    continue;
                }
                let j = self.joints[k];
                let fraction = match self.config.load_reading {
                    LoadReading::Torque => {
                        (self.output_torque(&j) / self.servo.stall_torque).clamp(-1.0, 1.0)
                    }
                    LoadReading::Duty => j.duty,
                };
                let load_reg = self.servo.present_load_register(fraction);
                let pos_units = self.servo.angle_to_units(j.angle);
                let sample = ServoSample {
                    time_s: t_poll + self.config.telemetry.latency_s,
                    leg: (k / 3) as u8,
                    joint: JointRole::ALL[k % 3],
                    load_nm: self.servo.load_register_to_nm(load_reg),
                    position_rad: self.servo.units_to_angle(pos_units),
                };
                self.pending.push(PendingSample { sample });
            }
        }
    }

    fn ground_truth(&self) -> GroundTruthSample {
        let body = self.dynamics.body();
        let feet = self
            .feet
            .iter()
            .zip(&self.foot_results)
            .map(|(s, c)| FootTruth {
                position_in_world_m: c.tip_in_world,
                in_contact: s.in_contact,
                normal_force_n: c.normal_force,
                slip_speed_mps: c.slip_speed,
                slip_distance_m: s.slip_distance_m,
                sinkage_m: c.sinkage,
            })
            .collect();
        GroundTruthSample {
            time_s: self.time_s,
            body_position_in_world_m: body.position,
            world_from_body_quat: body.quat_wxyz,
            body_yaw_rad: body.yaw,
            body_velocity_in_world_mps: body.linvel,
            body_angular_velocity_in_world_radps: body.angvel,
            feet,
            bus_current_a: self.bus_current_a,
        }
    }
}

impl Plant for Hexapod {
    type Error = SimError;

    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn send_goals(&mut self, goals: &JointGoals) -> Result<(), SimError> {
        if goals.positions_rad.len() != self.feet.len() {
            return Err(SimError::GoalShape {
                got: goals.positions_rad.len(),
                expected: self.feet.len(),
            });
        }
        if self.config.goal_drop_probability > 0.0
            && self.rng_goals.chance(self.config.goal_drop_probability)
        {
            return Ok(());
        }
        for (leg, q) in goals.positions_rad.iter().enumerate() {
            for (j, angle) in q.iter().enumerate() {
                self.joints[3 * leg + j].goal_units = self.servo.angle_to_units(*angle);
            }
        }
        Ok(())
    }

    fn receive(&mut self, until_s: f64, telemetry: &mut Telemetry) -> Result<(), SimError> {
        // Step until the clock reaches `until_s` (to within half a step).
        while self.time_s + 0.5 * self.config.dt_s < until_s {
            self.step()?;
            self.poll();
            self.current_window.0 += self.bus_current_a * self.config.dt_s;
            self.current_window.1 += self.config.dt_s;
            if self.time_s + 1e-12 >= self.next_gt_s {
                self.truth_samples += 1;
                self.next_gt_s = self.truth_samples as f64 * self.config.ground_truth_period_s;
                telemetry.ground_truth.push(self.ground_truth());
            }
            if self.time_s + 1e-12 >= self.next_current_s {
                self.current_readings += 1;
                self.next_current_s = self.current_readings as f64 * self.config.current_period_s;
                let (charge, span) = std::mem::take(&mut self.current_window);
                let mean = if span > 0.0 {
                    charge / span
                } else {
                    self.bus_current_a
                };
                telemetry.bus_current.push(CurrentSample {
                    time_s: self.time_s,
                    bus_current_a: (mean * 1000.0).round() / 1000.0,
                });
            }
        }
        // Deliver what has arrived, in arrival order.
        let now = self.time_s;
        let mut arrived: Vec<ServoSample> = Vec::new();
        self.pending.retain(|p| {
            if p.sample.time_s <= now + 1e-12 {
                arrived.push(p.sample);
                false
            } else {
                true
            }
        });
        arrived.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
        self.counters.delivered += arrived.len() as u64;
        telemetry.servo.extend(arrived);
        Ok(())
    }
}
