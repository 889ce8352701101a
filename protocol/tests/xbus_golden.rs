//! Golden byte vectors for Xbus frames, ids and MTi payloads (xsens_xbus.md §B.1–B.4).

use protocol::xbus::config::{FirmwareRevision, HardwareVersion, OptionFlags};
use protocol::xbus::message::Message;
use protocol::xbus::mtdata2::{self, RealKind, UtcTime, xdi};
use protocol::xbus::*;

fn hex(s: &str) -> Vec<u8> {
    hex::decode(s.replace(' ', "")).unwrap()
}

#[test]
fn goto_config_golden() {
    let f = Frame::master(MessageId::GoToConfig, vec![]);
    assert_eq!(f.to_bytes().unwrap(), [0xFA, 0xFF, 0x30, 0x00, 0xD1]);
    let d = Frame::decode(&[0xFA, 0xFF, 0x30, 0x00, 0xD1]).unwrap();
    assert_eq!(d.bus_id, BID_MASTER);
    assert_eq!(d.message_id, MessageId::GoToConfig);
    assert!(d.payload.is_empty());
    assert_eq!(d.message_id.ack(), MessageId::GoToConfigAck);
    assert_eq!(MessageId::GoToConfigAck.raw(), 0x31);
}

#[test]
fn checksum_rule_all_bytes_after_preamble_sum_to_zero() {
    // Error 0x42 with code 4 ("message invalid or not implemented"), as the emulator sends.
    let bytes = Frame::master(MessageId::Error, vec![0x04])
        .to_bytes()
        .unwrap();
    assert_eq!(bytes, hex("FA FF 42 01 04 BA"));
    let sum = bytes[1..].iter().fold(0u8, |a, b| a.wrapping_add(*b));
    assert_eq!(sum, 0);
    assert_eq!(checksum(&bytes[1..bytes.len() - 1]), 0xBA);
    let m = Message::decode(&Frame::decode(&bytes).unwrap()).unwrap();
    assert_eq!(m.payload, Payload::Error(ErrorCode::InvalidMessage));
    assert_eq!(ErrorCode::InvalidMessage.raw(), 4);
}

#[test]
fn standard_commands_encode_by_the_rule() {
    for (id, want) in [
        (MessageId::GoToMeasurement, "FA FF 10 00 F1"),
        (MessageId::ReqDid, "FA FF 00 00 01"),
        (MessageId::Reset, "FA FF 40 00 C1"),
        (MessageId::WakeUpAck, "FA FF 3F 00 C2"),
        (MessageId::ReqConfiguration, "FA FF 0C 00 F5"),
    ] {
        assert_eq!(
            Frame::master(id, vec![]).to_bytes().unwrap(),
            hex(want),
            "{id:?}"
        );
    }
}

#[test]
fn extended_length_frame() {
    // A 1320-byte eMTS reply (0x91) from MTw BID 3 uses FF + u16 length 0x0528.
    let payload = vec![0x5A; 1320];
    let f = Frame::new(3, MessageId::EmtsData, payload.clone());
    let bytes = f.to_bytes().unwrap();
    assert_eq!(&bytes[..6], &[0xFA, 0x03, 0x91, 0xFF, 0x05, 0x28]);
    assert_eq!(bytes.len(), 6 + 1320 + 1);
    assert_eq!(Frame::decode(&bytes).unwrap(), f);
    // 254 bytes still fits the standard form, 255 needs the extended one.
    assert_eq!(
        Frame::master(0x36, vec![0; 254]).to_bytes().unwrap()[3],
        254
    );
    let b255 = Frame::master(0x36, vec![0; 255]).to_bytes().unwrap();
    assert_eq!(&b255[3..6], &[0xFF, 0x00, 0xFF]);
}

