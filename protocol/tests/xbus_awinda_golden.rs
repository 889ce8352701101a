//! Golden vectors for the Awinda master messages and the MTw snapshot (xsens_awinda.md §3–§5).

use protocol::xbus::awinda::{
    self, FrameRates, InfoRequest, PacketErrorRate, WirelessConfig, status,
};
use protocol::xbus::config::DeviceRecord;
use protocol::xbus::message::Message;
use protocol::xbus::mtdata2::xdi;
use protocol::xbus::*;

fn hex(s: &str) -> Vec<u8> {
    hex::decode(s.replace(' ', "")).unwrap()
}

/// 46-byte snapshot: MTw 0x00B40001, frame 256, iq = 0.5 ×3 with rotation index 3 (z left
/// out), iv = (1, −1, 2^-12) m/s, mag (4096, −4096, 2048), 101000 Pa, status
/// Rotation=3 | BaroIsNew | MagIsNew, clipping counters 0 and 1.
const SNAPSHOT_HEX: &str = "00B40001 00000100 40000000 40000000 40000000 \
                            00010000 FFFF0000 00000010 1000 F000 0800 00018A88 1E00 00 01";

#[test]
fn snapshot_layout_big_endian() {
    let bytes = hex(SNAPSHOT_HEX);
    assert_eq!(bytes.len(), 46);
    let s = AwindaSnapshot::decode(&bytes).unwrap();
    assert_eq!(s.device_id, 0x00B4_0001);
    assert_eq!(s.frame_number, 256);
    assert_eq!(s.iq, [0x4000_0000; 3]);
    assert_eq!(s.iv, [0x0001_0000, -0x0001_0000, 16]);
    assert_eq!(s.mag, [4096, -4096, 2048]);
    assert_eq!(s.baro, 101_000);
    assert_eq!(s.status, 0x1E00);
    assert_eq!((s.acc_clipping, s.gyr_clipping), (0, 1));
    assert_eq!(s.rotation_index(), 3);
    assert!(s.mag_is_new() && s.baro_is_new());
    assert_eq!(s.velocity(), [1.0, -1.0, 1.0 / 4096.0]);
    assert_eq!(s.mag_au(), [1.0, -1.0, 0.5]);
    // Sent components are w, x, y (positions 0, 1, 2 after k = 3); z = +√(1 − 0.75).
    assert_eq!(s.quaternion().unwrap(), [0.5, 0.5, 0.5, 0.5]);
    assert_eq!(s.to_bytes().to_vec(), bytes);
}

#[test]
fn snapshot_rotation_index_selects_the_omitted_component() {
    let mut s = AwindaSnapshot::decode(&hex(SNAPSHOT_HEX)).unwrap();
    let h = std::f64::consts::FRAC_1_SQRT_2;
    // k = 1 (x omitted): sent y, z, w.
    s.status = 0x0800;
    s.iq = [0, 0, (h * 2_147_483_648.0).round() as i32];
    let q = s.quaternion().unwrap();
    assert!((q[0] - h).abs() < 1e-9 && (q[1] - h).abs() < 1e-9, "{q:?}");
    assert_eq!((q[2], q[3]), (0.0, 0.0));
    // k = 0 with nothing sent is the identity.
    s.status = 0;
    s.iq = [0; 3];
    assert_eq!(s.quaternion().unwrap(), [1.0, 0.0, 0.0, 0.0]);
    // Components whose squares sum above 1 cannot be a unit quaternion.
    s.iq = [0x7000_0000; 3];
    assert!(matches!(s.quaternion(), Err(Error::QuaternionNorm { .. })));
}

#[test]
fn snapshot_encode_smallest_three() {
    let mut s = AwindaSnapshot::decode(&hex(SNAPSHOT_HEX)).unwrap();
    s.set_quaternion([0.5, 0.5, 0.5, 0.5]).unwrap();
    // Ties pick the first index: w is left out, x, y, z are sent.
    assert_eq!(s.rotation_index(), 0);
    assert_eq!(s.iq, [0x4000_0000; 3]);
    assert_eq!(s.status & !status::ROTATION_MASK, 0x0600);

    // Largest magnitude negative: the whole quaternion flips so the omitted one is positive.
    let q = [-0.1, 0.2, -0.9, 0.3];
    let n = q.iter().map(|v: &f64| v * v).sum::<f64>().sqrt();
    s.set_quaternion(q).unwrap();
    assert_eq!(s.rotation_index(), 2);
    for v in s.iq {
        assert_eq!(v & 0x3FFF, 0, "low 14 bits must be zero");
    }
    let r = s.quaternion().unwrap();
    for i in 0..4 {
        assert!((r[i] + q[i] / n).abs() < 1e-5, "{r:?} vs -{q:?}/{n}");
    }
    assert_eq!(s.set_quaternion([0.0; 4]), Err(Error::InvalidQuaternion));
    assert_eq!(
        s.set_quaternion([f64::NAN, 0.0, 0.0, 1.0]),
        Err(Error::InvalidQuaternion)
    );
}

