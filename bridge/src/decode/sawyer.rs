//! `bridge decode sawyer`: one Sawyer-style UDP datagram (protobuf `hrc.sawyer.v1.Datagram`)
//! to JSON. The prost types do not derive serde, so the mapping is written out here; enum
//! values print with their `.proto` names.

use super::{Options, Wire};
use anyhow::{Context, Result, bail};
use protocol::sawyer::datagram::Body;
use protocol::sawyer::{Datagram, EstopButton, EstopSource, Mode, decode_datagram};
use serde_json::{Value, json};

pub(super) fn decode(wire: Wire, bytes: &[u8], _opts: Options) -> Result<Value> {
    if wire != Wire::Sawyer {
        bail!("{wire:?} is not the Sawyer wire");
    }
    let datagram = decode_datagram(bytes).context("Sawyer UDP datagram (hrc.sawyer.v1)")?;
    Ok(datagram_json(&datagram))
}

/// The JSON form of a validated datagram.
pub(crate) fn datagram_json(d: &Datagram) -> Value {
    let sent = d.sent.unwrap_or_default();
    json!({
        "sequence": d.sequence,
        "sent": { "monotonic_ns": sent.monotonic_ns, "wall_clock_ns": sent.wall_clock_ns },
        "body": d.body.as_ref().map(body_json),
    })
}

/// A proto enum value by its `.proto` name, or the raw number if unknown.
fn enum_name<E: TryFrom<i32>>(value: i32, name: fn(&E) -> &'static str) -> Value {
    match E::try_from(value) {
        Ok(e) => json!(name(&e)),
        Err(_) => json!(value),
    }
}

fn body_json(body: &Body) -> Value {
    match body {
        Body::JointCommand(c) => json!({
            "type": "joint_command",
            "mode": enum_name::<Mode>(c.mode, Mode::as_str_name),
            "names": c.names,
            "position": c.position,
            "velocity": c.velocity,
            "acceleration": c.acceleration,
            "effort": c.effort,
        }),
        Body::JointState(s) => json!({
            "type": "joint_state",
            "names": s.names,
            "position": s.position,
            "velocity": s.velocity,
            "effort": s.effort,
        }),
        Body::RobotState(r) => json!({
            "type": "robot_state",
            "homed": r.homed,
            "ready": r.ready,
            "enabled": r.enabled,
            "stopped": r.stopped,
            "error": r.error,
            "low_voltage": r.low_voltage,
            "estop_button": enum_name::<EstopButton>(r.estop_button, EstopButton::as_str_name),
            "estop_source": enum_name::<EstopSource>(r.estop_source, EstopSource::as_str_name),
        }),
        Body::Enable(_) => json!({ "type": "enable" }),
        Body::Disable(_) => json!({ "type": "disable" }),
        Body::Reset(_) => json!({ "type": "reset" }),
        Body::Stop(_) => json!({ "type": "stop" }),
        Body::SetCommandTimeout(t) => {
            json!({ "type": "set_command_timeout", "timeout_s": t.timeout_s })
        }
        Body::SetPublishRate(r) => json!({ "type": "set_publish_rate", "rate_hz": r.rate_hz }),
        Body::SetSpeedRatio(r) => json!({ "type": "set_speed_ratio", "ratio": r.ratio }),
    }
}