#[test]
fn non_canonical_extended_length_is_kept() {
    // LEN = FF with a u16 length of 0: accepted and re-encoded the same way.
    let bytes = [0xFA, 0xFF, 0x30, 0xFF, 0x00, 0x00, 0xD2];
    let f = Frame::decode(&bytes).unwrap();
    assert!(f.extended_length);
    assert_eq!(f.to_bytes().unwrap(), bytes);
}

#[test]
fn frame_errors_are_specific() {
    assert_eq!(
        Frame::decode(&[0xFB, 0xFF, 0x30, 0x00, 0xD1]),
        Err(Error::BadPreamble { found: 0xFB })
    );
    assert_eq!(
        Frame::decode(&[0xFA, 0xFF, 0x30, 0x00, 0xD0]),
        Err(Error::BadChecksum { sum: 0xFF })
    );
    assert_eq!(
        Frame::decode(&[0xFA, 0xFF, 0x30, 0x02, 0x00]),
        Err(Error::Truncated { needed: 7, have: 5 })
    );
    assert_eq!(
        Frame::decode(&[0xFA, 0xFF, 0x30, 0x00, 0xD1, 0x00]),
        Err(Error::TrailingBytes { extra: 1 })
    );
    assert_eq!(
        Frame::decode(&[]),
        Err(Error::Truncated { needed: 5, have: 0 })
    );
    let mut small = [0u8; 4];
    assert_eq!(
        encode_frame(0xFF, 0x30, &[], &mut small),
        Err(Error::BufferTooSmall { needed: 5, have: 4 })
    );
}

#[test]
fn message_id_table() {
    for (id, raw) in [
        (MessageId::WakeUp, 0x3E),
        (MessageId::WakeUpAck, 0x3F),
        (MessageId::GoToMeasurement, 0x10),
        (MessageId::DeviceId, 0x01),
        (MessageId::ReqProductCode, 0x1C),
        (MessageId::ReqHardwareVersion, 0x1E),
        (MessageId::ReqFirmwareRevision, 0x12),
        (MessageId::SetBaudrate, 0x18),
        (MessageId::SetOutputConfiguration, 0xC0),
        (MessageId::ReqConfiguration, 0x0C),
        (MessageId::SetPeriod, 0x04),
        (MessageId::RestoreFactoryDefaults, 0x0E),
        (MessageId::SetErrorMode, 0xDA),
        (MessageId::SetOptionFlags, 0x48),
        (MessageId::SetLocationId, 0x84),
        (MessageId::SetSyncSettings, 0x2C),
        (MessageId::SetAlignmentRotation, 0xEC),
        (MessageId::ReqData, 0x34),
        (MessageId::MtData, 0x32),
        (MessageId::MtData2, 0x36),
        (MessageId::Error, 0x42),
        (MessageId::Warning, 0x43),
    ] {
        assert_eq!(id.raw(), raw);
        assert_eq!(MessageId::from(raw), id);
    }
    // Every byte maps to exactly one id and back.
    for b in 0..=255u8 {
        assert_eq!(MessageId::from(b).raw(), b);
    }
    assert_eq!(MessageId::from(0xDC), MessageId::Other(0xDC));
    assert_eq!(MessageId::SetBaudrate.ack(), MessageId::SetBaudrateAck);
    assert_eq!(MessageId::ReqDid.ack(), MessageId::DeviceId);
    assert_eq!(MessageId::ReqConfiguration.ack(), MessageId::Configuration);
}

#[test]
fn error_codes() {
    for (raw, code) in [
        (0, ErrorCode::Ok),
        (3, ErrorCode::InvalidPeriod),
        (4, ErrorCode::InvalidMessage),
        (20, ErrorCode::XbusMasterFault(20)),
        (32, ErrorCode::BaudRateOutOfRange),
        (33, ErrorCode::InvalidParameter),
        (37, ErrorCode::WirelessFailed),
        (41, ErrorCode::DataOverflow),
        (42, ErrorCode::BufferOverflow),
        (48, ErrorCode::BatteryLow),
        (51, ErrorCode::AccessDenied),
        (99, ErrorCode::Other(99)),
    ] {
        assert_eq!(ErrorCode::from_raw(raw), code);
        assert_eq!(code.raw(), raw);
    }
    for b in 0..=255u8 {
        assert_eq!(ErrorCode::from_raw(b).raw(), b);
    }
}

