//! Independent decode check of our MTi emulator's MTData2 against the `xsens-mti` crate
//! (jonlamb-gh, 0.7.0, "unofficial and incomplete"): frames from the emulator's encoder in
//! all four precisions, and raw bytes read off the pty from a running emulator, are decoded
//! by the crate's byte-wise frame decoder and its MTData2 parsers, by our `protocol::xbus`
//! framer and decoder, and compared to what the emulator says it sent.
//!
//! What the crate covers is pinned in [`expected_coverage`]: a type the crate cannot parse
//! is listed (and printed) as such, so a gap never passes as agreement. Where the crate and
//! our decoder disagree (fixed-point 16.32), the spec decides: see docs/xsens.md
//! "Independent decode check".

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::time::Duration;

use drivers::xsens::driver::MtiDriverConfig;
use drivers::xsens::emulator::{MtiDevice, MtiEmulator, MtiEmulatorConfig, SentSample};
use drivers::xsens::motion::ConstantRotation;
use drivers::xsens::quat;
use protocol::xbus::mtdata2::xdi;
use protocol::xbus::{
    DataItem, Frame, Framer, MessageId, MtData2, OutputConfiguration, Precision, RealFormat,
};
use xsens_mti::decoder::Decoder;
use xsens_mti::message::{MessageDecode, MessageExt};
use xsens_mti::messages::MTData2;
use xsens_mti::mtdata2 as xm;
use xsens_mti::wire::{CoordinateSystem, DataType, Precision as XPrecision};

const ALL_PRECISIONS: [Precision; 4] = [
    Precision::Float32,
    Precision::Fixed1220,
    Precision::Fixed1632,
    Precision::Float64,
];

/// What happened when the crate met one kind of item.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Outcome {
    /// Parsed, and equal to our decode (bit-exact after the same number conversion).
    Agrees,
    /// The crate knows the data type but has no parser for its payload.
    NoParser,
    /// The crate's parser rejected the payload (its error).
    CannotParse(String),
}

/// (data type name, precision or None for the non-real types) → outcome.
type Coverage = BTreeMap<(&'static str, Option<&'static str>), Outcome>;

fn precision_name(p: Precision) -> &'static str {
    match p {
        Precision::Float32 => "float32",
        Precision::Fixed1220 => "fixed12.20",
        Precision::Fixed1632 => "fixed16.32",
        Precision::Float64 => "float64",
    }
}

/// The crate's coverage as we found it for 0.7.0 (docs/xsens.md lists the same table).
fn expected_coverage(precisions: &[Precision]) -> Coverage {
    let mut c = Coverage::new();
    for name in ["PacketCounter", "SampleTimeFine", "StatusWord"] {
        c.insert((name, None), Outcome::Agrees);
    }
    for &p in precisions {
        let pn = Some(precision_name(p));
        // The crate has DataType::Quaternion but no payload type for it.
        c.insert(("Quaternion", pn), Outcome::NoParser);
        for name in ["EulerAngles", "Acceleration", "RateOfTurn", "MagneticField"] {
            let o = if p == Precision::Fixed1632 {
                // It reads 16.32 values as 8-byte u64s (24 bytes for 3), the wire has 6 each.
                Outcome::CannotParse("MissingBytes".into())
            } else {
                Outcome::Agrees
            };
            c.insert((name, pn), o);
        }
    }
    c
}

fn crate_precision(p: Precision) -> XPrecision {
    match p {
        Precision::Float32 => XPrecision::Float32,
        Precision::Fixed1220 => XPrecision::Fp1220,
        Precision::Fixed1632 => XPrecision::Fp1632,
        Precision::Float64 => XPrecision::Float64,
    }
}

