//! Property tests: decode(encode(x)) == x for every Net F/T message type.

use proptest::prelude::*;
use protocol::netft::can::{CanFrame, CanMessage, CanRequest, LongReply, ShortReply1, ShortReply2};
use protocol::netft::rdt::{
    self, RdtCommand, RdtDestination, RdtRecord, RdtRequest, SampleCount, StatusWord,
};
use protocol::netft::tcp::{CalInfoReply, ReadFtReply, SysCommands, TcpRequest, ToolTransform};
use protocol::netft::units::{FORCE_UNITS, TORQUE_UNITS};
use protocol::netft::{Calibration, NetFtCalibrationXml, NetFtSettings};
use std::net::Ipv4Addr;

fn command() -> impl Strategy<Value = RdtCommand> {
    prop::sample::select(RdtCommand::ALL.to_vec())
}

fn request() -> impl Strategy<Value = RdtRequest> {
    (
        command(),
        any::<u32>(),
        prop::option::of((any::<u32>(), any::<u16>())),
    )
        .prop_map(|(command, n, dest)| RdtRequest {
            command,
            sample_count: SampleCount::from_wire(n),
            destination: dest.map(|(ip, port)| RdtDestination {
                address: Ipv4Addr::from(ip),
                port,
            }),
        })
}

fn record() -> impl Strategy<Value = RdtRecord> {
    (any::<u32>(), any::<u32>(), any::<u32>(), any::<[i32; 6]>()).prop_map(|(a, b, s, counts)| {
        RdtRecord {
            rdt_sequence: a,
            ft_sequence: b,
            status: StatusWord(s),
            counts,
        }
    })
}

fn tcp_request() -> impl Strategy<Value = TcpRequest> {
    prop_oneof![
        (any::<u16>(), any::<u16>()).prop_map(|(m, s)| TcpRequest::ReadFt {
            monitor_enable: m,
            sys_commands: SysCommands(s)
        }),
        Just(TcpRequest::ReadCalInfo),
        (any::<u8>(), any::<u8>(), any::<[i16; 6]>()).prop_map(|(d, a, values)| {
            TcpRequest::WriteTransform(ToolTransform {
                distance_units: d,
                angle_units: a,
                values,
            })
        }),
    ]
}

fn calinfo() -> impl Strategy<Value = CalInfoReply> {
    (
        prop::sample::select(FORCE_UNITS.to_vec()),
        prop::sample::select(TORQUE_UNITS.to_vec()),
        any::<u32>(),
        any::<u32>(),
        any::<[u16; 6]>(),
    )
        .prop_map(
            |(force_unit, torque_unit, cpf, cpt, scale_factors)| CalInfoReply {
                force_unit,
                torque_unit,
                counts_per_force: cpf,
                counts_per_torque: cpt,
                scale_factors,
            },
        )
}

/// Text that XML carries and the trimming parser reads back unchanged.
fn xml_text() -> impl Strategy<Value = String> {
    "[A-Za-z0-9_<>&\"'/#-]([A-Za-z0-9 _<>&\"'/#.-]{0,20}[A-Za-z0-9_<>&\"'/#-])?"
}

fn finite() -> impl Strategy<Value = f64> {
    prop::num::f64::NORMAL | prop::num::f64::ZERO | prop::num::f64::SUBNORMAL
}

fn settings() -> impl Strategy<Value = NetFtSettings> {
    (
        (
            xml_text(),
            prop::option::of(any::<u32>()),
            prop::option::of(xml_text()),
            prop::option::of(any::<u32>()),
        ),
        (any::<u32>(), any::<u32>()),
        (
            prop::sample::select(FORCE_UNITS.to_vec()),
            prop::sample::select(TORQUE_UNITS.to_vec()),
        ),
        (
            prop::option::of(prop::array::uniform6(finite())),
            prop::option::of(any::<u32>()),
            prop::option::of(any::<[i32; 6]>()),
        ),
    )
        .prop_map(
            |((name, sel, cfg, calsel), (cpf, cpt), (fu, tu), (mr, rate, bias))| NetFtSettings {
                product_name: name,
                active_config: sel,
                config_name: cfg,
                calibration_index: calsel,
                counts_per_force: cpf,
                counts_per_torque: cpt,
                force_unit: fu,
                torque_unit: tu,
                max_ratings: mr,
                rdt_rate_hz: rate,
                gauge_bias: bias,
            },
        )
}

