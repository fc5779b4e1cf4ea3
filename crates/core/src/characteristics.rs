//! The three terrain characteristics of the paper (§3.2) and a container indexed by them.

use serde::{Deserialize, Serialize};

/// One of the paper's terrain characteristics (§3.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Characteristic {
    /// Coxa, support section: `1 / mean |load|` (high when the foot slips).
    Slippage,
    /// Femur, lower + support sections: mean |load|.
    Sinkage,
    /// Coxa, lift + lower (swing) sections: mean |load|.
    Resistance,
}

impl Characteristic {
    /// All three, in the canonical order used by [`PerCharacteristic`] arrays.
    pub const ALL: [Characteristic; 3] = [
        Characteristic::Slippage,
        Characteristic::Sinkage,
        Characteristic::Resistance,
    ];

    /// Index in [`Characteristic::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Characteristic::Slippage => 0,
            Characteristic::Sinkage => 1,
            Characteristic::Resistance => 2,
        }
    }

    /// Lower-case name, as used in files and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Characteristic::Slippage => "slippage",
            Characteristic::Sinkage => "sinkage",
            Characteristic::Resistance => "resistance",
        }
    }

    /// Parse a lower-case name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Whether the paper models this characteristic as the inverse of Eq. 1 (slippage only).
    pub const fn inverse_model(self) -> bool {
        matches!(self, Characteristic::Slippage)
    }
}

/// A value for each characteristic, in [`Characteristic::ALL`] order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PerCharacteristic<T> {
    /// Slippage.
    pub slippage: T,
    /// Sinkage.
    pub sinkage: T,
    /// Resistance.
    pub resistance: T,
}

impl<T> PerCharacteristic<T> {
    /// Build from a function of the characteristic.
    pub fn from_fn(mut f: impl FnMut(Characteristic) -> T) -> Self {
        Self {
            slippage: f(Characteristic::Slippage),
            sinkage: f(Characteristic::Sinkage),
            resistance: f(Characteristic::Resistance),
        }
    }

    /// The value for `c`.
    pub fn get(&self, c: Characteristic) -> &T {
        match c {
            Characteristic::Slippage => &self.slippage,
            Characteristic::Sinkage => &self.sinkage,
            Characteristic::Resistance => &self.resistance,
        }
    }

    /// The value for `c`, mutably.
    pub fn get_mut(&mut self, c: Characteristic) -> &mut T {
        match c {
            Characteristic::Slippage => &mut self.slippage,
            Characteristic::Sinkage => &mut self.sinkage,
            Characteristic::Resistance => &mut self.resistance,
        }
    }

    /// Map every value.
    pub fn map<U>(&self, mut f: impl FnMut(Characteristic, &T) -> U) -> PerCharacteristic<U> {
        PerCharacteristic::from_fn(|c| f(c, self.get(c)))
    }
}
