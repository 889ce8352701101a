//! Orientation per MTw from reconstructed gyro, accelerometer and magnetometer data, with
//! VQF (`vqf-rs`), heading reset and paper A's calibration (eq. 18).

use std::collections::BTreeMap;

use vqf_rs::{Params, VQF};

use super::awinda::{AwindaDecoder, ImuSample, SampleKind};
use super::driver::MtwData;
use super::quat::{self, Mat3, Quat, Vec3};

/// Filter settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OrientationConfig {
    /// Fuse the magnetometer (heading from magnetic north instead of drifting).
    pub use_magnetometer: bool,
    /// VQF accelerometer time constant (s).
    pub tau_acc: f64,
    /// VQF magnetometer time constant (s).
    pub tau_mag: f64,
    /// Paper A eq. (18) R_calib: the hand frame in the robot base frame at calibration.
    pub hand_in_base_at_calibration: Mat3,
}

impl Default for OrientationConfig {
    fn default() -> Self {
        Self {
            use_magnetometer: true,
            tau_acc: 3.0,
            tau_mag: 9.0,
            hand_in_base_at_calibration: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        }
    }
}

/// One orientation estimate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OrientationEstimate {
    /// MTw device id.
    pub device_id: u32,
    /// Extended frame number.
    pub frame: i64,
    /// Host reception time (ns).
    pub t_ns: u64,
    /// Sensor to earth (ENU, z up) after heading reset, (w, x, y, z).
    pub quaternion: Quat,
    /// Orientation relative to the calibration pose, R_imu(t0)ᵀ R_imu(t), once calibrated.
    pub relative: Option<Quat>,
    /// Paper A's o_h = (α, β, γ) in degrees with R_rel = R_z(γ) R_y(β) R_x(α), once calibrated.
    pub euler_deg: Option<Vec3>,
    /// Paper A eq. (18): R_h^b = R_calib R_z(γ) R_y(β) R_x(α), once calibrated.
    pub hand_in_base: Option<Mat3>,
}

/// The filter of one MTw.
pub struct OrientationTracker {
    cfg: OrientationConfig,
    vqf: VQF,
    heading: Quat,
    calibration: Option<Quat>,
    last: Quat,
}

impl std::fmt::Debug for OrientationTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrientationTracker")
            .field("cfg", &self.cfg)
            .field("calibration", &self.calibration)
            .finish()
    }
}

fn from_vqf(q: vqf_rs::Quaternion) -> Quat {
    quat::normalize([q.0, q.1, q.2, q.3])
}

impl OrientationTracker {
    /// A filter for samples at `rate` Hz.
    pub fn new(rate: u16, cfg: OrientationConfig) -> Self {
        let ts = 1.0 / f64::from(rate.max(1));
        let params = Params {
            tau_acc: cfg.tau_acc.max(0.01),
            tau_mag: cfg.tau_mag.max(0.01),
            ..Default::default()
        };
        Self {
            cfg,
            vqf: VQF::new(ts, None, None, Some(params)),
            heading: quat::IDENTITY,
            calibration: None,
            last: quat::IDENTITY,
        }
    }

    /// Feeds a live sample (backfill samples are ignored: the filter never rewinds).
    pub fn update(&mut self, s: &ImuSample) -> Option<OrientationEstimate> {
        if s.kind != SampleKind::Live || !(s.dt > 0.0 && s.dt.is_finite()) {
            return None;
        }
        let finite = |v: &Vec3| v.iter().all(|x| x.is_finite());
        if !finite(&s.angular_rate) || !finite(&s.specific_force) {
            return None;
        }
        self.vqf.update_gyr_with_ts(s.angular_rate, s.dt);
        self.vqf.update_acc(s.specific_force);
        let q = match (self.cfg.use_magnetometer, s.magnetic_field) {
            (true, Some(m)) if finite(&m) => {
                self.vqf.update_mag(m);
                from_vqf(self.vqf.quat_9d())
            }
            (true, _) => from_vqf(self.vqf.quat_9d()),
            (false, _) => from_vqf(self.vqf.quat_6d()),
        };
        self.last = quat::normalize(quat::mul(self.heading, q));
        Some(self.estimate(s.device_id, s.frame, s.t_ns))
    }

