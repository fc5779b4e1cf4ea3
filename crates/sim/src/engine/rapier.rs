//! The articulated body on rapier3d (f64): rigid bodies without colliders, mass properties
//! set directly, joined as [`JointModel`] says.

use rapier3d_f64::prelude::*;
use terrastride_gait::kinematics::wrap_pi;
use terrastride_gait::robot::RobotDescription;

use super::{BodyState, Dynamics, JointDissipation, LinkInertias, Stance};
use super::{JointModel, StepConfig};
use crate::error::SimError;

type Vec3 = Vector;
type Quat = Rotation;

fn v3(a: [f64; 3]) -> Vec3 {
    Vector::new(a[0], a[1], a[2])
}

fn a3(v: Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

#[derive(Clone, Copy, Debug)]
struct RapierJoint {
    parent: RigidBodyHandle,
    child: RigidBodyHandle,
    axis_local: Vec3,
    /// Where rapier holds this joint's damping and friction.
    dissipation: Dissipation,
}

/// Where a joint's damping and gear friction live.
#[derive(Clone, Copy, Debug)]
enum Dissipation {
    /// Implicit in a multibody (DoF `dof` of the multibody that holds `handle`).
    Multibody {
        handle: MultibodyJointHandle,
        dof: usize,
    },
    /// Damping and friction as explicit torques.
    Explicit,
}

/// The hexapod's bodies and joints in a rapier world.
pub(crate) struct RapierDynamics {
    world: PhysicsWorld,
    body: RigidBodyHandle,
    tibiae: Vec<RigidBodyHandle>,
    joints: Vec<RapierJoint>,
    foot_local: Vec3,
}

impl RapierDynamics {
    pub(crate) fn new(
        robot: &RobotDescription,
        config: &StepConfig,
        stance: &Stance,
        servo: JointDissipation,
    ) -> Result<Self, SimError> {
        let t = &robot.leg_template;
        let q_neutral = &stance.q_neutral;
        let body_z0 = stance.body_z0;
        let m = LinkInertias::of(robot);

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = config.dt_s;
        world.integration_parameters.num_solver_iterations = config.solver_iterations;
        world.integration_parameters.num_internal_pgs_iterations = config.pgs_iterations;

        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, 0.0, body_z0))
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    m.body.0,
                    v3(m.body.1),
                ))
                .can_sleep(false),
        );

        let (coxa_mass, coxa_long, coxa_trans) = m.coxa;
        let (femur_mass, femur_long, femur_trans) = m.femur;
        let (tib_m, com_z, tib_trans, tib_long) = m.tibia;

        let mut tibiae = Vec::with_capacity(robot.num_legs());
        let mut joints = Vec::with_capacity(3 * robot.num_legs());
        // Per joint: its multibody joint handle, if it is one.
        let mut handles: Vec<Option<MultibodyJointHandle>> = Vec::new();
        for (leg, mount) in robot.legs.iter().enumerate() {
            let yaw = Quat::from_rotation_z(mount.mount_yaw);
            let out = yaw * Vector::X; // leg direction at zero coxa angle, body-aligned frames
            let pitch_axis = yaw * Vector::new(0.0, -1.0, 0.0);
            let mount_b = v3(mount.mount_in_body);
            let body_pos = Vector::new(0.0, 0.0, body_z0);
            let impulse = config.joints == JointModel::Impulse;
            let leg_mb = config.joints == JointModel::LegMultibodies;
            let q = q_neutral[leg];
            // Multibody: zero-angle poses (forward kinematics sets the angles below).
            // Impulse and per-leg multibodies: the bodies are placed at the stance's poses
            // (for the latter, forward kinematics then re-places femur and tibia from the coxa).
            let (r_coxa, r_femur, r_tibia) = if impulse || leg_mb {
                let rc = Quat::from_rotation_z(q[0]);
                let rf = rc * Quat::from_axis_angle(pitch_axis, q[1]);
                let rt = rf * Quat::from_axis_angle(pitch_axis, q[2]);
                (rc, rf, rt)
            } else {
                (Quat::IDENTITY, Quat::IDENTITY, Quat::IDENTITY)
            };
            let arm = if impulse { servo.armature } else { 0.0 };
            let arm_coxa = if impulse || leg_mb {
                servo.armature
            } else {
                0.0
            };
            let coxa_origin = body_pos + mount_b;
            let femur_origin = coxa_origin + r_coxa * (out * t.coxa_length);
            let tibia_origin = femur_origin + r_femur * (out * t.femur_length);

            // The coxa's centre of mass in its frame. With per-leg multibodies the coxa is a
            // free-floating multibody root, and rapier 0.36 integrates a free root's pose about
            // its frame origin with the velocity of its centre of mass, so the coxa's frame is
            // put at its centre of mass there (the joints' anchors shift to match).
            let coxa_com = out * (0.5 * t.coxa_length);
            let coxa_shift = if leg_mb { coxa_com } else { Vector::ZERO };
            let coxa = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(coxa_origin + r_coxa * coxa_shift, r_coxa))
                    .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                        coxa_com - coxa_shift,
                        coxa_mass,
                        Vector::new(coxa_long, coxa_trans, coxa_trans + arm_coxa),
                        yaw,
                    ))
                    .can_sleep(false),
            );
            let femur = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(femur_origin, r_femur))
                    .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                        out * (0.5 * t.femur_length),
                        femur_mass,
                        Vector::new(femur_long, femur_trans + arm, femur_trans),
                        yaw,
                    ))
                    .can_sleep(false),
            );
            let tibia = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(tibia_origin, r_tibia))
                    .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                        Vector::new(0.0, 0.0, com_z),
                        tib_m,
                        Vector::new(tib_trans, tib_trans + arm, tib_long),
                        yaw,
                    ))
                    .can_sleep(false),
            );
            let specs = [
                (body, coxa, Vector::Z, mount_b),
                (coxa, femur, pitch_axis, out * t.coxa_length - coxa_shift),
                (femur, tibia, pitch_axis, out * t.femur_length),
            ];
            for (j, (parent, child, axis, anchor1)) in specs.into_iter().enumerate() {
                let anchor2 = if j == 0 { -coxa_shift } else { Vector::ZERO };
                let joint = RevoluteJointBuilder::new(axis)
                    .local_anchor1(anchor1)
                    .local_anchor2(anchor2)
                    .contacts_enabled(false);
                if impulse || (leg_mb && j == 0) {
                    // Per-leg multibodies: the coxa is an impulse joint, damping and friction
                    // explicit as for `Impulse` (a rapier velocity motor as implicit damping,
                    // tried instead, was less accurate at 1 ms: coxa load +5.4 % against +2.1 %).
                    world.insert_impulse_joint(parent, child, joint);
                    handles.push(None);
                } else {
                    let h = world.insert_multibody_joint(parent, child, joint).ok_or(
                        SimError::Multibody {
                            what: "a joint was refused",
                        },
                    )?;
                    handles.push(Some(h));
                }
                joints.push(RapierJoint {
                    parent,
                    child,
                    axis_local: axis,
                    dissipation: Dissipation::Explicit, // a multibody's DoF is set below
                });
            }
            tibiae.push(tibia);
        }

        // Joint-space servo properties and the initial angles, on the assembled multibodies.
        if handles.len() != joints.len() {
            return Err(SimError::Multibody {
                what: "joints are missing",
            });
        }
        // One joint handle per multibody (keyed by its root body) runs its forward kinematics.
        let mut roots: Vec<(RigidBodyHandle, MultibodyJointHandle)> = Vec::new();
        for (k, h) in handles.iter().enumerate() {
            let Some(h) = *h else { continue };
            let (mb, link_id) = world
                .multibody_joints
                .get_mut(h)
                .ok_or(SimError::Multibody {
                    what: "links were not found",
                })?;
            let dof = mb
                .link(link_id)
                .ok_or(SimError::Multibody {
                    what: "links were not found",
                })?
                .assembly_id();
            mb.armature_mut()[dof] = servo.armature;
            mb.damping_mut()[dof] = servo.damping;
            mb.frictions_mut()[dof] = servo.gear_friction;
            let mut disp = vec![0.0; mb.ndofs()];
            disp[dof] = q_neutral[k / 3][k % 3];
            mb.apply_displacements(&disp);
            joints[k].dissipation = Dissipation::Multibody { handle: h, dof };
            let root = mb.root().rigid_body_handle();
            if !roots.iter().any(|(r, _)| *r == root) {
                roots.push((root, h));
            }
        }
        for (_, h) in &roots {
            if let Some((mb, _)) = world.multibody_joints.get_mut(*h) {
                if config.joints == JointModel::LegMultibodies {
                    // rapier gives a free root's angular DoFs a default damping of
                    // 0.1 N·m·s/rad on the link's absolute angular velocity (its linear DoFs
                    // get none); on a coxa that is 40 % of the servo's back-EMF damping about
                    // the coxa axis. Remove it.
                    for d in mb.damping_mut().iter_mut().take(6) {
                        *d = 0.0;
                    }
                }
                mb.forward_kinematics(&world.bodies, true);
                mb.update_rigid_bodies(&mut world.bodies, false);
            }
        }
        Ok(RapierDynamics {
            world,
            body,
            tibiae,
            joints,
            foot_local: Vector::new(0.0, 0.0, -m.rod_length),
        })
    }
}

