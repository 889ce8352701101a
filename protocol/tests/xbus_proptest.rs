//! Property tests: decode(encode(x)) == x for frames, MTData2 (each precision), output
//! configuration and snapshots; the framer finds every frame in a stream with noise.

use proptest::prelude::*;
use protocol::xbus::awinda::AwindaSnapshot;
use protocol::xbus::config::OutputSetting;
use protocol::xbus::mtdata2::{RealFormat, UtcTime};
use protocol::xbus::*;

fn frame() -> impl Strategy<Value = Frame> {
    (
        any::<u8>(),
        any::<u8>(),
        prop::collection::vec(any::<u8>(), 0..600),
        any::<bool>(),
    )
        .prop_map(|(bid, mid, payload, ext)| {
            let mut f = Frame::new(bid, mid, payload);
            f.extended_length |= ext;
            f
        })
}

fn precision() -> impl Strategy<Value = Precision> {
    prop_oneof![
        Just(Precision::Float32),
        Just(Precision::Fixed1220),
        Just(Precision::Fixed1632),
        Just(Precision::Float64)
    ]
}

fn coord() -> impl Strategy<Value = CoordinateFrame> {
    prop_oneof![
        Just(CoordinateFrame::Enu),
        Just(CoordinateFrame::Ned),
        Just(CoordinateFrame::Nwu)
    ]
}

/// A value exactly representable in `p`.
fn real(p: Precision) -> BoxedStrategy<f64> {
    match p {
        Precision::Float32 => (-1e6f32..1e6f32).prop_map(f64::from).boxed(),
        Precision::Fixed1220 => any::<i32>()
            .prop_map(|v| f64::from(v) / 1_048_576.0)
            .boxed(),
        // 48-bit raw values; keep to 2^53 magnitude so f64 is exact.
        Precision::Fixed1632 => (-(1i64 << 47)..(1i64 << 47))
            .prop_map(|v| v as f64 / 4_294_967_296.0)
            .boxed(),
        Precision::Float64 => (-1e12f64..1e12).boxed(),
    }
}

fn reals<const N: usize>(p: Precision) -> BoxedStrategy<[f64; N]> {
    prop::collection::vec(real(p), N)
        .prop_map(|v| {
            let mut a = [0.0; N];
            a.copy_from_slice(&v);
            a
        })
        .boxed()
}

fn snapshot() -> impl Strategy<Value = AwindaSnapshot> {
    (
        any::<u32>(),
        any::<u32>(),
        any::<[i32; 3]>(),
        any::<[i32; 3]>(),
        any::<[i16; 3]>(),
        any::<i32>(),
        any::<u16>(),
        any::<u8>(),
        any::<u8>(),
    )
        .prop_map(|(d, f, iq, iv, mag, baro, status, a, g)| AwindaSnapshot {
            device_id: d,
            frame_number: f,
            iq,
            iv,
            mag,
            baro,
            status,
            acc_clipping: a,
            gyr_clipping: g,
        })
}

