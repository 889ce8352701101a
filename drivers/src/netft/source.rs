//! Where the emulated sensor's forces come from, and the sensor model between the true wrench
//! and the counts on the wire (low-pass, noise, saturation, bias, threshold latch).

use std::sync::{Arc, Mutex};

use super::sim::{LowPass, SimRng};

/// Supplies the true wrench on the sensor, `[Fx, Fy, Fz, Tx, Ty, Tz]` in N and N·m in the
/// sensor frame, at `t` seconds since the emulator started. A later world implements this.
pub trait ForceSource: Send {
    /// The true wrench at time `t` (seconds since the emulator started).
    fn wrench(&mut self, t: f64) -> [f64; 6];
}

impl<F> ForceSource for F
where
    F: FnMut(f64) -> [f64; 6] + Send,
{
    fn wrench(&mut self, t: f64) -> [f64; 6] {
        self(t)
    }
}

/// A constant wrench.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantWrench(pub [f64; 6]);

impl ForceSource for ConstantWrench {
    fn wrench(&mut self, _t: f64) -> [f64; 6] {
        self.0
    }
}

/// A wrench set from outside (a test or a world thread) and read by the emulator.
#[derive(Debug, Clone, Default)]
pub struct SharedWrench(Arc<Mutex<[f64; 6]>>);

impl SharedWrench {
    /// A shared wrench starting at `initial`.
    pub fn new(initial: [f64; 6]) -> Self {
        Self(Arc::new(Mutex::new(initial)))
    }

    /// Replaces the wrench.
    pub fn set(&self, wrench: [f64; 6]) {
        if let Ok(mut w) = self.0.lock() {
            *w = wrench;
        }
    }

    /// The current wrench.
    pub fn get(&self) -> [f64; 6] {
        self.0.lock().map(|w| *w).unwrap_or([0.0; 6])
    }
}

impl ForceSource for SharedWrench {
    fn wrench(&mut self, _t: f64) -> [f64; 6] {
        self.get()
    }
}

/// Status bits the sensor model sets (masks as in the RDT status word).
pub mod status_bits {
    /// Error summary, set with any other bit.
    pub const SUMMARY: u32 = 0x8000_0000;
    /// Transducer saturation or A/D error.
    pub const SATURATION: u32 = 0x0002_0000;
    /// Monitor condition (threshold) latched.
    pub const LATCHED: u32 = 0x0001_0000;
}

/// Parameters of the sensor model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorModel {
    /// Counts per force unit (`cfgcpf`).
    pub counts_per_force: u32,
    /// Counts per torque unit (`cfgcpt`).
    pub counts_per_torque: u32,
    /// Newtons per force unit (1 for N).
    pub newtons_per_force_unit: f64,
    /// Newton-metres per torque unit (1 for N·m).
    pub newton_metres_per_torque_unit: f64,
    /// Rate of the internal sample counter `ft_sequence` in Hz.
    pub internal_rate_hz: f64,
    /// Cutoff of the first-order low-pass in Hz (paper B's Nano25 set-up: 73 Hz); 0 = none.
    pub filter_cutoff_hz: f64,
    /// Standard deviation of the Gaussian noise per axis, N and N·m.
    pub noise_std: [f64; 6],
    /// Rated range per axis (`cfgmr`), N and N·m; beyond it the value clips and the saturation
    /// bit is set.
    pub max_ratings: [f64; 6],
    /// Monitor condition: latch when |value| exceeds this on any axis (`None` = disabled).
    pub threshold: Option<[f64; 6]>,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SensorModel {
    /// Nano25-like defaults: 1e6 counts per N and per N·m, SI-125-3 ratings, 73 Hz, no noise.
    fn default() -> Self {
        Self {
            counts_per_force: 1_000_000,
            counts_per_torque: 1_000_000,
            newtons_per_force_unit: 1.0,
            newton_metres_per_torque_unit: 1.0,
            internal_rate_hz: 7000.0,
            filter_cutoff_hz: 73.0,
            noise_std: [0.0; 6],
            max_ratings: [125.0, 125.0, 500.0, 3.0, 3.0, 3.0],
            threshold: None,
            seed: 1,
        }
    }
}

/// One sensor reading as the device would report it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Internal sample counter.
    pub ft_sequence: u32,
    /// Status word.
    pub status: u32,
    /// Counts after bias, as sent.
    pub counts: [i32; 6],
}

/// The emulated transducer: source → low-pass → noise → saturation → counts − bias.
pub struct SensorState {
    model: SensorModel,
    source: Box<dyn ForceSource>,
    filter: LowPass<6>,
    rng: SimRng,
    last_t: Option<f64>,
    last_raw: [i64; 6],
    bias: [i64; 6],
    latched: bool,
    injected_status: u32,
}

impl std::fmt::Debug for SensorState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SensorState")
            .field("model", &self.model)
            .field("bias", &self.bias)
            .field("latched", &self.latched)
            .finish_non_exhaustive()
    }
}

