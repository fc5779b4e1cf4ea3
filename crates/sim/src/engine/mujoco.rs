//! The articulated body on MuJoCo (through `mujoco-rs`), built as MJCF from the robot
//! description.
//!
//! One kinematic tree: a free joint for the body and 18 hinges. MuJoCo's collision detection
//! is disabled (`<flag contact="disable"/>`: there are no geoms at all), so the only forces on
//! the feet are those of the plant's terrain law, applied through `xfrc_applied`; the servo
//! torques go into `qfrc_applied`. Euler integration, which treats joint damping implicitly;
//! the gear friction is MuJoCo's joint friction loss (a soft dry-friction constraint). The
//! step is split into `mj_step2` then `mj_step1`, so that positions, frames and velocities read
//! after a step are those of the new state (`mj_step` leaves the frames of the old one).

use std::fmt::Write as _;

use mujoco_rs::prelude::*;
use terrastride_gait::kinematics::wrap_pi;
use terrastride_gait::robot::RobotDescription;

use super::StepConfig;
use super::{BodyState, Dynamics, JointDissipation, LinkInertias, Stance};
use crate::error::SimError;

/// Free joint: 7 position coordinates (position, quaternion), 6 velocity ones.
const FREE_QPOS: usize = 7;
const FREE_QVEL: usize = 6;

/// The hexapod as a MuJoCo model and its data.
pub(crate) struct MujocoDynamics {
    data: MjData<Box<MjModel>>,
    /// Per leg: the tibia's body id and the foot centre's site id.
    feet: Vec<(usize, usize)>,
    joints: usize,
}