fn item() -> impl Strategy<Value = DataItem> {
    let real_item = (precision(), coord(), 0usize..12).prop_flat_map(|(p, c, kind)| {
        let format = RealFormat {
            precision: p,
            frame: c,
        };
        match kind {
            0 => real(p)
                .prop_map(move |value| DataItem::Temperature { value, format })
                .boxed(),
            1 => reals::<4>(p)
                .prop_map(move |q| DataItem::Quaternion { q, format })
                .boxed(),
            2 => reals::<9>(p)
                .prop_map(move |m| DataItem::RotationMatrix { m, format })
                .boxed(),
            3 => reals::<3>(p)
                .prop_map(move |rpy| DataItem::EulerAngles { rpy, format })
                .boxed(),
            4 => reals::<3>(p)
                .prop_map(move |v| DataItem::DeltaV { v, format })
                .boxed(),
            5 => reals::<3>(p)
                .prop_map(move |v| DataItem::Acceleration { v, format })
                .boxed(),
            6 => reals::<3>(p)
                .prop_map(move |v| DataItem::FreeAcceleration { v, format })
                .boxed(),
            7 => reals::<3>(p)
                .prop_map(move |v| DataItem::AccelerationHr { v, format })
                .boxed(),
            8 => reals::<3>(p)
                .prop_map(move |v| DataItem::RateOfTurn { v, format })
                .boxed(),
            9 => reals::<4>(p)
                .prop_map(move |q| DataItem::DeltaQ { q, format })
                .boxed(),
            10 => reals::<3>(p)
                .prop_map(move |v| DataItem::RateOfTurnHr { v, format })
                .boxed(),
            _ => reals::<3>(p)
                .prop_map(move |v| DataItem::MagneticField { v, format })
                .boxed(),
        }
    });
    prop_oneof![
        real_item,
        any::<u16>().prop_map(DataItem::PacketCounter),
        any::<u8>().prop_map(DataItem::PacketCounter8),
        any::<u32>().prop_map(DataItem::SampleTimeFine),
        any::<u32>().prop_map(DataItem::SampleTimeCoarse),
        (any::<u32>(), any::<u16>(), any::<[u8; 6]>()).prop_map(|(ns, y, b)| DataItem::UtcTime(
            UtcTime {
                nanoseconds: ns,
                year: y,
                month: b[0],
                day: b[1],
                hour: b[2],
                minute: b[3],
                second: b[4],
                flags: b[5]
            }
        )),
        (any::<u16>(), any::<u16>()).prop_map(|(start, end)| DataItem::FrameRange { start, end }),
        any::<u32>().prop_map(DataItem::BaroPressure),
        any::<u8>().prop_map(DataItem::StatusByte),
        any::<u32>().prop_map(DataItem::StatusWord),
        any::<i8>().prop_map(DataItem::Rssi),
        any::<u32>().prop_map(DataItem::DeviceId),
        any::<u16>().prop_map(DataItem::LocationId),
        (snapshot(), any::<bool>()).prop_map(|(snapshot, retransmitted)| {
            DataItem::AwindaSnapshot {
                snapshot,
                retransmitted,
            }
        }),
        // Raw items use XDIs no typed item claims (group 0x7000 is unused).
        (
            0x7000u16..0x7800,
            prop::collection::vec(any::<u8>(), 0..400)
        )
            .prop_map(|(xdi, data)| DataItem::Raw { xdi, data }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn frame_round_trip(f in frame()) {
        let bytes = f.to_bytes().unwrap();
        prop_assert_eq!(bytes.len(), f.encoded_len());
        prop_assert_eq!(Frame::decode(&bytes).unwrap(), f);
        prop_assert_eq!(bytes[1..].iter().fold(0u8, |a, b| a.wrapping_add(*b)), 0);
    }

    #[test]
    fn mtdata2_round_trip(items in prop::collection::vec(item(), 0..10)) {
        let m = MtData2 { items };
        let bytes = m.to_bytes().unwrap();
        prop_assert_eq!(MtData2::decode(&bytes).unwrap(), m);
    }

    #[test]
    fn real_precision_round_trip(p in precision(), c in coord(), v in reals::<3>(Precision::Fixed1220)) {
        // Values on the 12.20 grid within ±2048 are exact in every precision except float32,
        // where we round through f32 first.
        let v = if p == Precision::Float32 { v.map(|x| f64::from(x as f32)) } else { v };
        let format = RealFormat { precision: p, frame: c };
        let m = MtData2 { items: vec![DataItem::RateOfTurn { v, format }] };
        let bytes = m.to_bytes().unwrap();
        prop_assert_eq!(bytes[2] as usize, 3 * p.size());
        prop_assert_eq!(u16::from_be_bytes([bytes[0], bytes[1]]), 0x8020 | format.bits());
        prop_assert_eq!(MtData2::decode(&bytes).unwrap(), m);
    }

    #[test]
    fn output_configuration_round_trip(v in prop::collection::vec((any::<u16>(), any::<u16>()), 0..40)) {
        let cfg = OutputConfiguration(v.into_iter().map(|(xdi, rate)| OutputSetting { xdi, rate }).collect());
        prop_assert_eq!(OutputConfiguration::decode(&cfg.to_bytes()).unwrap(), cfg);
    }

    #[test]
    fn snapshot_round_trip(s in snapshot()) {
        prop_assert_eq!(AwindaSnapshot::decode(&s.to_bytes()).unwrap(), s);
    }

    #[test]
    fn snapshot_quaternion_encode_decode(
        q in prop::array::uniform4(-1.0f64..1.0).prop_filter("nonzero", |q| q.iter().map(|v| v * v).sum::<f64>() > 1e-3),
        base in snapshot()
    ) {
        let mut s = base;
        s.set_quaternion(q).unwrap();
        // Only the rotation bits of the status change.
        prop_assert_eq!(s.status & !0x1800, base.status & !0x1800);
        let r = s.quaternion().unwrap();
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let dot: f64 = r.iter().zip(q).map(|(a, b)| a * b / n).sum();
        // Same rotation up to sign, within the 2^-17 quantisation.
        prop_assert!(dot.abs() > 1.0 - 1e-8, "dot {}", dot);
        prop_assert!(r[s.rotation_index()] >= 0.0);
        // Re-encoding the decoded quaternion is a fixed point.
        let mut t = s;
        t.set_quaternion(r).unwrap();
        prop_assert_eq!(t.iq, s.iq);
    }

    #[test]
    fn framer_finds_every_frame_among_noise(
        frames in prop::collection::vec(frame(), 1..8),
        noise in prop::collection::vec(prop::collection::vec(any::<u8>().prop_filter("no preamble", |b| *b != 0xFA), 0..20), 8),
        chunk in 1usize..97,
    ) {
        let mut stream = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            stream.extend(&noise[i]);
            stream.extend(f.to_bytes().unwrap());
        }
        let mut framer = Framer::new();
        let mut got = Vec::new();
        for c in stream.chunks(chunk) {
            framer.push_all(c, |f| got.push(f));
        }
        prop_assert_eq!(got, frames);
    }
}