impl Dynamics for RapierDynamics {
    fn read_joints(&self, out: &mut [(f64, f64)]) {
        for (j, o) in self.joints.iter().zip(out) {
            let p = &self.world.bodies[j.parent];
            let c = &self.world.bodies[j.child];
            let rel = p.rotation().inverse() * *c.rotation();
            let s = Vector::new(rel.x, rel.y, rel.z).dot(j.axis_local);
            let angle = wrap_pi(2.0 * s.atan2(rel.w));
            let axis_w = *p.rotation() * j.axis_local;
            *o = (angle, (c.angvel() - p.angvel()).dot(axis_w));
        }
    }

    fn clear_loads(&mut self) {
        for rb in self.world.bodies.iter_mut() {
            rb.1.reset_forces(false);
            rb.1.reset_torques(false);
        }
    }

    fn add_joint_torque(&mut self, joint: usize, tau_nm: f64) {
        let j = self.joints[joint];
        let axis_w = *self.world.bodies[j.parent].rotation() * j.axis_local;
        self.world.bodies[j.child].add_torque(axis_w * tau_nm, false);
        self.world.bodies[j.parent].add_torque(axis_w * -tau_nm, false);
    }

    fn implicit_dissipation(&self, joint: usize) -> bool {
        matches!(
            self.joints[joint].dissipation,
            Dissipation::Multibody { .. }
        )
    }