/// The crate's 3-field parsers in one precision, converted to f64 the way the XDA does
/// (fixed 12.20 = signed i32 / 2^20; the crate hands out the raw u32).
fn crate_triple(ty: DataType, p: Precision, payload: &[u8]) -> Result<[f64; 3], String> {
    macro_rules! parse {
        ($t:ident, $a:ident, $b:ident, $c:ident) => {
            match p {
                Precision::Float32 => {
                    xm::$t::<f32>::from_be_slice(payload).map(|v| [v.$a, v.$b, v.$c].map(f64::from))
                }
                Precision::Float64 => {
                    xm::$t::<f64>::from_be_slice(payload).map(|v| [v.$a, v.$b, v.$c])
                }
                Precision::Fixed1220 => xm::$t::<u32>::from_be_slice(payload)
                    .map(|v| [v.$a, v.$b, v.$c].map(|r| f64::from(r as i32) / 1_048_576.0)),
                // Raw u64 per value; any conversion would be ours, so only success matters.
                Precision::Fixed1632 => xm::$t::<u64>::from_be_slice(payload)
                    .map(|v| [v.$a, v.$b, v.$c].map(|r| r as f64 / 4_294_967_296.0)),
            }
        };
    }
    let r = match ty {
        DataType::EulerAngles => parse!(EulerAngles, roll, pitch, yaw),
        DataType::Acceleration => parse!(Acceleration, x, y, z),
        DataType::RateOfTurn => parse!(RateOfTurn, x, y, z),
        DataType::MagneticField => parse!(MagneticField, x, y, z),
        other => return Err(format!("no 3-field parser for {other:?}")),
    };
    r.map_err(|e| format!("{e:?}"))
}

/// Quantisation bound of one value in a precision (half an LSB, or float32 relative).
fn quantum(p: Precision, magnitude: f64) -> f64 {
    match p {
        Precision::Float32 => magnitude.abs().max(1e-30) * 6e-8,
        Precision::Fixed1220 => 0.5 / 1_048_576.0 + 1e-12,
        Precision::Fixed1632 => 0.5 / 4_294_967_296.0 + 1e-12,
        Precision::Float64 => 0.0,
    }
}

fn assert_quantised(ours: &[f64], sent: &[f64], p: Precision, what: &str) {
    for (o, s) in ours.iter().zip(sent) {
        assert!(
            (o - s).abs() <= quantum(p, *s),
            "{what} ({}): decoded {ours:?}, emulator sent {sent:?}",
            precision_name(p)
        );
    }
}

/// Our decode of one MTData2 payload, checked against the emulator's record.
fn check_ours(m: &MtData2, sent: &SentSample, p: Precision) {
    for item in &m.items {
        match item {
            DataItem::PacketCounter(c) => assert_eq!(*c, sent.packet_counter),
            DataItem::SampleTimeFine(t) => assert_eq!(*t, sent.sample_time_fine),
            DataItem::StatusWord(w) => assert_eq!(*w, 0),
            DataItem::Quaternion { q, format } => {
                assert_eq!(*format, RealFormat::enu(p));
                assert_quantised(q, &sent.quaternion, p, "quaternion");
            }
            DataItem::EulerAngles { rpy, .. } => assert_quantised(rpy, &sent.euler_deg, p, "euler"),
            DataItem::Acceleration { v, .. } => {
                assert_quantised(v, &sent.acceleration, p, "acceleration")
            }
            DataItem::RateOfTurn { v, .. } => {
                assert_quantised(v, &sent.rate_of_turn, p, "rate of turn")
            }
            DataItem::MagneticField { v, .. } => {
                assert_quantised(v, &sent.magnetic_field, p, "magnetic field")
            }
            other => panic!("unexpected item {other:?}"),
        }
    }
}

