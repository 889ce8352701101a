//! Fuzz entry points (called by `protocol/fuzz/fuzz_targets/*.rs` and by the robustness test).
//!
//! Each function decodes `data` in every applicable version and direction (one
//! representative per group of versions with identical wire format); whatever decodes
//! is re-encoded, and the re-encoding must be byte-identical to the input and decode to the
//! same value. A failed assertion here is a codec bug.
#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use super::gripper;
use super::{Request, Response, RobotCommand, RobotState, TcpFramer, Version};

/// One version per distinct RobotState layout/enum range: v5 = v6, v7 = v8 = v9, v10.
const STATE_VERSIONS: [Version; 3] = [Version::V5, Version::V7, Version::V10];
/// One version per distinct RobotCommand layout: v5 = v6 (370 B), v7+ (371 B).
const COMMAND_VERSIONS: [Version; 2] = [Version::V5, Version::V7];
/// One version per distinct TCP id map / payload set (v9 is identical to v8).
const TCP_VERSIONS: [Version; 5] = [
    Version::V5,
    Version::V6,
    Version::V7,
    Version::V8,
    Version::V10,
];

/// RobotState datagram in every version.
pub fn state(data: &[u8]) {
    for v in STATE_VERSIONS {
        if let Ok(s) = RobotState::decode(v, data) {
            let enc = s.to_vec(v).expect("re-encode decoded RobotState");
            assert_eq!(enc.as_slice(), data, "RobotState {v:?} bytes");
            assert_eq!(RobotState::decode(v, &enc).as_ref(), Ok(&s));
        }
    }
}

/// RobotCommand datagram in every version.
pub fn command(data: &[u8]) {
    for v in COMMAND_VERSIONS {
        if let Ok(c) = RobotCommand::decode(v, data) {
            let enc = c.to_vec(v).expect("re-encode decoded RobotCommand");
            assert_eq!(enc.as_slice(), data, "RobotCommand {v:?} bytes");
            assert_eq!(RobotCommand::decode(v, &enc), Ok(c));
        }
    }
}

fn tcp_message(message: &[u8]) {
    for v in TCP_VERSIONS {
        if let Ok((h, req)) = Request::decode(v, message) {
            let enc = req.to_vec(v, h.command_id).expect("re-encode Request");
            assert_eq!(enc.as_slice(), message, "Request {v:?} bytes");
            assert_eq!(Request::decode(v, &enc), Ok((h, req)));
        }
        if let Ok((h, resp)) = Response::decode_with_limit(v, message, 1 << 20) {
            let enc = resp.to_vec(v, h.command_id).expect("re-encode Response");
            assert_eq!(enc.as_slice(), message, "Response {v:?} bytes");
            assert_eq!(Response::decode(v, &enc), Ok((h, resp)));
        }
    }
}

/// FCI TCP stream: framed, then every message decoded as request and response in every version.
pub fn tcp(data: &[u8]) {
    tcp_message(data);
    let mut framer = TcpFramer::new(1 << 16);
    let mut input = data;
    loop {
        let n = framer.push(input);
        input = input.get(n..).unwrap_or(&[]);
        let mut progressed = n > 0;
        loop {
            match framer.next_message() {
                Ok(Some(m)) => {
                    assert_eq!(m.bytes.len(), m.header.size as usize);
                    tcp_message(m.bytes);
                    progressed = true;
                }
                Ok(None) => break,
                Err(_) => return,
            }
        }
        if input.is_empty() || !progressed {
            return;
        }
    }
}

fn gripper_message(message: &[u8]) {
    if let Ok((h, req)) = gripper::Request::decode(message) {
        let enc = req.to_vec(h.command_id).expect("re-encode gripper Request");
        assert_eq!(enc.as_slice(), message, "gripper Request bytes");
        assert_eq!(gripper::Request::decode(&enc), Ok((h, req)));
    }
    if let Ok((h, resp)) = gripper::Response::decode(message) {
        let enc = resp
            .to_vec(h.command_id)
            .expect("re-encode gripper Response");
        assert_eq!(enc.as_slice(), message, "gripper Response bytes");
        assert_eq!(gripper::Response::decode(&enc), Ok((h, resp)));
    }
}

/// Gripper TCP stream: framed, then every message decoded as request and response.
pub fn gripper_tcp(data: &[u8]) {
    gripper_message(data);
    let mut framer = gripper::GripperFramer::new(1 << 12);
    let mut input = data;
    loop {
        let n = framer.push(input);
        input = input.get(n..).unwrap_or(&[]);
        let mut progressed = n > 0;
        loop {
            match framer.next_message() {
                Ok(Some(m)) => {
                    assert_eq!(m.bytes.len(), m.header.size as usize);
                    gripper_message(m.bytes);
                    progressed = true;
                }
                Ok(None) => break,
                Err(_) => return,
            }
        }
        if input.is_empty() || !progressed {
            return;
        }
    }
}

/// Gripper UDP state datagram.
pub fn gripper_state(data: &[u8]) {
    if let Ok(s) = gripper::GripperState::decode(data) {
        let enc = s.to_bytes().expect("re-encode GripperState");
        assert_eq!(enc.as_slice(), data, "GripperState bytes");
        assert_eq!(gripper::GripperState::decode(&enc), Ok(s));
    }
}