#[test]
fn device_id_families() {
    use DeviceFamily::*;
    for (id, fam) in [
        (0x0010_0001, XbusMaster),
        (0x0020_0ABC, AwindaStation),
        (0x0021_0001, AwindaDongle),
        (0x0022_0001, AwindaOem),
        (0x0120_1234, AwindaStation),
        (0x0121_1234, AwindaDongle),
        (0x0030_1234, MtiMtx),
        (0x0034_2322, Mtw),
        (0x0060_1234, Mti10Series),
        (0x0370_1234, Mti100Series),
        (0x0070_1234, Mti100Series),
        (0x0080_1234, Mtx2),
        (0x0084_1234, Mtw2),
        (0x00B4_1234, Mtw2),
        (0x8000_0000, Broadcast),
    ] {
        assert_eq!(DeviceId(id).family(), fam, "{id:08X}");
    }
    assert!(DeviceId(0x0120_1234).is_awinda2());
    assert!(!DeviceId(0x0020_0ABC).is_awinda2());
    assert!(DeviceId(0x00B4_0001).is_mtw());
    assert_eq!(DeviceFamily::from_product_code("AW-A2"), AwindaStation);
    assert_eq!(DeviceFamily::from_product_code("AW-DNG2-ANT"), AwindaDongle);
    assert_eq!(DeviceFamily::from_product_code("MTw2"), Mtw2);
    assert_eq!(DeviceFamily::from_product_code("MTW2-3A7G6"), Mtw2);
    assert_eq!(DeviceFamily::from_product_code("MTi-3-8A7G6"), Mti1Series);
    assert_eq!(DeviceFamily::from_product_code("MTi-30-2A8G4"), Mti10Series);
    assert_eq!(
        DeviceFamily::from_product_code("MTi-300-2A8G4"),
        Mti100Series
    );
    assert_eq!(DeviceFamily::from_product_code("MTi-630"), Mti600Series);
    assert_eq!(DeviceFamily::from_product_code("foo"), Unknown);
}

#[test]
fn baud_codes() {
    for (raw, baud) in [
        (0x80, Some(921_600)),
        (0x0A, Some(921_600)),
        (0x00, Some(460_800)),
        (0x01, Some(230_400)),
        (0x02, Some(115_200)),
        (0x03, Some(76_800)),
        (0x04, Some(57_600)),
        (0x05, Some(38_400)),
        (0x06, Some(28_800)),
        (0x07, Some(19_200)),
        (0x08, Some(14_400)),
        (0x09, Some(9_600)),
        (0x0B, Some(4_800)),
        (0x0C, Some(2_000_000)),
        (0x0D, None),
    ] {
        let c = BaudCode::from_raw(raw).unwrap();
        assert_eq!(c.baud(), baud);
        assert_eq!(c.raw(), raw);
    }
    assert_eq!(BaudCode::from_baud(921_600), Some(BaudCode::B921600));
    assert_eq!(
        BaudCode::from_raw(0x0E),
        Err(Error::InvalidValue {
            what: "baud code",
            value: 0x0E
        })
    );
    // Query (no data) vs set (1 byte) on the same id.
    assert_eq!(
        Payload::decode(MessageId::SetBaudrate, &[]).unwrap(),
        Payload::Empty
    );
    assert_eq!(
        Payload::decode(MessageId::SetBaudrate, &[0x02]).unwrap(),
        Payload::Baudrate(BaudCode::B115200)
    );
    assert_eq!(
        Frame::master(MessageId::SetBaudrate, vec![0x02])
            .to_bytes()
            .unwrap(),
        hex("FA FF 18 01 02 E6")
    );
}