/// Decodes one MTData2 payload with the crate and compares item by item to our decode.
/// Returns the packet counter the crate read.
fn check_crate(
    payload_frame: &xsens_mti::message::Frame<&[u8]>,
    ours: &MtData2,
    p: Precision,
    coverage: &mut Coverage,
) -> u16 {
    let msg = MTData2::decode(payload_frame).expect("crate decodes the MTData2 frame");
    let packets: Vec<_> = msg
        .into_iter()
        .collect::<Result<_, _>>()
        .expect("crate splits the MTData2 items");
    assert_eq!(packets.len(), ours.items.len(), "same number of items");
    let mut counter = None;
    for (pkt, item) in packets.iter().zip(&ours.items) {
        let id = pkt.data_id();
        assert_eq!(pkt.data_id().to_wire(), item.xdi(), "same XDI");
        let payload = pkt.payload();
        let outcome;
        let key;
        match item {
            DataItem::PacketCounter(c) => {
                let v = xm::PacketCounter::from_be_slice(payload).expect("packet counter");
                assert_eq!(v.0, *c);
                counter = Some(v.0);
                key = ("PacketCounter", None);
                outcome = Outcome::Agrees;
            }
            DataItem::SampleTimeFine(t) => {
                let v = xm::SampleTimeFine::from_be_slice(payload).expect("sample time fine");
                assert_eq!(v.0, *t);
                key = ("SampleTimeFine", None);
                outcome = Outcome::Agrees;
            }
            DataItem::StatusWord(w) => {
                let v = xm::StatusWord::from_be_slice(payload).expect("status word");
                assert_eq!(v.0, *w);
                key = ("StatusWord", None);
                outcome = Outcome::Agrees;
            }
            DataItem::Quaternion { format, .. } => {
                assert_eq!(id.data_type(), DataType::Quaternion);
                assert_eq!(id.precision(), crate_precision(format.precision));
                assert_eq!(payload.len(), 4 * format.precision.size());
                key = ("Quaternion", Some(precision_name(p)));
                outcome = Outcome::NoParser;
            }
            other => {
                let (name, v) = match other {
                    DataItem::EulerAngles { rpy, .. } => ("EulerAngles", rpy),
                    DataItem::Acceleration { v, .. } => ("Acceleration", v),
                    DataItem::RateOfTurn { v, .. } => ("RateOfTurn", v),
                    DataItem::MagneticField { v, .. } => ("MagneticField", v),
                    x => panic!("unexpected item {x:?}"),
                };
                assert_eq!(id.precision(), crate_precision(p), "{name} precision bits");
                assert_eq!(id.coordinate_system(), CoordinateSystem::Enu);
                key = (name, Some(precision_name(p)));
                outcome = match crate_triple(id.data_type(), p, payload) {
                    Ok(theirs) => {
                        assert_eq!(&theirs, v, "{name}: crate vs ours ({})", precision_name(p));
                        Outcome::Agrees
                    }
                    Err(e) => Outcome::CannotParse(e),
                };
            }
        }
        if let Some(prev) = coverage.insert(key, outcome.clone()) {
            assert_eq!(prev, outcome, "{key:?} outcome changed between samples");
        }
    }
    counter.expect("every frame carries a packet counter")
}

/// Feeds `bytes` to the crate's frame decoder and our framer; checks every MTData2 frame.
/// Returns how many MTData2 frames both decoders saw.
fn decode_stream(
    bytes: &[u8],
    p: Precision,
    sent: &dyn Fn(u16) -> Option<SentSample>,
    coverage: &mut Coverage,
) -> usize {
    let mut ours = Vec::new();
    let mut framer = Framer::new();
    framer.push_all(bytes, |f| {
        if f.message_id == MessageId::MtData2 {
            ours.push(MtData2::decode(&f.payload).expect("our decoder"));
        }
    });
    assert_eq!(framer.stats().bad_checksums, 0);
    let mut buf = [0u8; 2048];
    let mut dec = Decoder::new(&mut buf[..]).expect("crate decoder buffer");
    let mut seen = 0;
    for &b in bytes {
        match dec.decode(b) {
            Ok(Some(frame)) if frame.message_id() == MTData2::MSG_ID => {
                let m = ours.get(seen).expect("our framer found the same frames");
                let c = check_crate(&frame, m, p, coverage);
                let s = sent(c).expect("the emulator logged the sample");
                check_ours(m, &s, p);
                seen += 1;
            }
            Ok(_) => {}
            Err(e) => panic!("crate frame decoder: {e:?}"),
        }
    }
    assert_eq!(dec.invalid_count(), 0);
    assert_eq!(seen, ours.len(), "both decoders saw every MTData2 frame");
    seen
}

fn source() -> Box<ConstantRotation> {
    Box::new(ConstantRotation {
        start: quat::from_zyx(0.3, -0.4, 2.5),
        rate: [0.9, -0.7, 1.3],
    })
}

fn outputs(p: Precision) -> OutputConfiguration {
    let mut c = MtiDriverConfig::new("unused");
    c.precision = p;
    c.rate_hz = 100;
    c.output_configuration()
}

fn config_frames(p: Precision) -> Vec<Frame> {
    vec![
        Frame::master(MessageId::WakeUpAck, Vec::new()),
        Frame::master(MessageId::GoToConfig, Vec::new()),
        Frame::master(MessageId::SetOutputConfiguration, outputs(p).to_bytes()),
        Frame::master(MessageId::GoToMeasurement, Vec::new()),
    ]
}

fn print_coverage(c: &Coverage) {
    println!("xsens-mti 0.7.0 coverage of our MTData2:");
    for ((name, p), o) in c {
        println!("  {name:<15} {:<11} {o:?}", p.unwrap_or("-"));
    }
}

