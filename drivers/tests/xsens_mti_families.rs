//! The MTi emulator as an MTi 1-, 10-, 100- and 600-series device (sans-IO): every output
//! type at its limit rate, every precision and frame, SampleTimeFine on the internal clock,
//! the configuration messages a real MTi-300 answers, and the error codes of invalid requests.

use drivers::xsens::emulator::{
    MtiDevice, MtiEmulatorConfig, MtiFamily, MtiKind, MtiProduct, RESET_ORIENTATION, frame_rotation,
};
use drivers::xsens::motion::{ConstantRotation, Stationary};
use drivers::xsens::quat;
use protocol::xbus::config::{OutputSetting, RATE_MAX};
use protocol::xbus::mtdata2::{RealKind, xdi};
use protocol::xbus::{
    CoordinateFrame, DataItem, ErrorCode, Frame, MessageId, MtData2, OutputConfiguration, Precision,
};

const PRODUCTS: [&str; 4] = ["mti-3", "mti-30", "mti-300", "mti-630"];

/// Every MTData2 type an MTi may offer (the MTw-only ones are in `MTW_ONLY`).
const MTI_TYPES: [u16; 21] = [
    xdi::PACKET_COUNTER,
    xdi::PACKET_COUNTER8,
    xdi::SAMPLE_TIME_FINE,
    xdi::SAMPLE_TIME_COARSE,
    xdi::UTC_TIME,
    xdi::TEMPERATURE,
    xdi::QUATERNION,
    xdi::ROTATION_MATRIX,
    xdi::EULER_ANGLES,
    xdi::BARO_PRESSURE,
    xdi::DELTA_V,
    xdi::ACCELERATION,
    xdi::FREE_ACCELERATION,
    xdi::ACCELERATION_HR,
    xdi::RATE_OF_TURN,
    xdi::DELTA_Q,
    xdi::RATE_OF_TURN_HR,
    xdi::MAGNETIC_FIELD,
    xdi::STATUS_BYTE,
    xdi::STATUS_WORD,
    xdi::DEVICE_ID,
];

const MTW_ONLY: [u16; 6] = [
    xdi::FRAME_RANGE,
    xdi::TRIGGER_IN1,
    xdi::TRIGGER_IN2,
    xdi::AWINDA_SNAPSHOT,
    xdi::FULL_SNAPSHOT,
    xdi::RSSI,
];

fn quiet(product: MtiProduct) -> MtiEmulatorConfig {
    MtiEmulatorConfig {
        orientation_noise_deg: 0.0,
        gyro_noise: 0.0,
        acc_noise: 0.0,
        mag_noise: 0.0,
        ..MtiEmulatorConfig::for_product(product)
    }
}

fn device(name: &str) -> MtiDevice {
    let p = MtiProduct::from_name(name).expect("product");
    MtiDevice::new(
        quiet(p),
        Box::new(ConstantRotation {
            start: quat::from_zyx(0.3, -0.2, 1.1),
            rate: [0.4, -0.3, 0.6],
        }),
    )
}

fn send(d: &mut MtiDevice, id: impl Into<MessageId>, payload: Vec<u8>) -> Frame {
    let r = d.handle(&Frame::master(id, payload));
    assert_eq!(r.len(), 1, "one reply expected: {r:?}");
    r.into_iter().next().expect("reply")
}

fn configure(d: &mut MtiDevice, c: &OutputConfiguration) -> Frame {
    send(d, MessageId::SetOutputConfiguration, c.to_bytes())
}

fn error_code(f: &Frame) -> Option<ErrorCode> {
    (f.message_id == MessageId::Error).then(|| ErrorCode::from_raw(f.payload[0]))
}

fn setting(x: u16, rate: u16) -> OutputSetting {
    OutputSetting { xdi: x, rate }
}

fn packets(d: &mut MtiDevice, n: usize) -> Vec<(MtData2, drivers::xsens::emulator::SentSample)> {
    (0..n)
        .map(|_| {
            let (f, s) = d.next_sample().expect("measuring");
            assert_eq!(f.message_id, MessageId::MtData2);
            (MtData2::decode(&f.payload).expect("decodes"), s)
        })
        .collect()
}

