//! `bridge decode sawyer`: JSON fields and clear errors.

use bridge::decode::{Options, Wire, decode, parse_hex};
use serde_json::json;

fn run(hex: &str) -> anyhow::Result<serde_json::Value> {
    decode(Wire::Sawyer, &parse_hex(hex).unwrap(), Options::default())
}

#[test]
fn joint_command() {
    let v = run("08ac02 12021001 5216 0802 1208 72696768745f6a30 2208 000000000000e03f").unwrap();
    assert_eq!(v["sequence"], 300);
    assert_eq!(v["sent"], json!({"monotonic_ns": 0, "wall_clock_ns": 1}));
    assert_eq!(v["body"]["type"], "joint_command");
    assert_eq!(v["body"]["mode"], "VELOCITY");
    assert_eq!(v["body"]["names"], json!(["right_j0"]));
    assert_eq!(v["body"]["velocity"], json!([0.5]));
    assert_eq!(v["body"]["position"], json!([]));
}

#[test]
fn robot_state_and_requests() {
    let v = run("0807 1200 6206 1801 3803 4001").unwrap();
    assert_eq!(v["body"]["type"], "robot_state");
    assert_eq!(v["body"]["enabled"], true);
    assert_eq!(v["body"]["stopped"], false);
    assert_eq!(v["body"]["estop_button"], "ESTOP_BUTTON_RELEASED");
    assert_eq!(v["body"]["estop_source"], "ESTOP_SOURCE_USER");
    let v = run("08 01 12 03 08 e8 07 6a 00").unwrap();
    assert_eq!(v["body"], json!({"type": "enable"}));
    assert_eq!(v["sent"]["monotonic_ns"], 1000);
    let v = run("080c 12040801 1001 9201 03 08a006").unwrap();
    assert_eq!(
        v["body"],
        json!({"type": "set_publish_rate", "rate_hz": 800})
    );
}

#[test]
fn clear_errors() {
    let e = format!("{:#}", run("0801 1200").unwrap_err());
    assert!(e.contains("no body"), "{e}");
    let e = format!("{:#}", run("ff").unwrap_err());
    assert!(e.contains("protobuf"), "{e}");
    // Mode 0 (unspecified) in a joint command.
    let e = format!(
        "{:#}",
        run("08ac02 12021001 5216 0800 1208 72696768745f6a30 2208 000000000000e03f").unwrap_err()
    );
    assert!(e.contains("unknown or unspecified mode 0"), "{e}");
}
