//! The articulated dynamics behind the plant: the one part of the simulator that differs
//! between physics engines.
//!
//! The plant (`Hexapod`) owns everything else — the servo and electrical
//! model, the foot–terrain law ([`contact`](crate::contact)), the telemetry scheduler, the
//! ground truth and the upset guards — and hands an engine only what rigid-body dynamics
//! needs: per step, a torque about each joint's axis and a force at each foot, then a step
//! of `dt`; back, each joint's angle and speed, each foot's centre and velocity, and the
//! body's pose and twist. So two engines see the same robot, the same servo torques and the
//! same contact forces, and only the integration of the articulated body differs.
//!
//! Both engines build the same mechanism from the robot description (`LinkInertias`,
//! `Stance`): a free-floating body (uniform box) and per leg a coxa, femur and tibia on
//! revolute joints, each link's frame aligned with the body's at zero joint angles and its
//! principal inertia frame turned by the leg's mount yaw. Per joint DoF: the servo's reflected
//! rotor inertia (armature), its back-EMF slope plus bearing damping and its gear friction.

pub(crate) mod rapier;

#[cfg(feature = "mujoco")]
pub(crate) mod mujoco;

use terrastride_gait::robot::RobotDescription;

use crate::error::SimError;

/// Which physics engine integrates the articulated body.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// rapier3d (f64), in the representation [`JointModel`]
    /// chooses (default: one reduced-coordinate multibody).
    #[default]
    Rapier,
    /// MuJoCo through `mujoco-rs`: one kinematic tree with contacts disabled (the feet's
    /// forces come from [`contact`](crate::contact) as applied forces), Euler integration
    /// with implicit joint damping, gear friction as MuJoCo's joint friction loss. Needs
    /// the cargo feature `mujoco`.
    Mujoco,
}

impl Engine {
    /// Every engine, in order.
    pub const ALL: [Engine; 2] = [Engine::Rapier, Engine::Mujoco];

    /// The engine's name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Engine::Rapier => "rapier",
            Engine::Mujoco => "mujoco",
        }
    }

    /// The engine called `name`.
    pub fn from_name(name: &str) -> Option<Engine> {
        Engine::ALL.into_iter().find(|e| e.name() == name)
    }

    /// Whether this build carries the engine (MuJoCo needs the cargo feature `mujoco`).
    pub fn is_available(self) -> bool {
        match self {
            Engine::Rapier => true,
            Engine::Mujoco => cfg!(feature = "mujoco"),
        }
    }
}

impl core::fmt::Display for Engine {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// The floating body's state, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct BodyState {
    /// Body origin, m.
    pub position: [f64; 3],
    /// World-from-body rotation, quaternion `[w, x, y, z]`.
    pub quat_wxyz: [f64; 4],
    /// Linear velocity of the body origin, m/s.
    pub linvel: [f64; 3],
    /// Angular velocity, rad/s.
    pub angvel: [f64; 3],
    /// The body's z axis in the world (its "up").
    pub up: [f64; 3],
    /// Heading: yaw of the body's x axis about world z, rad.
    pub yaw: f64,
}

/// What the plant asks of a physics engine (see the module's doc). Joints are numbered
/// `3 · leg + role` (coxa, femur, tibia).
pub(crate) trait Dynamics: Send {
    /// Joint angles (rad, in (−π, π], 0 at the register centre) and speeds (rad/s), for the
    /// state after the last step, into `out` (one pair per joint).
    fn read_joints(&self, out: &mut [(f64, f64)]);
    /// Remove the torques and forces of the last step.
    fn clear_loads(&mut self);
    /// Add `tau_nm` about `joint`'s axis: on its child link, and the reaction on its parent.
    fn add_joint_torque(&mut self, joint: usize, tau_nm: f64);
    /// Whether the engine holds `joint`'s damping and gear friction itself (implicitly); if
    /// not, the plant applies them as explicit torques.
    fn implicit_dissipation(&self, joint: usize) -> bool;
    /// `joint`'s viscous damping, N·m·s/rad (a limp joint loses the back-EMF part).
    fn set_joint_damping(&mut self, joint: usize, damping: f64);
    /// Leg `leg`'s foot sphere centre (m) and the velocity (m/s) of the point of the foot at
    /// its lowest point `centre − radius·ẑ`, world frame.
    fn foot_centre_and_tip_velocity(&self, leg: usize, radius: f64) -> ([f64; 3], [f64; 3]);
    /// Leg `leg`'s foot sphere centre, world, m.
    fn foot_centre(&self, leg: usize) -> [f64; 3];
    /// Add a world-frame force (N) on leg `leg`'s tibia at the world point `point` (m).
    fn add_foot_force(&mut self, leg: usize, force: [f64; 3], point: [f64; 3]);
    /// Integrate one step.
    fn step(&mut self);
    /// The body's state after the last step.
    fn body(&self) -> BodyState;
}

/// Mass properties of the links, from the robot description: the body a uniform box; coxa
/// and femur rods (radius 12 mm) along the link; the tibia a rod (radius 8 mm) of
/// `tibia_length − foot_radius` down from the knee with the foot sphere at its end.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LinkInertias {
    /// Body mass, kg, and principal inertia about its centre (body axes), kg·m².
    pub body: (f64, [f64; 3]),
    /// Coxa: mass, inertia about its long axis and about a transverse axis through its centre.
    pub coxa: (f64, f64, f64),
    /// Femur: as the coxa.
    pub femur: (f64, f64, f64),
    /// Tibia with foot: mass, centre of mass height below the knee (negative), inertia about
    /// a transverse axis and about the long (vertical) axis through that centre.
    pub tibia: (f64, f64, f64, f64),
    /// Knee to foot centre, m (the tibia rod's length).
    pub rod_length: f64,
}