#[test]
fn output_configuration_from_mtdevice_run() {
    // mtdevice_cli "-c ip,..." sent 0xC0 starting with PacketCounter at 0x07D0 (2000 Hz).
    let cfg = OutputConfiguration(vec![
        OutputSetting {
            xdi: 0x1020,
            rate: 0x07D0,
        },
        OutputSetting {
            xdi: 0x2010,
            rate: 100,
        },
        OutputSetting {
            xdi: 0x8023,
            rate: 100,
        },
        OutputSetting {
            xdi: 0xE020,
            rate: 0xFFFF,
        },
    ]);
    let bytes = cfg.to_bytes();
    assert_eq!(bytes, hex("1020 07D0 2010 0064 8023 0064 E020 FFFF"));
    assert_eq!(OutputConfiguration::decode(&bytes).unwrap(), cfg);
    assert_eq!(
        OutputConfiguration::decode(&bytes[..5]),
        Err(Error::PayloadLength {
            what: "OutputConfiguration",
            got: 5
        })
    );
    let f = Frame::master(MessageId::SetOutputConfiguration, bytes);
    let m = Message::decode(&f).unwrap();
    assert_eq!(m.payload, Payload::OutputConfiguration(cfg));
}

#[test]
fn other_configuration_payloads() {
    assert_eq!(
        Payload::decode(MessageId::DeviceId, &hex("03701234")).unwrap(),
        Payload::DeviceId(DeviceId(0x0370_1234))
    );
    assert_eq!(
        Payload::decode(MessageId::HardwareVersion, &[2, 0]).unwrap(),
        Payload::HardwareVersion(HardwareVersion { major: 2, minor: 0 })
    );
    assert_eq!(
        Payload::decode(MessageId::FirmwareRevision, &[4, 6, 2]).unwrap(),
        Payload::FirmwareRevision(FirmwareRevision {
            major: 4,
            minor: 6,
            revision: 2,
            build: None
        })
    );
    let fw11 = hex("040602 00000010 00001234");
    let Payload::FirmwareRevision(fw) =
        Payload::decode(MessageId::FirmwareRevision, &fw11).unwrap()
    else {
        panic!("not a firmware revision")
    };
    assert_eq!(fw.build, Some((0x10, 0x1234)));
    assert_eq!(fw.to_bytes(), fw11);
    assert!(matches!(
        Payload::decode(MessageId::FirmwareRevision, &[4, 6]),
        Err(Error::PayloadLength { got: 2, .. })
    ));
    assert_eq!(
        Payload::decode(MessageId::ProductCode, b"AW-A2   ").unwrap(),
        Payload::ProductCode("AW-A2   ".into())
    );
    assert_eq!(config::decode_product_code(b"AW-A2 \0\0").unwrap(), "AW-A2");
    assert!(matches!(
        Payload::decode(MessageId::ProductCode, &[b'A'; 21]),
        Err(Error::PayloadLength { got: 21, .. })
    ));
    assert_eq!(
        Payload::decode(MessageId::SetOptionFlags, &hex("00000001 00000002")).unwrap(),
        Payload::OptionFlagsChange(OptionFlags { set: 1, clear: 2 })
    );
    assert_eq!(
        Payload::decode(MessageId::SetOptionFlagsAck, &hex("00000081")).unwrap(),
        Payload::OptionFlags(0x81)
    );
    assert_eq!(
        Payload::decode(MessageId::SetPeriod, &hex("0480")).unwrap(),
        Payload::U16(0x0480)
    );
    assert_eq!(
        Payload::decode(MessageId::SetSyncSettings, &[0; 24]).unwrap(),
        Payload::SyncSettings(vec![[0; 12]; 2])
    );
    let align = hex("00 3F800000 00000000 00000000 00000000");
    let p = Payload::decode(MessageId::SetAlignmentRotation, &align).unwrap();
    assert_eq!(p.to_bytes().unwrap(), align);
}