#[test]
fn snapshot_velocity_quantisation_and_wrap() {
    let mut s = AwindaSnapshot::decode(&hex(SNAPSHOT_HEX)).unwrap();
    s.set_velocity([1.0, -1.0, 0.0]).unwrap();
    assert_eq!(s.iv, [0x0001_0000, -0x0001_0000, 0]);
    s.set_velocity([32768.0, 0.0, 0.0]).unwrap();
    assert_eq!(s.iv[0], i32::MIN, "wraps mod 2^32");
    let mut a = s;
    let mut b = s;
    a.iv = [0x7FFF_FFF0, 0, 0];
    b.iv = [0x8000_0010u32 as i32, 0, 0];
    assert_eq!(
        AwindaSnapshot::velocity_increment(&a, &b),
        [32.0 / 65536.0, 0.0, 0.0]
    );
    assert!(s.set_velocity([f64::INFINITY, 0.0, 0.0]).is_err());
}

#[test]
fn per_mtw_mtdata2_is_53_bytes() {
    let mut payload = hex("C810 2E");
    payload.extend(hex(SNAPSHOT_HEX));
    payload.extend(hex("E040 01 C4"));
    assert_eq!(payload.len(), 53);
    let m = MtData2::decode(&payload).unwrap();
    let snap = AwindaSnapshot::decode(&hex(SNAPSHOT_HEX)).unwrap();
    assert_eq!(
        m.items,
        vec![
            DataItem::AwindaSnapshot {
                snapshot: snap,
                retransmitted: false
            },
            DataItem::Rssi(-60)
        ]
    );
    assert_eq!(m.to_bytes().unwrap(), payload);
    // Retransmitted copy: XDI 0xC811.
    payload[1] = 0x11;
    let m = MtData2::decode(&payload).unwrap();
    assert!(matches!(
        m.items[0],
        DataItem::AwindaSnapshot {
            retransmitted: true,
            ..
        }
    ));
    assert_eq!(m.items[0].xdi(), 0xC811);
    // Sent by MTw number 2 (BID 2).
    let f = m.to_frame(2).unwrap();
    assert_eq!(&f.to_bytes().unwrap()[..4], &[0xFA, 0x02, 0x36, 53]);
    // A snapshot of the wrong size is a typed error.
    assert_eq!(
        MtData2::decode(&hex("C810 02 0000")),
        Err(Error::ItemLength {
            xdi: 0xC810,
            expected: 46,
            got: 2
        })
    );
}

#[test]
fn goto_operational_ack_golden() {
    // The station's 0xC1 in the recordings: AwindaSnapshot at 100 Hz.
    let cfg = OutputConfiguration::awinda_snapshot(100);
    assert_eq!(cfg.to_bytes(), [0xC8, 0x10, 0x00, 0x64]);
    let f = Frame::master(MessageId::SetOutputConfigurationAck, cfg.to_bytes());
    assert_eq!(f.to_bytes().unwrap(), hex("FA FF C1 04 C8 10 00 64 00"));
    assert_eq!(MessageId::GOTO_OPERATIONAL.raw(), 0xC0);
    assert_eq!(xdi::AWINDA_SNAPSHOT, 0xC810);
}

