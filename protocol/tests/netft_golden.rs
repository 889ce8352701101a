//! Golden byte vectors for the Net F/T wires (numbers from the project's netft spec: the
//! manual's layouts and the requests real PyPI clients were seen sending).

use protocol::netft::can::{
    CanAssembler, CanFrame, CanMessage, CanRequest, CanSample, LongData, LongReply, ShortData,
    ShortReply1, ShortReply2,
};
use protocol::netft::rdt::{
    self, RdtCommand, RdtDestination, RdtRecord, RdtRequest, SampleCount, StatusFault,
    StatusSeverity, StatusWord,
};
use protocol::netft::scaling;
use protocol::netft::tcp::{
    CalInfoReply, ExpectedReply, ReadFtReply, ReplyFramer, SysCommands, TcpReply, TcpRequest,
};
use protocol::netft::{
    Calibration, ForceUnit, NetFtCalibrationXml, NetFtSettings, NetftError, SoftwareBias,
    TorqueUnit,
};
use std::net::Ipv4Addr;
use std::num::NonZeroU32;

fn h(s: &str) -> Vec<u8> {
    hex::decode(s.replace(' ', "")).unwrap()
}

fn count(n: u32) -> SampleCount {
    SampleCount::Exactly(NonZeroU32::new(n).unwrap())
}

#[test]
fn rdt_requests_seen_from_real_clients() {
    // (bytes, command, count) as logged by the emulator for NetFT 2.0.1 and pynetft 2.1.3.
    let cases = [
        ("1234000200000001", RdtCommand::StartRealtime, count(1)),
        ("1234000200000005", RdtCommand::StartRealtime, count(5)),
        ("123400020000000a", RdtCommand::StartRealtime, count(10)),
        (
            "1234000200000000",
            RdtCommand::StartRealtime,
            SampleCount::Infinite,
        ),
        (
            "1234004200000000",
            RdtCommand::SetSoftwareBias,
            SampleCount::Infinite,
        ),
        ("1234000000000000", RdtCommand::Stop, SampleCount::Infinite),
        (
            "1234000300000000",
            RdtCommand::StartBuffered,
            SampleCount::Infinite,
        ),
        ("1234000400000064", RdtCommand::StartMultiUnit, count(100)),
        (
            "1234004100000000",
            RdtCommand::ResetThresholdLatch,
            SampleCount::Infinite,
        ),
    ];
    for (hex, command, sample_count) in cases {
        let bytes = h(hex);
        let req = RdtRequest::decode(&bytes).unwrap();
        assert_eq!(req, RdtRequest::new(command, sample_count), "{hex}");
        let (buf, len) = req.to_bytes();
        assert_eq!(&buf[..len], &bytes[..], "{hex}");
    }
    assert_eq!(SampleCount::from_wire(0), SampleCount::Infinite);
    assert_eq!(SampleCount::from_wire(7).to_wire(), 7);
    assert!(RdtCommand::StartBuffered.starts_stream());
    assert!(!RdtCommand::SetSoftwareBias.starts_stream());
}

#[test]
fn rdt_extended_request_to_the_manuals_multicast_group() {
    // 0x8002 to 224.0.5.128 port 28250 (0x6e5a), the manual's own example.
    let bytes = h("1234 8002 00000000 e0000580 6e5a");
    let req = RdtRequest::decode(&bytes).unwrap();
    assert_eq!(req.command, RdtCommand::StartRealtime);
    assert_eq!(req.sample_count, SampleCount::Infinite);
    assert_eq!(
        req.destination,
        Some(RdtDestination {
            address: Ipv4Addr::new(224, 0, 5, 128),
            port: 28250
        })
    );
    let mut buf = [0u8; 14];
    assert_eq!(req.encode(&mut buf), Ok(14));
    assert_eq!(&buf[..], &bytes[..]);
}