#[test]
fn mti_configuration_is_118_bytes() {
    let rec = config::DeviceRecord {
        device_id: 0x0370_1234,
        reserved: [0; 8],
        filter_profile: 39,
        firmware: [4, 6, 2],
        filter_type: 1,
        filter_version: [1, 0],
    };
    let c = DeviceConfiguration::new(0x0370_1234, 0x0480, vec![rec]);
    let bytes = c.to_bytes().unwrap();
    assert_eq!(bytes.len(), 118);
    assert_eq!(&bytes[96..98], &[0, 1]);
    assert_eq!(&bytes[98..102], &hex("03701234")[..]);
    assert_eq!(DeviceConfiguration::decode(&bytes).unwrap(), c);
}

fn packet_counter_hex() -> Vec<u8> {
    hex("1020 02 1234")
}

#[test]
fn mtdata2_items_golden() {
    // PacketCounter 0x1234, SampleTimeFine 100000, quaternion float32 (1,0,0,0),
    // StatusWord 3.
    let mut p = packet_counter_hex();
    p.extend(hex("1060 04 000186A0"));
    p.extend(hex("2010 10 3F800000 00000000 00000000 00000000"));
    p.extend(hex("E020 04 00000003"));
    let m = MtData2::decode(&p).unwrap();
    assert_eq!(
        m.items,
        vec![
            DataItem::PacketCounter(0x1234),
            DataItem::SampleTimeFine(100_000),
            DataItem::Quaternion {
                q: [1.0, 0.0, 0.0, 0.0],
                format: RealFormat::FLOAT32_ENU
            },
            DataItem::StatusWord(3),
        ]
    );
    assert_eq!(m.to_bytes().unwrap(), p);
}

#[test]
fn mtdata2_precisions_and_frames() {
    // Acceleration (0x4020) with each precision: value 1.5, -2.25, 9.8125 in x, y, z.
    let f32b = hex("4020 0C 3FC00000 C0100000 411D0000");
    let fix1220 = hex("4021 0C 00180000 FFDC0000 009D0000");
    // 16.32: u32 fraction first, then i16 integer part (XDA XsMessage_setDataFP1632).
    let fix1632 = hex("4022 12 80000000 0001 C0000000 FFFD D0000000 0009");
    let f64b = hex("4023 18 3FF8000000000000 C002000000000000 4023A00000000000");
    for (bytes, precision) in [
        (f32b, Precision::Float32),
        (fix1220, Precision::Fixed1220),
        (fix1632, Precision::Fixed1632),
        (f64b, Precision::Float64),
    ] {
        let m = MtData2::decode(&bytes).unwrap();
        assert_eq!(
            m.items,
            vec![DataItem::Acceleration {
                v: [1.5, -2.25, 9.8125],
                format: RealFormat::enu(precision)
            }],
            "{precision:?}"
        );
        assert_eq!(m.to_bytes().unwrap(), bytes, "{precision:?}");
    }
    // Coordinate-frame bits: NED = 0x4, NWU = 0x8; 0xC is undefined and stays raw.
    let ned = MtData2::decode(&hex("2034 0C 00000000 00000000 42B40000")).unwrap();
    assert_eq!(
        ned.items[0],
        DataItem::EulerAngles {
            rpy: [0.0, 0.0, 90.0],
            format: RealFormat {
                precision: Precision::Float32,
                frame: CoordinateFrame::Ned
            }
        }
    );
    let nwu = MtData2::decode(&hex("2018 04 00000000")).unwrap_err();
    assert_eq!(
        nwu,
        Error::ItemLength {
            xdi: 0x2018,
            expected: 16,
            got: 4
        }
    );
    let undefined = MtData2::decode(&hex("201C 04 01020304")).unwrap();
    assert_eq!(
        undefined.items[0],
        DataItem::Raw {
            xdi: 0x201C,
            data: vec![1, 2, 3, 4]
        }
    );
}