#[test]
fn awinda_message_ids() {
    for (id, raw) in [
        (MessageId::MasterIndication, 0x46),
        (MessageId::ScanChannels, 0xB0),
        (MessageId::EnableMaster, 0xB2),
        (MessageId::DisableMaster, 0xB4),
        (MessageId::ReqRadioChannel, 0xB6),
        (MessageId::SetClientPriority, 0xB8),
        (MessageId::SetWirelessConfig, 0xBA),
        (MessageId::UpdateBias, 0xBC),
        (MessageId::ToggleIoPins, 0xBE),
        (MessageId::SetTransportMode, 0xC2),
        (MessageId::AcceptMtw, 0xC4),
        (MessageId::RejectMtw, 0xC6),
        (MessageId::InfoRequest, 0xC8),
        (MessageId::ReqFrameRates, 0xCA),
        (MessageId::StartRecording, 0xCC),
        (MessageId::StopRecording, 0xCE),
        (MessageId::ReqBatteryLevel, 0x88),
        (MessageId::ReqRetransmission, 0x3C),
        (MessageId::DiscardRetransmissions, 0x54),
        (MessageId::KeepAlive, 0x70),
        (MessageId::ReqMasterSettings, 0x8A),
        (MessageId::MasterSettings, 0x8B),
        (MessageId::AccessControlList, 0xAE),
        (MessageId::ReqStationOptions, 0x7C),
        (MessageId::EndOfRecording, 0x4E),
        (MessageId::ReqEmts, 0x90),
        (MessageId::EmtsData, 0x91),
    ] {
        assert_eq!(id.raw(), raw, "{id:?}");
        assert_eq!(MessageId::from(raw), id);
    }
    assert_eq!(MessageId::EnableMaster.ack(), MessageId::EnableMasterAck);
    assert_eq!(
        MessageId::ReqMasterSettings.ack(),
        MessageId::MasterSettings
    );
}

#[test]
fn master_indication_recording_start_stop() {
    // 7060 ms between start and stop for 706 frames at 100 Hz.
    let start = hex("11 00001000 0000");
    let stop = hex("12 00002B94 02C2");
    assert_eq!(
        MasterIndication::decode(&start).unwrap(),
        MasterIndication::RecordingStarted {
            station_time_ms: 0x1000,
            frame_low: 0
        }
    );
    let MasterIndication::RecordingStopped {
        station_time_ms,
        frame_low,
    } = MasterIndication::decode(&stop).unwrap()
    else {
        panic!("not a stop")
    };
    assert_eq!(station_time_ms - 0x1000, 7060);
    assert_eq!(frame_low, 706);
    assert_eq!(MasterIndication::decode(&stop).unwrap().to_bytes(), stop);
    assert!(matches!(
        MasterIndication::decode(&hex("11 0000")),
        Err(Error::PayloadLength { got: 3, .. })
    ));
}

#[test]
fn master_indication_per_and_1a() {
    let mut per = vec![0x18];
    for i in 0..32u32 {
        per.extend((0x00B4_0000 + i).to_be_bytes());
        per.push(if i == 3 { 0x51 } else { 0 });
    }
    assert_eq!(per.len(), 161);
    let MasterIndication::PacketErrorRates(v) = MasterIndication::decode(&per).unwrap() else {
        panic!("not 0x18")
    };
    assert_eq!(v.len(), 32);
    assert_eq!(
        v[3],
        PacketErrorRate {
            device_id: 0x00B4_0003,
            value: 0x51
        }
    );
    let ind = hex("1A 00B40001 72");
    assert_eq!(
        MasterIndication::decode(&ind).unwrap(),
        MasterIndication::Indication1A {
            device_id: 0x00B4_0001,
            value: 114
        }
    );
    // Sent with the MTw's BID.
    let f = Frame::new(1, MessageId::MasterIndication, ind.clone());
    let m = Message::decode(&f).unwrap();
    assert_eq!(m.bus_id, 1);
    assert!(matches!(m.payload, Payload::MasterIndication(_)));
    assert!(matches!(
        MasterIndication::decode(&per[..160]),
        Err(Error::PayloadLength { got: 160, .. })
    ));
    assert_eq!(
        MasterIndication::decode(&hex("77 0102")).unwrap(),
        MasterIndication::Other {
            code: 0x77,
            data: vec![1, 2]
        }
    );
}

#[test]
fn master_settings_147_bytes() {
    let mut bytes = hex("01201234");
    bytes.extend(b"AW-A2               ");
    bytes.extend(hex("02000100 0C 00 0064"));
    bytes.extend(vec![0u8; 114]);
    bytes[32] = 0x07;
    bytes[89] = 0x07;
    bytes.push(0x13);
    assert_eq!(bytes.len(), 147);
    let s = MasterSettings::decode(&bytes).unwrap();
    assert_eq!(s.device_id, 0x0120_1234);
    assert_eq!(s.product_code_str(), "AW-A2");
    assert_eq!(s.update_rate, 100);
    assert_eq!(s.radio_channel, 19);
    assert_eq!(s.to_bytes().unwrap(), bytes);
    let made = MasterSettings::new(0x0120_1234, "AW-A2", 100, 19)
        .to_bytes()
        .unwrap();
    assert_eq!(&made[..32], &bytes[..32]);
    assert_eq!((made[32], made[89], made[146]), (0x07, 0x07, 0x13));
    assert!(matches!(
        MasterSettings::decode(&bytes[..146]),
        Err(Error::PayloadLength { got: 146, .. })
    ));
}

