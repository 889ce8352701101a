//! A recorded hand orientation for the handover operator: an MTw's orientation samples
//! (e.g. an MT Manager recording imported with `bridge import`) replayed as the hand's
//! orientation instead of the scripted turns.
//!
//! **Alignment.** The recording's first sample is the calibration pose of paper A eq. (18):
//! the hand replays the motion *relative to that sample*, R_rel(t) = R(t₀)ᵀ R(t₀ + t), so the
//! operator's hand is R_h^b = R_calib · R_rel(t), exactly as an MTw calibrated at the
//! recording's first sample would report it. The recording's own heading and tilt at t₀ do
//! not matter; its motion is taken in the sensor axes of its first sample.
//!
//! **Between samples** the orientation turns at the constant body rate that carries one
//! sample into the next (a slerp, the shortest way), so the hand's angular rate is that
//! rate and integrating it reproduces the samples: what an emulated MTw's gyroscopes see is
//! consistent with the orientation.
//!
//! **Time.** `t` is the time since the recording's first sample; before it (t < 0) the hand
//! holds the first sample. **After the last sample the hand holds the last sample** at zero
//! rate, for as long as the run lasts.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Why samples cannot be replayed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// No sample at all.
    #[error("no orientation samples")]
    Empty,
    /// A time that is not finite, or not after the previous sample's.
    #[error("sample {index}: time {time} s is not finite or not after the previous sample")]
    Time {
        /// Index of the sample.
        index: usize,
        /// Its time (s).
        time: f64,
    },
    /// A quaternion that is not finite or not of unit norm (within 1e-3).
    #[error("sample {index}: quaternion {quaternion:?} is not a finite unit quaternion")]
    Quaternion {
        /// Index of the sample.
        index: usize,
        /// The quaternion (w, x, y, z).
        quaternion: [f64; 4],
    },
}

/// A hand orientation replayed from recorded samples; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct HandOrientationReplay {
    /// Sample times since the first sample (s), strictly increasing, `times[0] = 0`.
    times: Vec<f64>,
    /// R(t₀)ᵀ R(t_k) per sample.
    relative: Vec<UnitQuaternion<f64>>,
    /// Body rate from sample k to k + 1 (rad/s, sensor axes); one fewer than the samples.
    rates: Vec<Vector3<f64>>,
}

/// Largest deviation of a sample quaternion's norm from 1 that is accepted (and normalised).
pub const UNIT_NORM_TOLERANCE: f64 = 1e-3;