#[test]
fn product_names_choose_family_kind_and_limits() {
    let cases = [
        ("mti-3", MtiFamily::Series1, MtiKind::Ahrs, 1000, None),
        ("mti-1", MtiFamily::Series1, MtiKind::Imu, 1000, None),
        ("MTi-30", MtiFamily::Series10, MtiKind::Ahrs, 2000, None),
        (
            "mti-100",
            MtiFamily::Series100,
            MtiKind::Imu,
            2000,
            Some(100),
        ),
        (
            "mti-300",
            MtiFamily::Series100,
            MtiKind::Ahrs,
            2000,
            Some(100),
        ),
        (
            "mti-g-710",
            MtiFamily::Series100,
            MtiKind::Ahrs,
            2000,
            Some(100),
        ),
        (
            "mti-620",
            MtiFamily::Series600,
            MtiKind::Vru,
            2000,
            Some(100),
        ),
        (
            "mti-680",
            MtiFamily::Series600,
            MtiKind::Ahrs,
            2000,
            Some(100),
        ),
    ];
    for (name, family, kind, clock, baro) in cases {
        let p = MtiProduct::from_name(name).unwrap_or_else(|| panic!("{name}"));
        assert_eq!(
            (p.family, p.kind, p.clock_hz, p.baro_max_hz),
            (family, kind, clock, baro),
            "{name}"
        );
        assert_eq!(p.orientation_max_hz, 400);
    }
    for bad in ["mti-4", "mti-5000", "awinda", "mti-"] {
        assert!(MtiProduct::from_name(bad).is_none(), "{bad}");
    }
    let p = MtiProduct::from_name("mti-300").unwrap();
    assert_eq!(p.device_id, 0x0370_1234);
    assert_eq!(p.product_code, "MTi-300-2A8G4");
}

/// Every offered type at its limit rate, per family: each arrives exactly at its cadence
/// on the internal clock over one second of device time, SampleTimeFine counts that clock.
#[test]
fn every_output_type_at_its_limit_rate_per_family() {
    for name in PRODUCTS {
        let p = MtiProduct::from_name(name).unwrap();
        let clock = u64::from(p.clock_hz);
        let offered: Vec<(u16, u16)> = MTI_TYPES
            .iter()
            .filter_map(|t| p.limit(*t).map(|l| (*t, l)))
            .collect();
        assert!(offered.len() >= 18, "{name}: {offered:?}");
        let mut d = device(name);
        let c = OutputConfiguration(offered.iter().map(|(t, l)| setting(*t, *l)).collect());
        let echo = configure(&mut d, &c);
        assert_eq!(
            echo.message_id,
            MessageId::SetOutputConfigurationAck,
            "{name}"
        );
        assert_eq!(
            echo.payload,
            c.to_bytes(),
            "{name}: the ack echoes the configuration"
        );
        send(&mut d, MessageId::GoToMeasurement, vec![]);
        let got = packets(&mut d, clock as usize);
        let mut counts = std::collections::BTreeMap::<u16, u64>::new();
        for (k, (m, sent)) in got.iter().enumerate() {
            // One packet per tick at the limit: STF advances 10000 / clock per packet.
            assert_eq!(sent.tick, k as u64, "{name}");
            let stf = m
                .find(|i| match i {
                    DataItem::SampleTimeFine(t) => Some(*t),
                    _ => None,
                })
                .expect("stf in every packet");
            assert_eq!(u64::from(stf), k as u64 * 10_000 / clock, "{name}");
            for item in &m.items {
                *counts.entry(item.xdi() & xdi::TYPE_MASK).or_default() += 1;
            }
        }
        for (t, limit) in &offered {
            // Sent every round(clock / limit) ticks: exactly `limit` per second when it
            // divides the clock.
            let every = (clock + u64::from(*limit) / 2) / u64::from(*limit);
            assert_eq!(
                counts.get(t).copied().unwrap_or(0),
                clock.div_ceil(every),
                "{name}: {} at {limit} Hz over 1 s",
                protocol::xbus::mtdata2::xdi_name(*t)
            );
        }
    }
}

