//! Terrains as data: physical parameters with units, validated, with four built in.
//!
//! A terrain file is TOML. A *uniform* terrain has the tables `[ground]`, `[friction]` and,
//! optionally, `[layer]` (vegetation or loose material above the ground) and `[relief]`
//! (uneven ground: a smooth height field and holes). A *course* is a terrain made of patches
//! along world x: `[[patches]]` each with `start_x` (m) and either `builtin = "grass"`,
//! `file = "gravel.toml"` (a uniform terrain file, relative to the course file's folder) or
//! its own `[patches.ground]`, `[patches.friction]`, ... tables, and optionally a `name`
//! (default: the built-in's or the file's terrain name, else `patch N`). Every quantity is SI; the unit is
//! part of each field's documentation below and in the built-in files (`terrains/*.toml`).
//!
//! What the parameters mean physically is documented in [`crate::contact`], which implements
//! the foot–terrain law they feed.

use serde::Deserialize;

use terrastride_gait::error::InvalidField;

use crate::error::TerrainError;

/// Load-bearing ground: elastic-plastic normal response.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundSpec {
    /// Elastic normal stiffness of the foot contact, N/m.
    pub stiffness: f64,
    /// Normal damping, N·s/m (acts only while compressing or unloading, never pulls).
    pub damping: f64,
    /// Normal force at which the ground starts to yield plastically, N (use a large value
    /// for hard ground).
    pub yield_force: f64,
    /// Growth of the yield force with plastic depth (work hardening), N/m.
    pub hardening: f64,
    /// Largest plastic depth a footprint can reach, m.
    pub max_sinkage: f64,
}

/// Foot–ground friction: regularised Coulomb with an elastic stick phase.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionSpec {
    /// Static coefficient (stick limit), dimensionless.
    #[serde(rename = "static")]
    pub static_coefficient: f64,
    /// Kinetic coefficient (while slipping), dimensionless, ≤ static.
    pub kinetic: f64,
    /// Tangential stiffness of the stuck contact (rubber tip and surface), N/m.
    pub stiffness: f64,
    /// Tangential damping while stuck, N·s/m.
    pub damping: f64,
    /// Sliding speed above which the contact counts as slipping, m/s.
    pub slip_velocity: f64,
    /// Extra static coefficient during `catch_time` after touchdown (a carpet's pile grabbing
    /// the foot tip), dimensionless.
    #[serde(default)]
    pub touchdown_catch: f64,
    /// Duration of the touchdown catch, s.
    #[serde(default)]
    pub catch_time: f64,
}

/// Vegetation (grass stems) or a loose layer (mulch) above the ground that resists a foot
/// moving through it.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerSpec {
    /// Layer thickness above the ground surface, m.
    pub height: f64,
    /// Viscous drag on a fully immersed foot, N·s/m.
    pub viscous: f64,
    /// Velocity-independent (dry) drag on a fully immersed foot, N.
    pub dry: f64,
    /// Speed over which the dry drag is regularised to zero at rest, m/s.
    pub dry_velocity: f64,
}

/// Uneven ground.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReliefSpec {
    /// Amplitude of the smooth height field, m.
    #[serde(default)]
    pub amplitude: f64,
    /// Dominant wavelength of the height field, m.
    #[serde(default = "default_wavelength")]
    pub wavelength: f64,
    /// Mean number of holes per square metre.
    #[serde(default)]
    pub hole_density: f64,
    /// Hole radius, m.
    #[serde(default)]
    pub hole_radius: f64,
    /// Hole depth at its centre, m.
    #[serde(default)]
    pub hole_depth: f64,
}

fn default_wavelength() -> f64 {
    0.3
}

/// The physical description of one kind of ground.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Normal response.
    pub ground: GroundSpec,
    /// Friction.
    pub friction: FrictionSpec,
    /// Vegetation / loose layer, if any.
    pub layer: Option<LayerSpec>,
    /// Unevenness, if any.
    pub relief: Option<ReliefSpec>,
}

