//! `bridge decode` for the `fci` wires: Franka arm state/command datagrams, FCI TCP
//! messages, and the Franka Hand's TCP messages and UDP state.

use super::{Direction, Options, Wire};
use anyhow::{Context, Result, bail};
use protocol::fci::{self, CommandKind, Header, RobotCommand, RobotState, Version, gripper};
use serde_json::{Value, json};

/// Library bytes of a LoadModelLibrary response longer than this are summarised.
const MAX_LIBRARY_BYTES_SHOWN: usize = 64;

pub(super) fn decode(wire: Wire, bytes: &[u8], opts: Options) -> Result<Value> {
    match wire {
        Wire::Fci5State => state(Version::V5, bytes),
        Wire::Fci10State => state(Version::V10, bytes),
        Wire::Fci5Command => command(Version::V5, bytes),
        Wire::Fci10Command => command(Version::V10, bytes),
        Wire::FciTcp => fci_tcp(bytes, opts),
        Wire::GripperTcp => gripper_tcp(bytes, opts),
        Wire::GripperState => {
            let s =
                gripper::GripperState::decode(bytes).context("bad Franka Hand state datagram")?;
            Ok(json!({ "wire": "gripper-state", "size": bytes.len(), "state": s }))
        }
        other => bail!("{other:?} is not an FCI wire"),
    }
}

fn state(v: Version, bytes: &[u8]) -> Result<Value> {
    let s = RobotState::decode(v, bytes)
        .with_context(|| format!("bad FCI v{} RobotState datagram", v.as_u16()))?;
    Ok(json!({ "wire": "fci-state", "version": v.as_u16(), "size": bytes.len(), "state": s }))
}

fn command(v: Version, bytes: &[u8]) -> Result<Value> {
    let c = RobotCommand::decode(v, bytes)
        .with_context(|| format!("bad FCI v{} RobotCommand datagram", v.as_u16()))?;
    Ok(json!({ "wire": "fci-command", "version": v.as_u16(), "size": bytes.len(), "command": c }))
}

fn direction_name(d: Direction) -> &'static str {
    match d {
        Direction::Request => "request",
        Direction::Response => "response",
    }
}

fn fci_tcp(bytes: &[u8], opts: Options) -> Result<Value> {
    let raw = opts.version.unwrap_or(5);
    let v = Version::from_u16(raw).with_context(|| format!("--version {raw}"))?;
    let header = Header::decode(bytes).context("bad FCI TCP header")?;
    if header.size as usize != bytes.len() {
        bail!(
            "FCI TCP header says {} bytes but {} were given (pass exactly one message)",
            header.size,
            bytes.len()
        );
    }
    let kind = CommandKind::from_id(v, header.command)
        .with_context(|| format!("command id {} in FCI v{raw}", header.command))?;
    let payload_len = header.payload_len();
    // Guess: a payload of the request's fixed size is a request, otherwise a response.
    let (direction, guessed) = match opts.direction {
        Some(d) => (d, false),
        None if payload_len == kind.request_payload_len(v) => (Direction::Request, true),
        None => (Direction::Response, true),
    };
    let message = match direction {
        Direction::Request => {
            let (_, r) = fci::Request::decode(v, bytes)
                .with_context(|| format!("bad FCI v{raw} {kind:?} request"))?;
            serde_json::to_value(r)?
        }
        Direction::Response => {
            let (_, r) = fci::Response::decode(v, bytes)
                .with_context(|| format!("bad FCI v{raw} {kind:?} response"))?;
            let mut value = serde_json::to_value(&r)?;
            if let fci::Response::LoadModelLibrary(l) = &r {
                if l.library.len() > MAX_LIBRARY_BYTES_SHOWN {
                    value = json!({ "LoadModelLibrary": {
                        "status": l.status,
                        "library_len": l.library.len(),
                        "library_head_hex": hex::encode(&l.library[..MAX_LIBRARY_BYTES_SHOWN]),
                    }});
                }
            }
            value
        }
    };
    Ok(json!({
        "wire": "fci-tcp",
        "version": raw,
        "header": header,
        "command": kind,
        "direction": direction_name(direction),
        "direction_guessed": guessed,
        "message": message,
    }))
}

fn gripper_tcp(bytes: &[u8], opts: Options) -> Result<Value> {
    let header = gripper::Header::decode(bytes).context("bad Franka Hand TCP header")?;
    if header.size as usize != bytes.len() {
        bail!(
            "Franka Hand header says {} bytes but {} were given (pass exactly one message)",
            header.size,
            bytes.len()
        );
    }
    let kind = gripper::CommandKind::from_id(header.command).context("Franka Hand command id")?;
    let payload_len = bytes.len() - gripper::Header::LEN;
    // Connect is 14 bytes both ways; it is taken as a request unless --direction says otherwise.
    let (direction, guessed) = match opts.direction {
        Some(d) => (d, false),
        None if payload_len == kind.request_payload_len() => (Direction::Request, true),
        None => (Direction::Response, true),
    };
    let message = match direction {
        Direction::Request => serde_json::to_value(
            gripper::Request::decode(bytes)
                .with_context(|| format!("bad Franka Hand {kind:?} request"))?
                .1,
        )?,
        Direction::Response => serde_json::to_value(
            gripper::Response::decode(bytes)
                .with_context(|| format!("bad Franka Hand {kind:?} response"))?
                .1,
        )?,
    };
    Ok(json!({
        "wire": "gripper-tcp",
        "header": header,
        "command": kind,
        "direction": direction_name(direction),
        "direction_guessed": guessed,
        "message": message,
    }))
}