/// The refusals, answered as a 100-series device would: 2000 Hz inertial with
/// 400 Hz orientation, rates 0 and 30, ΔV, Δq, free acceleration, temperature, pressure,
/// status byte, UTC time, AccelerationHR and the NED frame all accepted and streamed.
#[test]
fn mti_300_accepts_what_the_real_one_does() {
    let mut d = device("mti-300");
    let c = OutputConfiguration(vec![
        setting(xdi::PACKET_COUNTER, 0),
        setting(xdi::SAMPLE_TIME_FINE, RATE_MAX),
        setting(xdi::ACCELERATION, 2000),
        setting(xdi::RATE_OF_TURN, 2000),
        setting(xdi::QUATERNION | CoordinateFrame::Ned.bits(), 400),
        setting(xdi::DELTA_V, 400),
        setting(xdi::DELTA_Q, 400),
        setting(xdi::FREE_ACCELERATION, 30),
        setting(xdi::TEMPERATURE, 100),
        setting(xdi::BARO_PRESSURE, 50),
        setting(xdi::STATUS_BYTE, 0),
        setting(xdi::UTC_TIME, 100),
        setting(xdi::ACCELERATION_HR, 1000),
    ]);
    let r = configure(&mut d, &c);
    assert_eq!(r.message_id, MessageId::SetOutputConfigurationAck, "{r:?}");
    send(&mut d, MessageId::GoToMeasurement, vec![]);
    let got = packets(&mut d, 4000);
    let count = |t: u16| {
        got.iter()
            .filter(|(m, _)| m.items.iter().any(|i| i.xdi() & xdi::TYPE_MASK == t))
            .count()
    };
    assert_eq!(count(xdi::ACCELERATION), 4000);
    assert_eq!(count(xdi::QUATERNION), 800);
    assert_eq!(count(xdi::DELTA_Q), 800);
    assert_eq!(count(xdi::BARO_PRESSURE), 100);
    assert_eq!(count(xdi::ACCELERATION_HR), 2000);
    // 30 Hz does not divide 2000 Hz: every round(2000/30) = 67 ticks (29.85 Hz).
    assert_eq!(count(xdi::FREE_ACCELERATION), 4000usize.div_ceil(67));
    assert_eq!(
        count(xdi::PACKET_COUNTER),
        4000,
        "rate 0: with every packet"
    );
    let counters: Vec<u16> = got
        .iter()
        .filter_map(|(m, _)| {
            m.find(|i| match i {
                DataItem::PacketCounter(c) => Some(*c),
                _ => None,
            })
        })
        .collect();
    assert!(counters.windows(2).all(|w| w[1] == w[0].wrapping_add(1)));
    // ΔV over one 400 Hz interval is acceleration × 2.5 ms; Δq the rotation of ω × 2.5 ms.
    let (m, sent) = &got[0];
    let dv = m
        .find(|i| match i {
            DataItem::DeltaV { v, .. } => Some(*v),
            _ => None,
        })
        .unwrap();
    for (d, a) in dv.iter().zip(sent.acceleration) {
        assert!((d - a * 0.0025).abs() < 1e-6);
    }
}

fn real_item(m: &MtData2, kind: RealKind) -> (Vec<f64>, protocol::xbus::RealFormat) {
    m.items
        .iter()
        .find_map(|i| {
            i.reals()
                .filter(|(k, _, _)| *k == kind)
                .map(|(_, v, f)| (v.to_vec(), f))
        })
        .expect("item present")
}

fn quantum(p: Precision) -> f64 {
    match p {
        Precision::Float32 => 2e-6,
        Precision::Fixed1220 => 2e-6,
        Precision::Fixed1632 => 1e-9,
        Precision::Float64 => 1e-12,
    }
}