impl SensorState {
    /// A transducer following `model`, reading forces from `source`.
    pub fn new(model: SensorModel, source: Box<dyn ForceSource>) -> Self {
        Self {
            filter: LowPass::new(model.filter_cutoff_hz),
            rng: SimRng::new(model.seed),
            model,
            source,
            last_t: None,
            last_raw: [0; 6],
            bias: [0; 6],
            latched: false,
            injected_status: 0,
        }
    }

    /// The model parameters.
    pub fn model(&self) -> &SensorModel {
        &self.model
    }

    /// Samples the transducer at `t` seconds (non-decreasing; earlier times reuse the filter
    /// state without stepping it).
    pub fn sample(&mut self, t: f64) -> Reading {
        let truth = self.source.wrench(t);
        let dt = self.last_t.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t = Some(self.last_t.map_or(t, |l| l.max(t)));
        let filtered = self.filter.step(&truth, dt);
        let mut status = self.injected_status;
        let mut counts = [0i32; 6];
        for axis in 0..6 {
            let noisy = filtered[axis] + self.model.noise_std[axis] * self.rng.normal();
            let limit = self.model.max_ratings[axis].abs();
            let value = if noisy.abs() > limit || !noisy.is_finite() {
                status |= status_bits::SATURATION;
                if noisy.is_nan() {
                    0.0
                } else {
                    noisy.clamp(-limit, limit)
                }
            } else {
                noisy
            };
            if let Some(th) = self.model.threshold
                && value.abs() > th[axis].abs()
            {
                self.latched = true;
            }
            let per_unit = if axis < 3 {
                f64::from(self.model.counts_per_force) / self.model.newtons_per_force_unit
            } else {
                f64::from(self.model.counts_per_torque) / self.model.newton_metres_per_torque_unit
            };
            let raw = (value * per_unit).round() as i64;
            self.last_raw[axis] = raw;
            counts[axis] =
                (raw - self.bias[axis]).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
        }
        if self.latched {
            status |= status_bits::LATCHED;
        }
        if status != 0 {
            status |= status_bits::SUMMARY;
        }
        let ft_sequence =
            ((t.max(0.0) * self.model.internal_rate_hz + 1e-6) as u64 & 0xFFFF_FFFF) as u32;
        Reading {
            ft_sequence,
            status,
            counts,
        }
    }

    /// Hardware bias (RDT 0x0042, READFT sysCommands bit 0): the latest raw reading becomes zero.
    pub fn set_bias(&mut self) {
        self.bias = self.last_raw;
    }

    /// Removes the bias.
    pub fn clear_bias(&mut self) {
        self.bias = [0; 6];
    }

    /// The gauge bias in counts.
    pub fn bias(&self) -> [i64; 6] {
        self.bias
    }

    /// Clears the threshold latch (RDT 0x0041, READFT sysCommands bit 1).
    pub fn reset_latch(&mut self) {
        self.latched = false;
    }

    /// Status bits reported on top of the model's own (fault injection), e.g. 0x0000_0004
    /// (internal temperature).
    pub fn set_injected_status(&mut self, bits: u32) {
        self.injected_status = bits;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> SensorModel {
        SensorModel {
            filter_cutoff_hz: 0.0,
            ..SensorModel::default()
        }
    }

    #[test]
    fn counts_scale_bias_saturation_and_latch() {
        let mut s = SensorState::new(
            SensorModel {
                threshold: Some([10.0; 6]),
                ..model()
            },
            Box::new(ConstantWrench([1.5, -2.0, 9.81, 0.1, -0.2, 0.3])),
        );
        let r = s.sample(0.001);
        assert_eq!(
            r.counts,
            [1_500_000, -2_000_000, 9_810_000, 100_000, -200_000, 300_000]
        );
        assert_eq!(r.status, 0);
        assert_eq!(r.ft_sequence, 7);
        s.set_bias();
        assert_eq!(s.sample(0.002).counts, [0; 6]);

        let mut s = SensorState::new(
            SensorModel {
                threshold: Some([10.0; 6]),
                ..model()
            },
            Box::new(|t: f64| {
                if t < 1.0 {
                    [0.0, 0.0, 600.0, 0.0, 0.0, 0.0]
                } else {
                    [0.0; 6]
                }
            }),
        );
        let r = s.sample(0.5);
        assert_eq!(r.counts[2], 500_000_000, "clipped at the 500 N rating");
        assert_eq!(r.status, 0x8003_0000, "saturation + latch + summary");
        let r = s.sample(1.5);
        assert_eq!(r.status, 0x8001_0000, "latch stays until reset");
        s.reset_latch();
        assert_eq!(s.sample(2.0).status, 0);
    }

    #[test]
    fn noise_is_seeded() {
        let m = SensorModel {
            noise_std: [0.05; 6],
            ..model()
        };
        let mut a = SensorState::new(m.clone(), Box::new(ConstantWrench([0.0; 6])));
        let mut b = SensorState::new(m, Box::new(ConstantWrench([0.0; 6])));
        let ra = a.sample(0.1);
        assert_eq!(ra, b.sample(0.1));
        assert!(ra.counts.iter().any(|&c| c != 0));
    }
}
