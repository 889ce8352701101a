//! Counts to SI units, and the software bias.
//!
//! Net F/T manual §10.3: force = counts / counts-per-force, torque = counts / counts-per-torque,
//! in the configured units; READFT's 16-bit counts are value × counts-per-unit / scale factor.

use super::NetftError;
use super::tcp::{CalInfoReply, ReadFtReply};
use super::units::{ForceUnit, TorqueUnit};
use super::xml::NetFtSettings;
use serde::{Deserialize, Serialize};

/// A force/torque sample in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wrench {
    /// Fx, Fy, Fz in newtons.
    pub force_n: [f64; 3],
    /// Tx, Ty, Tz in newton-metres.
    pub torque_nm: [f64; 3],
}

impl Wrench {
    /// From Fx, Fy, Fz, Tx, Ty, Tz.
    pub fn from_array(w: [f64; 6]) -> Self {
        Self {
            force_n: [w[0], w[1], w[2]],
            torque_nm: [w[3], w[4], w[5]],
        }
    }

    /// Fx, Fy, Fz, Tx, Ty, Tz.
    pub fn to_array(&self) -> [f64; 6] {
        let [fx, fy, fz] = self.force_n;
        let [tx, ty, tz] = self.torque_nm;
        [fx, fy, fz, tx, ty, tz]
    }
}

/// What is needed to turn counts into newtons and newton-metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Counts per force unit (> 0).
    pub counts_per_force: f64,
    /// Counts per torque unit (> 0).
    pub counts_per_torque: f64,
    /// The configured force unit.
    pub force_unit: ForceUnit,
    /// The configured torque unit.
    pub torque_unit: TorqueUnit,
}

impl Calibration {
    /// A calibration; counts per unit must be finite and positive.
    pub fn new(
        counts_per_force: f64,
        counts_per_torque: f64,
        force_unit: ForceUnit,
        torque_unit: TorqueUnit,
    ) -> Result<Self, NetftError> {
        if !(counts_per_force.is_finite() && counts_per_force > 0.0) {
            return Err(NetftError::BadCalibration("counts per force must be > 0"));
        }
        if !(counts_per_torque.is_finite() && counts_per_torque > 0.0) {
            return Err(NetftError::BadCalibration("counts per torque must be > 0"));
        }
        Ok(Self {
            counts_per_force,
            counts_per_torque,
            force_unit,
            torque_unit,
        })
    }

    /// From a READCALINFO reply.
    pub fn from_calinfo(info: &CalInfoReply) -> Result<Self, NetftError> {
        Self::new(
            f64::from(info.counts_per_force),
            f64::from(info.counts_per_torque),
            info.force_unit,
            info.torque_unit,
        )
    }

    /// From `netftapi2.xml`.
    pub fn from_settings(settings: &NetFtSettings) -> Result<Self, NetftError> {
        Self::new(
            f64::from(settings.counts_per_force),
            f64::from(settings.counts_per_torque),
            settings.force_unit,
            settings.torque_unit,
        )
    }

    /// RDT counts (Fx..Tz) to SI: counts / counts-per-unit × SI per unit.
    pub fn wrench(&self, counts: &[i32; 6]) -> Wrench {
        self.scale([
            f64::from(counts[0]),
            f64::from(counts[1]),
            f64::from(counts[2]),
            f64::from(counts[3]),
            f64::from(counts[4]),
            f64::from(counts[5]),
        ])
    }

    /// Raw values (counts, or counts × scale factor) to SI.
    fn scale(&self, v: [f64; 6]) -> Wrench {
        let f = self.force_unit.to_newtons();
        let t = self.torque_unit.to_newton_metres();
        let cf = self.counts_per_force;
        let ct = self.counts_per_torque;
        Wrench {
            force_n: [v[0] / cf * f, v[1] / cf * f, v[2] / cf * f],
            torque_nm: [v[3] / ct * t, v[4] / ct * t, v[5] / ct * t],
        }
    }

    /// RDT counts (Fx..Tz) in the device's configured units (no SI conversion).
    pub fn in_device_units(&self, counts: &[i32; 6]) -> [f64; 6] {
        let mut out = [0.0; 6];
        for (i, (o, c)) in out.iter_mut().zip(counts).enumerate() {
            let per = if i < 3 {
                self.counts_per_force
            } else {
                self.counts_per_torque
            };
            *o = f64::from(*c) / per;
        }
        out
    }

    /// SI to RDT counts (rounded, saturating): the emulator's direction.
    pub fn to_counts(&self, wrench: &Wrench) -> [i32; 6] {
        let f = self.counts_per_force / self.force_unit.to_newtons();
        let t = self.counts_per_torque / self.torque_unit.to_newton_metres();
        let c = |v: f64, k: f64| (v * k).round() as i32; // `as` saturates and maps NaN to 0
        [
            c(wrench.force_n[0], f),
            c(wrench.force_n[1], f),
            c(wrench.force_n[2], f),
            c(wrench.torque_nm[0], t),
            c(wrench.torque_nm[1], t),
            c(wrench.torque_nm[2], t),
        ]
    }

    /// A READFT reply to SI: value = counts16 × scale factor / counts-per-unit.
    pub fn readft_wrench(&self, reply: &ReadFtReply, scale_factors: &[u16; 6]) -> Wrench {
        self.counts16_wrench(&reply.counts, scale_factors)
    }

    /// 16-bit counts (Fx..Tz; READFT, or CAN short data — the same scaling is assumed there,
    /// **inferred**) to SI: value = counts16 × scale factor / counts-per-unit.
    pub fn counts16_wrench(&self, counts: &[i16; 6], scale_factors: &[u16; 6]) -> Wrench {
        let mut v = [0.0f64; 6];
        for (i, o) in v.iter_mut().enumerate() {
            *o = f64::from(counts[i]) * f64::from(scale_factors[i]);
        }
        self.scale(v)
    }
}

/// The device's 16-bit counts from its 32-bit counts: counts / scale factor, rounded and
/// saturated to i16 (a zero scale factor reads as 1). The emulators' direction.
pub fn counts16(counts: &[i32; 6], scale_factors: &[u16; 6]) -> [i16; 6] {
    std::array::from_fn(|i| {
        let q = f64::from(counts[i]) / f64::from(scale_factors[i].max(1));
        q.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
    })
}
/// Host-side (software) bias: counts recorded at a tare moment and subtracted afterwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SoftwareBias {
    /// Counts subtracted from every sample.
    pub offset: [i32; 6],
}

impl SoftwareBias {
    /// No bias.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes `counts` as the new zero.
    pub fn set(&mut self, counts: &[i32; 6]) {
        self.offset = *counts;
    }

    /// Takes the mean of `samples` (rounded to nearest) as the new zero; no-op when empty.
    pub fn set_mean(&mut self, samples: &[[i32; 6]]) {
        if samples.is_empty() {
            return;
        }
        let mut sum = [0i64; 6];
        for s in samples {
            for (acc, c) in sum.iter_mut().zip(s) {
                *acc += i64::from(*c);
            }
        }
        let n = samples.len() as f64;
        for (o, s) in self.offset.iter_mut().zip(sum) {
            *o = (s as f64 / n).round() as i32;
        }
    }

    /// Forgets the bias.
    pub fn clear(&mut self) {
        self.offset = [0; 6];
    }

    /// `counts − offset`, saturating.
    pub fn apply(&self, counts: &[i32; 6]) -> [i32; 6] {
        let mut out = [0i32; 6];
        for ((o, c), b) in out.iter_mut().zip(counts).zip(&self.offset) {
            *o = c.saturating_sub(*b);
        }
        out
    }
}