#[test]
fn emulator_encoder_every_precision_against_xsens_mti() {
    let mut coverage = Coverage::new();
    for p in ALL_PRECISIONS {
        let mut dev = MtiDevice::new(MtiEmulatorConfig::default(), source());
        for f in config_frames(p) {
            for reply in dev.handle(&f) {
                assert_ne!(reply.message_id, MessageId::Error, "{f:?} refused");
            }
        }
        let mut bytes = Vec::new();
        let mut log = Vec::new();
        for _ in 0..300 {
            let (frame, sent) = dev.next_sample().expect("measuring");
            bytes.extend(frame.to_bytes().expect("encodable"));
            log.push(sent);
        }
        let seen = decode_stream(
            &bytes,
            p,
            &|c| log.iter().find(|s| s.packet_counter == c).copied(),
            &mut coverage,
        );
        assert_eq!(seen, 300);
    }
    print_coverage(&coverage);
    assert_eq!(coverage, expected_coverage(&ALL_PRECISIONS));
}

#[test]
fn status_word_bits_match_the_crate() {
    // The emulator always reports 0; set bits the crate names (0 self-test, 1 filter valid,
    // 2 GNSS fix) and a high bit through our encoder.
    for w in [0x0000_0001u32, 0x0000_0002, 0x0000_0004, 0x8000_0003] {
        let frame = MtData2 {
            items: vec![DataItem::StatusWord(w)],
        }
        .to_frame(0xFF)
        .expect("frame");
        let bytes = frame.to_bytes().expect("bytes");
        let mut buf = [0u8; 512];
        let mut dec = Decoder::new(&mut buf[..]).expect("buffer");
        let mut got = None;
        for &b in &bytes {
            if let Some(f) = dec.decode(b).expect("frame") {
                let pkt = MTData2::decode(&f)
                    .expect("MTData2")
                    .into_iter()
                    .next()
                    .expect("one item")
                    .expect("item");
                assert_eq!(pkt.data_id().data_type(), DataType::StatusWord);
                got = Some(xm::StatusWord::from_be_slice(pkt.payload()).expect("status word"));
            }
        }
        let s = got.expect("decoded");
        assert_eq!(s.0, w);
        assert_eq!(s.self_test(), w & 1 != 0);
        assert_eq!(s.filter_valid(), w & 2 != 0);
        assert_eq!(s.gnss_fix(), w & 4 != 0);
    }
}

#[test]
fn fixed_1632_layout_follows_the_xda_not_the_crate() {
    // XDA's XsMessage_getDataFPValues advances 6 bytes per 16.32 value: a u32 fraction, then
    // an i16 integer part. -1.25 = -2^32 * 1.25 = 0xFFFF_FFFE_C000_0000 (48-bit two's
    // complement): fraction 0xC000_0000, integer 0xFFFE.
    let one = [0xC0, 0x00, 0x00, 0x00, 0xFF, 0xFE];
    let payload: Vec<u8> = one.iter().chain(&one).chain(&one).copied().collect();
    let xdi_acc = xdi::ACCELERATION | Precision::Fixed1632.bits();
    match DataItem::decode(xdi_acc, &payload).expect("ours") {
        DataItem::Acceleration { v, .. } => assert_eq!(v, [-1.25; 3]),
        other => panic!("{other:?}"),
    }
    // The crate wants 24 bytes (3 × u64) for the same item and refuses the 18 on the wire.
    assert_eq!(xm::Acceleration::<u64>::WIRE_SIZE, 24);
    assert!(xm::Acceleration::<u64>::from_be_slice(&payload).is_err());
}