/// Every real-valued type in every precision and frame: values decode to what was sent,
/// earth-frame quantities rotated into NED / NWU, sensor-frame ones unchanged.
#[test]
fn every_precision_and_frame() {
    let precisions = [
        Precision::Float32,
        Precision::Fixed1220,
        Precision::Fixed1632,
        Precision::Float64,
    ];
    let frames = [
        CoordinateFrame::Enu,
        CoordinateFrame::Ned,
        CoordinateFrame::Nwu,
    ];
    for p in precisions {
        for fr in frames {
            let mut d = device("mti-630");
            let bits = p.bits() | fr.bits();
            let c = OutputConfiguration(vec![
                setting(xdi::PACKET_COUNTER, RATE_MAX),
                setting(xdi::QUATERNION | bits, 100),
                setting(xdi::ROTATION_MATRIX | bits, 100),
                setting(xdi::EULER_ANGLES | bits, 100),
                setting(xdi::FREE_ACCELERATION | bits, 100),
                setting(xdi::ACCELERATION | bits, 100),
                setting(xdi::RATE_OF_TURN | bits, 100),
                setting(xdi::MAGNETIC_FIELD | bits, 100),
                setting(xdi::DELTA_V | bits, 100),
                setting(xdi::DELTA_Q | bits, 100),
                setting(xdi::ACCELERATION_HR | bits, 100),
                setting(xdi::RATE_OF_TURN_HR | bits, 100),
                setting(xdi::TEMPERATURE | bits, 100),
            ]);
            let r = configure(&mut d, &c);
            assert_eq!(
                r.message_id,
                MessageId::SetOutputConfigurationAck,
                "{p:?} {fr:?}"
            );
            send(&mut d, MessageId::GoToMeasurement, vec![]);
            let tol = quantum(p) * 20.0;
            for (m, sent) in packets(&mut d, 20) {
                for item in &m.items {
                    if let Some((_, _, f)) = item.reals() {
                        assert_eq!((f.precision, f.frame), (p, fr));
                    }
                }
                let r = frame_rotation(fr);
                let (q, _) = real_item(&m, RealKind::Quaternion);
                let q = [q[0], q[1], q[2], q[3]];
                let back = quat::mul(quat::conj(r), q);
                assert!(
                    quat::angle_between(back, sent.quaternion) < 1e-4,
                    "{p:?} {fr:?}: {back:?} vs {:?}",
                    sent.quaternion
                );
                let (e, _) = real_item(&m, RealKind::EulerAngles);
                let qe = quat::from_zyx(e[0].to_radians(), e[1].to_radians(), e[2].to_radians());
                assert!(quat::angle_between(qe, q) < 1e-4, "{p:?} {fr:?} Euler");
                let (fa, _) = real_item(&m, RealKind::FreeAcceleration);
                let expect = quat::rotate(r, sent.free_acceleration);
                for k in 0..3 {
                    assert!((fa[k] - expect[k]).abs() < 1e-3, "{p:?} {fr:?} free acc");
                }
                let (a, _) = real_item(&m, RealKind::Acceleration);
                assert_eq!(a.len(), 3, "{p:?} acc");
                for (got, want) in a.iter().zip(sent.acceleration) {
                    assert!((got - want).abs() < tol * 10.0, "{p:?} acc");
                }
                let (g, _) = real_item(&m, RealKind::RateOfTurn);
                assert_eq!(g.len(), 3, "{p:?} gyr");
                for (got, want) in g.iter().zip(sent.rate_of_turn) {
                    assert!((got - want).abs() < tol, "{p:?} gyr");
                }
                let (t, _) = real_item(&m, RealKind::Temperature);
                assert!((t[0] - 25.0).abs() < tol * 10.0);
            }
        }
    }
}