#[test]
fn station_configuration_258_bytes() {
    let devices: Vec<DeviceRecord> = (1..=8u32)
        .map(|n| DeviceRecord {
            device_id: 0x00B4_0000 + n,
            reserved: [0; 8],
            filter_profile: 46,
            firmware: [4, 14, 0],
            filter_type: 1,
            filter_version: [1, 0],
        })
        .collect();
    let c = DeviceConfiguration::new(0x0120_1234, 0x0480, devices);
    let bytes = c.to_bytes().unwrap();
    assert_eq!(bytes.len(), 258);
    assert_eq!(&bytes[0..6], &hex("01201234 0480")[..]);
    assert_eq!(&bytes[96..98], &[0, 8]);
    // Entry n (1-based) is the MTw with BID n.
    assert_eq!(&bytes[98 + 20 * 2..98 + 20 * 2 + 4], &hex("00B40003")[..]);
    assert_eq!(&bytes[98 + 14..98 + 17], &[4, 14, 0]);
    let d = DeviceConfiguration::decode(&bytes).unwrap();
    assert_eq!(d, c);
    let mut wrong = bytes.clone();
    wrong[97] = 7;
    assert_eq!(
        DeviceConfiguration::decode(&wrong),
        Err(Error::DeviceCount {
            declared: 7,
            records: 8
        })
    );
    assert!(matches!(
        DeviceConfiguration::decode(&bytes[..257]),
        Err(Error::PayloadLength { got: 257, .. })
    ));
    // Carried in an extended frame (258 > 254).
    let f = Frame::master(MessageId::Configuration, bytes);
    assert_eq!(&f.to_bytes().unwrap()[3..6], &[0xFF, 0x01, 0x02]);
}

#[test]
fn inferred_radio_and_rate_payloads() {
    assert_eq!(awinda::encode_enable_master(19).unwrap(), [0x00, 0x13]);
    assert_eq!(awinda::decode_enable_master(&[0x00, 0x13]).unwrap(), 19);
    assert_eq!(awinda::decode_enable_master(&[0x13]).unwrap(), 19);
    assert!(matches!(
        awinda::encode_enable_master(26),
        Err(Error::InvalidValue { value: 26, .. })
    ));
    assert_eq!(awinda::decode_radio_channel(&[0xFF, 0xFF]).unwrap(), None);
    assert_eq!(
        awinda::decode_radio_channel(&[0x00, 0x0B]).unwrap(),
        Some(11)
    );
    assert_eq!(
        Payload::decode(MessageId::EnableMaster, &[0, 25]).unwrap(),
        Payload::RadioChannel(Some(25))
    );
    assert_eq!(
        Payload::decode(MessageId::DisableMaster, &[]).unwrap(),
        Payload::Empty
    );
    let fr = FrameRates {
        xdi: 0xC810,
        rates: vec![120, 100, 80, 60, 40],
    };
    assert_eq!(FrameRates::decode(&fr.to_bytes()).unwrap(), fr);
    assert_eq!(
        Payload::decode(MessageId::ReqFrameRates, &[0, 0]).unwrap(),
        Payload::FrameRatesRequest(0)
    );
    assert_eq!(
        InfoRequest::decode(&[0]).unwrap(),
        InfoRequest::BatteryLevel
    );
    assert!(matches!(
        InfoRequest::decode(&[9]),
        Err(Error::InvalidValue { value: 9, .. })
    ));
    assert_eq!(
        Payload::decode(MessageId::AcceptMtw, &hex("00B40001")).unwrap(),
        Payload::DeviceId(DeviceId(0x00B4_0001))
    );
    let w = WirelessConfig {
        packet_error_rate: true,
        extended_buffer: false,
        uplink_timeout_s: 10,
        sync_loss_timeout_s: 30,
    };
    assert_eq!(w.to_bytes(), [1, 0, 0, 10, 0, 30]);
    assert_eq!(WirelessConfig::decode(&w.to_bytes()).unwrap(), w);
}