/// The MJCF of `robot` (see the module's doc): link frames aligned with the body's at zero
/// joint angles, each link's principal inertia frame turned by its leg's mount yaw, as the
/// rapier engine has them.
pub(crate) fn mjcf(robot: &RobotDescription, dt_s: f64, servo: JointDissipation) -> String {
    let m = LinkInertias::of(robot);
    let t = &robot.leg_template;
    let mut x = String::new();
    let v = |a: [f64; 3]| format!("{} {} {}", a[0], a[1], a[2]);
    // Writing to a String cannot fail.
    let _ = writeln!(x, r#"<mujoco model="terrastride-hexapod">"#);
    let _ = writeln!(
        x,
        r#"  <compiler angle="radian" inertiafromgeom="false" autolimits="false"/>"#
    );
    let _ = writeln!(
        x,
        r#"  <option timestep="{dt_s}" gravity="0 0 -9.81" integrator="Euler"><flag contact="disable"/></option>"#
    );
    let joint = |name: &str, axis: [f64; 3]| {
        format!(
            r#"<joint name="{name}" type="hinge" axis="{}" armature="{}" damping="{}" frictionloss="{}"/>"#,
            v(axis),
            servo.armature,
            servo.damping,
            servo.gear_friction
        )
    };
    let _ = writeln!(x, "  <worldbody>");
    let _ = writeln!(x, r#"    <body name="base" pos="0 0 0">"#);
    let _ = writeln!(x, r#"      <freejoint name="root"/>"#);
    let _ = writeln!(
        x,
        r#"      <inertial pos="0 0 0" mass="{}" diaginertia="{}"/>"#,
        m.body.0,
        v(m.body.1)
    );
    for (leg, mount) in robot.legs.iter().enumerate() {
        let (s, c) = mount.mount_yaw.sin_cos();
        let half = 0.5 * mount.mount_yaw;
        let quat = format!("{} 0 0 {}", half.cos(), half.sin());
        let out = |len: f64| [c * len, s * len, 0.0];
        let pitch = [s, -c, 0.0];
        let (cm, cl, ct) = m.coxa;
        let (fm, fl, ft) = m.femur;
        let (tm, tz, tt, tl) = m.tibia;
        let _ = writeln!(
            x,
            r#"      <body name="coxa{leg}" pos="{}">"#,
            v(mount.mount_in_body)
        );
        let _ = writeln!(
            x,
            "        {}",
            joint(&format!("coxa{leg}"), [0.0, 0.0, 1.0])
        );
        let _ = writeln!(
            x,
            r#"        <inertial pos="{}" quat="{quat}" mass="{cm}" diaginertia="{cl} {ct} {ct}"/>"#,
            v(out(0.5 * t.coxa_length))
        );
        let _ = writeln!(
            x,
            r#"        <body name="femur{leg}" pos="{}">"#,
            v(out(t.coxa_length))
        );
        let _ = writeln!(x, "          {}", joint(&format!("femur{leg}"), pitch));
        let _ = writeln!(
            x,
            r#"          <inertial pos="{}" quat="{quat}" mass="{fm}" diaginertia="{fl} {ft} {ft}"/>"#,
            v(out(0.5 * t.femur_length))
        );
        let _ = writeln!(
            x,
            r#"          <body name="tibia{leg}" pos="{}">"#,
            v(out(t.femur_length))
        );
        let _ = writeln!(x, "            {}", joint(&format!("tibia{leg}"), pitch));
        let _ = writeln!(
            x,
            r#"            <inertial pos="0 0 {tz}" quat="{quat}" mass="{tm}" diaginertia="{tt} {tt} {tl}"/>"#
        );
        let _ = writeln!(
            x,
            r#"            <site name="foot{leg}" pos="0 0 {}"/>"#,
            -m.rod_length
        );
        let _ = writeln!(x, "          </body>\n        </body>\n      </body>");
    }
    let _ = writeln!(x, "    </body>\n  </worldbody>\n</mujoco>");
    x
}

impl MujocoDynamics {
    pub(crate) fn new(
        robot: &RobotDescription,
        config: &StepConfig,
        stance: &Stance,
        servo: JointDissipation,
    ) -> Result<Self, SimError> {
        let model = MjModel::from_xml_string(&mjcf(robot, config.dt_s, servo))
            .map_err(SimError::MujocoModel)?;
        let mut feet = Vec::with_capacity(robot.num_legs());
        for leg in 0..robot.num_legs() {
            let body = model.name_to_id(MjtObjBase::mjOBJ_BODY, &format!("tibia{leg}"));
            let site = model.name_to_id(MjtObjBase::mjOBJ_SITE, &format!("foot{leg}"));
            match (body, site) {
                (Some(b), Some(s)) => feet.push((b, s)),
                _ => {
                    return Err(SimError::Multibody {
                        what: "a foot was not found in the MuJoCo model",
                    });
                }
            }
        }
        let mut data = MjData::new(Box::new(model));
        let joints = 3 * robot.num_legs();
        if data.qpos().len() != FREE_QPOS + joints || data.qvel().len() != FREE_QVEL + joints {
            return Err(SimError::Multibody {
                what: "the MuJoCo model has other degrees of freedom than the robot",
            });
        }
        {
            let q = data.qpos_mut();
            q[..FREE_QPOS].copy_from_slice(&[0.0, 0.0, stance.body_z0, 1.0, 0.0, 0.0, 0.0]);
            for (k, angle) in stance.q_neutral.iter().flatten().enumerate() {
                q[FREE_QPOS + k] = *angle;
            }
        }
        data.step1();
        Ok(MujocoDynamics { data, feet, joints })
    }

    /// World-from-body rotation (row-major) of body 1, the robot's body.
    fn body_rotation(&self) -> [f64; 9] {
        self.data.xmat()[1]
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

impl Dynamics for MujocoDynamics {
    fn read_joints(&self, out: &mut [(f64, f64)]) {
        let (q, qd) = (self.data.qpos(), self.data.qvel());
        for (k, o) in out.iter_mut().enumerate().take(self.joints) {
            *o = (wrap_pi(q[FREE_QPOS + k]), qd[FREE_QVEL + k]);
        }
    }

    fn clear_loads(&mut self) {
        self.data.qfrc_applied_mut().fill(0.0);
        self.data.xfrc_applied_mut().fill([0.0; 6]);
    }

    fn add_joint_torque(&mut self, joint: usize, tau_nm: f64) {
        // A hinge's generalised force acts on its child and, as reaction, on its parent.
        self.data.qfrc_applied_mut()[FREE_QVEL + joint] += tau_nm;
    }

    fn implicit_dissipation(&self, _joint: usize) -> bool {
        true
    }

    fn set_joint_damping(&mut self, joint: usize, damping: f64) {
        // SAFETY: only a damping coefficient changes; no size, address or structure of the
        // model does, so the data stays consistent with it.
        unsafe { self.data.model_mut() }.dof_damping_mut()[FREE_QVEL + joint] = damping;
    }

    fn foot_centre_and_tip_velocity(&self, leg: usize, radius: f64) -> ([f64; 3], [f64; 3]) {
        let (_, site) = self.feet[leg];
        let centre = self.data.site_xpos()[site];
        // [angular; linear] at the site, world orientation.
        let w = self
            .data
            .object_velocity(MjtObjBase::mjOBJ_SITE, site, false);
        let (omega, v) = ([w[0], w[1], w[2]], [w[3], w[4], w[5]]);
        let r = cross(omega, [0.0, 0.0, -radius]);
        (centre, [v[0] + r[0], v[1] + r[1], v[2] + r[2]])
    }

    fn foot_centre(&self, leg: usize) -> [f64; 3] {
        self.data.site_xpos()[self.feet[leg].1]
    }

    fn add_foot_force(&mut self, leg: usize, force: [f64; 3], point: [f64; 3]) {
        let (body, _) = self.feet[leg];
        // xfrc_applied acts at the body's centre of mass: the force there plus its moment.
        let com = self.data.xipos()[body];
        let arm = [point[0] - com[0], point[1] - com[1], point[2] - com[2]];
        let torque = cross(arm, force);
        let slot = &mut self.data.xfrc_applied_mut()[body];
        for i in 0..3 {
            slot[i] += force[i];
            slot[3 + i] += torque[i];
        }
    }

    fn step(&mut self) {
        self.data.step2();
        self.data.step1();
    }

    fn body(&self) -> BodyState {
        let q = self.data.qpos();
        let qd = self.data.qvel();
        let r = self.body_rotation();
        // The free joint's angular velocity is in the body's frame; its linear one in the world's.
        let wl = [qd[3], qd[4], qd[5]];
        let angvel = [
            r[0] * wl[0] + r[1] * wl[1] + r[2] * wl[2],
            r[3] * wl[0] + r[4] * wl[1] + r[5] * wl[2],
            r[6] * wl[0] + r[7] * wl[1] + r[8] * wl[2],
        ];
        BodyState {
            position: [q[0], q[1], q[2]],
            quat_wxyz: [q[3], q[4], q[5], q[6]],
            linvel: [qd[0], qd[1], qd[2]],
            angvel,
            up: [r[2], r[5], r[8]],
            yaw: r[3].atan2(r[0]),
        }
    }
}
