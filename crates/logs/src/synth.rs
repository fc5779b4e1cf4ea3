//! A synthetic quadruped log with known truth, for tests, benchmarks and demonstrations.
//!
//! [`SynthLog`] *generates* a wide-format CSV (the columns of the built-in quadruped map,
//! [`crate::map::QUADRUPED_MAP_TOML`]) row by row as it is read, so an hour at 1 kHz costs no
//! memory and no disk. The gait is a trot (legs FL, RR at 0°, FR, RL at 180°) whose period
//! runs linearly from `period_s` to `period_s · (1 + period_drift)` over the log:
//! `T(t) = T₀ (1 + a t)`, `a = drift / duration`, so the reference phase in turns is
//! `φ(t) = ln(1 + a t) / (a T₀)` (`t / T₀` without drift) and cycle `k` starts at
//! `t_k = (e^{a T₀ k} − 1) / a` ([`SynthLog::cycle_start_s`]).
//!
//! Signals of each leg, with ψ the leg's own phase in turns (φ + offset), and
//! `σ = (ψ − lift_off) mod 1` the step phase from the foot's lift-off (default lift-off 0,
//! stance share ½: the paper's sections):
//! * hip position `−A cos 2πψ` rad (minimum at ψ = 0: the cycle start; the forward sweep
//!   increases it), plus Gaussian noise;
//! * hip load (coxa role) `+0.4` N·m in swing (σ < 1 − stance share), `−1.2` N·m in support:
//!   so resistance 0.4 N·m and slippage 1/1.2 = 0.833 (N·m)⁻¹;
//! * knee load (femur role) `0.8` N·m in lift (the swing's first half), `2.0` N·m after:
//!   sinkage 2.0 N·m;
//! * abduction load 0.1 N·m (role ignored); loads get Gaussian noise too;
//! * with [`SynthConfig::contact_columns`], a foot contact flag per leg (`<leg>_contact`: 1 in
//!   support, 0 in swing), for stance detection.
//!
//! The four load levels are [`SynthLoads`], so that logs of different "terrains" differ in
//! known ways.
//!
//! Messiness, all optional: timestamp jitter, sample-and-hold (values update at
//! `servo_rate_hz` and repeat in between), rows dropped, rows duplicated, NaN cells, and a
//! gap of `gap_s` every `gap_every_s`.

use std::io::Read;

/// Legs of the quadruped map and their gait offsets, turns.
pub const LEGS: [(&str, f64); 4] = [("FL", 0.0), ("FR", 0.5), ("RL", 0.5), ("RR", 0.0)];
/// Resistance of the generated loads, N·m.
pub const TRUE_RESISTANCE_NM: f64 = 0.4;
/// Support load magnitude of the hip, N·m (slippage is its inverse).
pub const TRUE_SUPPORT_LOAD_NM: f64 = 1.2;
/// Sinkage of the generated loads, N·m.
pub const TRUE_SINKAGE_NM: f64 = 2.0;

/// The load levels of the generated log, N·m (see the [module documentation](self)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthLoads {
    /// Hip load in swing (the resistance).
    pub resistance_nm: f64,
    /// Hip load magnitude in support (slippage is its inverse); the hip pushes back, so the
    /// signed load is negative.
    pub support_nm: f64,
    /// Knee load in lift.
    pub lift_nm: f64,
    /// Knee load in lower and support (the sinkage).
    pub sinkage_nm: f64,
}