    fn set_joint_damping(&mut self, joint: usize, damping: f64) {
        if let Dissipation::Multibody { handle, dof } = self.joints[joint].dissipation {
            if let Some((mb, _)) = self.world.multibody_joints.get_mut(handle) {
                mb.damping_mut()[dof] = damping;
            }
        }
    }

    fn foot_centre_and_tip_velocity(&self, leg: usize, radius: f64) -> ([f64; 3], [f64; 3]) {
        let rb = &self.world.bodies[self.tibiae[leg]];
        let c = rb.position().transform_point(self.foot_local);
        let tip = c - Vector::new(0.0, 0.0, radius);
        (a3(c), a3(rb.velocity_at_point(tip)))
    }

    fn foot_centre(&self, leg: usize) -> [f64; 3] {
        let rb = &self.world.bodies[self.tibiae[leg]];
        a3(rb.position().transform_point(self.foot_local))
    }

    fn add_foot_force(&mut self, leg: usize, force: [f64; 3], point: [f64; 3]) {
        let f = v3(force);
        if f.length_squared() > 0.0 {
            self.world.bodies[self.tibiae[leg]].add_force_at_point(f, v3(point), false);
        }
    }

    fn step(&mut self) {
        self.world.step();
    }

    fn body(&self) -> BodyState {
        let body = &self.world.bodies[self.body];
        let r = *body.rotation();
        let fwd = r * Vector::X;
        BodyState {
            position: a3(body.translation()),
            quat_wxyz: [r.w, r.x, r.y, r.z],
            linvel: a3(body.linvel()),
            angvel: a3(body.angvel()),
            up: a3(r * Vector::Z),
            yaw: fwd.y.atan2(fwd.x),
        }
    }
}
