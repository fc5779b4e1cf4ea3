//! Foot–terrain contact (ours): elastic-plastic normal force that leaves footprints,
//! regularised Coulomb friction with an elastic stick phase, a drag layer, uneven ground.
//!
//! The foot is a sphere of radius r on the tibia; its lowest point (the *tip*) meets the
//! ground. All forces act at the tip and are applied to the tibia link as external forces.
//! The ground normal is taken as vertical (relief slopes stay below ~0.2 rad, holes are
//! shallow bowls), so "normal" is world z and "tangential" the world x–y plane.
//!
//! # Ground height
//! `z_u(x, y)` — the undisturbed surface — is the patch's relief: a smooth field of three
//! seeded sinusoids (|z| ≤ amplitude) minus seeded holes (paraboloid bowls of the given radius
//! and centre depth, one per cell of a jittered grid with the given density). Footprints lower
//! it further: the ground at (x, y) is `z_g = z_u − d_p`, with `d_p` the deepest footprint there.
//!
//! # Normal force: elastic-plastic, footprints kept
//! Penetration δ = z_g − z_tip. While δ > 0 the normal force is
//! `N = max(0, k·δ + c·δ̇)` — a spring-damper that pushes but never pulls. The ground yields
//! when the elastic force k·δ exceeds `N_y = yield_force + hardening · d_p`: the plastic depth
//! grows by the return-mapping increment `(k·δ − N_y)/(k + hardening)` (capped at
//! `max_sinkage`), so the force follows the hardening line. Plastic depth is never undone:
//! when the foot lifts off, the footprint (tip position, depth, a radius of 1.5 r) is stored
//! and a later foot landing in it meets the lowered ground. The 512 most recent footprints are
//! kept (older ones lie far behind the robot).
//!
//! # Friction: regularised Coulomb with stick–slip
//! A tangential spring (the "bristle": rubber tip and surface compliance) of stiffness k_t
//! and damping c_t is stretched by the tip's tangential motion while it sticks:
//! `F_t = −k_t·s − c_t·v_t`, `ṡ = v_t`. When |F_t| would exceed μ·N the contact slides: F_t is
//! capped at μ·N and the spring is reset to that length. μ is the static coefficient while
//! the contact sticks, the kinetic one while it slides faster than `slip_velocity`
//! (μ_k < μ_s gives stick–slip), plus `touchdown_catch` during `catch_time` after touchdown
//! (a carpet's pile hooking the tip). This replaces the usual viscous regularisation
//! F = μN·v/v_ε, whose slope μN/v_ε on a 25 g tibia is what made explicit integration step-size
//! sensitive; the stick spring has a physical, moderate stiffness instead.
//!
//! # Layer: vegetation or loose material
//! A layer of thickness H above the undisturbed surface drags on a foot inside it with
//! `F = −φ·(c_v·v + F_dry·v/√(|v|² + v_d²))`, v the tip velocity (3-D), φ ∈ [0, 1] the immersed
//! fraction `(z_u + H − z_tip)/H`. A higher swing spends less of it immersed (less resistance),
//! a faster swing meets more viscous drag.

use crate::rng::Rng;
use crate::terrain::{ReliefSpec, Surface, Terrain};

/// Per-foot contact state carried between steps.
#[derive(Clone, Copy, Debug, Default)]
pub struct FootContact {
    /// Tip touching the ground.
    pub in_contact: bool,
    /// Stick-spring extension in world x–y, m.
    pub spring: [f64; 2],
    /// Sliding faster than the slip velocity.
    pub slipping: bool,
    /// Plastic depth under the foot, m.
    pub plastic_depth: f64,
    /// Time of the last touchdown, s.
    pub touchdown_s: f64,
    /// Cumulative tangential travel while in contact, m.
    pub slip_distance_m: f64,
}

/// What the contact law produced this step.
#[derive(Clone, Copy, Debug, Default)]
pub struct ContactResult {
    /// Total force on the foot in the world frame, N.
    pub force_in_world: [f64; 3],
    /// Point of application (the tip), world, m.
    pub tip_in_world: [f64; 3],
    /// Normal force, N.
    pub normal_force: f64,
    /// Tangential tip speed while in contact, m/s.
    pub slip_speed: f64,
    /// Depth of the tip below the undisturbed surface (0 above it), m.
    pub sinkage: f64,
}

#[derive(Clone, Copy, Debug)]
struct Footprint {
    x: f64,
    y: f64,
    depth: f64,
    radius: f64,
}

#[derive(Clone, Copy, Debug)]
struct ReliefField {
    spec: ReliefSpec,
    waves: [(f64, f64, f64); 3], // (kx, ky, phase)
    seed: u64,
}