/// Invalid requests get the device's error codes.
#[test]
fn refused_requests_and_their_error_codes() {
    let invalid = ErrorCode::InvalidParameter;
    let cases: Vec<(&str, &str, Vec<OutputSetting>)> = vec![
        (
            "mti-300",
            "acc above 2000 Hz",
            vec![setting(xdi::ACCELERATION, 2001)],
        ),
        (
            "mti-300",
            "orientation above 400 Hz",
            vec![setting(xdi::QUATERNION, 800)],
        ),
        (
            "mti-300",
            "free acc above 400 Hz",
            vec![setting(xdi::FREE_ACCELERATION, 1000)],
        ),
        (
            "mti-300",
            "pressure above 100 Hz",
            vec![setting(xdi::BARO_PRESSURE, 200)],
        ),
        (
            "mti-3",
            "1-series acc above 1000 Hz",
            vec![setting(xdi::ACCELERATION, 2000)],
        ),
        (
            "mti-30",
            "no barometer on the 10-series",
            vec![setting(xdi::BARO_PRESSURE, 50)],
        ),
        (
            "mti-100",
            "no orientation on an IMU",
            vec![setting(xdi::QUATERNION, 100)],
        ),
        (
            "mti-610",
            "no free acceleration on an IMU",
            vec![setting(xdi::FREE_ACCELERATION, 100)],
        ),
        (
            "mti-300",
            "frame bits 0xC undefined",
            vec![setting(xdi::QUATERNION | 0xC, 100)],
        ),
        (
            "mti-300",
            "precision bits on a counter",
            vec![setting(xdi::PACKET_COUNTER | 1, RATE_MAX)],
        ),
        (
            "mti-300",
            "a type listed twice",
            vec![
                setting(xdi::ACCELERATION, 100),
                setting(xdi::ACCELERATION | 3, 100),
            ],
        ),
        ("mti-300", "unknown type", vec![setting(0x7770, 100)]),
    ];
    for (name, what, list) in cases {
        let mut d = device(name);
        let r = configure(&mut d, &OutputConfiguration(list));
        assert_eq!(error_code(&r), Some(invalid), "{name}: {what}");
    }
    for t in MTW_ONLY {
        let mut d = device("mti-300");
        let r = configure(&mut d, &OutputConfiguration(vec![setting(t, 100)]));
        assert_eq!(error_code(&r), Some(invalid), "MTw-only {t:#06x}");
    }
    let mut d = device("mti-300");
    let before = send(&mut d, MessageId::SetOutputConfiguration, vec![]);
    let bad = [
        (
            MessageId::SetOutputConfiguration,
            vec![0x20, 0x10, 0x00],
            invalid,
        ),
        (MessageId::SetOutputConfiguration, vec![0; 33 * 4], invalid),
        (MessageId::Other(0x77), vec![], ErrorCode::InvalidMessage),
        (
            MessageId::SetBaudrate,
            vec![0x42],
            ErrorCode::BaudRateOutOfRange,
        ),
        (MessageId::ResetOrientation, vec![0x00, 0x02], invalid),
        (MessageId::ResetOrientation, vec![0x01], invalid),
        (MessageId::SetAlignmentRotation, vec![2], invalid),
        (
            MessageId::SetAlignmentRotation,
            alignment(2, quat::IDENTITY),
            invalid,
        ),
        (
            MessageId::SetAlignmentRotation,
            alignment(0, [2.0, 0.0, 0.0, 0.0]),
            invalid,
        ),
        (MessageId::SetSyncSettings, vec![0; 5], invalid),
        (
            MessageId::SetSyncSettings,
            vec![8, 1, 9, 0, 0, 0, 0, 0, 0, 0, 0, 0],
            invalid,
        ),
        (
            MessageId::SetOptionFlags,
            [1u32, 1].iter().flat_map(|v| v.to_be_bytes()).collect(),
            invalid,
        ),
        (MessageId::RestoreFactoryDefaults, vec![1], invalid),
    ];
    for (id, p, code) in bad {
        let r = send(&mut d, id, p.clone());
        assert_eq!(error_code(&r), Some(code), "{id:?} {p:02X?}");
    }
    // Nothing refused changed the configuration.
    assert_eq!(
        send(&mut d, MessageId::SetOutputConfiguration, vec![]),
        before
    );
}