#[test]
fn raw_pty_bytes_against_xsens_mti() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let mut coverage = Coverage::new();
    for p in ALL_PRECISIONS {
        let cfg = MtiEmulatorConfig::default();
        let emu = rt
            .block_on(async { MtiEmulator::spawn(cfg, source(), None) })
            .expect("pty");
        let path = emu.slave_path().to_path_buf();
        // A plain blocking client on the slave, outside the runtime: our frames out, raw
        // bytes in, until 150 MTData2 frames' worth have arrived.
        let reader = std::thread::spawn(move || -> std::io::Result<Vec<u8>> {
            let mut port = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .open(&path)?;
            for f in config_frames(p) {
                port.write_all(&f.to_bytes().map_err(std::io::Error::other)?)?;
                std::thread::sleep(Duration::from_millis(20));
            }
            let mut out = Vec::new();
            let mut buf = [0u8; 4096];
            let mut framer = Framer::new();
            let mut frames = 0;
            let deadline = std::time::Instant::now() + Duration::from_secs(20);
            while frames < 150 && std::time::Instant::now() < deadline {
                let n = port.read(&mut buf)?;
                let chunk = buf.get(..n).unwrap_or_default();
                out.extend_from_slice(chunk);
                framer.push_all(chunk, |f| {
                    frames += usize::from(f.message_id == MessageId::MtData2)
                });
            }
            Ok(out)
        });
        let bytes = reader.join().expect("reader thread").expect("pty I/O");
        let seen = decode_stream(&bytes, p, &|c| emu.sent(c), &mut coverage);
        assert!(seen >= 150, "{seen} MTData2 frames off the pty");
        drop(emu);
    }
    print_coverage(&coverage);
    assert_eq!(coverage, expected_coverage(&ALL_PRECISIONS));
}

/// The crate's data-type name for one of our items (None: the crate has no name for it).
fn crate_type_of(item: &DataItem) -> DataType {
    DataType::from(item.xdi() & 0xF8F0)
}

