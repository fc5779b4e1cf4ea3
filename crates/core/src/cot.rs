//! Cost of transport (paper §4.3, Eq. 2 and 3).
//!
//! ```text
//! c_T = V · I / (m · g · v)                                      (Eq. 2, dimensionless)
//! %c_T = (I_adapted · v_init) / (I_init · v_adapted) · 100        (Eq. 3, same V, m, g)
//! ```
//!
//! `I` and `v` are means over windows of whole gait cycles. Eq. 3 follows from Eq. 2 when the
//! supply voltage, mass and gravity are the same in both windows, as within one trial.
//!
//! ```
//! use terrastride_core::cot::{cost_of_transport, percent_cost_of_transport, WindowMeans};
//! let c = cost_of_transport(12.0, 5.8, 2.0, 0.1).unwrap();
//! assert!((c - 12.0 * 5.8 / (2.0 * 9.80665 * 0.1)).abs() < 1e-12);
//! let init = WindowMeans { current_a: 5.77, speed_m_per_s: 0.05 };
//! let adapted = WindowMeans { current_a: 5.87, speed_m_per_s: 0.10 };
//! let pct = percent_cost_of_transport(init, adapted).unwrap();
//! assert!((pct - 5.87 * 0.05 / (5.77 * 0.10) * 100.0).abs() < 1e-9);
//! ```

pub use terrastride_units::STANDARD_GRAVITY_M_PER_S2;

/// Why a cost of transport could not be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CotError {
    /// An input was not finite or not positive where it must be.
    #[error("{field} must be finite and positive, got {value}")]
    Invalid {
        /// Which input.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

fn positive(field: &'static str, value: f64) -> Result<f64, CotError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(CotError::Invalid { field, value })
    }
}

/// Absolute cost of transport, Eq. 2: `V·I / (m·g·v)`.
pub fn cost_of_transport(
    voltage_v: f64,
    current_a: f64,
    mass_kg: f64,
    speed_m_per_s: f64,
) -> Result<f64, CotError> {
    Ok(
        positive("voltage_v", voltage_v)? * positive("current_a", current_a)?
            / (positive("mass_kg", mass_kg)?
                * STANDARD_GRAVITY_M_PER_S2
                * positive("speed_m_per_s", speed_m_per_s)?),
    )
}

/// Mean current and speed over a window of whole gait cycles.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WindowMeans {
    /// Mean bus current, A.
    pub current_a: f64,
    /// Mean forward speed, m/s.
    pub speed_m_per_s: f64,
}

/// The paper's within-trial comparison, Eq. 3, in percent (100 % = no change).
pub fn percent_cost_of_transport(
    initial: WindowMeans,
    adapted: WindowMeans,
) -> Result<f64, CotError> {
    Ok(positive("adapted current_a", adapted.current_a)?
        * positive("initial speed_m_per_s", initial.speed_m_per_s)?
        / (positive("initial current_a", initial.current_a)?
            * positive("adapted speed_m_per_s", adapted.speed_m_per_s)?)
        * 100.0)
}
