//! `bridge decode xbus <hex>`: one or more back-to-back Xbus frames to JSON, with the header
//! fields, the message name, the typed payload, MTData2 items, and Awinda snapshots with
//! their reconstructed quaternion.

use super::{Options, Wire, XbusSource};
use anyhow::{Result, bail};
use protocol::xbus::mtdata2::{DataItem, xdi_name};
use protocol::xbus::{AwindaSnapshot, DeviceId, FrameRef, FramerLimits, MessageId, Payload};
use serde_json::{Value, json};

pub(super) fn decode(wire: Wire, bytes: &[u8], opts: Options) -> Result<Value> {
    if wire != Wire::Xbus {
        bail!("the xbus decoder cannot decode {wire:?}");
    }
    if bytes.is_empty() {
        bail!("no bytes given: expected one or more Xbus frames (FA BID MID LEN … CS)");
    }
    // The same limits as the framer of that source: a live port never carries more than
    // 2048 payload bytes; a recording's 0x98 log blocks may be larger.
    let (limits, source) = match opts.xbus_source {
        XbusSource::Port => (FramerLimits::LIVE_PORT, "port"),
        XbusSource::File => (FramerLimits::LOG_FILE, "file"),
    };
    let mut frames = Vec::new();
    let mut offset = 0usize;
    while let Some(rest) = bytes.get(offset..).filter(|r| !r.is_empty()) {
        let (frame, used) = limits.decode_prefix(rest).map_err(|e| {
            let more = match (&e, opts.xbus_source) {
                (protocol::xbus::Error::PayloadTooLong { .. }, XbusSource::Port) => {
                    " (the framing limit of a live port; a recording's 0x98 log block needs \
                     --xbus-source file)"
                }
                _ => "",
            };
            anyhow::anyhow!(
                "Xbus frame #{} at byte offset {offset} (source {source}): {e}{more}{}",
                frames.len() + 1,
                hint(rest)
            )
        })?;
        frames.push(frame_json(&frame, offset, used));
        offset += used;
    }
    Ok(json!({ "wire": "xbus", "frame_count": frames.len(), "frames": frames }))
}

fn hint(rest: &[u8]) -> String {
    match rest.first() {
        Some(0xFA) => String::new(),
        Some(_) => match rest.iter().position(|b| *b == 0xFA) {
            Some(i) => format!(" (the next 0xFA preamble is {i} bytes further on)"),
            None => " (no 0xFA preamble anywhere in the rest of the input)".to_string(),
        },
        None => String::new(),
    }
}

/// One frame as JSON (header fields, name, typed payload), as `bridge decode xbus` prints it.
pub fn frame_json(frame: &FrameRef<'_>, offset: usize, length: usize) -> Value {
    let id = MessageId::from(frame.message_id);
    let mut out = json!({
        "offset": offset,
        "length": length,
        "bus_id": frame.bus_id,
        "bus": bus_name(frame.bus_id),
        "message_id": format!("0x{:02X}", frame.message_id),
        "message": id.name(),
        "extended_length": frame.extended_length,
        "payload_length": frame.payload.len(),
        "payload_hex": hex::encode_upper(frame.payload),
    });
    match Payload::decode(id, frame.payload) {
        Ok(p) => out["payload"] = payload_json(&p),
        Err(e) => out["payload_error"] = Value::String(format!("{} payload: {e}", id.name())),
    }
    out
}

fn bus_name(bid: u8) -> String {
    match bid {
        0xFF => "master".to_string(),
        0x00 => "broadcast".to_string(),
        n => format!("device {n} (Awinda: MTw at Configuration position {n})"),
    }
}

fn payload_json(p: &Payload) -> Value {
    match p {
        Payload::MtData2(m) => {
            let items: Vec<Value> = m.items.iter().map(item_json).collect();
            json!({ "MtData2": { "items": items } })
        }
        Payload::DeviceId(d) => json!({ "DeviceId": device_json(*d) }),
        Payload::OutputConfiguration(c) => {
            let v: Vec<Value> =
                c.0.iter()
                    .map(|s| {
                        json!({
                            "xdi": format!("0x{:04X}", s.xdi),
                            "name": xdi_name(s.xdi),
                            "rate_hz": if s.rate == protocol::xbus::config::RATE_MAX {
                                json!("max (0xFFFF)")
                            } else {
                                json!(s.rate)
                            },
                        })
                    })
                    .collect();
            json!({ "OutputConfiguration": v })
        }
        Payload::Error(code) => json!({ "Error": {
            "code": code.raw(),
            "name": format!("{code:?}"),
            "meaning": code.description(),
        }}),
        other => serde_json::to_value(other).unwrap_or(Value::Null),
    }
}

fn device_json(d: DeviceId) -> Value {
    json!({ "id": d.to_string(), "family": format!("{:?}", d.family()) })
}

/// One MTData2 item as JSON (values with precision and frame, or the typed value).
pub fn item_json(item: &DataItem) -> Value {
    let xdi = format!("0x{:04X}", item.xdi());
    match item {
        DataItem::AwindaSnapshot {
            snapshot,
            retransmitted,
        } => json!({
            "xdi": xdi,
            "name": item.name(),
            "retransmitted": retransmitted,
            "snapshot": snapshot_json(snapshot),
        }),
        _ => {
            let mut v = json!({ "xdi": xdi, "name": item.name() });
            if let Some((_, values, format)) = item.reals() {
                v["precision"] = json!(format!("{:?}", format.precision));
                v["frame"] = json!(format!("{:?}", format.frame));
                v["values"] = json!(values);
            } else {
                v["value"] = serde_json::to_value(item).unwrap_or(Value::Null);
            }
            v
        }
    }
}

fn snapshot_json(s: &AwindaSnapshot) -> Value {
    let quaternion = match s.quaternion() {
        Ok(q) => json!(q),
        Err(e) => json!({ "error": e.to_string() }),
    };
    json!({
        "device": device_json(DeviceId(s.device_id)),
        "frame_number": s.frame_number,
        "rotation_index": s.rotation_index(),
        "iq_raw": s.iq,
        "quaternion_wxyz": quaternion,
        "iv_raw": s.iv,
        "velocity_integral_m_s": s.velocity(),
        "mag_raw": s.mag,
        "mag_au_inferred_2^-12": s.mag_au(),
        "baro_pa": s.baro,
        "status": format!("0x{:04X}", s.status),
        "mag_is_new": s.mag_is_new(),
        "baro_is_new": s.baro_is_new(),
        "acc_clipping_counter": s.acc_clipping,
        "gyr_clipping_counter": s.gyr_clipping,
    })
}