impl Default for SynthLoads {
    fn default() -> Self {
        Self {
            resistance_nm: TRUE_RESISTANCE_NM,
            support_nm: TRUE_SUPPORT_LOAD_NM,
            lift_nm: 0.8,
            sinkage_nm: TRUE_SINKAGE_NM,
        }
    }
}

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Length of the log, s.
    pub duration_s: f64,
    /// Logger rows per second (before drops), Hz.
    pub rate_hz: f64,
    /// Gait period at the start, s.
    pub period_s: f64,
    /// Fractional change of the period over the log (0.2: 20 % longer at the end).
    pub period_drift: f64,
    /// Hip swing amplitude, rad.
    pub amplitude_rad: f64,
    /// Standard deviation of the position noise, rad.
    pub position_noise_rad: f64,
    /// Standard deviation of the load noise, N·m.
    pub load_noise_nm: f64,
    /// Timestamp jitter, uniform ± this fraction of the row interval (< 0.5).
    pub jitter_frac: f64,
    /// Sample-and-hold: values change at this rate and repeat in between (`None`: every row).
    pub servo_rate_hz: Option<f64>,
    /// Probability that a row is dropped.
    pub drop_prob: f64,
    /// Probability that a row is written twice.
    pub duplicate_prob: f64,
    /// Probability that a cell is `NaN`.
    pub nan_prob: f64,
    /// A gap every this many seconds (0: none).
    pub gap_every_s: f64,
    /// Length of each gap, s.
    pub gap_s: f64,
    /// Seed of the noise and the messiness.
    pub seed: u64,
    /// Where the foot lifts off in the leg's phase, turns (−0.25: a quarter cycle before the
    /// hip's turning point).
    pub lift_off_turns: f64,
    /// Share of the cycle the foot is on the ground (0–1, exclusive).
    pub stance_share: f64,
    /// The load levels.
    pub loads: SynthLoads,
    /// Write a `<leg>_contact` column per leg (1 in support, 0 in swing).
    pub contact_columns: bool,
    /// Write a `body_speed` column, m/s: this mean speed, surging ±30 % twice a cycle (so
    /// every cycle walks exactly `speed · period`).
    pub speed_mps: Option<f64>,
}

impl Default for SynthConfig {
    /// One minute at 200 Hz, 1 s period, no drift, clean.
    fn default() -> Self {
        Self {
            duration_s: 60.0,
            rate_hz: 200.0,
            period_s: 1.0,
            period_drift: 0.0,
            amplitude_rad: 0.3,
            position_noise_rad: 0.0,
            load_noise_nm: 0.0,
            jitter_frac: 0.0,
            servo_rate_hz: None,
            drop_prob: 0.0,
            duplicate_prob: 0.0,
            nan_prob: 0.0,
            gap_every_s: 0.0,
            gap_s: 0.0,
            seed: 1,
            lift_off_turns: 0.0,
            stance_share: 0.5,
            loads: SynthLoads::default(),
            contact_columns: false,
            speed_mps: None,
        }
    }
}

/// The built-in quadruped map (TOML) with a foot "joint" per leg carrying the log's
/// `<leg>_contact` column as its contact signal: the map of a log written with
/// [`SynthConfig::contact_columns`].
pub fn quadruped_map_with_contacts_toml() -> String {
    let mut map = crate::map::QUADRUPED_MAP_TOML.to_string();
    map += "\n# Each foot's contact flag (1 on the ground): the legs' stance signal.\n";
    for (leg, _) in LEGS {
        map += &format!(
            "\n[[joints]]\nname = \"{leg}_foot\"\nleg = \"{leg}\"\nrole = \"ignore\"\ncontact = {{ column = \"{leg}_contact\" }}\n"
        );
    }
    map
}

/// A map's TOML with a `body` joint carrying the log's `body_speed` column (m/s) as the
/// body's speed: the map of a log written with [`SynthConfig::speed_mps`].
pub fn with_body_speed_toml(map: &str) -> String {
    format!(
        "{map}\n# The body's forward speed, m/s (odometry).\n\n[[joints]]\nname = \"body\"\nrole = \"ignore\"\nspeed = {{ column = \"body_speed\" }}\n"
    )
}

