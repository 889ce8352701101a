//! Awinda snapshots → IMU data, per MTw (xsens_awinda.md §4b).
//!
//! Consecutive cumulative snapshots are differenced in wrapping arithmetic: the velocity
//! increment ΔV = wrap32(iV_k − iV_{k−1}) · 2^-16 (reference frame), the specific force
//! a = R(q_mid)ᵀ ΔV / Δt with q_mid the slerp halfway between the two orientations, the
//! orientation increment dq = conj(q_{k−1}) ⊗ q_k and the angular rate rotvec(dq) / Δt. Over
//! missing frames the same formulas give the exact total increment with Δt = n / rate.
//!
//! The live stream is delivered in order and never rewound. Retransmissions (XDI 0xC811)
//! that arrive within the history window (default 3.5 s) and fill a frame the live stream
//! skipped produce [`SampleKind::Backfill`] samples for the intervals they complete, for
//! recording and offline use; a later backfill of an interval refines an earlier one.

use std::collections::{BTreeMap, BTreeSet};

use protocol::xbus::AwindaSnapshot;

use super::driver::MtwData;
use super::quat::{self, Quat, Vec3};

/// Whether a sample came from the live stream or from a retransmission.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SampleKind {
    /// In order, as the frames arrived live (possibly spanning lost frames).
    Live,
    /// Completed later from a retransmission; covers frames already spanned by a live sample.
    Backfill,
}

/// IMU quantities of one MTw over the interval (`frame − frames`, `frame`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImuSample {
    /// MTw device id.
    pub device_id: u32,
    /// Extended (unwrapped) frame number at the end of the interval.
    pub frame: i64,
    /// Frames the interval spans (1 without loss).
    pub frames: u32,
    /// Δt = frames / rate (s).
    pub dt: f64,
    /// Mean angular rate over the interval, body frame (rad/s): rotvec(dq) / Δt.
    pub angular_rate: Vec3,
    /// Mean specific force, body frame (m/s²): R(q_mid)ᵀ ΔV / Δt.
    pub specific_force: Vec3,
    /// Orientation increment dq = conj(q_{k−1}) ⊗ q_k.
    pub delta_q: Quat,
    /// Velocity increment in the integrator's reference frame (m/s).
    pub delta_v: Vec3,
    /// The cumulative (gyro-only) SDI orientation at the end of the interval.
    pub sdi_orientation: Quat,
    /// Magnetic field (a.u., scale inferred) when the snapshot marks it new.
    pub magnetic_field: Option<Vec3>,
    /// Pressure (Pa, inferred) when the snapshot marks it new.
    pub pressure: Option<f64>,
    /// Live or backfill.
    pub kind: SampleKind,
    /// Host reception time of the snapshot closing the interval (ns).
    pub t_ns: u64,
}

/// RSSI statistics of one MTw (dBm).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RssiStats {
    /// Messages with an RSSI.
    pub count: u64,
    /// Lowest.
    pub min: i8,
    /// Highest.
    pub max: i8,
    /// Mean.
    pub mean: f64,
    /// Latest.
    pub last: i8,
}

impl RssiStats {
    fn add(&mut self, v: i8) {
        if self.count == 0 {
            self.min = v;
            self.max = v;
        }
        self.min = self.min.min(v);
        self.max = self.max.max(v);
        self.count += 1;
        self.mean += (f64::from(v) - self.mean) / self.count as f64;
        self.last = v;
    }
}

/// Per-MTw packet statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MtwStats {
    /// Live snapshots accepted.
    pub live: u64,
    /// Frames missing from the live stream.
    pub lost_live: u64,
    /// Retransmitted snapshots received.
    pub retransmissions: u64,
    /// Retransmissions that filled a missing frame.
    pub recovered: u64,
    /// Missing frames that left the history window without a retransmission.
    pub unrecovered: u64,
    /// Duplicates and out-of-order live snapshots dropped.
    pub duplicates: u64,
    /// Retransmissions of frames outside the window or never missing.
    pub late_discarded: u64,
    /// Snapshots rejected as invalid (quaternion norm > 1).
    pub invalid: u64,
    /// Integrator restarts (frame jump beyond the window): differencing starts over.
    pub resyncs: u64,
    /// RSSI.
    pub rssi: RssiStats,
}

impl MtwStats {
    /// Fraction of frames that missed their live slot.
    pub fn live_loss_ratio(&self) -> f64 {
        let total = self.live + self.lost_live;
        if total == 0 {
            0.0
        } else {
            self.lost_live as f64 / total as f64
        }
    }
}

/// Snapshot differencing of one MTw.
#[derive(Debug, Clone)]
pub struct MtwDecoder {
    device_id: u32,
    rate: f64,
    window: i64,
    last: Option<(i64, u32)>,
    history: BTreeMap<i64, AwindaSnapshot>,
    missing: BTreeSet<i64>,
    stats: MtwStats,
}

