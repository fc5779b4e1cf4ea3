//! Write telemetry as a long-format CSV log (`time_s,joint,kind,value`), as
//! `terrastride walk --csv` does, readable with the built-in PhantomX map: servo loads and
//! positions, goals, and (from a simulator's ground truth) each foot's normal force.
//!
//! Precision: times with 6 decimals (1 µs), loads and angles with 6 decimals (10⁻⁶ N·m,
//! 10⁻⁶ rad). The rounding error of a value is at most half of that, far below one AX-12A
//! step (1.5/1023 N·m, 5.1·10⁻³ rad), so a replay of a written log sees the same samples up
//! to 0.5 µs of time and 5·10⁻⁷ of value.

use std::io::Write;

use terrastride_core::telemetry::{JointRole, ServoSample};

/// A long-format CSV writer. Joint names are `<leg name>_<role>` (e.g. `LF_coxa`).
pub struct LongCsvWriter<W: Write> {
    out: W,
    legs: Vec<String>,
    rows: u64,
}

impl<W: Write> LongCsvWriter<W> {
    /// A writer for legs named `legs` (in leg order); writes the header at once.
    pub fn new(mut out: W, legs: Vec<String>) -> std::io::Result<Self> {
        writeln!(
            out,
            "# terrastride long-format telemetry: SI units (s, N·m, rad)"
        )?;
        writeln!(out, "time_s,joint,kind,value")?;
        Ok(Self { out, legs, rows: 0 })
    }

    fn joint(&self, leg: usize, role: JointRole) -> String {
        let name = self.legs.get(leg).map_or("?", String::as_str);
        format!("{name}_{}", role.name())
    }

    /// One servo reading: a `load` row and, if the reading has one, a `position` row.
    pub fn servo(&mut self, s: &ServoSample) -> std::io::Result<()> {
        let j = self.joint(usize::from(s.leg), s.joint);
        writeln!(self.out, "{:.6},{j},load,{:.6}", s.time_s, s.load_nm)?;
        self.rows += 1;
        if s.position_rad.is_finite() {
            writeln!(
                self.out,
                "{:.6},{j},position,{:.6}",
                s.time_s, s.position_rad
            )?;
            self.rows += 1;
        }
        Ok(())
    }

    /// Goal positions of every leg at `time_s`: `[coxa, femur, tibia]` per leg, rad.
    pub fn goals(&mut self, time_s: f64, goals_rad: &[[f64; 3]]) -> std::io::Result<()> {
        for (leg, g) in goals_rad.iter().enumerate() {
            for role in JointRole::ALL {
                let j = self.joint(leg, role);
                writeln!(self.out, "{time_s:.6},{j},goal,{:.6}", g[role.index()])?;
                self.rows += 1;
            }
        }
        Ok(())
    }

    /// Each foot's normal ground force at `time_s`, N, in leg order: a `<leg>_foot,contact`
    /// row per leg (the built-in PhantomX map reads it as the leg's stance signal).
    pub fn feet(&mut self, time_s: f64, normal_forces_n: &[f64]) -> std::io::Result<()> {
        for (leg, f) in normal_forces_n.iter().enumerate() {
            let name = self.legs.get(leg).map_or("?", String::as_str);
            writeln!(self.out, "{time_s:.6},{name}_foot,contact,{f:.4}")?;
            self.rows += 1;
        }
        Ok(())
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flush and return the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}