impl SynthConfig {
    /// A trot like a real quadruped's log: 3.3 Hz, a logger at 820 rows/s over servos that
    /// update at 50 Hz (sample-and-hold), current-like load noise (0.15 N·m), position noise,
    /// timestamp jitter; the foot lifts off a quarter cycle before the hip's turning point
    /// and is on the ground 60 % of the cycle; contact columns; 40 s.
    pub fn fast_trot(seed: u64) -> Self {
        Self {
            duration_s: 40.0,
            rate_hz: 820.0,
            period_s: 1.0 / 3.3,
            amplitude_rad: 0.25,
            position_noise_rad: 0.002,
            load_noise_nm: 0.15,
            jitter_frac: 0.2,
            servo_rate_hz: Some(50.0),
            lift_off_turns: -0.25,
            stance_share: 0.6,
            contact_columns: true,
            seed,
            ..Self::default()
        }
    }
}

/// The generator; implements [`Read`] (the CSV bytes).
pub struct SynthLog {
    cfg: SynthConfig,
    row: u64,
    rows: u64,
    buf: Vec<u8>,
    pos: usize,
    header_done: bool,
    rng: u64,
    /// Per signal: next update time and the held text.
    held: Vec<(f64, String)>,
}

/// Columns per leg: abd load, hip load, hip position, knee load, contact.
const PER_LEG: usize = 5;

impl SynthLog {
    /// A generator for `cfg`.
    pub fn new(cfg: SynthConfig) -> Self {
        let rows = (cfg.duration_s * cfg.rate_hz).max(0.0) as u64;
        Self {
            rng: cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
            cfg,
            row: 0,
            rows,
            buf: Vec::with_capacity(512),
            pos: 0,
            header_done: false,
            held: vec![(f64::NEG_INFINITY, String::new()); LEGS.len() * PER_LEG],
        }
    }

    /// The header line's columns (without contact columns).
    pub fn columns() -> Vec<String> {
        Self::columns_with(false)
    }

    /// The header line's columns of a log written with `cfg`.
    pub fn columns_of(cfg: &SynthConfig) -> Vec<String> {
        let mut c = Self::columns_with(cfg.contact_columns);
        if cfg.speed_mps.is_some() {
            c.push("body_speed".into());
        }
        c
    }

    /// The header line's columns, with or without the contact columns.
    pub fn columns_with(contact: bool) -> Vec<String> {
        let mut c = vec!["time_s".to_string()];
        for (leg, _) in LEGS {
            for s in [
                "abd_load",
                "hip_load",
                "hip_position",
                "knee_load",
                "contact",
            ] {
                if s != "contact" || contact {
                    c.push(format!("{leg}_{s}"));
                }
            }
        }
        c
    }

    /// The configuration.
    pub fn config(&self) -> &SynthConfig {
        &self.cfg
    }

    fn drift_rate(&self) -> f64 {
        self.cfg.period_drift / self.cfg.duration_s.max(1e-9)
    }

    /// The true reference phase at `t`, turns.
    pub fn phase_turns(&self, t: f64) -> f64 {
        let a = self.drift_rate();
        if a.abs() < 1e-12 {
            t / self.cfg.period_s
        } else {
            (a * t).ln_1p() / (a * self.cfg.period_s)
        }
    }

    /// When reference cycle `k` starts (φ = k), s.
    pub fn cycle_start_s(&self, k: f64) -> f64 {
        let a = self.drift_rate();
        if a.abs() < 1e-12 {
            k * self.cfg.period_s
        } else {
            (a * self.cfg.period_s * k).exp_m1() / a
        }
    }

    /// The true period of the cycle starting nearest to `t`, s.
    pub fn true_period_near(&self, t: f64) -> f64 {
        let k = self.phase_turns(t).round();
        self.cycle_start_s(k + 1.0) - self.cycle_start_s(k)
    }