/// The ground: terrain, its seeded relief and the footprints left on it.
#[derive(Clone, Debug)]
pub struct Ground {
    terrain: Terrain,
    relief: Vec<Option<ReliefField>>,
    footprints: Vec<Footprint>,
    next_footprint: usize,
}

const MAX_FOOTPRINTS: usize = 512;

fn hash3(a: i64, b: i64, seed: u64) -> u64 {
    let mut r = Rng::new(
        seed ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
    );
    r.next_u64()
}

impl Ground {
    /// A fresh (footprint-free) ground for `terrain`, relief seeded by `seed`.
    pub fn new(terrain: Terrain, seed: u64) -> Self {
        let relief = terrain
            .patches
            .iter()
            .enumerate()
            .map(|(i, (_, s))| {
                s.relief.map(|spec| {
                    let mut rng = Rng::new(seed, 1000 + i as u64);
                    let mut waves = [(0.0, 0.0, 0.0); 3];
                    for (w, scale) in waves.iter_mut().zip([1.0, 0.7, 1.4]) {
                        let dir = rng.range(0.0, core::f64::consts::TAU);
                        let k = core::f64::consts::TAU / (spec.wavelength * scale);
                        *w = (
                            k * dir.cos(),
                            k * dir.sin(),
                            rng.range(0.0, core::f64::consts::TAU),
                        );
                    }
                    ReliefField {
                        spec,
                        waves,
                        seed: seed ^ (0xA5A5_0000 + i as u64),
                    }
                })
            })
            .collect();
        Ground {
            terrain,
            relief,
            footprints: Vec::new(),
            next_footprint: 0,
        }
    }