#[test]
fn mtdata2_every_listed_type_decodes() {
    let cases: Vec<(&str, &str)> = vec![
        ("1020 02 0001", "PacketCounter"),
        ("1060 04 00000001", "SampleTimeFine"),
        ("1070 04 00000002", "SampleTimeCoarse"),
        ("1010 0C 000003E8 07EA 0C 0E 09 1E 00 07", "UtcTime"),
        ("1080 04 0001 0002", "FrameRange"),
        ("1090 01 07", "PacketCounter8"),
        ("2010 10 3F800000 00000000 00000000 00000000", "Quaternion"),
        (
            "2020 24 3F800000 00000000 00000000 00000000 3F800000 00000000 00000000 00000000 3F800000",
            "RotationMatrix",
        ),
        ("2030 0C 00000000 00000000 00000000", "EulerAngles"),
        ("4010 0C 00000000 00000000 00000000", "DeltaV"),
        ("4020 0C 00000000 00000000 411CE80A", "Acceleration"),
        ("4030 0C 00000000 00000000 00000000", "FreeAcceleration"),
        ("4040 0C 00000000 00000000 00000000", "AccelerationHR"),
        ("8020 0C 00000000 00000000 00000000", "RateOfTurn"),
        ("8030 10 3F800000 00000000 00000000 00000000", "DeltaQ"),
        ("8040 0C 00000000 00000000 00000000", "RateOfTurnHR"),
        ("C020 0C 3F800000 00000000 00000000", "MagneticField"),
        ("E010 01 03", "StatusByte"),
        ("E020 04 00000003", "StatusWord"),
        ("E040 01 C4", "Rssi"),
        ("E080 04 00B40001", "DeviceId"),
        ("E090 02 0005", "LocationId"),
        ("0810 04 41C80000", "Temperature"),
        ("3010 04 00018A88", "BaroPressure"),
        ("4810 08 01 00 00001000 0005", "TriggerIn1"),
        ("4820 08 02 01 00001000 0005", "TriggerIn2"),
    ];
    for (h, name) in cases {
        let bytes = hex(h);
        let m = MtData2::decode(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(m.items.len(), 1);
        assert_eq!(m.items[0].name(), name);
        let id = u16::from_be_bytes([bytes[0], bytes[1]]);
        assert_eq!(m.items[0].xdi(), id);
        assert_eq!(mtdata2::xdi_name(id), name);
        assert_eq!(m.to_bytes().unwrap(), bytes, "{name}");
    }
    let m = MtData2::decode(&hex("1010 0C 000003E8 07EA 0C 0E 09 1E 00 07")).unwrap();
    assert_eq!(
        m.items[0],
        DataItem::UtcTime(UtcTime {
            nanoseconds: 1000,
            year: 2026,
            month: 12,
            day: 14,
            hour: 9,
            minute: 30,
            second: 0,
            flags: 7
        })
    );
    assert_eq!(
        MtData2::decode(&hex("E040 01 C4")).unwrap().items[0],
        DataItem::Rssi(-60)
    );
    assert_eq!(
        MtData2::decode(&hex("0810 04 41C80000")).unwrap().items[0],
        DataItem::Temperature {
            value: 25.0,
            format: RealFormat::FLOAT32_ENU
        }
    );
    assert_eq!(
        RealKind::from_type(xdi::ROTATION_MATRIX).unwrap().count(),
        9
    );
}

#[test]
fn mtdata2_unknown_xdi_is_raw_and_continuation_joins() {
    let m = MtData2::decode(&hex("7777 03 010203 1020 02 0009")).unwrap();
    assert_eq!(
        m.items,
        vec![
            DataItem::Raw {
                xdi: 0x7777,
                data: vec![1, 2, 3]
            },
            DataItem::PacketCounter(9)
        ]
    );
    // A 300-byte item travels as 255 + 45 with the same XDI.
    let mut bytes = hex("7777 FF");
    bytes.extend(vec![0xAB; 255]);
    bytes.extend(hex("7777 2D"));
    bytes.extend(vec![0xCD; 45]);
    let m = MtData2::decode(&bytes).unwrap();
    let DataItem::Raw { data, .. } = &m.items[0] else {
        panic!("not raw")
    };
    assert_eq!(data.len(), 300);
    assert_eq!(m.to_bytes().unwrap(), bytes);
}

#[test]
fn mtdata2_malformed_lengths_are_typed() {
    assert_eq!(
        MtData2::decode(&hex("1020 03 000102")),
        Err(Error::ItemLength {
            xdi: 0x1020,
            expected: 2,
            got: 3
        })
    );
    assert_eq!(
        MtData2::decode(&hex("1020 04 0001")),
        Err(Error::ItemTruncated {
            xdi: 0x1020,
            declared: 4,
            available: 2
        })
    );
    assert_eq!(
        MtData2::decode(&hex("1020 02 0001 10")),
        Err(Error::ItemHeaderTruncated { available: 1 })
    );
    assert_eq!(
        MtData2::decode(&hex("4020 0C 7FC00000 00000000 00000000")),
        Err(Error::NonFinite { xdi: 0x4020 })
    );
    assert_eq!(
        MtData2::decode(&hex("4022 0C 00000000 0000 00000000 0000")),
        Err(Error::ItemLength {
            xdi: 0x4022,
            expected: 18,
            got: 12
        })
    );
}

#[test]
fn mtdata2_encode_rejects_unrepresentable_values() {
    let m = MtData2 {
        items: vec![DataItem::Acceleration {
            v: [5000.0, 0.0, 0.0],
            format: RealFormat::enu(Precision::Fixed1220),
        }],
    };
    assert_eq!(
        m.to_bytes(),
        Err(Error::OutOfRange {
            xdi: 0x4021,
            value: 5000.0
        })
    );
    let nan = MtData2 {
        items: vec![DataItem::RateOfTurn {
            v: [f64::NAN, 0.0, 0.0],
            format: RealFormat::FLOAT32_ENU,
        }],
    };
    assert_eq!(nan.to_bytes(), Err(Error::NonFinite { xdi: 0x8020 }));
}

#[test]
fn typed_payloads_re_encode_to_the_same_frame() {
    let frames = [
        "FA FF 30 00 D1",
        "FA FF 42 01 04 BA",
        "FA FF 18 01 02 E6",
        "FA FF C1 04 C8 10 00 64 00",
    ];
    for h in frames {
        let f = Frame::decode(&hex(h)).unwrap();
        let m = Message::decode(&f).unwrap();
        assert_eq!(m.to_frame().unwrap().to_bytes().unwrap(), hex(h), "{h}");
    }
    let payloads: Vec<(MessageId, Vec<u8>)> = vec![
        (MessageId::DeviceId, hex("03701234")),
        (MessageId::ProductCode, b"MTi-300".to_vec()),
        (MessageId::HardwareVersion, vec![2, 0]),
        (MessageId::FirmwareRevision, vec![4, 6, 2]),
        (MessageId::SetOptionFlags, hex("00000001 00000002")),
        (MessageId::SetOptionFlagsAck, hex("00000081")),
        (MessageId::SetErrorMode, hex("0001")),
        (MessageId::SetLocationId, hex("0005")),
        (MessageId::SetSyncSettings, vec![7; 12]),
        (MessageId::ReqFrameRates, hex("C810")),
        (MessageId::SetClientPriority, vec![200]),
        (MessageId::Warning, vec![1, 2, 3]),
    ];
    for (id, p) in payloads {
        let decoded = Payload::decode(id, &p).unwrap();
        assert!(!matches!(decoded, Payload::Raw(_)) || id == MessageId::Warning);
        assert_eq!(decoded.to_bytes().unwrap(), p, "{id:?}");
    }
    let s = awinda::AwindaSnapshot::new(0x00B4_0001, 7);
    assert_eq!(s.quaternion().unwrap(), [1.0, 0.0, 0.0, 0.0]);
}