#[test]
fn rdt_request_errors() {
    assert_eq!(
        RdtRequest::decode(&h("12340002000000")),
        Err(NetftError::Truncated {
            expected: 8,
            actual: 7
        })
    );
    assert_eq!(
        RdtRequest::decode(&h("4321000200000000")),
        Err(NetftError::BadHeader(0x4321))
    );
    assert_eq!(
        RdtRequest::decode(&h("1234000100000000")),
        Err(NetftError::UnknownRdtCommand(0x0001))
    );
    // Extended flag but only 8 bytes.
    assert_eq!(
        RdtRequest::decode(&h("1234800200000000")),
        Err(NetftError::Truncated {
            expected: 14,
            actual: 8
        })
    );
    // 14 bytes without the extended flag.
    assert_eq!(
        RdtRequest::decode(&h("1234000200000000e00005806e5a")),
        Err(NetftError::WrongLength {
            expected: 8,
            actual: 14
        })
    );
    assert_eq!(
        RdtRequest::decode(&[0x12; 15]),
        Err(NetftError::Oversized {
            max: 14,
            actual: 15
        })
    );
    let mut small = [0u8; 7];
    assert_eq!(
        RdtRequest::new(RdtCommand::Stop, SampleCount::Infinite).encode(&mut small),
        Err(NetftError::BufferTooSmall {
            needed: 8,
            available: 7
        })
    );
}

const RECORD_HEX: &str =
    "00000001 00000005 80010000 000be6e0 001e8480 ff6a4fb0 000003e8 fffff830 00007530";

fn golden_record() -> RdtRecord {
    RdtRecord {
        rdt_sequence: 1,
        ft_sequence: 5,
        status: StatusWord(0x8001_0000),
        counts: [780_000, 2_000_000, -9_810_000, 1000, -2000, 30_000],
    }
}

#[test]
fn rdt_record_big_endian() {
    let bytes = h(RECORD_HEX);
    assert_eq!(bytes.len(), 36);
    let record = RdtRecord::decode(&bytes).unwrap();
    assert_eq!(record, golden_record());
    assert_eq!(&record.to_bytes()[..], &bytes[..]);
    // Scaled with 1e6 counts per N and per N-m, as pynetft reported [0.78, 2.0, -9.81] N.
    let cal = Calibration::new(1e6, 1e6, ForceUnit::N, TorqueUnit::NM).unwrap();
    let w = cal.wrench(&record.counts);
    assert_eq!(w.force_n, [0.78, 2.0, -9.81]);
    assert_eq!(w.torque_nm, [0.001, -0.002, 0.03]);
    assert_eq!(cal.to_counts(&w), record.counts);
}

#[test]
fn rdt_buffered_datagram() {
    let one = h(RECORD_HEX);
    let mut three = one.clone();
    three.extend_from_slice(&one);
    three.extend_from_slice(&one);
    let records: Vec<_> = rdt::decode_datagram(&three).unwrap().collect();
    assert_eq!(records, vec![golden_record(); 3]);
    let mut buf = [0u8; rdt::MAX_DATAGRAM_LEN];
    assert_eq!(rdt::encode_datagram(&records, &mut buf), Ok(108));
    assert_eq!(&buf[..108], &three[..]);

    assert_eq!(
        rdt::decode_datagram(&three[..71]).unwrap_err(),
        NetftError::NotWholeRecords(71)
    );
    assert_eq!(
        rdt::decode_datagram(&one[..35]).unwrap_err(),
        NetftError::Truncated {
            expected: 36,
            actual: 35
        }
    );
    assert_eq!(
        rdt::decode_datagram(&vec![0; 41 * 36]).unwrap_err(),
        NetftError::Oversized {
            max: 1440,
            actual: 1476
        }
    );
    assert_eq!(
        RdtRecord::decode(&three[..72]),
        Err(NetftError::WrongLength {
            expected: 36,
            actual: 72
        })
    );
    assert_eq!(rdt::decode_datagram(&vec![0; 40 * 36]).unwrap().len(), 40);
}

