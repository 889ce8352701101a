//! Awinda: station control and bit-exact snapshots over a pty, gap and retransmission
//! handling, full-pipeline orientation accuracy against the emulator's ground truth, and
//! hostile snapshot bytes.

use std::collections::HashMap;
use std::time::Duration;

use drivers::xsens::awinda::{AwindaDecoder, MtwDecoder, SampleKind};
use drivers::xsens::driver::{MtwData, StationDriver, StationDriverConfig, StationEvent};
use drivers::xsens::motion::{
    ConstantRotation, HandMotion, MagneticDisturbance, Noise, OrientationSource,
};
use drivers::xsens::orientation::{AwindaPipeline, OrientationConfig, OrientationTracker};
use drivers::xsens::quat;
use drivers::xsens::station_emulator::{
    RadioModel, StationDevice, StationEmulator, StationEmulatorConfig,
};
use protocol::xbus::{
    AwindaSnapshot, DataItem, Frame, Framer, MessageId, MtData2, OutputConfiguration,
};

fn rotating(n: usize) -> Vec<Box<dyn OrientationSource>> {
    (0..n)
        .map(|i| {
            Box::new(ConstantRotation {
                start: quat::from_zyx(0.1 * i as f64, 0.0, 0.0),
                rate: [0.2, 0.5, -0.3],
            }) as Box<dyn OrientationSource>
        })
        .collect()
}