fn alignment(frame: u8, q: [f64; 4]) -> Vec<u8> {
    let mut v = vec![frame];
    for x in q {
        v.extend_from_slice(&(x as f32).to_be_bytes());
    }
    v
}

fn stationary(q: quat::Quat) -> MtiDevice {
    MtiDevice::new(quiet(MtiProduct::mti_300()), Box::new(Stationary(q)))
}

fn first_quat(d: &mut MtiDevice) -> quat::Quat {
    let (f, _) = d.next_sample().expect("measuring");
    let m = MtData2::decode(&f.payload).unwrap();
    m.find(|i| match i {
        DataItem::Quaternion { q, .. } => Some(*q),
        _ => None,
    })
    .expect("quaternion")
}

/// AlignmentRotation (sensor and local), ResetOrientation (heading, inclination,
/// alignment, defaults), RestoreFactoryDefaults, SyncSettings and option flags.
#[test]
fn alignment_reset_orientation_factory_defaults_and_settings() {
    let q0 = quat::from_zyx(0.2, -0.3, 1.0);
    let mut d = stationary(q0);
    send(&mut d, MessageId::GoToConfig, vec![]);
    let qs = quat::from_zyx(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    let ql = quat::from_zyx(0.1, 0.0, 0.0);
    for (frame, q) in [(0u8, qs), (1, ql)] {
        let r = send(&mut d, MessageId::SetAlignmentRotation, alignment(frame, q));
        assert_eq!(r.message_id, MessageId::SetAlignmentRotationAck);
        let r = send(&mut d, MessageId::SetAlignmentRotation, vec![frame]);
        assert_eq!(r.payload, alignment(frame, q), "query returns what was set");
    }
    send(&mut d, MessageId::GoToMeasurement, vec![]);
    let expect = quat::mul(quat::mul(ql, q0), qs);
    assert!(quat::angle_between(first_quat(&mut d), expect) < 1e-5);
    // Heading reset: yaw 0, roll and pitch kept.
    let before = quat::to_zyx(first_quat(&mut d));
    let r = send(&mut d, RESET_ORIENTATION, vec![0, 1]);
    assert_eq!(r.message_id.raw(), RESET_ORIENTATION + 1);
    let after = quat::to_zyx(first_quat(&mut d));
    assert!(after[2].abs() < 1e-5, "heading reset: {after:?}");
    assert!((after[0] - before[0]).abs() < 1e-5 && (after[1] - before[1]).abs() < 1e-5);
    // Inclination reset: roll and pitch 0.
    send(&mut d, RESET_ORIENTATION, vec![0, 3]);
    let inc = quat::to_zyx(first_quat(&mut d));
    assert!(
        inc[0].abs() < 1e-5 && inc[1].abs() < 1e-5,
        "inclination reset: {inc:?}"
    );
    // Alignment reset: identity.
    send(&mut d, RESET_ORIENTATION, vec![0, 4]);
    assert!(quat::angle_between(first_quat(&mut d), quat::IDENTITY) < 1e-5);
    // Default alignment: both rotations back to identity: the sensor's own orientation.
    send(&mut d, RESET_ORIENTATION, vec![0, 7]);
    assert!(quat::angle_between(first_quat(&mut d), q0) < 1e-5);
    // Sync settings and option flags are kept and read back.
    send(&mut d, MessageId::GoToConfig, vec![]);
    let sync = vec![
        3, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 8, 1, 2, 1, 0, 0, 0, 0, 0, 10, 0, 0,
    ];
    let r = send(&mut d, MessageId::SetSyncSettings, sync.clone());
    assert_eq!(r.message_id, MessageId::SetSyncSettingsAck);
    assert_eq!(
        send(&mut d, MessageId::SetSyncSettings, vec![]).payload,
        sync
    );
    let flags: Vec<u8> = [0x0000_0081u32, 0]
        .iter()
        .flat_map(|v| v.to_be_bytes())
        .collect();
    let r = send(&mut d, MessageId::SetOptionFlags, flags);
    assert_eq!(r.payload, 0x81u32.to_be_bytes());
    // RestoreFactoryDefaults: outputs, baud, flags, sync and alignment back to the factory.
    send(
        &mut d,
        MessageId::SetOutputConfiguration,
        OutputConfiguration(vec![setting(xdi::ACCELERATION, 2000)]).to_bytes(),
    );
    send(&mut d, MessageId::SetBaudrate, vec![0x80]);
    send(&mut d, MessageId::SetAlignmentRotation, alignment(0, qs));
    let r = send(&mut d, MessageId::RestoreFactoryDefaults, vec![]);
    assert_eq!(r.message_id, MessageId::RestoreFactoryDefaultsAck);
    let factory = OutputConfiguration(vec![
        setting(xdi::PACKET_COUNTER, RATE_MAX),
        setting(xdi::SAMPLE_TIME_FINE, RATE_MAX),
        setting(xdi::QUATERNION, 100),
    ]);
    assert_eq!(
        send(&mut d, MessageId::SetOutputConfiguration, vec![]).payload,
        factory.to_bytes()
    );
    assert_eq!(
        send(&mut d, MessageId::SetBaudrate, vec![]).payload,
        vec![0x02]
    );
    assert_eq!(
        send(&mut d, MessageId::SetOptionFlags, vec![]).payload,
        vec![0; 4]
    );
    assert!(
        send(&mut d, MessageId::SetSyncSettings, vec![])
            .payload
            .is_empty()
    );
    assert_eq!(
        send(&mut d, MessageId::SetAlignmentRotation, vec![0]).payload,
        alignment(0, quat::IDENTITY)
    );
    // Polled data (ReqData) answers one MTData2 payload in Config.
    let r = send(&mut d, MessageId::ReqData, vec![]);
    assert_eq!(r.message_id, MessageId::ReqDataAck);
    assert_eq!(MtData2::decode(&r.payload).unwrap().items.len(), 3);
    // The legacy configuration (118 bytes) is still answered.
    assert_eq!(
        send(&mut d, MessageId::ReqConfiguration, vec![])
            .payload
            .len(),
        118
    );
}

/// The legacy path: SetPeriod, SetOutputMode and SetOutputSettings select legacy MTData
/// (0x32) in the MT0100P order, read back in the 118-byte configuration; SetOutputConfiguration
/// returns to MTData2; a list of only XDI_None turns MTData2 off.
#[test]
fn legacy_output_mode_and_mtdata() {
    let q0 = quat::from_zyx(0.2, -0.1, 0.7);
    let mut d = stationary(q0);
    send(&mut d, MessageId::GoToConfig, vec![]);
    // 400 Hz: 288 periods of 1/115200 s.
    send(&mut d, MessageId::SetPeriod, 288u16.to_be_bytes().to_vec());
    let r = send(
        &mut d,
        MessageId::SetOutputMode,
        0x0806u16.to_be_bytes().to_vec(),
    );
    assert_eq!(r.message_id, MessageId::SetOutputModeAck);
    let r = send(
        &mut d,
        MessageId::SetOutputSettings,
        1u32.to_be_bytes().to_vec(),
    );
    assert_eq!(r.message_id, MessageId::SetOutputSettingsAck);
    assert_eq!(
        send(&mut d, MessageId::SetOutputMode, vec![]).payload,
        0x0806u16.to_be_bytes()
    );
    let c = send(&mut d, MessageId::ReqConfiguration, vec![]);
    let cfg = protocol::xbus::DeviceConfiguration::decode(&c.payload).unwrap();
    assert_eq!(cfg.sampling_period, 288);
    let rec = &cfg.devices[0].reserved;
    assert_eq!(u16::from_be_bytes([rec[0], rec[1]]), 55, "data length");
    assert_eq!(u16::from_be_bytes([rec[2], rec[3]]), 0x0806, "mode");
    assert_eq!(
        u32::from_be_bytes([rec[4], rec[5], rec[6], rec[7]]),
        1,
        "settings"
    );
    send(&mut d, MessageId::GoToMeasurement, vec![]);
    let mut last = None;
    for k in 0..10u16 {
        let (f, sent) = d.next_sample().unwrap();
        assert_eq!(f.message_id, MessageId::MtData);
        assert_eq!(f.payload.len(), 55);
        assert_eq!(sent.tick, 5 * u64::from(k), "400 Hz on the 2000 Hz clock");
        let v = |i: usize| f32::from_be_bytes(f.payload[4 * i..4 * i + 4].try_into().unwrap());
        for a in 0..3 {
            assert!((f64::from(v(a)) - sent.acceleration[a]).abs() < 1e-5);
        }
        let q = [v(9), v(10), v(11), v(12)].map(f64::from);
        let nwu = quat::mul(frame_rotation(CoordinateFrame::Nwu), q0);
        assert!(
            quat::angle_between(q, nwu) < 1e-5,
            "legacy orientation is NWU"
        );
        assert_eq!(f.payload[52], 0x01, "status");
        let counter = u16::from_be_bytes([f.payload[53], f.payload[54]]);
        assert_eq!(counter, k);
        last = Some(counter);
    }
    assert_eq!(last, Some(9));
    // Euler angles in fixed 12.20, no calibrated data, no counter.
    send(&mut d, MessageId::GoToConfig, vec![]);
    send(
        &mut d,
        MessageId::SetOutputMode,
        0x0004u16.to_be_bytes().to_vec(),
    );
    send(
        &mut d,
        MessageId::SetOutputSettings,
        0x0104u32.to_be_bytes().to_vec(),
    );
    send(&mut d, MessageId::GoToMeasurement, vec![]);
    let (f, _) = d.next_sample().unwrap();
    assert_eq!(f.payload.len(), 12);
    let e: Vec<f64> = (0..3)
        .map(|i| {
            f64::from(i32::from_be_bytes(
                f.payload[4 * i..4 * i + 4].try_into().unwrap(),
            )) / 1_048_576.0
        })
        .collect();
    let nwu = quat::mul(frame_rotation(CoordinateFrame::Nwu), q0);
    let want = quat::to_zyx(nwu).map(f64::to_degrees);
    for k in 0..3 {
        assert!((e[k] - want[k]).abs() < 1e-4, "{e:?} vs {want:?}");
    }
    // Refused legacy requests.
    send(&mut d, MessageId::GoToConfig, vec![]);
    for (id, p) in [
        (MessageId::SetOutputMode, 0x0010u16.to_be_bytes().to_vec()),
        (MessageId::SetOutputMode, vec![1]),
        (MessageId::SetOutputSettings, 3u32.to_be_bytes().to_vec()),
        (
            MessageId::SetOutputSettings,
            0x0200u32.to_be_bytes().to_vec(),
        ),
    ] {
        let r = send(&mut d, id, p);
        assert_eq!(error_code(&r), Some(ErrorCode::InvalidParameter), "{id:?}");
    }
    // SetOutputConfiguration returns to MTData2.
    let c = OutputConfiguration(vec![setting(xdi::QUATERNION, 100)]);
    configure(&mut d, &c);
    send(&mut d, MessageId::GoToMeasurement, vec![]);
    assert_eq!(d.next_sample().unwrap().0.message_id, MessageId::MtData2);
    // A list of XDI_None only: accepted, nothing streamed.
    send(&mut d, MessageId::GoToConfig, vec![]);
    let none = OutputConfiguration(vec![setting(0x0000, 0)]);
    let r = configure(&mut d, &none);
    assert_eq!(r.message_id, MessageId::SetOutputConfigurationAck);
    send(&mut d, MessageId::GoToMeasurement, vec![]);
    assert!(d.next_sample().is_none());
    // An IMU has no legacy orientation either.
    let mut imu = device("mti-100");
    let r = send(
        &mut imu,
        MessageId::SetOutputMode,
        0x0004u16.to_be_bytes().to_vec(),
    );
    assert_eq!(error_code(&r), Some(ErrorCode::InvalidParameter));
}