#[test]
fn status_word_bits() {
    let latched = StatusWord(0x8001_0000);
    assert_eq!(
        latched.faults().collect::<Vec<_>>(),
        vec![StatusFault::ErrorSummary, StatusFault::ThresholdLatched]
    );
    assert_eq!(latched.severity(), StatusSeverity::Warning);
    assert_eq!(StatusWord(0).severity(), StatusSeverity::Healthy);
    assert_eq!(StatusWord(0).faults().count(), 0);
    let saturated = StatusWord(0x8002_0000);
    assert!(saturated.contains(StatusFault::SaturationOrAdc));
    assert_eq!(saturated.severity(), StatusSeverity::Error);
    assert_eq!(StatusFault::HttpFailure.mask(), 0x0000_0002);
    assert_eq!(StatusFault::CanCommunication.mask(), 0x0020_0000);
    assert_eq!(StatusWord(0x0000_8001).unknown_bits(), 0x0000_8001);
    assert_eq!(StatusWord(0xffff_ffff).faults().count(), 30);
    assert_eq!(StatusWord::from_upper_half(0x8001), latched);
}

#[test]
fn tcp_readcalinfo_golden() {
    let request = h("01 00000000000000000000000000000000000000");
    assert_eq!(TcpRequest::decode(&request), Ok(TcpRequest::ReadCalInfo));
    assert_eq!(&TcpRequest::ReadCalInfo.to_bytes()[..], &request[..]);

    let reply = h("1234 02 03 000f4240 000f4240 0001 0001 0001 0001 0001 0001");
    let info = CalInfoReply::decode(&reply).unwrap();
    assert_eq!(
        info,
        CalInfoReply {
            force_unit: ForceUnit::N,
            torque_unit: TorqueUnit::NM,
            counts_per_force: 1_000_000,
            counts_per_torque: 1_000_000,
            scale_factors: [1; 6],
        }
    );
    assert_eq!(&info.to_bytes()[..], &reply[..]);
    let cal = Calibration::from_calinfo(&info).unwrap();
    assert_eq!(cal.counts_per_force, 1e6);

    let mut bad_unit = reply.clone();
    bad_unit[2] = 7;
    assert_eq!(
        CalInfoReply::decode(&bad_unit),
        Err(NetftError::UnknownForceUnit(7))
    );
    bad_unit[2] = 2;
    bad_unit[3] = 0;
    assert_eq!(
        CalInfoReply::decode(&bad_unit),
        Err(NetftError::UnknownTorqueUnit(0))
    );
    assert_eq!(
        CalInfoReply::decode(&reply[..23]),
        Err(NetftError::Truncated {
            expected: 24,
            actual: 23
        })
    );
    let mut bad_header = reply.clone();
    bad_header[0] = 0x21;
    assert_eq!(
        CalInfoReply::decode(&bad_header),
        Err(NetftError::BadHeader(0x2134))
    );
}

#[test]
fn tcp_readft_golden() {
    let request = h("00 000000000000000000000000000000 0003 0001");
    let req = TcpRequest::decode(&request).unwrap();
    assert_eq!(
        req,
        TcpRequest::ReadFt {
            monitor_enable: 3,
            sys_commands: SysCommands(SysCommands::BIAS)
        }
    );
    assert_eq!(&req.to_bytes()[..], &request[..]);
    if let TcpRequest::ReadFt { sys_commands, .. } = req {
        assert!(sys_commands.bias());
        assert!(!sys_commands.clear_latch());
    }

    let reply = h("1234 8001 0064 ff9c 0000 7fff 8000 0001");
    let ft = ReadFtReply::decode(&reply).unwrap();
    assert_eq!(
        ft,
        ReadFtReply {
            status: 0x8001,
            counts: [100, -100, 0, 32767, -32768, 1]
        }
    );
    assert_eq!(&ft.to_bytes()[..], &reply[..]);
    // value = counts × scaleFactor / countsPerUnit.
    let cal = Calibration::new(1e6, 1e6, ForceUnit::N, TorqueUnit::NM).unwrap();
    let w = cal.readft_wrench(&ft, &[10_000; 6]);
    assert_eq!(w.force_n, [1.0, -1.0, 0.0]);
    assert_eq!(w.torque_nm[2], 0.01);

    assert_eq!(
        TcpRequest::decode(&h("03 00000000000000000000000000000000000000")),
        Err(NetftError::UnsupportedTcpCommand(3))
    );
    assert_eq!(
        TcpRequest::decode(&h("09 00000000000000000000000000000000000000")),
        Err(NetftError::UnknownTcpCommand(9))
    );
    assert_eq!(
        TcpRequest::decode(&[0; 21]),
        Err(NetftError::WrongLength {
            expected: 20,
            actual: 21
        })
    );
}