impl HandOrientationReplay {
    /// The replay of `(time s, quaternion (w, x, y, z) sensor → reference)` samples; times
    /// may start anywhere but must increase strictly.
    pub fn from_samples(samples: &[(f64, [f64; 4])]) -> Result<Self, ReplayError> {
        let Some(&(t0, _)) = samples.first() else {
            return Err(ReplayError::Empty);
        };
        let mut times = Vec::with_capacity(samples.len());
        let mut absolute = Vec::with_capacity(samples.len());
        for (index, &(t, q)) in samples.iter().enumerate() {
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(q.iter().all(|v| v.is_finite()) && (norm - 1.0).abs() <= UNIT_NORM_TOLERANCE) {
                return Err(ReplayError::Quaternion {
                    index,
                    quaternion: q,
                });
            }
            let rel_t = t - t0;
            if !rel_t.is_finite() || times.last().is_some_and(|&p| rel_t <= p) {
                return Err(ReplayError::Time { index, time: t });
            }
            times.push(rel_t);
            absolute.push(UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q[0], q[1], q[2], q[3],
            )));
        }
        let first_inv = absolute[0].inverse();
        let relative: Vec<_> = absolute.iter().map(|q| first_inv * q).collect();
        let rates = relative
            .windows(2)
            .zip(times.windows(2))
            .map(|(q, t)| {
                let mut d = q[0].inverse() * q[1];
                if d.w < 0.0 {
                    d = UnitQuaternion::new_unchecked(-d.into_inner());
                }
                d.scaled_axis() / (t[1] - t[0])
            })
            .collect();
        Ok(Self {
            times,
            relative,
            rates,
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Never true (a replay has at least one sample).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Time from the first to the last sample (s).
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// The relative orientation R(t₀)ᵀ R(t₀ + t) and the body angular rate (rad/s, sensor
    /// axes) at `t` s after the first sample: the first sample before it, the last one (at
    /// rest) after the end.
    pub fn at(&self, t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let last = self.times.len() - 1;
        if t.is_nan() || t <= 0.0 {
            return (self.relative[0], Vector3::zeros());
        }
        if t >= self.times[last] {
            return (self.relative[last], Vector3::zeros());
        }
        // times[k] ≤ t < times[k + 1].
        let k = self.times.partition_point(|&s| s <= t) - 1;
        let w = self.rates[k];
        let q = self.relative[k] * UnitQuaternion::from_scaled_axis(w * (t - self.times[k]));
        (q, w)
    }

    /// [`Self::at`] as paper A's angles: (α, β, γ) with R_rel = Rz(γ)·Ry(β)·Rx(α), the
    /// rotation matrix, the quaternion `[w, x, y, z]` and the body rate.
    pub fn hand_at(&self, t: f64) -> (Vector3<f64>, Matrix3<f64>, [f64; 4], Vector3<f64>) {
        let (q, w) = self.at(t);
        // nalgebra's (roll, pitch, yaw) are those of Rz(yaw)·Ry(pitch)·Rx(roll).
        let (a, b, g) = q.euler_angles();
        (
            Vector3::new(a, b, g),
            q.to_rotation_matrix().into_inner(),
            [q.w, q.i, q.j, q.k],
            w,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quat(q: UnitQuaternion<f64>) -> [f64; 4] {
        [q.w, q.i, q.j, q.k]
    }

    #[test]
    fn replays_relative_to_the_first_sample_and_holds_the_last() {
        // An arbitrary absolute start, then a turn about the sensor's own x axis at 0.5 rad/s.
        let start = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let samples: Vec<(f64, [f64; 4])> = (0..=10)
            .map(|k| {
                let t = 5.0 + 0.1 * k as f64;
                let turn = UnitQuaternion::from_scaled_axis(Vector3::x() * 0.5 * (t - 5.0));
                // Alternate signs: q and −q are the same rotation.
                let q = quat(start * turn);
                (t, if k % 2 == 0 { q } else { q.map(|v| -v) })
            })
            .collect();
        let r = HandOrientationReplay::from_samples(&samples).unwrap();
        assert_eq!(r.len(), 11);
        assert!((r.duration() - 1.0).abs() < 1e-12);
        for t in [0.0, 0.05, 0.37, 0.999] {
            let (q, w) = r.at(t);
            let want = UnitQuaternion::from_scaled_axis(Vector3::x() * 0.5 * t);
            assert!(q.angle_to(&want) < 1e-9, "t {t}: {}", q.angle_to(&want));
            if t > 0.0 {
                assert!((w - Vector3::x() * 0.5).norm() < 1e-9, "{w}");
            }
        }
        let (q, w) = r.at(7.0);
        assert!(q.angle_to(&UnitQuaternion::from_scaled_axis(Vector3::x() * 0.5)) < 1e-9);
        assert_eq!(w, Vector3::zeros());
        let (q, _) = r.at(-1.0);
        assert!(q.angle() < 1e-12);
        // Paper A's angles give the same rotation.
        let (e, m, _, _) = r.hand_at(0.6);
        let from_angles = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), e.z)
            * nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), e.y)
            * nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), e.x);
        assert!((from_angles.into_inner() - m).norm() < 1e-12);
        assert!((e.x - 0.3).abs() < 1e-9 && e.y.abs() < 1e-9 && e.z.abs() < 1e-9);
    }

    #[test]
    fn refuses_what_cannot_be_replayed() {
        let id = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(
            HandOrientationReplay::from_samples(&[]),
            Err(ReplayError::Empty)
        );
        assert_eq!(
            HandOrientationReplay::from_samples(&[(0.0, id), (0.0, id)]),
            Err(ReplayError::Time {
                index: 1,
                time: 0.0
            })
        );
        assert!(matches!(
            HandOrientationReplay::from_samples(&[(0.0, id), (f64::NAN, id)]),
            Err(ReplayError::Time { index: 1, .. })
        ));
        for bad in [[f64::NAN, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0], [0.0; 4]] {
            assert!(matches!(
                HandOrientationReplay::from_samples(&[(0.0, id), (0.01, bad)]),
                Err(ReplayError::Quaternion { index: 1, .. })
            ));
        }
        // One sample: the hand holds it.
        let r = HandOrientationReplay::from_samples(&[(3.0, [0.0, 1.0, 0.0, 0.0])]).unwrap();
        assert_eq!(r.duration(), 0.0);
        assert!(r.at(1.0).0.angle() < 1e-12);
    }
}
