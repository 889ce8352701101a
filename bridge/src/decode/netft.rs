//! `bridge decode` for the `netft` wires: RDT requests and datagrams, TCP 49151 READCALINFO and
//! READFT (request or reply), and CAN frames.

use super::{Direction, Options, Wire};
use anyhow::{Context, Result, bail};
use protocol::netft::can::{CanFrame, CanMessage};
use protocol::netft::rdt::{self, RdtRecord, RdtRequest, StatusWord};
use protocol::netft::tcp::{self, CalInfoReply, ReadFtReply, TcpRequest};
use serde_json::{Value, json};

pub(super) fn decode(wire: Wire, bytes: &[u8], opts: Options) -> Result<Value> {
    match wire {
        Wire::NetftRequest => request(bytes),
        Wire::NetftRdt => datagram(bytes),
        Wire::NetftCalinfo => tcp_message(bytes, opts.direction, tcp::CALINFO_REPLY_LEN, calinfo),
        Wire::NetftReadft => tcp_message(bytes, opts.direction, tcp::READFT_REPLY_LEN, readft),
        Wire::NetftCan => can(bytes, opts.can_id),
        other => bail!("{other:?} is not a Net F/T wire"),
    }
}

fn request(bytes: &[u8]) -> Result<Value> {
    let req = RdtRequest::decode(bytes).context("Net F/T RDT request (8 or 14 bytes)")?;
    let count = req.sample_count.to_wire();
    Ok(json!({
        "command": req.command,
        "command_code": format!("0x{:04x}", req.command.code()),
        "sample_count": count,
        "until_stopped": count == 0,
        "extended": req.destination.is_some(),
        "destination": req.destination.map(|d| json!({
            "address": d.address.to_string(),
            "port": d.port,
        })),
    }))
}

fn status(word: StatusWord) -> Value {
    json!({
        "word": format!("0x{:08x}", word.0),
        "severity": word.severity(),
        "faults": word.faults().collect::<Vec<_>>(),
        "unknown_bits": format!("0x{:08x}", word.unknown_bits()),
    })
}

fn record(r: &RdtRecord) -> Value {
    let c = r.counts;
    json!({
        "rdt_sequence": r.rdt_sequence,
        "ft_sequence": r.ft_sequence,
        "status": status(r.status),
        "counts": { "fx": c[0], "fy": c[1], "fz": c[2], "tx": c[3], "ty": c[4], "tz": c[5] },
    })
}

fn datagram(bytes: &[u8]) -> Result<Value> {
    let records =
        rdt::decode_datagram(bytes).context("Net F/T RDT datagram (n × 36 bytes, 1 ≤ n ≤ 40)")?;
    let records: Vec<Value> = records.map(|r| record(&r)).collect();
    Ok(json!({ "record_count": records.len(), "records": records }))
}

/// Decodes a TCP message: the 20-byte request, or the reply of `reply_len` bytes. Without
/// `--direction` the size decides.
fn tcp_message(
    bytes: &[u8],
    direction: Option<Direction>,
    reply_len: usize,
    reply: fn(&[u8]) -> Result<Value>,
) -> Result<Value> {
    let direction = direction.unwrap_or(if bytes.len() == tcp::REQUEST_LEN {
        Direction::Request
    } else {
        Direction::Response
    });
    match direction {
        Direction::Request => {
            let req = TcpRequest::decode(bytes).context("Net F/T TCP request (20 bytes)")?;
            let mut v = serde_json::to_value(req)?;
            if let TcpRequest::ReadFt { sys_commands, .. } = req {
                v["bias"] = json!(sys_commands.bias());
                v["clear_latch"] = json!(sys_commands.clear_latch());
            }
            Ok(json!({ "request": v }))
        }
        Direction::Response => {
            if bytes.len() != reply_len {
                // Let the decoder report the precise error, but say which reply was expected.
                return reply(bytes).with_context(|| format!("expected a {reply_len}-byte reply"));
            }
            reply(bytes)
        }
    }
}

fn calinfo(bytes: &[u8]) -> Result<Value> {
    let info = CalInfoReply::decode(bytes).context("Net F/T READCALINFO reply (24 bytes)")?;
    Ok(json!({
        "reply": "READCALINFO",
        "force_unit": info.force_unit.name(),
        "force_unit_code": info.force_unit.code(),
        "torque_unit": info.torque_unit.name(),
        "torque_unit_code": info.torque_unit.code(),
        "counts_per_force": info.counts_per_force,
        "counts_per_torque": info.counts_per_torque,
        "scale_factors": info.scale_factors,
    }))
}

fn readft(bytes: &[u8]) -> Result<Value> {
    let r = ReadFtReply::decode(bytes).context("Net F/T READFT reply (16 bytes)")?;
    let c = r.counts;
    Ok(json!({
        "reply": "READFT",
        "status": status(StatusWord::from_upper_half(r.status)),
        "counts": { "fx": c[0], "fy": c[1], "fz": c[2], "tx": c[3], "ty": c[4], "tz": c[5] },
    }))
}

/// A CAN frame. The base identifier is not on the wire, so a one-byte frame is read as a
/// request on `base = id`, and an eight-byte frame is shown under every reply slot it could
/// fill (short 1 at base+5, short 2 at base+6, long at base+1..4 — the long ones inferred).
fn can(bytes: &[u8], can_id: Option<u32>) -> Result<Value> {
    let id = can_id.context("netft-can needs --can-id (the frame's CAN identifier)")?;
    let frame = CanFrame::new(id, bytes).context("Net F/T CAN frame")?;
    let mut out = json!({
        "id": format!("0x{id:x}"),
        "dlc": bytes.len(),
        "data": hex::encode(bytes),
    });
    match bytes.len() {
        1 => {
            let msg =
                CanMessage::decode(id, &frame).context("Net F/T CAN request on the base id")?;
            out["base"] = json!(format!("0x{id:x}"));
            out["message"] = serde_json::to_value(msg)?;
        }
        8 => {
            let mut readings = Vec::new();
            for offset in (1..=6u32).rev() {
                let Some(base) = id.checked_sub(offset) else {
                    continue;
                };
                if let Ok(msg) = CanMessage::decode(base, &frame) {
                    readings.push(json!({
                        "if_base": format!("0x{base:x}"),
                        "offset": offset,
                        "inferred": (1..=4).contains(&offset),
                        "message": serde_json::to_value(msg)?,
                    }));
                }
            }
            if readings.is_empty() {
                bail!("CAN id 0x{id:x} is too small to be a Net F/T reply (base+1..base+6)");
            }
            out["readings"] = Value::Array(readings);
        }
        n => bail!("a Net F/T CAN frame has 1 data byte (request) or 8 (reply), this one has {n}"),
    }
    Ok(out)
}