/// A validated terrain: patches of surfaces along world x (one patch for a uniform terrain).
#[derive(Clone, Debug, PartialEq)]
pub struct Terrain {
    /// Name (from the file, or the built-in's).
    pub name: String,
    /// `(start_x in m, surface)`, sorted by start; the first patch extends to −∞.
    pub patches: Vec<(f64, Surface)>,
    /// Each patch's name, in the order of `patches` (a uniform terrain's is its name).
    pub patch_names: Vec<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSurface {
    ground: Option<GroundSpec>,
    friction: Option<FrictionSpec>,
    layer: Option<LayerSpec>,
    relief: Option<ReliefSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPatch {
    start_x: f64,
    name: Option<String>,
    builtin: Option<String>,
    file: Option<String>,
    ground: Option<GroundSpec>,
    friction: Option<FrictionSpec>,
    layer: Option<LayerSpec>,
    relief: Option<ReliefSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTerrain {
    name: String,
    #[serde(default)]
    #[allow(dead_code)]
    description: String,
    ground: Option<GroundSpec>,
    friction: Option<FrictionSpec>,
    layer: Option<LayerSpec>,
    relief: Option<ReliefSpec>,
    #[serde(default)]
    patches: Vec<RawPatch>,
}

/// Built-in terrain names.
pub const BUILTIN_NAMES: [&str; 4] = ["concrete", "carpet", "grass", "mulch"];

fn builtin_text(name: &str) -> Option<&'static str> {
    match name {
        "concrete" => Some(include_str!("terrains/concrete.toml")),
        "carpet" => Some(include_str!("terrains/carpet.toml")),
        "grass" => Some(include_str!("terrains/grass.toml")),
        "mulch" => Some(include_str!("terrains/mulch.toml")),
        _ => None,
    }
}

/// The TOML text of the built-in terrain `name`, which [`Terrain::builtin`] parses.
pub fn builtin_toml(name: &str) -> Result<&'static str, TerrainError> {
    builtin_text(name).ok_or_else(|| TerrainError::UnknownBuiltin {
        name: name.to_string(),
        known: BUILTIN_NAMES.join(", "),
    })
}

impl Terrain {
    /// A built-in terrain by name (`concrete`, `carpet`, `grass`, `mulch`).
    pub fn builtin(name: &str) -> Result<Terrain, TerrainError> {
        Terrain::from_toml_str(builtin_toml(name)?, &format!("builtin:{name}"))
    }

