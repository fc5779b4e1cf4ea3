//! Command-line changes to a robot map, and writing the changed map back out.
//!
//! [`MapOverrides`] edits the map *file* (its TOML table) before it is validated, so that an
//! override is checked exactly as the same field written in the file would be, and
//! [`MapSource::edited_toml`] gives the file a user can save (`replay --write-map`) to stop
//! repeating the overrides. Comments of the original file are not kept.
//!
//! ```
//! use terrastride_logs::overrides::{MapOverrides, MapSource};
//!
//! let src = MapSource::builtin("quadruped").unwrap();
//! let o = MapOverrides {
//!     period_s: Some((0.1, 2.0)),
//!     offsets_deg: vec![("FR".into(), 170.0)],
//!     sections_deg: vec![(None, -90.0, 54.0)],
//!     ..MapOverrides::default()
//! };
//! let map = src.resolve(&o).unwrap();
//! assert_eq!(map.legs[1].offset_deg, 170.0);
//! assert!((map.legs[3].sections.swing_deg() - 144.0).abs() < 1e-9);
//! assert!((map.reference.phase.min_period_s - 0.1).abs() < 1e-12);
//! ```

use std::path::Path;

use terrastride_core::phase::SweepDirection;
use toml::{Table, Value};

use crate::map::{MapError, PHANTOMX_MAP_TOML, QUADRUPED_MAP_TOML, RobotMap, Signal};

/// Changes to a map, as given on the command line.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MapOverrides {
    /// `reference.joint`, and `reference.signal` when given.
    pub reference: Option<(String, Option<Signal>)>,
    /// `reference.forward`.
    pub forward: Option<SweepDirection>,
    /// `reference.min_period_s` and `max_period_s`, s.
    pub period_s: Option<(f64, f64)>,
    /// `legs[name].offset_deg`, degrees.
    pub offsets_deg: Vec<(String, f64)>,
    /// Lift-off and touchdown, degrees: for one leg by name, or every leg (`None`). Applied
    /// in order, so a later one for a leg wins.
    pub sections_deg: Vec<(Option<String>, f64, f64)>,
}

impl MapOverrides {
    /// Whether nothing is changed.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// A map's TOML source and where it came from.
#[derive(Clone, Debug)]
pub struct MapSource {
    /// The TOML text.
    pub text: String,
    /// A path or `builtin:NAME`, for errors.
    pub origin: String,
}

impl MapSource {
    /// A built-in map (`phantomx`, `quadruped`).
    pub fn builtin(name: &str) -> Option<Self> {
        let text = match name {
            "phantomx" => PHANTOMX_MAP_TOML,
            "quadruped" => QUADRUPED_MAP_TOML,
            _ => return None,
        };
        Some(Self {
            text: text.to_string(),
            origin: format!("builtin:{name}"),
        })
    }

    /// A map file.
    pub fn file(path: &Path) -> Result<Self, MapError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
            origin: origin.clone(),
            source,
        })?;
        Ok(Self { text, origin })
    }

    /// The validated map with the overrides applied.
    pub fn resolve(&self, o: &MapOverrides) -> Result<RobotMap, MapError> {
        if o.is_empty() {
            return RobotMap::from_toml_str(&self.text, &self.origin);
        }
        let text = self.edited_toml(o)?;
        RobotMap::from_toml_str(
            &text,
            &format!("{} with the command line's changes", self.origin),
        )
    }

    /// The map file with the overrides applied, as TOML text.
    pub fn edited_toml(&self, o: &MapOverrides) -> Result<String, MapError> {
        let mut t: Table = self.text.parse().map_err(|source| MapError::Parse {
            origin: self.origin.clone(),
            source: Box::new(source),
        })?;
        let bad = |field: &str, reason: String| MapError::Invalid {
            origin: self.origin.clone(),
            field: field.to_string(),
            reason,
        };
        if o.reference.is_some() || o.forward.is_some() || o.period_s.is_some() {
            let r = table_mut(&mut t, "reference")
                .ok_or_else(|| bad("reference", "is not a table".into()))?;
            if let Some((joint, signal)) = &o.reference {
                r.insert("joint".into(), Value::String(joint.clone()));
                if let Some(s) = signal {
                    r.insert("signal".into(), Value::String(s.name().into()));
                }
            }
            if let Some(f) = o.forward {
                let name = match f {
                    SweepDirection::Increasing => "increasing",
                    SweepDirection::Decreasing => "decreasing",
                };
                r.insert("forward".into(), Value::String(name.into()));
            }
            if let Some((lo, hi)) = o.period_s {
                r.insert("min_period_s".into(), Value::Float(lo));
                r.insert("max_period_s".into(), Value::Float(hi));
            }
        }
        // Sections: the last all-legs entry replaces every leg's, then per-leg entries after
        // it apply in order.
        let last_all = o.sections_deg.iter().rposition(|s| s.0.is_none());
        if let Some(i) = last_all {
            let (_, lift, touch) = o.sections_deg[i];
            let mut s = Table::new();
            s.insert("lift_off_deg".into(), Value::Float(lift));
            s.insert("touchdown_deg".into(), Value::Float(touch));
            t.insert("sections".into(), Value::Table(s));
        }
        let per_leg = &o.sections_deg[last_all.map_or(0, |i| i + 1)..];
        let legs = t
            .get_mut("legs")
            .and_then(Value::as_array_mut)
            .ok_or_else(|| bad("legs", "is not an array of tables".into()))?;
        if last_all.is_some() {
            for l in legs.iter_mut().filter_map(Value::as_table_mut) {
                l.remove("lift_off_deg");
                l.remove("touchdown_deg");
            }
        }
        let names: Vec<String> = legs
            .iter()
            .filter_map(|l| l.get("name").and_then(Value::as_str).map(String::from))
            .collect();
        let origin = &self.origin;
        let leg_named = |legs: &'_ mut Vec<Value>, name: &str, what: &str| {
            legs.iter_mut()
                .filter_map(Value::as_table_mut)
                .find(|l| l.get("name").and_then(Value::as_str) == Some(name))
                .ok_or_else(|| MapError::Invalid {
                    origin: origin.clone(),
                    field: what.to_string(),
                    reason: format!("no leg named {name:?} (legs: {})", names.join(", ")),
                })
                .map(|_| ())
        };
        for (leg, deg) in &o.offsets_deg {
            leg_named(legs, leg, "--offset")?;
            set_leg(legs, leg, &[("offset_deg", *deg)]);
        }
        for (leg, lift, touch) in per_leg {
            let Some(name) = leg else { continue };
            leg_named(legs, name, "--sections")?;
            set_leg(
                legs,
                name,
                &[("lift_off_deg", *lift), ("touchdown_deg", *touch)],
            );
        }
        Ok(t.to_string())
    }
}

fn set_leg(legs: &mut [Value], name: &str, fields: &[(&str, f64)]) {
    if let Some(l) = legs
        .iter_mut()
        .filter_map(Value::as_table_mut)
        .find(|l| l.get("name").and_then(Value::as_str) == Some(name))
    {
        for (k, v) in fields {
            l.insert((*k).into(), Value::Float(*v));
        }
    }
}

fn table_mut<'a>(t: &'a mut Table, key: &str) -> Option<&'a mut Table> {
    t.get_mut(key).and_then(Value::as_table_mut)
}