    /// The terrain.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    fn patch_index(&self, x: f64) -> usize {
        let mut idx = 0;
        for (i, (start, _)) in self.terrain.patches.iter().enumerate() {
            if x >= *start {
                idx = i;
            } else {
                break;
            }
        }
        idx
    }

    /// The surface parameters at (x, ·).
    pub fn surface_at(&self, x: f64) -> &Surface {
        &self.terrain.patches[self.patch_index(x)].1
    }

    /// Undisturbed surface height (relief and holes, no footprints), m.
    pub fn undisturbed_height(&self, x: f64, y: f64) -> f64 {
        let Some(Some(f)) = self.relief.get(self.patch_index(x)) else {
            return 0.0;
        };
        let mut h = 0.0;
        for (kx, ky, ph) in f.waves {
            h += (kx * x + ky * y + ph).sin();
        }
        h *= f.spec.amplitude / 3.0;
        if f.spec.hole_density > 0.0 && f.spec.hole_radius > 0.0 && f.spec.hole_depth > 0.0 {
            let cell = 1.0 / f.spec.hole_density.sqrt();
            let (ci, cj) = ((x / cell).floor() as i64, (y / cell).floor() as i64);
            let mut deepest: f64 = 0.0;
            for di in -1..=1 {
                for dj in -1..=1 {
                    let (i, j) = (ci + di, cj + dj);
                    let r = hash3(i, j, f.seed);
                    let u1 = (r >> 11) as f64 / (1u64 << 53) as f64;
                    let u2 = ((r.rotate_left(29)) >> 11) as f64 / (1u64 << 53) as f64;
                    let hx = (i as f64 + u1) * cell;
                    let hy = (j as f64 + u2) * cell;
                    let d2 = (x - hx).powi(2) + (y - hy).powi(2);
                    let r2 = f.spec.hole_radius * f.spec.hole_radius;
                    if d2 < r2 {
                        deepest = deepest.max(f.spec.hole_depth * (1.0 - d2 / r2));
                    }
                }
            }
            h -= deepest;
        }
        h
    }

    fn footprint_depth(&self, x: f64, y: f64) -> f64 {
        let mut d: f64 = 0.0;
        for f in &self.footprints {
            let r2 = (x - f.x).powi(2) + (y - f.y).powi(2);
            if r2 < f.radius * f.radius {
                d = d.max(f.depth);
            }
        }
        d
    }

    /// Ground height including footprints, m.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.undisturbed_height(x, y) - self.footprint_depth(x, y)
    }

    fn store_footprint(&mut self, fp: Footprint) {
        if self.footprints.len() < MAX_FOOTPRINTS {
            self.footprints.push(fp);
        } else {
            self.footprints[self.next_footprint] = fp;
            self.next_footprint = (self.next_footprint + 1) % MAX_FOOTPRINTS;
        }
    }

    /// Number of footprints currently stored.
    pub fn footprint_count(&self) -> usize {
        self.footprints.len()
    }

    /// Evaluate the contact law for one foot (sphere centre `centre`, radius `radius`, tip
    /// velocity `tip_vel`, all world frame, SI) over a step `dt` at time `time_s`.
    pub fn foot_force(
        &mut self,
        state: &mut FootContact,
        centre: [f64; 3],
        radius: f64,
        tip_vel: [f64; 3],
        dt: f64,
        time_s: f64,
    ) -> ContactResult {
        let tip = [centre[0], centre[1], centre[2] - radius];
        let surf = *self.surface_at(tip[0]);
        let z_u = self.undisturbed_height(tip[0], tip[1]);
        let mut out = ContactResult {
            tip_in_world: tip,
            sinkage: (z_u - tip[2]).max(0.0),
            ..ContactResult::default()
        };
        let mut force = [0.0; 3];

        // Layer drag (acts whether or not the tip touches the ground).
        if let Some(layer) = surf.layer {
            let phi = ((z_u + layer.height - tip[2]) / layer.height).clamp(0.0, 1.0);
            if phi > 0.0 {
                let speed2 = tip_vel.iter().map(|v| v * v).sum::<f64>();
                let reg = 1.0 / (speed2 + layer.dry_velocity * layer.dry_velocity).sqrt();
                for k in 0..3 {
                    force[k] -= phi * (layer.viscous * tip_vel[k] + layer.dry * tip_vel[k] * reg);
                }
            }
        }

        let fp_depth = self.footprint_depth(tip[0], tip[1]);
        let depth_under = if state.in_contact {
            state.plastic_depth.max(fp_depth)
        } else {
            fp_depth
        };
        let g = surf.ground;
        let mut delta = z_u - depth_under - tip[2];
        if delta <= 0.0 {
            if state.in_contact {
                self.lift_off(state, tip, radius);
            }
            out.force_in_world = force;
            return out;
        }
        if !state.in_contact {
            state.in_contact = true;
            state.touchdown_s = time_s;
            state.spring = [0.0; 2];
            state.slipping = false;
        }
        state.plastic_depth = depth_under;
        // Plastic flow by return mapping.
        let n_yield = g.yield_force + g.hardening * state.plastic_depth;
        if g.stiffness * delta > n_yield && state.plastic_depth < g.max_sinkage {
            let inc = (g.stiffness * delta - n_yield) / (g.stiffness + g.hardening);
            let new_depth = (state.plastic_depth + inc).min(g.max_sinkage);
            delta -= new_depth - state.plastic_depth;
            state.plastic_depth = new_depth;
        }
        let normal = (g.stiffness * delta - g.damping * tip_vel[2]).max(0.0);
        force[2] += normal;
        out.normal_force = normal;

        // Friction with an elastic stick phase.
        let f = surf.friction;
        let vt = [tip_vel[0], tip_vel[1]];
        let speed_t = vt[0].hypot(vt[1]);
        state.spring[0] += vt[0] * dt;
        state.spring[1] += vt[1] * dt;
        let mut ft = [
            -f.stiffness * state.spring[0] - f.damping * vt[0],
            -f.stiffness * state.spring[1] - f.damping * vt[1],
        ];
        let catch = if time_s - state.touchdown_s < f.catch_time {
            f.touchdown_catch
        } else {
            0.0
        };
        let mu = if state.slipping {
            f.kinetic
        } else {
            f.static_coefficient + catch
        };
        let limit = mu * normal;
        let mag = ft[0].hypot(ft[1]);
        if mag > limit {
            let scale = if mag > 0.0 { limit / mag } else { 0.0 };
            ft = [ft[0] * scale, ft[1] * scale];
            // Spring reset to the length that carries the capped force.
            state.spring = [-ft[0] / f.stiffness, -ft[1] / f.stiffness];
            state.slipping = speed_t > f.slip_velocity;
        } else {
            state.slipping = false;
        }
        force[0] += ft[0];
        force[1] += ft[1];
        state.slip_distance_m += speed_t * dt;
        out.slip_speed = speed_t;
        out.force_in_world = force;
        out
    }

    fn lift_off(&mut self, state: &mut FootContact, tip: [f64; 3], radius: f64) {
        if state.plastic_depth > 1e-5 {
            self.store_footprint(Footprint {
                x: tip[0],
                y: tip[1],
                depth: state.plastic_depth,
                radius: 1.5 * radius,
            });
        }
        state.in_contact = false;
        state.plastic_depth = 0.0;
        state.spring = [0.0; 2];
        state.slipping = false;
    }
}
