//! `bridge decode` for the Net F/T wires: JSON fields and clear errors.

use bridge::decode::{Direction, Options, Wire, decode, parse_hex};
use serde_json::json;

fn run(wire: Wire, hex: &str, opts: Options) -> anyhow::Result<serde_json::Value> {
    decode(wire, &parse_hex(hex).unwrap(), opts)
}

#[test]
fn request_plain_and_extended() {
    let v = run(
        Wire::NetftRequest,
        "12 34 00 02 00 00 00 05",
        Options::default(),
    )
    .unwrap();
    assert_eq!(v["command"], "StartRealtime");
    assert_eq!(v["sample_count"], 5);
    assert_eq!(v["until_stopped"], false);
    assert_eq!(v["destination"], serde_json::Value::Null);
    let v = run(
        Wire::NetftRequest,
        "1234 8002 00000000 e0000580 6e5a",
        Options::default(),
    )
    .unwrap();
    assert_eq!(
        v["destination"],
        json!({"address": "224.0.5.128", "port": 28250})
    );
    assert_eq!(v["until_stopped"], true);
    let bias = run(Wire::NetftRequest, "0x1234004200000000", Options::default()).unwrap();
    assert_eq!(bias["command"], "SetSoftwareBias");
    assert_eq!(bias["command_code"], "0x0042");
}

#[test]
fn rdt_records_with_status_faults() {
    let one = "00000001 00000005 80010000 000be6e0 001e8480 ff6a4fb0 000003e8 fffff830 00007530";
    let v = run(Wire::NetftRdt, &format!("{one} {one}"), Options::default()).unwrap();
    assert_eq!(v["record_count"], 2);
    let r = &v["records"][1];
    assert_eq!(r["rdt_sequence"], 1);
    assert_eq!(r["counts"]["fz"], -9_810_000);
    assert_eq!(r["status"]["word"], "0x80010000");
    assert_eq!(r["status"]["severity"], "Warning");
    assert_eq!(
        r["status"]["faults"],
        json!(["ErrorSummary", "ThresholdLatched"])
    );
}

#[test]
fn calinfo_reply_and_request() {
    let reply = "12 34 02 03 00 0f 42 40 00 0f 42 40 00 01 00 01 00 01 00 01 00 01 00 01";
    let v = run(Wire::NetftCalinfo, reply, Options::default()).unwrap();
    assert_eq!(v["force_unit"], "N");
    assert_eq!(v["torque_unit"], "N-m");
    assert_eq!(v["counts_per_force"], 1_000_000);
    assert_eq!(v["scale_factors"], json!([1, 1, 1, 1, 1, 1]));
    let req = run(
        Wire::NetftCalinfo,
        &format!("01{}", "00".repeat(19)),
        Options::default(),
    )
    .unwrap();
    assert_eq!(req["request"], "ReadCalInfo");
}

#[test]
fn readft_reply_and_request() {
    let v = run(
        Wire::NetftReadft,
        "1234 8001 0064 ff9c 0000 7fff 8000 0001",
        Options::default(),
    )
    .unwrap();
    assert_eq!(v["counts"]["fy"], -100);
    assert_eq!(v["status"]["word"], "0x80010000");
    let opts = Options {
        direction: Some(Direction::Request),
        ..Options::default()
    };
    let req = run(
        Wire::NetftReadft,
        &format!("00{}0002", "00".repeat(17)),
        opts,
    )
    .unwrap();
    assert_eq!(req["request"]["clear_latch"], true);
    assert_eq!(req["request"]["bias"], false);
}

#[test]
fn can_frames() {
    let opts = |id| Options {
        can_id: Some(id),
        ..Options::default()
    };
    let v = run(Wire::NetftCan, "02", opts(0x100)).unwrap();
    assert_eq!(v["message"], json!({"Request": "ShortData"}));
    let v = run(Wire::NetftCan, "640038ff2c0170fe", opts(0x105)).unwrap();
    let readings = v["readings"].as_array().unwrap();
    let short1 = readings.iter().find(|r| r["offset"] == 5).unwrap();
    assert_eq!(short1["if_base"], "0x100");
    assert_eq!(
        short1["message"]["Short1"],
        json!({"fx": 100, "tx": -200, "fy": 300, "ty": -400})
    );
    assert_eq!(short1["inferred"], false);
    assert!(readings.iter().any(|r| r["inferred"] == true));
}

#[test]
fn clear_errors() {
    let err = |wire, hex: &str, opts| format!("{:#}", run(wire, hex, opts).unwrap_err());
    let e = err(Wire::NetftRdt, "00000001", Options::default());
    assert!(e.contains("truncated: need 36 bytes, got 4"), "{e}");
    let e = err(Wire::NetftRdt, &"00".repeat(37), Options::default());
    assert!(e.contains("not a whole number of 36-byte records"), "{e}");
    let e = err(Wire::NetftRequest, "1234000900000000", Options::default());
    assert!(e.contains("unknown RDT command 0x0009"), "{e}");
    let e = err(
        Wire::NetftCalinfo,
        "1234 09 03 000f4240 000f4240 0001 0001 0001 0001 0001 0001",
        Options::default(),
    );
    assert!(e.contains("unknown force unit code 9"), "{e}");
    let e = err(Wire::NetftCan, "02", Options::default());
    assert!(e.contains("--can-id"), "{e}");
    let e = err(
        Wire::NetftCan,
        "0102",
        Options {
            can_id: Some(5),
            ..Options::default()
        },
    );
    assert!(e.contains("has 2"), "{e}");
}