#[test]
fn tcp_reply_framer_resynchronises() {
    let mut stream = h("ff 12 00 12"); // garbage, including a false 0x12 start
    stream.extend_from_slice(&h(
        "1234 02 03 000f4240 000f4240 0001 0001 0001 0001 0001 0001",
    ));
    stream.extend_from_slice(&h("1234 0000 0001 0002 0003 0004 0005 0006"));
    let mut framer = ReplyFramer::new();
    let (used, reply) = framer.push(&stream, ExpectedReply::CalInfo);
    assert_eq!(used, 28);
    assert!(matches!(reply, Some(Ok(TcpReply::CalInfo(_)))));
    assert_eq!(framer.discarded(), 4);
    // Byte-by-byte feeding works too.
    let mut last = None;
    for b in &stream[used..] {
        let (n, r) = framer.push(std::slice::from_ref(b), ExpectedReply::ReadFt);
        assert_eq!(n, 1);
        if r.is_some() {
            last = r;
        }
    }
    assert_eq!(
        last,
        Some(Ok(TcpReply::ReadFt(ReadFtReply {
            status: 0,
            counts: [1, 2, 3, 4, 5, 6]
        })))
    );
}

const NETFTAPI2: &str = r#"<?xml version="1.0" encoding="utf-8"?>
<netft>
  <prodname>Net F/T  Nano25</prodname>
  <setcfgsel>0</setcfgsel>
  <cfgnam>Config #1</cfgnam>
  <cfgcalsel>0</cfgcalsel>
  <cfgcpf>1000000</cfgcpf>
  <cfgcpt>1000000</cfgcpt>
  <scfgfu>N</scfgfu>
  <scfgtu>N-m</scfgtu>
  <cfgmr>250;250;1000;6;6;6</cfgmr>
  <comrdtrate>7000</comrdtrate>
  <setbias>0;-12;5;0;0;1</setbias>
</netft>
"#;

#[test]
fn xml_netftapi2_parse_and_write() {
    let s = NetFtSettings::parse(NETFTAPI2).unwrap();
    assert_eq!(s.product_name, "Net F/T  Nano25");
    assert_eq!(s.active_config, Some(0));
    assert_eq!(s.config_name.as_deref(), Some("Config #1"));
    assert_eq!(s.counts_per_force, 1_000_000);
    assert_eq!(s.counts_per_torque, 1_000_000);
    assert_eq!(s.force_unit, ForceUnit::N);
    assert_eq!(s.torque_unit, TorqueUnit::NM);
    assert_eq!(s.max_ratings, Some([250.0, 250.0, 1000.0, 6.0, 6.0, 6.0]));
    assert_eq!(s.rdt_rate_hz, Some(7000));
    assert_eq!(s.gauge_bias, Some([0, -12, 5, 0, 0, 1]));
    let written = s.to_xml().unwrap();
    assert_eq!(NetFtSettings::parse(&written), Ok(s.clone()));
    assert!(written.contains("<scfgtu>N-m</scfgtu>"));
    let cal = Calibration::from_settings(&s).unwrap();
    assert_eq!(cal.torque_unit, TorqueUnit::NM);
}