fn rod_inertia(mass: f64, length: f64, radius: f64) -> (f64, f64) {
    // (about the long axis, about a transverse axis through the centre)
    let long = 0.5 * mass * radius * radius;
    let trans = mass * (length * length / 12.0 + radius * radius / 4.0);
    (long, trans)
}

impl LinkInertias {
    pub(crate) fn of(robot: &RobotDescription) -> Self {
        let b = &robot.body;
        let [hx, hy, hz] = b.half_extents;
        let body_inertia = [
            b.mass * (hy * hy + hz * hz) / 3.0,
            b.mass * (hx * hx + hz * hz) / 3.0,
            b.mass * (hx * hx + hy * hy) / 3.0,
        ];
        let t = &robot.leg_template;
        let link_radius = 0.012;
        let (coxa_long, coxa_trans) = rod_inertia(t.coxa_mass, t.coxa_length, link_radius);
        let (femur_long, femur_trans) = rod_inertia(t.femur_mass, t.femur_length, link_radius);
        let rod_len = t.tibia_length - t.foot_radius;
        let tib_m = t.tibia_mass + t.foot_mass;
        let com_z = -(t.tibia_mass * 0.5 * rod_len + t.foot_mass * rod_len) / tib_m;
        let (rod_long, rod_trans) = rod_inertia(t.tibia_mass, rod_len, 0.008);
        let sphere = 0.4 * t.foot_mass * t.foot_radius * t.foot_radius;
        let tib_trans = rod_trans
            + t.tibia_mass * (com_z + 0.5 * rod_len).powi(2)
            + sphere
            + t.foot_mass * (com_z + rod_len).powi(2);
        let tib_long = rod_long + sphere;
        LinkInertias {
            body: (b.mass, body_inertia),
            coxa: (t.coxa_mass, coxa_long, coxa_trans),
            femur: (t.femur_mass, femur_long, femur_trans),
            tibia: (tib_m, com_z, tib_trans, tib_long),
            rod_length: rod_len,
        }
    }
}

/// Per-DoF servo properties both engines give each joint.
#[derive(Clone, Copy, Debug)]
pub(crate) struct JointDissipation {
    /// Reflected rotor inertia, kg·m².
    pub armature: f64,
    /// Back-EMF slope plus bearing damping, N·m·s/rad.
    pub damping: f64,
    /// Coulomb gear friction, N·m.
    pub gear_friction: f64,
}

/// Where the robot starts: its neutral joint angles per leg (rad) and the body height (m)
/// that puts the lowest foot 1 mm above the ground, body level, at the origin of x–y.
#[derive(Clone, Debug)]
pub(crate) struct Stance {
    pub q_neutral: Vec<[f64; 3]>,
    pub body_z0: f64,
}

/// How rapier represents the 18 leg joints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointModel {
    /// One reduced-coordinate multibody (24 DoF); armature, back-EMF damping and gear friction
    /// are treated implicitly by the multibody solver (default, accurate).
    Multibody,
    /// Impulse (constraint) joints between free bodies: the armature is added to each child
    /// link's inertia about its joint axis, damping and gear friction (regularised over
    /// 0.05 rad/s) are explicit torques. Experimental: faster per step, less accurate.
    Impulse,
    /// One reduced-coordinate multibody per leg (root: the coxa link, free-floating; femur
    /// and tibia as multibody revolute joints, 8 DoF each), each attached to the body (a plain
    /// rigid body) by an impulse revolute joint at the coxa. Femur and tibia servo properties
    /// are implicit in the leg's multibody as in [`JointModel::Multibody`]; at the coxa they
    /// are as in [`JointModel::Impulse`] (armature added to the coxa link's inertia about its
    /// axis, damping and gear friction explicit). Experimental: about half the multibody's
    /// cost per step; within 5 % of the converged reference at dt 1 ms with
    /// `SimConfig::pgs_iterations` = 4, or at 0.5 ms, on concrete and mulch (on carpet the
    /// coxa and tibia loads are 5.7 and 5.2 % off at 1 ms).
    LegMultibodies,
}

/// What an engine's step needs of the plant's configuration (`SimConfig`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct StepConfig {
    /// Step, s.
    pub dt_s: f64,
    /// rapier's joint representation (MuJoCo has one: a kinematic tree).
    pub joints: JointModel,
    /// rapier's solver iterations per step.
    pub solver_iterations: usize,
    /// rapier's internal PGS iterations per solver iteration.
    pub pgs_iterations: usize,
}

/// The engine `engine` for `robot`, or an error when this build does not carry it.
pub(crate) fn build(
    engine: Engine,
    robot: &RobotDescription,
    config: &StepConfig,
    stance: &Stance,
    dissipation: JointDissipation,
) -> Result<Box<dyn Dynamics>, SimError> {
    match engine {
        Engine::Rapier => Ok(Box::new(rapier::RapierDynamics::new(
            robot,
            config,
            stance,
            dissipation,
        )?)),
        #[cfg(feature = "mujoco")]
        Engine::Mujoco => Ok(Box::new(mujoco::MujocoDynamics::new(
            robot,
            config,
            stance,
            dissipation,
        )?)),
        #[cfg(not(feature = "mujoco"))]
        Engine::Mujoco => Err(SimError::EngineNotBuilt {
            engine: engine.name(),
            feature: "mujoco",
        }),
    }
}