impl MtwDecoder {
    /// A decoder for one MTw at `rate` Hz with a retransmission window of `window_s` seconds.
    pub fn new(device_id: u32, rate: u16, window_s: f64) -> Self {
        let rate = f64::from(rate.max(1));
        Self {
            device_id,
            rate,
            window: ((window_s * rate).ceil() as i64).max(8),
            last: None,
            history: BTreeMap::new(),
            missing: BTreeSet::new(),
            stats: MtwStats::default(),
        }
    }

    /// Statistics so far.
    pub fn stats(&self) -> MtwStats {
        self.stats
    }

    /// Differences two snapshots `n` frames apart.
    fn sample(
        &self,
        a: &AwindaSnapshot,
        b: &AwindaSnapshot,
        end: i64,
        n: i64,
        kind: SampleKind,
        t_ns: u64,
    ) -> Option<ImuSample> {
        let qa = a.quaternion().ok()?;
        let qb = b.quaternion().ok()?;
        let frames = u32::try_from(n).ok().filter(|n| *n > 0)?;
        let dt = f64::from(frames) / self.rate;
        let dq = quat::normalize(quat::mul(quat::conj(qa), qb));
        let w = quat::to_rotvec(dq).map(|v| v / dt);
        let q_mid = quat::slerp(qa, qb, 0.5);
        let dv = AwindaSnapshot::velocity_increment(a, b);
        let f = quat::rotate_inv(q_mid, dv).map(|v| v / dt);
        Some(ImuSample {
            device_id: self.device_id,
            frame: end,
            frames,
            dt,
            angular_rate: w,
            specific_force: f,
            delta_q: dq,
            delta_v: dv,
            sdi_orientation: qb,
            magnetic_field: b.mag_is_new().then(|| b.mag_au()),
            pressure: b.baro_is_new().then_some(f64::from(b.baro)),
            kind,
            t_ns,
        })
    }

    fn prune(&mut self, newest: i64) {
        let oldest = newest - self.window;
        while let Some((&k, _)) = self.history.first_key_value() {
            if k >= oldest {
                break;
            }
            self.history.pop_first();
        }
        while let Some(&k) = self.missing.first() {
            if k >= oldest {
                break;
            }
            self.missing.pop_first();
            self.stats.unrecovered += 1;
        }
    }

    /// Feeds one snapshot; returns the samples it completes (at most two).
    pub fn push(
        &mut self,
        snap: &AwindaSnapshot,
        retransmitted: bool,
        rssi: Option<i8>,
        t_ns: u64,
    ) -> Vec<ImuSample> {
        if let Some(r) = rssi {
            self.stats.rssi.add(r);
        }
        if snap.quaternion().is_err() {
            self.stats.invalid += 1;
            return Vec::new();
        }
        let mut out = Vec::new();
        if retransmitted {
            self.stats.retransmissions += 1;
            let Some((last_ext, last_raw)) = self.last else {
                self.stats.late_discarded += 1;
                return out;
            };
            let ext = last_ext + i64::from(snap.frame_number.wrapping_sub(last_raw) as i32);
            if !self.missing.remove(&ext) {
                if self.history.contains_key(&ext) {
                    self.stats.duplicates += 1;
                } else {
                    self.stats.late_discarded += 1;
                }
                return out;
            }
            self.stats.recovered += 1;
            self.history.insert(ext, *snap);
            let prev = self.history.range(..ext).next_back().map(|(k, v)| (*k, *v));
            let next = self.history.range(ext + 1..).next().map(|(k, v)| (*k, *v));
            if let Some((pk, p)) = prev {
                out.extend(self.sample(&p, snap, ext, ext - pk, SampleKind::Backfill, t_ns));
            }
            if let Some((nk, n)) = next {
                out.extend(self.sample(snap, &n, nk, nk - ext, SampleKind::Backfill, t_ns));
            }
            return out;
        }
        let ext = match self.last {
            None => i64::from(snap.frame_number),
            Some((last_ext, last_raw)) => {
                let d = i64::from(snap.frame_number.wrapping_sub(last_raw) as i32);
                if d <= 0 {
                    self.stats.duplicates += 1;
                    return out;
                }
                if d > self.window {
                    // Integrator or radio restart: start over.
                    self.stats.resyncs += 1;
                    self.history.clear();
                    self.stats.unrecovered += self.missing.len() as u64;
                    self.missing.clear();
                    self.last = Some((last_ext + d, snap.frame_number));
                    self.history.insert(last_ext + d, *snap);
                    self.stats.live += 1;
                    return out;
                }
                let ext = last_ext + d;
                if let Some(prev) = self.history.get(&last_ext).copied() {
                    out.extend(self.sample(&prev, snap, ext, d, SampleKind::Live, t_ns));
                }
                for m in last_ext + 1..ext {
                    self.missing.insert(m);
                }
                self.stats.lost_live += (d - 1) as u64;
                ext
            }
        };
        self.stats.live += 1;
        self.last = Some((ext, snap.frame_number));
        self.history.insert(ext, *snap);
        self.prune(ext);
        out
    }
}