#[test]
fn xml_spelling_variants() {
    let minimal = |fu: &str, tu: &str| {
        format!(
            "<NetFT><PRODNAME>x</PRODNAME><cfgCPF> 1000000.0 </cfgCPF><cfgcpt>1000</cfgcpt>\
             <scfgfu>{fu}</scfgfu><scfgtu>{tu}</scfgtu><cfgmr>1, 2, 3, 4, 5, 6</cfgmr></NetFT>"
        )
    };
    for (fu, tu, f, t) in [
        ("N", "Nm", ForceUnit::N, TorqueUnit::NM),
        ("N", "Nmm", ForceUnit::N, TorqueUnit::NMm),
        ("kgf", "kg-cm", ForceUnit::Kgf, TorqueUnit::KgfCm),
        ("lbf", "lbf-in", ForceUnit::Lbf, TorqueUnit::LbfIn),
        ("klbf", "lbf-ft", ForceUnit::Klbf, TorqueUnit::LbfFt),
        ("kN", "kN-m", ForceUnit::KN, TorqueUnit::KNM),
        ("gf", "N-mm", ForceUnit::Gf, TorqueUnit::NMm),
        ("n", "n-m", ForceUnit::N, TorqueUnit::NM),
    ] {
        let s = NetFtSettings::parse(&minimal(fu, tu)).unwrap();
        assert_eq!((s.force_unit, s.torque_unit), (f, t), "{fu} {tu}");
        assert_eq!(s.counts_per_force, 1_000_000);
        assert_eq!(s.max_ratings, Some([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    }
    assert_eq!(
        NetFtSettings::parse(&minimal("N", "ft-lb")),
        Err(NetftError::UnknownUnitName("ft-lb".into()))
    );
}

#[test]
fn xml_errors() {
    let no_cpf = NETFTAPI2.replace("<cfgcpf>1000000</cfgcpf>", "");
    assert_eq!(
        NetFtSettings::parse(&no_cpf),
        Err(NetftError::MissingElement("cfgcpf"))
    );
    let twice = NETFTAPI2.replace("<scfgfu>N</scfgfu>", "<scfgfu>N</scfgfu><scfgfu>N</scfgfu>");
    assert_eq!(
        NetFtSettings::parse(&twice),
        Err(NetftError::DuplicateElement("scfgfu"))
    );
    let bad = NETFTAPI2.replace("1000000</cfgcpt>", "1e6x</cfgcpt>");
    assert!(matches!(
        NetFtSettings::parse(&bad),
        Err(NetftError::BadElementValue {
            element: "cfgcpt",
            ..
        })
    ));
    let five = NETFTAPI2.replace("250;250;1000;6;6;6", "250;250;1000;6;6");
    assert!(matches!(
        NetFtSettings::parse(&five),
        Err(NetftError::BadElementValue {
            element: "cfgmr",
            ..
        })
    ));
    let nan = NETFTAPI2.replace("250;250;1000;6;6;6", "NaN;250;1000;6;6;6");
    assert!(matches!(
        NetFtSettings::parse(&nan),
        Err(NetftError::BadElementValue {
            element: "cfgmr",
            ..
        })
    ));
    assert!(matches!(
        NetFtSettings::parse("<netft><prodname>"),
        Err(NetftError::Xml(_))
    ));
    let huge = format!("<netft>{}</netft>", " ".repeat(70_000));
    assert_eq!(
        NetFtSettings::parse(&huge),
        Err(NetftError::Oversized {
            max: 65536,
            actual: huge.len()
        })
    );
    assert!(matches!(
        NetFtSettings::parse_bytes(&[0x3c, 0xff, 0xfe]),
        Err(NetftError::Xml(_))
    ));
    let mut s = NetFtSettings::parse(NETFTAPI2).unwrap();
    s.product_name = "bad\u{1}name".into();
    assert!(matches!(
        s.to_xml(),
        Err(NetftError::BadElementValue {
            element: "prodname",
            ..
        })
    ));
}

#[test]
fn xml_netftcalapi() {
    let text = "<netftCalibration><calsn>FT12345</calsn><calcpf>1000000</calcpf>\
                <calcpt>1000</calcpt></netftCalibration>";
    let cal = NetFtCalibrationXml::parse(text).unwrap();
    assert_eq!(
        cal,
        NetFtCalibrationXml {
            serial: "FT12345".into(),
            counts_per_force: 1_000_000,
            counts_per_torque: 1000
        }
    );
    assert_eq!(NetFtCalibrationXml::parse(&cal.to_xml().unwrap()), Ok(cal));
    assert_eq!(
        NetFtCalibrationXml::parse("<netftCalibration><calcpf>1</calcpf></netftCalibration>"),
        Err(NetftError::MissingElement("calcpt"))
    );
}

#[test]
fn can_short_data() {
    let base = 0x100;
    let request = CanFrame::new(base, &[0x02]).unwrap();
    assert_eq!(
        CanMessage::decode(base, &request),
        Ok(CanMessage::Request(CanRequest::ShortData))
    );
    assert_eq!(
        CanMessage::Request(CanRequest::Bias)
            .encode(base)
            .unwrap()
            .data(),
        &[0x04]
    );

    // Fx=100, Tx=-200, Fy=300, Ty=-400 little-endian on base+5.
    let r1 = CanFrame::new(base + 5, &h("640038ff2c0170fe")).unwrap();
    // Fz=-5000, Tz=6, status=0x8001, sample=0xfffe on base+6.
    let r2 = CanFrame::new(base + 6, &h("78ec06000180feff")).unwrap();
    let m1 = CanMessage::decode(base, &r1).unwrap();
    let m2 = CanMessage::decode(base, &r2).unwrap();
    assert_eq!(
        m1,
        CanMessage::Short1(ShortReply1 {
            fx: 100,
            tx: -200,
            fy: 300,
            ty: -400
        })
    );
    assert_eq!(
        m2,
        CanMessage::Short2(ShortReply2 {
            fz: -5000,
            tz: 6,
            status: 0x8001,
            sample: 0xfffe
        })
    );
    assert_eq!(m1.encode(base), Ok(r1));
    assert_eq!(m2.encode(base), Ok(r2));

    let mut asm = CanAssembler::new();
    assert_eq!(asm.push(&m1), None);
    let sample = ShortData {
        counts: [100, 300, -5000, -200, -400, 6],
        status: 0x8001,
        sample: 0xfffe,
    };
    assert_eq!(asm.push(&m2), Some(CanSample::Short(sample)));
    assert_eq!(sample.to_messages(), [m1, m2]);
    // A new request aborts a half-received sample.
    assert_eq!(asm.push(&m1), None);
    assert_eq!(asm.push(&CanMessage::Request(CanRequest::ShortData)), None);
    assert_eq!(asm.push(&m2), None);

    // 16-bit counts scale like READFT's (inferred): value = counts × scale factor / cpf.
    let cal = Calibration::new(1e6, 1e6, ForceUnit::N, TorqueUnit::NM).unwrap();
    let sf = [12_500, 12_500, 12_500, 1_000, 1_000, 1_000];
    let w = cal.counts16_wrench(&sample.counts, &sf);
    assert_eq!(w.force_n, [1.25, 3.75, -62.5]);
    assert_eq!(w.torque_nm, [-0.2, -0.4, 0.006]);
    // The device's direction: 32-bit counts / scale factor, rounded, saturated.
    assert_eq!(
        scaling::counts16(
            &[1_250_000, 3_756_249, -62_500_000, -200_000, -400_000, 6_000],
            &sf
        ),
        sample.counts
    );
    assert_eq!(
        scaling::counts16(
            &[i32::MAX, i32::MIN, 0, 1, -1, 499],
            &[1, 1, 0, 1, 1, 1_000]
        ),
        [i16::MAX, i16::MIN, 0, 1, -1, 0]
    );
}

#[test]
fn can_long_data_inferred() {
    let base = 0x20;
    let mut asm = CanAssembler::new();
    let mut out = None;
    for (index, (first, second)) in [(1, -1), (2, -2), (3, -3), (0x4000_0000, 77)]
        .into_iter()
        .enumerate()
    {
        let msg = CanMessage::Long(LongReply {
            index: index as u8,
            first,
            second,
        });
        let frame = msg.encode(base).unwrap();
        assert_eq!(frame.id(), base + 1 + index as u32);
        assert_eq!(CanMessage::decode(base, &frame), Ok(msg));
        out = asm.push(&msg);
    }
    assert_eq!(
        out,
        Some(CanSample::Long(LongData {
            counts: [1, 2, 3, -1, -2, -3],
            status: 0x4000_0000,
            sample: 77
        }))
    );
}

#[test]
fn can_errors() {
    let base = 0x100;
    assert_eq!(
        CanFrame::new(1, &[0; 9]),
        Err(NetftError::CanDataTooLong(9))
    );
    assert_eq!(
        CanFrame::new(0x2000_0000, &[]),
        Err(NetftError::CanIdOutOfRange(0x2000_0000))
    );
    let wrong_id = CanFrame::new(base + 7, &[0; 8]).unwrap();
    assert_eq!(
        CanMessage::decode(base, &wrong_id),
        Err(NetftError::UnexpectedCanId { id: base + 7, base })
    );
    let below = CanFrame::new(base - 1, &[2]).unwrap();
    assert!(matches!(
        CanMessage::decode(base, &below),
        Err(NetftError::UnexpectedCanId { .. })
    ));
    let short = CanFrame::new(base + 5, &[0; 7]).unwrap();
    assert_eq!(
        CanMessage::decode(base, &short),
        Err(NetftError::CanLength {
            id: base + 5,
            expected: 8,
            actual: 7
        })
    );
    let long_req = CanFrame::new(base, &[2, 0]).unwrap();
    assert_eq!(
        CanMessage::decode(base, &long_req),
        Err(NetftError::CanLength {
            id: base,
            expected: 1,
            actual: 2
        })
    );
    let bad_op = CanFrame::new(base, &[0x10]).unwrap();
    assert_eq!(
        CanMessage::decode(base, &bad_op),
        Err(NetftError::UnknownCanOpcode(0x10))
    );
    let top = CanFrame::new(0x1FFF_FFFF, &[2]).unwrap();
    assert_eq!(
        CanMessage::decode(0x1FFF_FFFE, &top),
        Err(NetftError::CanIdOutOfRange(0x1FFF_FFFE))
    );
}

#[test]
fn scaling_units_and_bias() {
    let cal = Calibration::new(1e6, 1e3, ForceUnit::Lbf, TorqueUnit::NMm).unwrap();
    let w = cal.wrench(&[1_000_000, 0, 0, 1000, 0, 0]);
    assert!((w.force_n[0] - 4.448_221_615_260_5).abs() < 1e-12);
    assert!((w.torque_nm[0] - 0.001).abs() < 1e-15);
    assert_eq!(
        cal.in_device_units(&[2_000_000, 0, 0, 3000, 0, 0])[..4],
        [2.0, 0.0, 0.0, 3.0]
    );
    assert_eq!(
        Calibration::new(0.0, 1.0, ForceUnit::N, TorqueUnit::NM),
        Err(NetftError::BadCalibration("counts per force must be > 0"))
    );
    assert!(Calibration::new(1.0, f64::NAN, ForceUnit::N, TorqueUnit::NM).is_err());
    assert!((ForceUnit::Kgf.to_newtons() - 9.80665).abs() < 1e-12);
    assert!((TorqueUnit::LbfFt.to_newton_metres() - 1.355_817_948_331_4).abs() < 1e-12);

    let mut bias = SoftwareBias::new();
    bias.set(&[10, -10, 100, 0, 0, i32::MIN]);
    assert_eq!(
        bias.apply(&[15, -5, 100, 1, -1, 0]),
        [5, 5, 0, 1, -1, i32::MAX]
    );
    bias.set_mean(&[[0, 0, 0, 0, 0, 0], [3, -3, 10, 1, 2, 4]]);
    assert_eq!(bias.offset, [2, -2, 5, 1, 1, 2]);
    bias.clear();
    assert_eq!(bias.apply(&[1, 2, 3, 4, 5, 6]), [1, 2, 3, 4, 5, 6]);
    for code in 1..=6 {
        assert_eq!(ForceUnit::from_code(code).unwrap().code(), code);
        assert_eq!(TorqueUnit::from_code(code).unwrap().code(), code);
    }
}

#[test]
fn sequence_tracker_classifies_streams() {
    use protocol::netft::rdt::{FtOrder, RdtOrder, SequenceCheck, SequenceTracker};
    let rec = |rdt_sequence, ft_sequence| RdtRecord {
        rdt_sequence,
        ft_sequence,
        ..RdtRecord::default()
    };
    let mut t = SequenceTracker::new();
    let check = |rdt, ft| SequenceCheck { rdt, ft };
    assert_eq!(
        t.observe(&rec(1, 1_000_100)),
        check(RdtOrder::First, FtOrder::First)
    );
    assert_eq!(
        t.observe(&rec(2, 1_000_107)),
        check(RdtOrder::InOrder, FtOrder::Advancing)
    );
    assert_eq!(
        t.observe(&rec(5, 1_000_130)),
        check(RdtOrder::Lost(2), FtOrder::Advancing)
    );
    assert_eq!(
        t.observe(&rec(5, 1_000_130)),
        check(RdtOrder::Duplicate, FtOrder::Stalled)
    );
    assert_eq!(
        t.observe(&rec(4, 1_000_120)),
        check(RdtOrder::OutOfOrder, FtOrder::Backwards)
    );
    assert_eq!(
        t.observe(&rec(6, 1_000_130)),
        check(RdtOrder::InOrder, FtOrder::Stalled)
    );
    assert_eq!(
        t.observe(&rec(1, 1_000_200)),
        check(RdtOrder::NewStream, FtOrder::Advancing)
    );
    assert_eq!(
        t.observe(&rec(2, 3)),
        check(RdtOrder::InOrder, FtOrder::Restarted)
    );
    let mut w = SequenceTracker::new();
    w.observe(&rec(u32::MAX, u32::MAX));
    assert_eq!(
        w.observe(&rec(0, 0)),
        check(RdtOrder::InOrder, FtOrder::Advancing)
    );
}

#[test]
fn tcp_request_framer_reassembles() {
    use protocol::netft::tcp::RequestFramer;
    let mut stream = TcpRequest::ReadCalInfo.to_bytes().to_vec();
    stream.extend_from_slice(
        &TcpRequest::ReadFt {
            monitor_enable: 0,
            sys_commands: SysCommands(1),
        }
        .to_bytes(),
    );
    let mut framer = RequestFramer::new();
    let mut got = Vec::new();
    for chunk in stream.chunks(7) {
        let mut rest = chunk;
        while !rest.is_empty() {
            let (used, req) = framer.push(rest);
            rest = &rest[used..];
            got.extend(req);
        }
    }
    assert_eq!(
        got,
        vec![
            Ok(TcpRequest::ReadCalInfo),
            Ok(TcpRequest::ReadFt {
                monitor_enable: 0,
                sys_commands: SysCommands(1)
            })
        ]
    );
}
