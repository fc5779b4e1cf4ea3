//! The robot map argument shared by the commands that read a robot's joints (`replay`,
//! `compare`, `ros2`).

use std::path::Path;

use anyhow::Context;
use terrastride_logs::overrides::MapSource;

/// A map argument: `builtin:NAME` or a TOML file.
pub(crate) fn map_source(arg: &str) -> anyhow::Result<MapSource> {
    if let Some(name) = arg.strip_prefix("builtin:") {
        return MapSource::builtin(name)
            .with_context(|| format!("no built-in map {name:?} (phantomx, quadruped)"));
    }
    Ok(MapSource::file(Path::new(arg))?)
}