    /// Load a terrain file (a course's `file` patches relative to its folder).
    pub fn from_file(path: &std::path::Path) -> Result<Terrain, TerrainError> {
        let text = std::fs::read_to_string(path).map_err(|source| TerrainError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Terrain::parse(&text, &path.display().to_string(), path.parent())
    }

    /// Parse and validate terrain TOML; `origin` names the source in errors. A course's
    /// `file` patches are refused here (there is no folder to find them in): load the course
    /// with [`Terrain::from_file`].
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Terrain, TerrainError> {
        Terrain::parse(text, origin, None)
    }

    fn parse(
        text: &str,
        origin: &str,
        folder: Option<&std::path::Path>,
    ) -> Result<Terrain, TerrainError> {
        let raw: RawTerrain = toml::from_str(text).map_err(|source| TerrainError::Parse {
            origin: origin.to_string(),
            source: Box::new(source),
        })?;
        let mut patches: Vec<(f64, Surface, String)> = Vec::new();
        let uniform = RawSurface {
            ground: raw.ground,
            friction: raw.friction,
            layer: raw.layer,
            relief: raw.relief,
        };
        let has_uniform = uniform.ground.is_some() || uniform.friction.is_some();
        if raw.patches.is_empty() {
            patches.push((
                f64::NEG_INFINITY,
                surface(uniform, origin, "")?,
                raw.name.clone(),
            ));
        } else {
            if has_uniform {
                return Err(TerrainError::Invalid(InvalidField::new(
                    origin,
                    "patches".to_string(),
                    f64::NAN,
                    "a course has [[patches]] only, no top-level [ground]/[friction]",
                )));
            }
            for (i, p) in raw.patches.into_iter().enumerate() {
                let prefix = format!("patches[{i}].");
                if !p.start_x.is_finite() {
                    return Err(TerrainError::Invalid(InvalidField::new(
                        origin,
                        format!("{prefix}start_x"),
                        p.start_x,
                        "must be finite (m)",
                    )));
                }
                let given = |what: &str| {
                    TerrainError::Invalid(InvalidField::new(
                        origin,
                        format!("{prefix}{what}"),
                        f64::NAN,
                        "give one of `builtin`, `file` or the surface tables",
                    ))
                };
                let tables = p.ground.is_some() || p.friction.is_some() || p.layer.is_some();
                let (mut s, default_name) = match (p.builtin, p.file) {
                    (Some(_), Some(_)) => return Err(given("file")),
                    (Some(_), None) | (None, Some(_)) if tables => return Err(given("builtin")),
                    (Some(name), None) => {
                        let t = Terrain::builtin(&name)?;
                        (t.patches[0].1, name)
                    }
                    (None, Some(file)) => {
                        let Some(folder) = folder else {
                            return Err(TerrainError::Invalid(InvalidField::new(
                                origin,
                                format!("{prefix}file"),
                                f64::NAN,
                                "a file patch needs the course loaded from a file",
                            )));
                        };
                        let t = Terrain::from_file(&folder.join(&file))?;
                        if t.patches.len() != 1 {
                            return Err(TerrainError::Invalid(InvalidField::new(
                                origin,
                                format!("{prefix}file"),
                                t.patches.len() as f64,
                                "must be a uniform terrain, not a course (patches)",
                            )));
                        }
                        (t.patches[0].1, t.name)
                    }
                    (None, None) => (
                        surface(
                            RawSurface {
                                ground: p.ground,
                                friction: p.friction,
                                layer: p.layer,
                                relief: p.relief,
                            },
                            origin,
                            &prefix,
                        )?,
                        format!("patch {}", i + 1),
                    ),
                };
                // A built-in's or a file's ground, with relief of the course's own.
                if let Some(r) = p.relief {
                    s.relief = Some(r);
                }
                patches.push((p.start_x, s, p.name.unwrap_or(default_name)));
            }
            patches.sort_by(|a, b| a.0.total_cmp(&b.0));
            patches[0].0 = f64::NEG_INFINITY;
        }
        Ok(Terrain {
            name: raw.name,
            patch_names: patches.iter().map(|p| p.2.clone()).collect(),
            patches: patches.into_iter().map(|(x, s, _)| (x, s)).collect(),
        })
    }

    /// Index of the patch at world x (m): the last whose `start_x` is at or before it.
    pub fn patch_at(&self, x: f64) -> usize {
        self.patches
            .iter()
            .rposition(|(start, _)| x >= *start)
            .unwrap_or(0)
    }

    /// The surface at world x (m).
    pub fn surface_at(&self, x: f64) -> &Surface {
        let mut s = &self.patches[0].1;
        for (start, surf) in &self.patches {
            if x >= *start {
                s = surf;
            } else {
                break;
            }
        }
        s
    }
}

fn surface(raw: RawSurface, origin: &str, prefix: &str) -> Result<Surface, TerrainError> {
    let missing = |table: &str| TerrainError::Missing {
        origin: origin.to_string(),
        field: format!("{prefix}{table}"),
    };
    let ground = raw.ground.ok_or_else(|| missing("ground"))?;
    let friction = raw.friction.ok_or_else(|| missing("friction"))?;
    let check = |field: &str, v: f64, ok: bool, reason: &str| {
        if v.is_finite() && ok {
            Ok(())
        } else {
            Err(TerrainError::Invalid(InvalidField::new(
                origin,
                format!("{prefix}{field}"),
                v,
                reason,
            )))
        }
    };
    let g = ground;
    check(
        "ground.stiffness",
        g.stiffness,
        g.stiffness > 0.0,
        "must be > 0 (N/m)",
    )?;
    check(
        "ground.damping",
        g.damping,
        g.damping >= 0.0,
        "must be >= 0 (N·s/m)",
    )?;
    check(
        "ground.yield_force",
        g.yield_force,
        g.yield_force > 0.0,
        "must be > 0 (N)",
    )?;
    check(
        "ground.hardening",
        g.hardening,
        g.hardening >= 0.0,
        "must be >= 0 (N/m)",
    )?;
    check(
        "ground.max_sinkage",
        g.max_sinkage,
        (0.0..=0.2).contains(&g.max_sinkage),
        "must be in [0, 0.2] (m)",
    )?;
    let f = friction;
    check(
        "friction.static",
        f.static_coefficient,
        (0.0..=3.0).contains(&f.static_coefficient),
        "must be in [0, 3]",
    )?;
    check(
        "friction.kinetic",
        f.kinetic,
        f.kinetic >= 0.0 && f.kinetic <= f.static_coefficient,
        "must be in [0, static]",
    )?;
    check(
        "friction.stiffness",
        f.stiffness,
        f.stiffness > 0.0,
        "must be > 0 (N/m)",
    )?;
    check(
        "friction.damping",
        f.damping,
        f.damping >= 0.0,
        "must be >= 0 (N·s/m)",
    )?;
    check(
        "friction.slip_velocity",
        f.slip_velocity,
        f.slip_velocity > 0.0,
        "must be > 0 (m/s)",
    )?;
    check(
        "friction.touchdown_catch",
        f.touchdown_catch,
        f.touchdown_catch >= 0.0,
        "must be >= 0",
    )?;
    check(
        "friction.catch_time",
        f.catch_time,
        f.catch_time >= 0.0,
        "must be >= 0 (s)",
    )?;
    if let Some(l) = raw.layer {
        check("layer.height", l.height, l.height > 0.0, "must be > 0 (m)")?;
        check(
            "layer.viscous",
            l.viscous,
            l.viscous >= 0.0,
            "must be >= 0 (N·s/m)",
        )?;
        check("layer.dry", l.dry, l.dry >= 0.0, "must be >= 0 (N)")?;
        check(
            "layer.dry_velocity",
            l.dry_velocity,
            l.dry_velocity > 0.0,
            "must be > 0 (m/s)",
        )?;
    }
    if let Some(r) = raw.relief {
        check(
            "relief.amplitude",
            r.amplitude,
            r.amplitude >= 0.0,
            "must be >= 0 (m)",
        )?;
        check(
            "relief.wavelength",
            r.wavelength,
            r.wavelength > 0.0,
            "must be > 0 (m)",
        )?;
        check(
            "relief.hole_density",
            r.hole_density,
            (0.0..=1000.0).contains(&r.hole_density),
            "must be in [0, 1000] (1/m²)",
        )?;
        check(
            "relief.hole_radius",
            r.hole_radius,
            r.hole_radius >= 0.0,
            "must be >= 0 (m)",
        )?;
        check(
            "relief.hole_depth",
            r.hole_depth,
            r.hole_depth >= 0.0,
            "must be >= 0 (m)",
        )?;
    }
    Ok(Surface {
        ground,
        friction,
        layer: raw.layer,
        relief: raw.relief,
    })
}