async fn event(d: &mut StationDriver) -> StationEvent {
    match tokio::time::timeout(Duration::from_secs(10), d.next()).await {
        Ok(Some(e)) => e,
        other => panic!("no station event: {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn station_control_and_bit_exact_snapshots_over_pty() {
    let cfg = StationEmulatorConfig::with_mtws(2);
    let emu = StationEmulator::spawn(cfg, rotating(2), None).unwrap();
    let mut dc = StationDriverConfig::new(emu.slave_path().to_string_lossy());
    dc.mtws = 2;
    dc.channel = 25;
    let mut drv = StationDriver::spawn(dc);
    match event(&mut drv).await {
        StationEvent::Connected(info) => {
            assert_eq!(info.device_id, 0x0120_0ABC);
            assert_eq!(info.product_code.as_deref(), Some("AW-A2"));
        }
        e => panic!("expected Connected, got {e:?}"),
    }
    assert_eq!(
        event(&mut drv).await,
        StationEvent::MtwsJoined(vec![0x00B4_1000, 0x00B4_1001])
    );
    // 2 MTws: the maximum 120 Hz.
    assert_eq!(
        event(&mut drv).await,
        StationEvent::Measuring { update_rate: 120 }
    );
    let mut got: Vec<MtwData> = Vec::new();
    while got.len() < 120 {
        if let StationEvent::Data(d) = event(&mut drv).await {
            got.push(d);
        }
    }
    let sent = emu.sent();
    for d in &got {
        let s = sent
            .iter()
            .find(|s| {
                s.snapshot.device_id == d.snapshot.device_id
                    && s.snapshot.frame_number == d.snapshot.frame_number
            })
            .expect("the emulator sent this snapshot");
        assert_eq!(s.snapshot.to_bytes(), d.snapshot.to_bytes(), "bit-exact");
        assert_eq!(s.bus_id, d.bus_id);
        assert!(!d.retransmitted);
        assert!(d.rssi.is_some());
    }
    // Bus ids follow the Configuration order.
    assert!(got.iter().all(|d| d.bus_id == 1 || d.bus_id == 2));
    assert!(
        got.iter()
            .all(|d| (d.bus_id == 1) == (d.snapshot.device_id == 0x00B4_1000))
    );
    drv.stop();
    loop {
        match event(&mut drv).await {
            StationEvent::Stopped => break,
            StationEvent::Data(_) => {}
            e => panic!("expected Stopped, got {e:?}"),
        }
    }
    assert_eq!(drv.stats().unexpected, 0);
    assert_eq!(drv.stats().device_errors, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn update_rate_is_capped_by_the_mtw_count() {
    let emu =
        StationEmulator::spawn(StationEmulatorConfig::with_mtws(6), rotating(6), None).unwrap();
    let mut dc = StationDriverConfig::new(emu.slave_path().to_string_lossy());
    dc.mtws = 6;
    dc.update_rate = Some(120);
    let mut drv = StationDriver::spawn(dc);
    loop {
        match event(&mut drv).await {
            StationEvent::Measuring { update_rate } => {
                assert_eq!(update_rate, 100);
                break;
            }
            StationEvent::MtwsJoined(ids) => assert_eq!(ids.len(), 6),
            StationEvent::Connected(_) => {}
            e => panic!("unexpected {e:?}"),
        }
    }
}

/// Drives a sans-IO station through its control sequence.
fn measuring_station(
    n: usize,
    rate: u16,
    radio: RadioModel,
    sources: Vec<Box<dyn OrientationSource>>,
) -> StationDevice {
    let mut cfg = StationEmulatorConfig::with_mtws(n);
    cfg.radio = radio;
    let mut st = StationDevice::new(cfg, sources);
    let ok = |r: Vec<Frame>, id: MessageId| assert_eq!(r[0].message_id, id, "{r:?}");
    ok(
        st.handle(&Frame::master(MessageId::GoToConfig, vec![])),
        MessageId::GoToConfigAck,
    );
    ok(
        st.handle(&Frame::master(MessageId::EnableMaster, vec![0, 11])),
        MessageId::EnableMasterAck,
    );
    st.set_time(60.0);
    ok(
        st.handle(&Frame::master(
            MessageId::SetOutputConfiguration,
            OutputConfiguration::awinda_snapshot(rate).to_bytes(),
        )),
        MessageId::SetOutputConfigurationAck,
    );
    ok(
        st.handle(&Frame::master(MessageId::GoToMeasurement, vec![])),
        MessageId::GoToMeasurementAck,
    );
    st
}

/// Encodes the station's frames onto a byte stream and decodes them as the driver does.
fn over_the_wire(frames: Vec<Frame>, framer: &mut Framer) -> Vec<MtwData> {
    let mut out = Vec::new();
    for f in frames {
        let bytes = f.to_bytes().unwrap();
        framer.push_all(&bytes, |g| {
            if g.message_id != MessageId::MtData2 {
                return;
            }
            let m = MtData2::decode(&g.payload).unwrap();
            let rssi = m.find(|i| match i {
                DataItem::Rssi(r) => Some(*r),
                _ => None,
            });
            for item in m.items {
                if let DataItem::AwindaSnapshot {
                    snapshot,
                    retransmitted,
                } = item
                {
                    out.push(MtwData {
                        t_ns: 0,
                        bus_id: g.bus_id,
                        snapshot,
                        retransmitted,
                        rssi,
                    });
                }
            }
        });
    }
    out
}

#[test]
fn gaps_and_retransmissions() {
    let radio = RadioModel {
        loss: 0.2,
        permanent_loss: 0.1,
        retransmit_delay: (2, 300),
        rssi_dbm: -70.0,
    };
    let mut st = measuring_station(2, 100, radio, rotating(2));
    let mut framer = Framer::new();
    let mut dec = AwindaDecoder::new(100);
    let mut live_end: HashMap<u32, i64> = HashMap::new();
    let mut live_spans: HashMap<u32, Vec<(i64, i64)>> = HashMap::new();
    let mut first: HashMap<u32, i64> = HashMap::new();
    let mut backfill = 0;
    let frames_run = 3000;
    for _ in 0..frames_run {
        for d in over_the_wire(st.next_frame(), &mut framer) {
            for s in dec.push(&d) {
                match s.kind {
                    SampleKind::Live => {
                        // Live samples arrive in order and tile the time axis.
                        let start = s.frame - i64::from(s.frames);
                        if let Some(prev) = live_end.get(&s.device_id) {
                            assert_eq!(*prev, start, "live samples must be contiguous");
                        } else {
                            first.insert(s.device_id, start);
                        }
                        live_end.insert(s.device_id, s.frame);
                        live_spans
                            .entry(s.device_id)
                            .or_default()
                            .push((start, s.frame));
                        assert!((s.dt - f64::from(s.frames) / 100.0).abs() < 1e-12);
                        // The constant rotation is recovered across every gap.
                        for (w, t) in s.angular_rate.iter().zip([0.2, 0.5, -0.3]) {
                            assert!(
                                (w - t).abs() < 0.05,
                                "rate {:?} over {} frames",
                                s.angular_rate,
                                s.frames
                            );
                        }
                    }
                    SampleKind::Backfill => {
                        backfill += 1;
                        // A backfill refines an interval a live sample already spanned.
                        let start = s.frame - i64::from(s.frames);
                        let spans = &live_spans[&s.device_id];
                        assert!(
                            spans
                                .iter()
                                .any(|(a, b)| *a <= start && s.frame <= *b && b - a > 1)
                        );
                    }
                }
            }
        }
    }
    assert!(backfill > 100, "backfill samples: {backfill}");
    for (id, st) in dec.stats() {
        let covered = live_end[&id] - first[&id];
        // Everything from the first to the last live frame is covered exactly once.
        assert_eq!(covered as u64, st.live - 1 + st.lost_live, "{st:?}");
        assert!((st.live_loss_ratio() - 0.2).abs() < 0.03, "{st:?}");
        // Every lost frame is recovered, expired, or still inside the window.
        assert!(st.recovered + st.unrecovered <= st.lost_live);
        // 10% of lost slots are never resent; the rest arrive unless still in flight
        // (at most 300 frames × 20% loss ≈ 60 at the end of the run).
        assert!(
            st.recovered as f64 >= 0.85 * 0.9 * st.lost_live as f64 - 60.0,
            "{st:?}"
        );
        assert!(st.unrecovered > 0, "{st:?}");
        assert_eq!(st.duplicates, 0);
        assert_eq!(st.invalid, 0);
        assert!(st.rssi.count > 0 && st.rssi.min <= st.rssi.max);
        assert!((st.rssi.mean + 70.0).abs() < 3.0, "{st:?}");
    }
}

/// Runs the whole pipeline (emulator → bytes → decoder → VQF) on a hand motion and returns
/// (RMS, max) of the orientation error in degrees after calibration, and the RMS of the
/// absolute inclination (tilt) error, which needs no calibration.
fn hand_motion_error(radio: RadioModel, use_mag: bool) -> (f64, f64, f64) {
    hand_motion_error_with(radio, use_mag, None)
}

/// As [`hand_motion_error`], optionally with a magnetic disturbance (start, end, field).
fn hand_motion_error_with(
    radio: RadioModel,
    use_mag: bool,
    disturbance: Option<(f64, f64, [f64; 3])>,
) -> (f64, f64, f64) {
    let rate = 100u16;
    let motion = HandMotion {
        rest: 8.0,
        phase: 0.0,
        base: quat::from_zyx(0.15, -0.1, 0.3),
    };
    let source: Box<dyn OrientationSource> = match disturbance {
        None => Box::new(motion),
        Some((a, b, field)) => Box::new(MagneticDisturbance {
            inner: motion,
            during: (a, b),
            field,
        }),
    };
    let mut st = measuring_station(1, rate, radio, vec![source]);
    let mut framer = Framer::new();
    let cfg = OrientationConfig {
        use_magnetometer: use_mag,
        ..Default::default()
    };
    let mut pipe = AwindaPipeline::new(rate, cfg);
    let mut truth: HashMap<u32, quat::Quat> = HashMap::new();
    let mut calib_truth = None;
    let mut first_frame = None;
    let (mut sum_sq, mut max, mut n) = (0.0f64, 0.0f64, 0u64);
    let (mut tilt_sq, mut tilt_n) = (0.0f64, 0u64);
    let total_frames = 48 * u32::from(rate);
    for _ in 0..total_frames {
        let frames = st.next_frame();
        for t in &st.last_truth {
            truth.insert(t.frame_number, t.motion.orientation);
        }
        for d in over_the_wire(frames, &mut framer) {
            for e in pipe.push(&d) {
                let first = *first_frame.get_or_insert(e.frame - 1);
                let t = (e.frame - first) as f64 / f64::from(rate);
                let q_true = truth[&(e.frame as u32)];
                if t >= 7.5 {
                    // Gravity direction in the body frame, estimated vs true.
                    let up_est = quat::rotate_inv(e.quaternion, [0.0, 0.0, 1.0]);
                    let up_true = quat::rotate_inv(q_true, [0.0, 0.0, 1.0]);
                    let dot: f64 = up_est.iter().zip(up_true).map(|(a, b)| a * b).sum();
                    let tilt = dot.clamp(-1.0, 1.0).acos().to_degrees();
                    tilt_sq += tilt * tilt;
                    tilt_n += 1;
                }
                if calib_truth.is_none() && t >= 7.5 {
                    pipe.calibrate();
                    calib_truth = Some(q_true);
                    continue;
                }
                if let (Some(c), Some(rel)) = (calib_truth, e.relative) {
                    let rel_true = quat::mul(quat::conj(c), q_true);
                    let err = quat::angle_between(rel, rel_true).to_degrees();
                    sum_sq += err * err;
                    max = max.max(err);
                    n += 1;
                }
            }
        }
    }
    assert!(n > 3000, "evaluated {n} estimates");
    (
        (sum_sq / n as f64).sqrt(),
        max,
        (tilt_sq / tilt_n.max(1) as f64).sqrt(),
    )
}

#[test]
fn orientation_accuracy_on_a_hand_motion() {
    let clean = RadioModel::default();
    let lossy = RadioModel {
        loss: 0.1,
        permanent_loss: 0.2,
        retransmit_delay: (2, 300),
        rssi_dbm: -75.0,
    };
    let (rms, max, tilt) = hand_motion_error(clean, true);
    println!(
        "orientation error, no radio loss, 9D: RMS {rms:.3} deg, max {max:.3} deg, tilt RMS {tilt:.3} deg"
    );
    let (rms_l, max_l, tilt_l) = hand_motion_error(lossy, true);
    println!(
        "orientation error, 10% radio loss, 9D: RMS {rms_l:.3} deg, max {max_l:.3} deg, tilt RMS {tilt_l:.3} deg"
    );
    let (rms6, max6, tilt6) = hand_motion_error(clean, false);
    println!(
        "orientation error, no radio loss, 6D: RMS {rms6:.3} deg, max {max6:.3} deg, tilt RMS {tilt6:.3} deg"
    );
    assert!(tilt < 1.0 && tilt_l < 1.0 && tilt6 < 1.0);
    // A 10 s disturbance of 0.5 a.u. (half the Earth field) horizontally, as steel near
    // the hand would cause: VQF's rejection keeps 9D close to 6D.
    let dist = Some((20.0, 30.0, [0.5, 0.0, 0.0]));
    let (rms_d, max_d, _) = hand_motion_error_with(clean, true, dist);
    println!(
        "orientation error, 10 s magnetic disturbance, 9D: RMS {rms_d:.3} deg, max {max_d:.3} deg"
    );
    let (rms_d6, max_d6, _) = hand_motion_error_with(clean, false, dist);
    println!(
        "orientation error, 10 s magnetic disturbance, 6D: RMS {rms_d6:.3} deg, max {max_d6:.3} deg"
    );
    assert!(rms_d6 < 1.0, "6D ignores the magnetometer: {rms_d6}");
    assert!(
        rms_d < 2.0 && max_d < 5.0,
        "disturbed 9D: {rms_d} / {max_d}"
    );
    assert!(rms < 1.0 && max < 2.5, "clean: {rms} / {max}");
    assert!(rms_l < 1.0 && max_l < 2.5, "lossy: {rms_l} / {max_l}");
    assert!(rms6 < 1.0 && max6 < 2.5, "6D: {rms6} / {max6}");
}

#[test]
fn hostile_snapshot_bytes() {
    let mut good = AwindaSnapshot {
        device_id: 0x00B4_0001,
        frame_number: 10,
        iq: [0; 3],
        iv: [0; 3],
        mag: [0; 3],
        baro: 0,
        status: 0,
        acc_clipping: 0,
        gyr_clipping: 0,
    };
    good.set_quaternion(quat::IDENTITY).unwrap();
    let mut d = MtwDecoder::new(1, 100, 3.0);
    assert!(d.push(&good, false, None, 0).is_empty());
    // Components whose squares sum above 1: rejected, counted, no sample.
    let mut bad = good;
    bad.frame_number = 11;
    bad.iq = [i32::MAX, i32::MAX, i32::MIN];
    assert!(d.push(&bad, false, None, 0).is_empty());
    assert_eq!(d.stats().invalid, 1);
    // Frame going backwards: dropped as a duplicate, never reordered.
    let mut back = good;
    back.frame_number = 9;
    assert!(d.push(&back, false, None, 0).is_empty());
    assert_eq!(d.stats().duplicates, 1);
    // A jump of 2^31 frames: a restart, not a 21-million-second sample.
    let mut jump = good;
    jump.frame_number = 10u32.wrapping_add(0x7FFF_FFFF);
    assert!(d.push(&jump, false, None, 0).is_empty());
    assert_eq!(d.stats().resyncs, 1);
    // More device ids than a station can serve.
    let mut dec = AwindaDecoder::new(100);
    for i in 0..40u32 {
        let mut s = good;
        s.device_id = 0x00B4_0000 + i;
        dec.push_snapshot(&s, false, None, 0);
    }
    assert_eq!(dec.rejected, 8);
    // Random bytes and random flags: never a panic, never a non-finite sample.
    let mut rng = Noise::new(99);
    let mut dec = AwindaDecoder::new(60);
    let mut tracker = OrientationTracker::new(60, OrientationConfig::default());
    let mut accepted = 0;
    for i in 0..20_000u32 {
        let mut bytes = [0u8; 46];
        for b in bytes.iter_mut() {
            *b = rng.next_u64() as u8;
        }
        // Keep a few device ids and plausible frame numbers half of the time.
        bytes[0..4].copy_from_slice(&(0x00B4_0000 + (i % 3)).to_be_bytes());
        if i % 2 == 0 {
            bytes[4..8].copy_from_slice(&(i / 2).to_be_bytes());
        }
        let Ok(s) = AwindaSnapshot::decode(&bytes) else {
            continue;
        };
        // Via MTData2 too (both XDIs), as the driver sees it.
        let xdi = 0xC810u16 | (i % 2) as u16;
        let mut payload = xdi.to_be_bytes().to_vec();
        payload.push(46);
        payload.extend_from_slice(&bytes);
        let m = MtData2::decode(&payload).unwrap();
        assert!(matches!(m.items[0], DataItem::AwindaSnapshot { .. }));
        for out in dec.push_snapshot(&s, i % 5 == 0, Some(-60), 0) {
            accepted += 1;
            assert!(out.dt > 0.0 && out.dt.is_finite());
            assert!(out.angular_rate.iter().all(|v| v.is_finite()));
            assert!(out.specific_force.iter().all(|v| v.is_finite()));
            if let Some(e) = tracker.update(&out) {
                assert!(e.quaternion.iter().all(|v| v.is_finite()));
            }
        }
        // Truncated and oversized items are typed errors.
        assert!(AwindaSnapshot::decode(&bytes[..45]).is_err());
        let mut long = payload.clone();
        long[2] = 47;
        long.push(0);
        assert!(MtData2::decode(&long).is_err());
    }
    let total_invalid: u64 = dec.stats().values().map(|s| s.invalid).sum();
    assert!(total_invalid > 0);
    assert!(accepted > 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn station_restart_is_survived() {
    let link = std::env::temp_dir().join(format!("xsens-station-{}", std::process::id()));
    let emu = StationEmulator::spawn(
        StationEmulatorConfig::with_mtws(1),
        rotating(1),
        Some(&link),
    )
    .unwrap();
    let mut dc = StationDriverConfig::new(link.to_string_lossy());
    dc.timing.data_timeout = Duration::from_millis(500);
    let mut drv = StationDriver::spawn(dc);
    loop {
        if let StationEvent::Data(_) = event(&mut drv).await {
            break;
        }
    }
    drop(emu);
    loop {
        match event(&mut drv).await {
            StationEvent::Disconnected { .. } => break,
            StationEvent::Data(_) => {}
            e => panic!("expected Disconnected, got {e:?}"),
        }
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let _emu2 = StationEmulator::spawn(
        StationEmulatorConfig::with_mtws(1),
        rotating(1),
        Some(&link),
    )
    .unwrap();
    loop {
        match event(&mut drv).await {
            StationEvent::Measuring { update_rate } => {
                assert_eq!(update_rate, 120);
                break;
            }
            StationEvent::Disconnected { .. }
            | StationEvent::Connected(_)
            | StationEvent::MtwsJoined(_) => {}
            e => panic!("unexpected {e:?}"),
        }
    }
    assert!(matches!(event(&mut drv).await, StationEvent::Data(_)));
    assert_eq!(drv.stats().connections, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cli_read_awinda_calibrates_and_stops() {
    use drivers::xsens::cli::{AwindaOutput, read_awinda};
    let emu =
        StationEmulator::spawn(StationEmulatorConfig::with_mtws(2), rotating(2), None).unwrap();
    let mut dc = StationDriverConfig::new(emu.slave_path().to_string_lossy());
    dc.mtws = 2;
    let mut estimates = Vec::new();
    let mut stopped = false;
    tokio::time::timeout(
        Duration::from_secs(20),
        read_awinda(
            dc,
            OrientationConfig::default(),
            Some(Duration::from_millis(300)),
            Some(240),
            |o| {
                match o {
                    AwindaOutput::Estimate(e) => estimates.push(*e),
                    AwindaOutput::Event(StationEvent::Stopped) => stopped = true,
                    AwindaOutput::Event(_) => {}
                }
                true
            },
        ),
    )
    .await
    .unwrap();
    assert!(stopped);
    assert!(estimates.len() >= 240);
    let calibrated: Vec<_> = estimates.iter().filter(|e| e.euler_deg.is_some()).collect();
    assert!(!calibrated.is_empty());
    // Right after calibration the angles are near zero and then grow with the rotation.
    let first = calibrated[0].euler_deg.unwrap();
    assert!(first.iter().all(|a| a.abs() < 2.0), "{first:?}");
    assert!(
        estimates
            .iter()
            .all(|e| e.quaternion.iter().all(|v| v.is_finite()))
    );
}
