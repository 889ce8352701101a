//! libfranka-compatible client-side torque shaping: first-order low-pass filter, torque-rate
//! limiting against `state.tau_J_d`, and finite-value checks. Allocation-free.

use super::physics::{JOINTS, Joints};

/// libfranka's `kMaxTorqueRate` (0.9.2 and 0.21.x): 1000 − 1e-3 Nm/s per joint.
pub const MAX_TORQUE_RATE: f64 = 1000.0 - 1e-3;
/// libfranka's control period, s.
pub const DELTA_T: f64 = 1e-3;
/// Cutoff frequency at or above which the low-pass filter is off (libfranka `kMaxCutoffFrequency`).
pub const MAX_CUTOFF_FREQUENCY: f64 = 1000.0;
/// Default cutoff frequency of libfranka's `Robot::control`, Hz.
pub const DEFAULT_CUTOFF_FREQUENCY: f64 = 100.0;

/// How the client shapes the user's torques before sending them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TorqueShaping {
    /// Limit the torque rate to [`MAX_TORQUE_RATE`] against `state.tau_J_d` (libfranka default on).
    pub limit_rate: bool,
    /// Low-pass cutoff in Hz; `>= 1000` disables the filter (libfranka default 100 Hz).
    pub cutoff_frequency: f64,
}

impl Default for TorqueShaping {
    fn default() -> Self {
        Self {
            limit_rate: true,
            cutoff_frequency: DEFAULT_CUTOFF_FREQUENCY,
        }
    }
}

impl TorqueShaping {
    /// Neither filter nor rate limit (pylibfranka's `writeOnce` behaviour).
    pub const RAW: Self = Self {
        limit_rate: false,
        cutoff_frequency: MAX_CUTOFF_FREQUENCY,
    };

    /// Applies filter then rate limit (libfranka's order) to `tau`, relative to the robot's last
    /// received command `last_tau_d` (`state.tau_J_d`).
    pub fn apply(&self, tau: &Joints, last_tau_d: &Joints) -> Joints {
        let mut out = *tau;
        if self.cutoff_frequency < MAX_CUTOFF_FREQUENCY {
            for j in 0..JOINTS {
                out[j] = low_pass(DELTA_T, out[j], last_tau_d[j], self.cutoff_frequency);
            }
        }
        if self.limit_rate {
            out = limit_rate(MAX_TORQUE_RATE, &out, last_tau_d, DELTA_T);
        }
        out
    }
}

/// First-order low-pass: y = g·u + (1 − g)·y_prev with g = Δt / (Δt + 1/(2π f_c)).
pub fn low_pass(dt: f64, u: f64, y_prev: f64, cutoff_hz: f64) -> f64 {
    let g = dt / (dt + 1.0 / (2.0 * std::f64::consts::PI * cutoff_hz));
    g * u + (1.0 - g) * y_prev
}

/// Clamps each joint's change to ±`max_rate`·`dt` relative to `last`.
pub fn limit_rate(max_rate: f64, commanded: &Joints, last: &Joints, dt: f64) -> Joints {
    let mut out = [0.0; JOINTS];
    for j in 0..JOINTS {
        let rate = ((commanded[j] - last[j]) / dt).clamp(-max_rate, max_rate);
        out[j] = last[j] + rate * dt;
    }
    out
}

/// Index of the first non-finite value, if any.
pub fn first_non_finite(v: &Joints) -> Option<usize> {
    v.iter().position(|x| !x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step_response(shaping: TorqueShaping, n: usize) -> Vec<f64> {
        let target = [5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut last = [0.0; JOINTS];
        let mut out = Vec::new();
        for _ in 0..n {
            last = shaping.apply(&target, &last);
            out.push(last[0]);
        }
        out
    }

    #[test]
    fn rate_limit_matches_libfranka_step() {
        // libfranka 0.9.2, 5 Nm step, limiter on, filter off: 1, 2, 3, 4, 5 Nm (spec §2.10).
        let s = TorqueShaping {
            limit_rate: true,
            cutoff_frequency: 1000.0,
        };
        let r = step_response(s, 6);
        for (i, v) in r.iter().take(5).enumerate() {
            assert!((v - (i as f64 + 1.0)).abs() < 1e-2, "cycle {i}: {v}");
        }
        assert!((r[5] - 5.0).abs() < 1e-9);
    }

    #[test]
    fn low_pass_matches_libfranka_step() {
        // libfranka 0.9.2, limiter off, 100 Hz: 1.93, 3.11, 3.84, 4.29 Nm.
        let s = TorqueShaping {
            limit_rate: false,
            cutoff_frequency: 100.0,
        };
        let r = step_response(s, 4);
        for (v, e) in r.iter().zip([1.93, 3.11, 3.84, 4.29]) {
            assert!((v - e).abs() < 0.01, "{v} vs {e}");
        }
    }

    #[test]
    fn raw_passes_through_and_finite_check() {
        let r = step_response(TorqueShaping::RAW, 2);
        assert_eq!(r, vec![5.0, 5.0]);
        let mut v = [0.0; JOINTS];
        assert_eq!(first_non_finite(&v), None);
        v[3] = f64::NAN;
        assert_eq!(first_non_finite(&v), Some(3));
    }
}