/// Every MTData2 type the emulator now offers (ΔV, Δq, free acceleration, HR, temperature,
/// pressure, status byte, UTC time, sample time coarse, device and location id) in the ENU,
/// NED and NWU frames, through the crate's frame decoder and item splitter: the same items
/// and XDIs, the crate's data type and coordinate system equal our decode, and the payloads
/// the crate can parse equal ours. What it cannot parse is pinned and printed.
#[test]
fn new_types_and_frames_against_xsens_mti() {
    use drivers::xsens::emulator::MtiProduct;
    use protocol::xbus::CoordinateFrame;
    use protocol::xbus::config::OutputSetting;
    let mut coverage: BTreeMap<&'static str, Outcome> = BTreeMap::new();
    for frame in [
        CoordinateFrame::Enu,
        CoordinateFrame::Ned,
        CoordinateFrame::Nwu,
    ] {
        let f = frame.bits();
        let list = [
            (xdi::PACKET_COUNTER, 0xFFFF),
            (xdi::SAMPLE_TIME_FINE, 0xFFFF),
            (xdi::SAMPLE_TIME_COARSE, 100),
            (xdi::UTC_TIME, 100),
            (xdi::TEMPERATURE | f, 100),
            (xdi::QUATERNION | f, 400),
            (xdi::EULER_ANGLES | f, 400),
            (xdi::BARO_PRESSURE, 50),
            (xdi::DELTA_V | f, 400),
            (xdi::ACCELERATION | f, 2000),
            (xdi::FREE_ACCELERATION | f, 400),
            (xdi::ACCELERATION_HR | f, 1000),
            (xdi::RATE_OF_TURN | f, 2000),
            (xdi::DELTA_Q | f, 400),
            (xdi::RATE_OF_TURN_HR | f, 1000),
            (xdi::MAGNETIC_FIELD | f, 100),
            (xdi::STATUS_BYTE, 0xFFFF),
            (xdi::STATUS_WORD, 0xFFFF),
            (xdi::DEVICE_ID, 100),
            (xdi::LOCATION_ID, 100),
        ];
        let outputs = OutputConfiguration(
            list.iter()
                .map(|(x, r)| OutputSetting { xdi: *x, rate: *r })
                .collect(),
        );
        let mut dev = MtiDevice::new(
            MtiEmulatorConfig::for_product(MtiProduct::mti_300()),
            source(),
        );
        for f in [
            Frame::master(MessageId::GoToConfig, Vec::new()),
            Frame::master(MessageId::SetOutputConfiguration, outputs.to_bytes()),
            Frame::master(MessageId::GoToMeasurement, Vec::new()),
        ] {
            for r in dev.handle(&f) {
                assert_ne!(r.message_id, MessageId::Error, "{f:?} refused");
            }
        }
        let mut bytes = Vec::new();
        for _ in 0..400 {
            bytes.extend(dev.next_sample().expect("measuring").0.to_bytes().unwrap());
        }
        let mut ours = Vec::new();
        Framer::new().push_all(&bytes, |f| ours.push(MtData2::decode(&f.payload).unwrap()));
        let mut buf = [0u8; 2048];
        let mut dec = Decoder::new(&mut buf[..]).expect("buffer");
        let mut k = 0;
        for &b in &bytes {
            let Some(fr) = dec.decode(b).expect("crate frame decoder") else {
                continue;
            };
            let m = &ours[k];
            k += 1;
            let pkts: Vec<_> = MTData2::decode(&fr)
                .expect("crate decodes MTData2")
                .into_iter()
                .collect::<Result<_, _>>()
                .expect("crate splits the items");
            assert_eq!(pkts.len(), m.items.len());
            for (pkt, item) in pkts.iter().zip(&m.items) {
                let id = pkt.data_id();
                assert_eq!(id.to_wire(), item.xdi());
                assert_eq!(id.data_type(), crate_type_of(item), "{}", item.name());
                if let Some((_, _, fmt)) = item.reals() {
                    let cs = match fmt.frame {
                        CoordinateFrame::Enu => CoordinateSystem::Enu,
                        CoordinateFrame::Ned => CoordinateSystem::Ned,
                        CoordinateFrame::Nwu => CoordinateSystem::Nwu,
                    };
                    assert_eq!(id.coordinate_system(), cs, "{}", item.name());
                }
                let p = pkt.payload();
                let outcome = match item {
                    DataItem::UtcTime(t) => {
                        let v = xm::UtcTime::from_be_slice(p).expect("utc");
                        assert_eq!(
                            (v.ns, v.year, v.month, v.day, v.hour, v.minute, v.second),
                            (
                                t.nanoseconds,
                                t.year,
                                t.month,
                                t.day,
                                t.hour,
                                t.minute,
                                t.second
                            )
                        );
                        assert_eq!(v.flags.utc_valid(), t.flags & 0x04 != 0);
                        Outcome::Agrees
                    }
                    DataItem::SampleTimeCoarse(t) => {
                        assert_eq!(xm::SampleTimeCoarse::from_be_slice(p).expect("stc").0, *t);
                        Outcome::Agrees
                    }
                    DataItem::PacketCounter(c) => {
                        assert_eq!(xm::PacketCounter::from_be_slice(p).expect("pc").0, *c);
                        Outcome::Agrees
                    }
                    DataItem::SampleTimeFine(t) => {
                        assert_eq!(xm::SampleTimeFine::from_be_slice(p).expect("stf").0, *t);
                        Outcome::Agrees
                    }
                    DataItem::StatusWord(w) => {
                        assert_eq!(xm::StatusWord::from_be_slice(p).expect("sw").0, *w);
                        Outcome::Agrees
                    }
                    DataItem::EulerAngles { rpy: v, .. }
                    | DataItem::Acceleration { v, .. }
                    | DataItem::RateOfTurn { v, .. }
                    | DataItem::MagneticField { v, .. } => {
                        match crate_triple(id.data_type(), Precision::Float32, p) {
                            Ok(theirs) => {
                                assert_eq!(&theirs, v, "{}", item.name());
                                Outcome::Agrees
                            }
                            Err(e) => Outcome::CannotParse(e),
                        }
                    }
                    _ => Outcome::NoParser,
                };
                if let Some(prev) = coverage.insert(item.name(), outcome.clone()) {
                    assert_eq!(prev, outcome, "{} outcome changed", item.name());
                }
            }
        }
        assert_eq!(k, ours.len(), "both decoders saw every frame");
        assert_eq!(k, 400);
    }
    println!("xsens-mti 0.7.0 on the new types (ENU, NED, NWU; float32):");
    for (name, o) in &coverage {
        println!("  {name:<17} {o:?}");
    }
    let agrees = [
        "Acceleration",
        "EulerAngles",
        "MagneticField",
        "PacketCounter",
        "RateOfTurn",
        "SampleTimeCoarse",
        "SampleTimeFine",
        "StatusWord",
        "UtcTime",
    ];
    let no_parser = [
        "AccelerationHR",
        "BaroPressure",
        "DeltaQ",
        "DeltaV",
        "DeviceId",
        "FreeAcceleration",
        "LocationId",
        "Quaternion",
        "RateOfTurnHR",
        "StatusByte",
        "Temperature",
    ];
    for n in agrees {
        assert_eq!(coverage.get(n), Some(&Outcome::Agrees), "{n}");
    }
    for n in no_parser {
        assert_eq!(coverage.get(n), Some(&Outcome::NoParser), "{n}");
    }
    assert_eq!(coverage.len(), agrees.len() + no_parser.len());
}