/// Most MTws one station serves.
pub const MAX_MTWS: usize = 32;

/// Snapshot differencing for every MTw of a station, keyed by device id.
#[derive(Debug, Clone)]
pub struct AwindaDecoder {
    rate: u16,
    window_s: f64,
    mtws: BTreeMap<u32, MtwDecoder>,
    /// Snapshots dropped because more than [`MAX_MTWS`] device ids appeared.
    pub rejected: u64,
}

impl AwindaDecoder {
    /// A decoder for the station's update rate, with a 3.5 s retransmission window.
    pub fn new(rate: u16) -> Self {
        Self {
            rate,
            window_s: 3.5,
            mtws: BTreeMap::new(),
            rejected: 0,
        }
    }

    /// Feeds one MTw data message from the station driver.
    pub fn push(&mut self, d: &MtwData) -> Vec<ImuSample> {
        self.push_snapshot(&d.snapshot, d.retransmitted, d.rssi, d.t_ns)
    }

    /// Feeds one snapshot.
    pub fn push_snapshot(
        &mut self,
        snap: &AwindaSnapshot,
        retransmitted: bool,
        rssi: Option<i8>,
        t_ns: u64,
    ) -> Vec<ImuSample> {
        if !self.mtws.contains_key(&snap.device_id) && self.mtws.len() >= MAX_MTWS {
            self.rejected += 1;
            return Vec::new();
        }
        let (rate, window) = (self.rate, self.window_s);
        self.mtws
            .entry(snap.device_id)
            .or_insert_with(|| MtwDecoder::new(snap.device_id, rate, window))
            .push(snap, retransmitted, rssi, t_ns)
    }

    /// Statistics per MTw.
    pub fn stats(&self) -> BTreeMap<u32, MtwStats> {
        self.mtws.iter().map(|(k, v)| (*k, v.stats())).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap(frame: u32, q: Quat, v: Vec3) -> AwindaSnapshot {
        let mut s = AwindaSnapshot {
            device_id: 0x00B4_0001,
            frame_number: frame,
            iq: [0; 3],
            iv: [0; 3],
            mag: [0; 3],
            baro: 0,
            status: 0,
            acc_clipping: 0,
            gyr_clipping: 0,
        };
        s.set_quaternion(q).unwrap();
        s.set_velocity(v).unwrap();
        s
    }

    #[test]
    fn differencing_across_a_wrap_and_a_gap() {
        let mut d = MtwDecoder::new(1, 100, 3.0);
        let q0 = quat::IDENTITY;
        let q1 = quat::from_rotvec([0.0, 0.0, 0.03]);
        assert!(
            d.push(&snap(u32::MAX, q0, [32767.0, 0.0, 0.0]), false, None, 0)
                .is_empty()
        );
        // Three frames later across the u32 wrap, velocity wrapping past +32768 m/s.
        let out = d.push(&snap(2, q1, [32767.0 + 0.3, 0.0, 0.0]), false, Some(-50), 0);
        assert_eq!(out.len(), 1);
        let s = out[0];
        assert_eq!(s.frames, 3);
        assert!((s.dt - 0.03).abs() < 1e-12);
        assert!(
            (s.angular_rate[2] - 1.0).abs() < 1e-3,
            "{:?}",
            s.angular_rate
        );
        assert!((s.delta_v[0] - 0.3).abs() < 1e-3, "{:?}", s.delta_v);
        assert_eq!(d.stats().lost_live, 2);
        // Retransmission of a missing frame backfills both sides.
        let b = d.push(
            &snap(0, quat::from_rotvec([0.0, 0.0, 0.01]), [32767.1, 0.0, 0.0]),
            true,
            None,
            0,
        );
        assert_eq!(b.len(), 2);
        assert!(b.iter().all(|s| s.kind == SampleKind::Backfill));
        assert_eq!((b[0].frame, b[0].frames), (i64::from(u32::MAX) + 1, 1));
        assert_eq!(b[1].frames, 2);
        // A duplicate retransmission and an old live frame change nothing.
        assert!(d.push(&snap(0, q1, [0.0; 3]), true, None, 0).is_empty());
        assert!(d.push(&snap(1, q1, [0.0; 3]), false, None, 0).is_empty());
        let st = d.stats();
        assert_eq!((st.recovered, st.duplicates), (1, 2));
    }
}
