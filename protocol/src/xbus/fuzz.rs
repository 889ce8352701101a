//! Entry points for the cargo-fuzz targets and the robustness tests. Each must never panic on
//! any input; the framer target also checks that every popped frame re-encodes identically.
//! (Panics here are the fuzzer's signal, so the invariant checks use `assert!`.)
#![allow(clippy::panic)]

use super::frame::FrameRef;
use super::{AwindaSnapshot, Framer, MasterIndication, MasterSettings, MtData2, Payload};
use super::{DeviceConfiguration, MessageId};

/// Pushes `data` into a framer in chunks whose sizes come from the data itself, pops every
/// frame, checks it re-encodes to the exact bytes it came from, and bounds the buffer.
pub fn framer(data: &[u8]) {
    let mut framer = Framer::with_max_payload(600);
    let cap = framer.capacity();
    let mut rest = data;
    let mut seed: u32 = data
        .iter()
        .fold(0x9E37_79B9, |h, b| h.rotate_left(5) ^ u32::from(*b));
    let mut total_frame_bytes = 0u64;
    while !rest.is_empty() {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let want = 1 + (seed >> 24) as usize % 64;
        let chunk = rest.get(..want.min(rest.len())).unwrap_or_default();
        let mut sub = chunk;
        while !sub.is_empty() {
            let n = framer.push(sub);
            sub = sub.get(n..).unwrap_or_default();
            assert!(framer.buffered() <= cap, "framer buffer exceeded its bound");
            while let Some(f) = framer.pop() {
                let bytes = match f.to_bytes() {
                    Ok(b) => b,
                    Err(e) => panic!("popped frame does not encode: {e}"),
                };
                let again = FrameRef::decode(&bytes).map(|r| r.to_owned());
                assert_eq!(again.as_ref(), Ok(&f), "frame re-decode differs");
                total_frame_bytes += bytes.len() as u64;
                // A payload that decodes must survive encode → decode unchanged (bytes may differ
                // where decoding normalises, e.g. product-code padding).
                if let Ok(p) = Payload::decode(f.message_id, &f.payload) {
                    let again = p.to_bytes().and_then(|b| Payload::decode(f.message_id, &b));
                    assert_eq!(again.as_ref(), Ok(&p), "payload round trip differs");
                }
            }
        }
        rest = rest.get(chunk.len()..).unwrap_or_default();
    }
    let s = framer.stats();
    assert_eq!(s.bytes_in, data.len() as u64);
    assert!(
        total_frame_bytes + s.skipped_bytes + framer.buffered() as u64 == s.bytes_in,
        "framer lost track of bytes"
    );
    // The one-shot decoder must not panic on the same bytes either.
    let _ = FrameRef::decode_prefix(data);
}

/// Frames `data` as a log file (`.mtb`) in chunks, then declares the end: never panics, the
/// buffer stays bounded, frames re-encode exactly, and every byte is framed or skipped.
pub fn log_file_framer(data: &[u8]) {
    use super::FrameSource;
    let mut framer = Framer::for_source(FrameSource::LogFile);
    let cap = framer.capacity();
    let mut framed = 0u64;
    let check = |f: &super::Frame, framed: &mut u64| {
        let bytes = match f.to_bytes() {
            Ok(b) => b,
            Err(e) => panic!("popped frame does not encode: {e}"),
        };
        *framed += bytes.len() as u64;
    };
    let mut rest = data;
    let mut step = 1usize;
    while !rest.is_empty() {
        step = (step * 7 + 3) % 9000 + 1;
        let chunk = rest.get(..step.min(rest.len())).unwrap_or_default();
        let mut sub = chunk;
        while !sub.is_empty() {
            let n = framer.push(sub);
            sub = sub.get(n..).unwrap_or_default();
            assert!(framer.buffered() <= cap, "framer buffer exceeded its bound");
            while let Some(f) = framer.pop() {
                check(&f, &mut framed);
            }
        }
        rest = rest.get(chunk.len()..).unwrap_or_default();
    }
    for f in framer.finish() {
        check(&f, &mut framed);
    }
    let s = framer.stats();
    assert_eq!(framer.buffered(), 0, "finish left bytes behind");
    assert_eq!(
        framed + s.skipped_bytes,
        data.len() as u64,
        "framer lost track of bytes"
    );
}

/// Decodes `data` as an MTData2 payload; whatever decodes must survive encode → decode.
pub fn mtdata2(data: &[u8]) {
    if let Ok(m) = MtData2::decode(data) {
        let bytes = match m.to_bytes() {
            Ok(b) => b,
            Err(e) => panic!("decoded MTData2 does not re-encode: {e}"),
        };
        assert_eq!(
            MtData2::decode(&bytes).as_ref(),
            Ok(&m),
            "MTData2 round trip differs"
        );
    }
    let _ = Payload::decode(MessageId::MtData2, data);
}

/// Decodes `data` with every Awinda decoder; snapshots must round-trip bit for bit.
pub fn awinda(data: &[u8]) {
    if let Some(head) = data.get(..AwindaSnapshot::LEN) {
        if let Ok(s) = AwindaSnapshot::decode(head) {
            assert_eq!(&s.to_bytes()[..], head, "snapshot round trip differs");
            if let Ok(q) = s.quaternion() {
                let n: f64 = q.iter().map(|v| v * v).sum();
                assert!((n - 1.0).abs() < 1e-5, "reconstructed quaternion not unit");
                let mut t = s;
                if t.set_quaternion(q).is_ok() {
                    let _ = t.quaternion();
                }
            }
        }
    }
    let _ = AwindaSnapshot::decode(data);
    if let Ok(m) = MasterIndication::decode(data) {
        assert_eq!(m.to_bytes(), data, "MasterIndication round trip differs");
    }
    if let Ok(m) = MasterSettings::decode(data) {
        assert_eq!(
            m.to_bytes().as_deref(),
            Ok(data),
            "MasterSettings round trip differs"
        );
    }
    if let Ok(c) = DeviceConfiguration::decode(data) {
        assert_eq!(
            c.to_bytes().as_deref(),
            Ok(data),
            "Configuration round trip differs"
        );
    }
    for id in [
        MessageId::EnableMaster,
        MessageId::ReqRadioChannelAck,
        MessageId::ReqFrameRatesAck,
        MessageId::InfoRequest,
        MessageId::SetWirelessConfig,
        MessageId::SetOutputConfigurationAck,
        MessageId::AcceptMtw,
    ] {
        let _ = Payload::decode(id, data);
    }
}