    fn uniform(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 11) as f64 / (1u64 << 53) as f64
    }

    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn in_gap(&self, t: f64) -> bool {
        let c = &self.cfg;
        c.gap_every_s > 0.0 && c.gap_s > 0.0 && {
            let r = t.rem_euclid(c.gap_every_s);
            r >= c.gap_every_s - c.gap_s
        }
    }

    /// Generate the next row into `buf` (possibly nothing: dropped or in a gap).
    fn next_row(&mut self) {
        use std::fmt::Write;
        let i = self.row;
        self.row += 1;
        let dt = 1.0 / self.cfg.rate_hz;
        let jitter = (2.0 * self.uniform() - 1.0) * self.cfg.jitter_frac.clamp(0.0, 0.49) * dt;
        let t = i as f64 * dt + jitter;
        if self.in_gap(t) || self.uniform() < self.cfg.drop_prob {
            return;
        }
        let phi = self.phase_turns(t);
        let mut line = String::with_capacity(256);
        let _ = write!(line, "{t:.6}");
        let l = self.cfg.loads;
        let swing = 1.0 - self.cfg.stance_share;
        for (li, (_, offset)) in LEGS.iter().enumerate() {
            let psi = (phi + offset).rem_euclid(1.0);
            let sigma = (psi - self.cfg.lift_off_turns).rem_euclid(1.0);
            let in_swing = sigma < swing;
            let hip = if in_swing {
                l.resistance_nm
            } else {
                -l.support_nm
            };
            let knee = if sigma < 0.5 * swing {
                l.lift_nm
            } else {
                l.sinkage_nm
            };
            let pos = -self.cfg.amplitude_rad * (std::f64::consts::TAU * psi).cos();
            let contact = if in_swing { 0.0 } else { 1.0 };
            let values = [
                (0.1, self.cfg.load_noise_nm, 4),
                (hip, self.cfg.load_noise_nm, 4),
                (pos, self.cfg.position_noise_rad, 5),
                (knee, self.cfg.load_noise_nm, 4),
                (contact, 0.0, 0),
            ];
            for (si, (v, sd, digits)) in values.into_iter().enumerate() {
                if si == 4 && !self.cfg.contact_columns {
                    continue;
                }
                let slot = li * PER_LEG + si;
                let due = match self.cfg.servo_rate_hz {
                    Some(r) if r > 0.0 => t >= self.held[slot].0,
                    _ => true,
                };
                if due {
                    let x = v + sd * self.gauss();
                    let next = match self.cfg.servo_rate_hz {
                        Some(r) if r > 0.0 => {
                            // Each servo on its own schedule: the next update one servo period on.
                            let last = self.held[slot].0;
                            let p = 1.0 / r;
                            if last.is_finite() && t - last < p {
                                last + p
                            } else {
                                t + p
                            }
                        }
                        _ => t,
                    };
                    self.held[slot] = (next, format!("{x:.digits$}"));
                }
                line.push(',');
                if self.uniform() < self.cfg.nan_prob {
                    line.push_str("NaN");
                } else {
                    line.push_str(&self.held[slot].1);
                }
            }
        }
        if let Some(v) = self.cfg.speed_mps {
            let surge = 1.0 + 0.3 * (2.0 * std::f64::consts::TAU * phi).sin();
            let _ = write!(line, ",{:.6}", v * surge);
        }
        line.push('\n');
        self.buf.extend_from_slice(line.as_bytes());
        if self.uniform() < self.cfg.duplicate_prob {
            self.buf.extend_from_slice(line.as_bytes());
        }
    }
}

impl Read for SynthLog {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        while self.pos >= self.buf.len() {
            self.buf.clear();
            self.pos = 0;
            if !self.header_done {
                self.header_done = true;
                self.buf
                    .extend_from_slice(Self::columns_of(&self.cfg).join(",").as_bytes());
                self.buf.push(b'\n');
            } else if self.row < self.rows {
                self.next_row();
            } else {
                return Ok(0);
            }
        }
        let n = out.len().min(self.buf.len() - self.pos);
        out[..n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}