    fn estimate(&self, device_id: u32, frame: i64, t_ns: u64) -> OrientationEstimate {
        let relative = self
            .calibration
            .map(|c| quat::normalize(quat::mul(quat::conj(c), self.last)));
        OrientationEstimate {
            device_id,
            frame,
            t_ns,
            quaternion: self.last,
            relative,
            euler_deg: relative.map(|r| quat::to_zyx(r).map(f64::to_degrees)),
            hand_in_base: relative
                .map(|r| quat::mat_mul(self.cfg.hand_in_base_at_calibration, quat::to_matrix(r))),
        }
    }

    /// The current orientation (sensor to earth, heading reset applied).
    pub fn orientation(&self) -> Quat {
        self.last
    }

    /// Heading reset: from now on the current yaw reads zero (tilt is kept).
    pub fn reset_heading(&mut self) {
        let yaw = quat::to_zyx(self.last)[2];
        let undo = [(yaw / 2.0).cos(), 0.0, 0.0, -(yaw / 2.0).sin()];
        self.heading = quat::normalize(quat::mul(undo, self.heading));
        self.last = quat::normalize(quat::mul(undo, self.last));
    }

    /// Paper A eq. (18): the operator holds the calibration pose; the current orientation
    /// becomes the reference the angles (α, β, γ) are measured from.
    pub fn calibrate(&mut self) {
        self.calibration = Some(self.last);
    }
}

/// Decoder and one filter per MTw: station data in, orientation estimates out.
#[derive(Debug)]
pub struct AwindaPipeline {
    rate: u16,
    cfg: OrientationConfig,
    decoder: AwindaDecoder,
    trackers: BTreeMap<u32, OrientationTracker>,
}

impl AwindaPipeline {
    /// A pipeline at the station's update rate.
    pub fn new(rate: u16, cfg: OrientationConfig) -> Self {
        Self {
            rate,
            cfg,
            decoder: AwindaDecoder::new(rate),
            trackers: BTreeMap::new(),
        }
    }

    /// Feeds one MTw message; returns the estimates of the live samples it completed
    /// (backfill samples are returned separately by [`AwindaPipeline::push_snapshot`]).
    pub fn push(&mut self, d: &MtwData) -> Vec<OrientationEstimate> {
        self.push_snapshot(d).0
    }

    /// Feeds one MTw message; returns the live estimates and all IMU samples (live and
    /// backfill) it completed.
    pub fn push_snapshot(&mut self, d: &MtwData) -> (Vec<OrientationEstimate>, Vec<ImuSample>) {
        let samples = self.decoder.push(d);
        let mut out = Vec::new();
        for s in &samples {
            let (rate, cfg) = (self.rate, self.cfg);
            let t = self
                .trackers
                .entry(s.device_id)
                .or_insert_with(|| OrientationTracker::new(rate, cfg));
            out.extend(t.update(s));
        }
        (out, samples)
    }

    /// Calibrates every MTw (the operator holds the calibration pose).
    pub fn calibrate(&mut self) {
        self.trackers.values_mut().for_each(|t| t.calibrate());
    }

    /// Heading reset on every MTw.
    pub fn reset_heading(&mut self) {
        self.trackers.values_mut().for_each(|t| t.reset_heading());
    }

    /// The decoder (statistics).
    pub fn decoder(&self) -> &AwindaDecoder {
        &self.decoder
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_angles_follow_paper_a_eq_18() {
        let mut t = OrientationTracker::new(100, OrientationConfig::default());
        t.last = quat::from_zyx(0.1, 0.2, 0.3);
        t.calibrate();
        // Rotate by α = 10°, β = −20°, γ = 30° about the sensor axes after calibration.
        let rel = quat::from_zyx(
            10f64.to_radians(),
            (-20f64).to_radians(),
            30f64.to_radians(),
        );
        t.last = quat::mul(t.last, rel);
        let e = t.estimate(1, 0, 0);
        let a = e.euler_deg.unwrap();
        assert!((a[0] - 10.0).abs() < 1e-9 && (a[1] + 20.0).abs() < 1e-9);
        assert!((a[2] - 30.0).abs() < 1e-9);
        let m = e.hand_in_base.unwrap();
        let r = quat::to_matrix(rel);
        for i in 0..3 {
            for j in 0..3 {
                assert!((m[i][j] - r[i][j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn heading_reset_zeroes_yaw_keeps_tilt() {
        let mut t = OrientationTracker::new(100, OrientationConfig::default());
        t.last = quat::from_zyx(0.2, -0.1, 1.3);
        t.reset_heading();
        let a = quat::to_zyx(t.orientation());
        assert!(a[2].abs() < 1e-9);
        assert!((a[0] - 0.2).abs() < 1e-9 && (a[1] + 0.1).abs() < 1e-9);
    }
}