fn can_message() -> impl Strategy<Value = CanMessage> {
    prop_oneof![
        prop::sample::select(vec![
            CanRequest::LongData,
            CanRequest::ShortData,
            CanRequest::Bias,
            CanRequest::ClearLatch
        ])
        .prop_map(CanMessage::Request),
        any::<[i16; 4]>().prop_map(|[fx, tx, fy, ty]| CanMessage::Short1(ShortReply1 {
            fx,
            tx,
            fy,
            ty
        })),
        (any::<i16>(), any::<i16>(), any::<u16>(), any::<u16>()).prop_map(
            |(fz, tz, status, sample)| CanMessage::Short2(ShortReply2 {
                fz,
                tz,
                status,
                sample
            })
        ),
        (0u8..4, any::<i32>(), any::<i32>()).prop_map(|(index, first, second)| CanMessage::Long(
            LongReply {
                index,
                first,
                second
            }
        )),
    ]
}

proptest! {
    /// 16-bit counts survive the device's 32-bit → 16-bit step and back (any scale factor).
    #[test]
    fn counts16_inverts_scaling(c in any::<[i16; 6]>(), sf in any::<[u16; 6]>(), jitter in any::<[i8; 6]>()) {
        let sf = sf.map(|s| s.max(1));
        // Off by less than half a scale factor: rounds back to the same count.
        let wide: [i32; 6] = std::array::from_fn(|i| {
            let half = (i32::from(sf[i]) - 1) / 2;
            i32::from(c[i]) * i32::from(sf[i]) + i32::from(jitter[i]) % (half + 1)
        });
        prop_assert_eq!(protocol::netft::scaling::counts16(&wide, &sf), c);
        let cal = Calibration::new(1e6, 1e6, protocol::netft::ForceUnit::N, protocol::netft::TorqueUnit::NM).unwrap();
        let w = cal.counts16_wrench(&c, &sf);
        prop_assert!(w.force_n.iter().chain(&w.torque_nm).all(|v| v.is_finite()));
    }

    #[test]
    fn rdt_request_round_trip(req in request()) {
        let (buf, len) = req.to_bytes();
        prop_assert_eq!(len, if req.destination.is_some() { 14 } else { 8 });
        prop_assert_eq!(RdtRequest::decode(&buf[..len]), Ok(req));
    }

    #[test]
    fn rdt_record_round_trip(r in record()) {
        prop_assert_eq!(RdtRecord::decode(&r.to_bytes()), Ok(r));
    }

    #[test]
    fn rdt_datagram_round_trip(records in prop::collection::vec(record(), 1..=40)) {
        let mut buf = [0u8; rdt::MAX_DATAGRAM_LEN];
        let len = rdt::encode_datagram(&records, &mut buf).unwrap();
        prop_assert_eq!(len, records.len() * 36);
        let back: Vec<_> = rdt::decode_datagram(&buf[..len]).unwrap().collect();
        prop_assert_eq!(back, records);
    }

    #[test]
    fn tcp_request_round_trip(req in tcp_request()) {
        prop_assert_eq!(TcpRequest::decode(&req.to_bytes()), Ok(req));
    }

    #[test]
    fn readft_round_trip(status in any::<u16>(), counts in any::<[i16; 6]>()) {
        let r = ReadFtReply { status, counts };
        prop_assert_eq!(ReadFtReply::decode(&r.to_bytes()), Ok(r));
    }

    #[test]
    fn calinfo_round_trip(c in calinfo()) {
        prop_assert_eq!(CalInfoReply::decode(&c.to_bytes()), Ok(c));
    }

    #[test]
    fn netftapi2_round_trip(s in settings()) {
        let text = s.to_xml().unwrap();
        prop_assert_eq!(NetFtSettings::parse(&text), Ok(s));
    }

    #[test]
    fn netftcalapi_round_trip(serial in xml_text(), cpf in any::<u32>(), cpt in any::<u32>()) {
        let c = NetFtCalibrationXml { serial, counts_per_force: cpf, counts_per_torque: cpt };
        prop_assert_eq!(NetFtCalibrationXml::parse(&c.to_xml().unwrap()), Ok(c));
    }

    #[test]
    fn can_round_trip(msg in can_message(), base in 0u32..0x7F9) {
        let frame = msg.encode(base).unwrap();
        prop_assert_eq!(CanMessage::decode(base, &frame), Ok(msg));
        let raw = protocol::netft::can::RawCanFrame::from(frame);
        prop_assert_eq!(CanFrame::try_from(raw), Ok(frame));
    }

    #[test]
    fn scaling_round_trip(counts in prop::array::uniform6(-100_000_000i32..100_000_000)) {
        let cal = Calibration::new(1e6, 1e6, protocol::netft::ForceUnit::N, protocol::netft::TorqueUnit::NM).unwrap();
        prop_assert_eq!(cal.to_counts(&cal.wrench(&counts)), counts);
    }
}
