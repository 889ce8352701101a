//! Fuzz entry points (called by `protocol/fuzz/fuzz_targets/netft_*.rs` and the robustness
//! tests): decode untrusted bytes; on success re-encode and check the round trip.
//!
//! A failed round-trip check panics on purpose: that is the fuzzer's finding.
#![allow(clippy::panic)]

use super::can::{CanFrame, CanMessage};
use super::rdt::{self, RdtRecord, RdtRequest};
use super::tcp::{CalInfoReply, ReadFtReply, TcpRequest};
use super::xml::{NetFtCalibrationXml, NetFtSettings};

/// RDT: request (8/14 B) and record datagrams; exact byte round trip.
pub fn rdt(data: &[u8]) {
    if let Ok(req) = RdtRequest::decode(data) {
        let (buf, len) = req.to_bytes();
        assert_eq!(buf.get(..len), Some(data), "RDT request round trip");
    }
    if let Ok(records) = rdt::decode_datagram(data) {
        let records: Vec<RdtRecord> = records.collect();
        let mut buf = [0u8; rdt::MAX_DATAGRAM_LEN];
        let len = rdt::encode_datagram(&records, &mut buf).unwrap_or(0);
        assert_eq!(buf.get(..len), Some(data), "RDT datagram round trip");
    }
}

/// TCP 49151: requests (reserved bytes ignored, so compared as messages) and both replies
/// (compared as bytes).
pub fn tcp(data: &[u8]) {
    if let Ok(req) = TcpRequest::decode(data) {
        assert_eq!(
            TcpRequest::decode(&req.to_bytes()),
            Ok(req),
            "TCP request round trip"
        );
    }
    if let Ok(reply) = ReadFtReply::decode(data) {
        assert_eq!(&reply.to_bytes()[..], data, "READFT round trip");
    }
    if let Ok(reply) = CalInfoReply::decode(data) {
        assert_eq!(&reply.to_bytes()[..], data, "READCALINFO round trip");
    }
    let mut requests = super::tcp::RequestFramer::new();
    let mut rest = data;
    while !rest.is_empty() {
        let (used, _) = requests.push(rest);
        if used == 0 {
            break;
        }
        rest = rest.get(used..).unwrap_or(&[]);
    }
    let mut framer = super::tcp::ReplyFramer::new();
    let mut rest = data;
    while !rest.is_empty() {
        let expect = if rest.len() % 2 == 0 {
            super::tcp::ExpectedReply::ReadFt
        } else {
            super::tcp::ExpectedReply::CalInfo
        };
        let (used, _) = framer.push(rest, expect);
        if used == 0 {
            break;
        }
        rest = rest.get(used..).unwrap_or(&[]);
    }
}

/// HTTP XML: both documents; parse, write, parse again, compare.
pub fn xml(data: &[u8]) {
    if let Ok(settings) = NetFtSettings::parse_bytes(data) {
        if let Ok(text) = settings.to_xml() {
            assert_eq!(
                NetFtSettings::parse(&text),
                Ok(settings),
                "netftapi2 round trip"
            );
        }
    }
    if let Ok(cal) = NetFtCalibrationXml::parse_bytes(data) {
        if let Ok(text) = cal.to_xml() {
            assert_eq!(
                NetFtCalibrationXml::parse(&text),
                Ok(cal),
                "netftcalapi round trip"
            );
        }
    }
}

/// CAN: bytes 0..2 = base identifier (LE, 11 bits), 2..6 = frame identifier (LE), rest = data.
pub fn can(data: &[u8]) {
    let (Some(base), Some(id), Some(payload)) = (data.get(0..2), data.get(2..6), data.get(6..))
    else {
        return;
    };
    let base = u32::from(u16::from_le_bytes([base[0], base[1]]) & 0x7FF);
    let id = u32::from_le_bytes([id[0], id[1], id[2], id[3]]);
    let Ok(frame) = CanFrame::new(id, payload) else {
        return;
    };
    if let Ok(msg) = CanMessage::decode(base, &frame) {
        assert_eq!(msg.encode(base), Ok(frame), "CAN round trip");
        let mut assembler = super::can::CanAssembler::new();
        let _ = assembler.push(&msg);
    }
}
