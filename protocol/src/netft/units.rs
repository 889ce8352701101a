//! Force and torque unit codes (READCALINFO bytes 2 and 3) and names (`scfgfu`/`scfgtu`).

use super::NetftError;
use serde::{Deserialize, Serialize};

/// Force unit of the active configuration (Net F/T manual §11, unit code table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ForceUnit {
    /// Pound-force, code 1.
    Lbf = 1,
    /// Newton, code 2.
    N = 2,
    /// Kilo-pound-force, code 3.
    Klbf = 3,
    /// Kilonewton, code 4.
    KN = 4,
    /// Kilogram-force, code 5.
    Kgf = 5,
    /// Gram-force, code 6.
    Gf = 6,
}

/// Torque unit of the active configuration (Net F/T manual §11, unit code table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TorqueUnit {
    /// Pound-force inch, code 1.
    LbfIn = 1,
    /// Pound-force foot, code 2.
    LbfFt = 2,
    /// Newton-metre, code 3.
    NM = 3,
    /// Newton-millimetre, code 4.
    NMm = 4,
    /// Kilogram-force centimetre, code 5.
    KgfCm = 5,
    /// Kilonewton-metre, code 6.
    KNM = 6,
}

/// Every force unit, in code order.
pub const FORCE_UNITS: [ForceUnit; 6] = [
    ForceUnit::Lbf,
    ForceUnit::N,
    ForceUnit::Klbf,
    ForceUnit::KN,
    ForceUnit::Kgf,
    ForceUnit::Gf,
];

/// Every torque unit, in code order.
pub const TORQUE_UNITS: [TorqueUnit; 6] = [
    TorqueUnit::LbfIn,
    TorqueUnit::LbfFt,
    TorqueUnit::NM,
    TorqueUnit::NMm,
    TorqueUnit::KgfCm,
    TorqueUnit::KNM,
];

/// Standard gravity in m/s², for the kgf and gf units.
const G0: f64 = 9.806_65;
/// One pound-force in newtons.
const LBF_N: f64 = 4.448_221_615_260_5;

impl ForceUnit {
    /// The wire code (1..=6).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Decodes a wire code.
    pub fn from_code(code: u8) -> Result<Self, NetftError> {
        FORCE_UNITS
            .get(usize::from(code).wrapping_sub(1))
            .copied()
            .ok_or(NetftError::UnknownForceUnit(code))
    }

    /// The name the device writes in `scfgfu`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Lbf => "lbf",
            Self::N => "N",
            Self::Klbf => "klbf",
            Self::KN => "kN",
            Self::Kgf => "kgf",
            Self::Gf => "gf",
        }
    }

    /// Parses a unit name; exact spelling first, then case-insensitively.
    pub fn from_name(name: &str) -> Result<Self, NetftError> {
        let name = name.trim();
        FORCE_UNITS
            .iter()
            .find(|u| u.name() == name)
            .or_else(|| {
                FORCE_UNITS
                    .iter()
                    .find(|u| u.name().eq_ignore_ascii_case(name))
            })
            .copied()
            .ok_or_else(|| NetftError::UnknownUnitName(super::clip(name)))
    }

    /// Newtons per one of this unit.
    pub fn to_newtons(self) -> f64 {
        match self {
            Self::Lbf => LBF_N,
            Self::N => 1.0,
            Self::Klbf => 1000.0 * LBF_N,
            Self::KN => 1000.0,
            Self::Kgf => G0,
            Self::Gf => G0 / 1000.0,
        }
    }
}

impl TorqueUnit {
    /// The wire code (1..=6).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Decodes a wire code.
    pub fn from_code(code: u8) -> Result<Self, NetftError> {
        TORQUE_UNITS
            .get(usize::from(code).wrapping_sub(1))
            .copied()
            .ok_or(NetftError::UnknownTorqueUnit(code))
    }

    /// The name the device writes in `scfgtu`.
    pub fn name(self) -> &'static str {
        match self {
            Self::LbfIn => "lbf-in",
            Self::LbfFt => "lbf-ft",
            Self::NM => "N-m",
            Self::NMm => "N-mm",
            Self::KgfCm => "kgf-cm",
            Self::KNM => "kN-m",
        }
    }

    /// Parses a unit name. Accepts the aliases pynetft accepts ("Nm", "Nmm", "kg-cm"), then any
    /// spelling case-insensitively.
    pub fn from_name(name: &str) -> Result<Self, NetftError> {
        let name = name.trim();
        let alias = match name {
            "Nm" => Some(Self::NM),
            "Nmm" => Some(Self::NMm),
            "kg-cm" => Some(Self::KgfCm),
            _ => None,
        };
        alias
            .or_else(|| TORQUE_UNITS.iter().copied().find(|u| u.name() == name))
            .or_else(|| {
                TORQUE_UNITS
                    .iter()
                    .copied()
                    .find(|u| u.name().eq_ignore_ascii_case(name))
            })
            .or_else(|| match name.to_ascii_lowercase().as_str() {
                "nm" => Some(Self::NM),
                "nmm" => Some(Self::NMm),
                "kg-cm" => Some(Self::KgfCm),
                _ => None,
            })
            .ok_or_else(|| NetftError::UnknownUnitName(super::clip(name)))
    }

    /// Newton-metres per one of this unit.
    pub fn to_newton_metres(self) -> f64 {
        match self {
            Self::LbfIn => LBF_N * 0.0254,
            Self::LbfFt => LBF_N * 0.3048,
            Self::NM => 1.0,
            Self::NMm => 0.001,
            Self::KgfCm => G0 * 0.01,
            Self::KNM => 1000.0,
        }
    }
}
