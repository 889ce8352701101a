//! Ground-truth motion that the emulators sense: a pluggable source of orientation, body
//! angular rate, specific force and magnetic field (a later emulated world plugs in here).

use super::quat::{self, Quat, Vec3};

/// Standard gravity (m/s²).
pub const GRAVITY: f64 = 9.81;
/// Earth magnetic field in the reference (ENU) frame, in XDA's a.u. (≈ 1 at calibration):
/// pointing north and down with a 65° dip.
pub const EARTH_FIELD_AU: Vec3 = [0.0, 0.4226, -0.9063];

/// What an ideal IMU at time `t` would sense.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotionSample {
    /// Orientation, body to reference (ENU, z up), (w, x, y, z).
    pub orientation: Quat,
    /// Angular rate in the body frame (rad/s).
    pub angular_rate: Vec3,
    /// Specific force in the body frame (m/s²): R(q)ᵀ (a + g·ẑ); +9.81 on z when flat at rest.
    pub specific_force: Vec3,
    /// Magnetic field in the body frame (a.u.).
    pub magnetic_field: Vec3,
}

/// A source of ground-truth motion.
pub trait OrientationSource: Send {
    /// The motion at time `t` seconds since the emulator started.
    fn sample(&mut self, t: f64) -> MotionSample;
}

/// Completes a sample from a pose function by numerical differentiation.
fn sample_from(
    orientation: impl Fn(f64) -> Quat,
    acceleration: impl Fn(f64) -> Vec3,
    t: f64,
) -> MotionSample {
    const H: f64 = 1e-4;
    let q = orientation(t);
    let d = quat::to_rotvec(quat::mul(
        quat::conj(orientation(t - H / 2.0)),
        orientation(t + H / 2.0),
    ));
    let a = acceleration(t);
    MotionSample {
        orientation: q,
        angular_rate: d.map(|v| v / H),
        specific_force: quat::rotate_inv(q, [a[0], a[1], a[2] + GRAVITY]),
        magnetic_field: quat::rotate_inv(q, EARTH_FIELD_AU),
    }
}

/// A fixed orientation (the sensor lies still).
#[derive(Debug, Clone, Copy)]
pub struct Stationary(pub Quat);

impl OrientationSource for Stationary {
    fn sample(&mut self, t: f64) -> MotionSample {
        let q = quat::normalize(self.0);
        sample_from(|_| q, |_| [0.0; 3], t)
    }
}

/// A constant rotation rate about a body axis from an initial orientation.
#[derive(Debug, Clone, Copy)]
pub struct ConstantRotation {
    /// Orientation at t = 0.
    pub start: Quat,
    /// Body angular rate (rad/s).
    pub rate: Vec3,
}

impl OrientationSource for ConstantRotation {
    fn sample(&mut self, t: f64) -> MotionSample {
        let (s, r) = (self.start, self.rate);
        sample_from(
            |t| quat::mul(s, quat::from_rotvec(r.map(|v| v * t))),
            |_| [0.0; 3],
            t,
        )
    }
}

/// An operator's hand: held still in the calibration pose for `rest` seconds, then rolling,
/// pitching and turning (up to ±45°, ±30°, ±60°, peak rates around 150°/s) while moving
/// ±0.15 m, as in a handover.
#[derive(Debug, Clone, Copy)]
pub struct HandMotion {
    /// Seconds of rest before the motion starts.
    pub rest: f64,
    /// Phase offset so several MTws do not move identically.
    pub phase: f64,
    /// The orientation during rest.
    pub base: Quat,
}

impl Default for HandMotion {
    fn default() -> Self {
        Self {
            rest: 5.0,
            phase: 0.0,
            base: quat::from_zyx(0.0, 0.0, 0.3),
        }
    }
}

impl HandMotion {
    fn envelope(&self, t: f64) -> f64 {
        // Smooth 2 s ramp from rest into motion.
        let x = ((t - self.rest) / 2.0).clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    }

    /// The true orientation at `t`.
    pub fn orientation(&self, t: f64) -> Quat {
        let e = self.envelope(t);
        let tau = (t - self.rest).max(0.0);
        let p = self.phase;
        let roll = e * 0.78 * (2.0 * std::f64::consts::PI * 0.5 * tau + p).sin();
        let pitch = e * 0.52 * (2.0 * std::f64::consts::PI * 0.31 * tau + 2.0 * p).sin();
        let yaw = e * 1.05 * (2.0 * std::f64::consts::PI * 0.17 * tau + 3.0 * p).sin();
        quat::mul(self.base, quat::from_zyx(roll, pitch, yaw))
    }

    /// The true linear acceleration (reference frame) at `t`.
    pub fn acceleration(&self, t: f64) -> Vec3 {
        let tau = (t - self.rest).max(0.0);
        let w = 2.0 * std::f64::consts::PI * 0.4;
        let e = self.envelope(t);
        // Second derivative of 0.15 sin(w τ) with the envelope treated as slow.
        let a = -e * 0.15 * w * w * (w * tau + self.phase).sin();
        [a, 0.5 * a, 0.0]
    }
}

impl OrientationSource for HandMotion {
    fn sample(&mut self, t: f64) -> MotionSample {
        let me = *self;
        sample_from(|t| me.orientation(t), |t| me.acceleration(t), t)
    }
}

/// Another source with a magnetic disturbance (reference frame, a.u.) added between two
/// times, e.g. steel of the robot near the hand.
#[derive(Debug, Clone, Copy)]
pub struct MagneticDisturbance<S> {
    /// The undisturbed motion.
    pub inner: S,
    /// Start and end of the disturbance (s).
    pub during: (f64, f64),
    /// Field added in the reference frame (a.u.).
    pub field: Vec3,
}

impl<S: OrientationSource> OrientationSource for MagneticDisturbance<S> {
    fn sample(&mut self, t: f64) -> MotionSample {
        let mut m = self.inner.sample(t);
        if t >= self.during.0 && t < self.during.1 {
            let d = quat::rotate_inv(m.orientation, self.field);
            for (a, b) in m.magnetic_field.iter_mut().zip(d) {
                *a += b;
            }
        }
        m
    }
}

/// A small seeded random generator (SplitMix64) with Gaussian samples, so emulator noise is
/// reproducible without a dependency.
#[derive(Debug, Clone)]
pub struct Noise {
    state: u64,
    spare: Option<f64>,
}

impl Noise {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x9E37_79B9_7F4A_7C15,
            spare: None,
        }
    }

    /// Next raw 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn gaussian(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// A 3-vector of N(0, sigma²).
    pub fn gaussian3(&mut self, sigma: f64) -> Vec3 {
        [
            sigma * self.gaussian(),
            sigma * self.gaussian(),
            sigma * self.gaussian(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_senses_gravity_and_no_rotation() {
        let mut m = HandMotion::default();
        let s = m.sample(1.0);
        let g = s.specific_force;
        assert!((g[0].powi(2) + g[1].powi(2) + g[2].powi(2)).sqrt() - GRAVITY < 1e-9);
        assert!(s.angular_rate.iter().all(|w| w.abs() < 1e-9));
    }

    #[test]
    fn constant_rotation_rate_is_recovered() {
        let mut c = ConstantRotation {
            start: quat::from_zyx(0.1, 0.2, 0.3),
            rate: [0.5, -1.0, 2.0],
        };
        let s = c.sample(3.0);
        for (a, b) in s.angular_rate.iter().zip([0.5, -1.0, 2.0]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }
}
