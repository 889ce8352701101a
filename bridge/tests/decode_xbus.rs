//! `bridge decode xbus`: frames from hex to JSON, and clear errors.

use bridge::decode::{Options, Wire, decode, parse_hex};

fn run(hex: &str) -> anyhow::Result<serde_json::Value> {
    decode(Wire::Xbus, &parse_hex(hex)?, Options::default())
}

const SNAPSHOT: &str = "00B40001 00000100 40000000 40000000 40000000 \
                        00010000 FFFF0000 00000010 1000 F000 0800 00018A88 1E00 00 01";

fn frame(bid: u8, mid: u8, payload: &[u8]) -> String {
    let f = protocol::xbus::Frame::new(bid, mid, payload.to_vec());
    hex::encode(f.to_bytes().unwrap())
}

#[test]
fn goto_config_header_fields() {
    let v = run("FA FF 30 00 D1").unwrap();
    assert_eq!(v["frame_count"], 1);
    let f = &v["frames"][0];
    assert_eq!(f["bus_id"], 255);
    assert_eq!(f["bus"], "master");
    assert_eq!(f["message_id"], "0x30");
    assert_eq!(f["message"], "GoToConfig");
    assert_eq!(f["payload_length"], 0);
    assert_eq!(f["payload"], "Empty");
}

#[test]
fn several_frames_and_error_reply() {
    let v = run("FA FF 30 00 D1 FA FF 42 01 04 BA").unwrap();
    assert_eq!(v["frame_count"], 2);
    assert_eq!(v["frames"][1]["offset"], 5);
    assert_eq!(v["frames"][1]["payload"]["Error"]["code"], 4);
    assert_eq!(
        v["frames"][1]["payload"]["Error"]["meaning"],
        "message invalid or not implemented"
    );
}

#[test]
fn output_configuration_shows_xdi_names() {
    let v = run("FA FF C1 04 C8 10 00 64 00").unwrap();
    let c = &v["frames"][0]["payload"]["OutputConfiguration"][0];
    assert_eq!(c["xdi"], "0xC810");
    assert_eq!(c["name"], "AwindaSnapshot");
    assert_eq!(c["rate_hz"], 100);
}

#[test]
fn mtdata2_items_are_decoded() {
    // PacketCounter 7 and a float32 identity quaternion.
    let mut p = hex::decode("1020020007").unwrap();
    p.extend(hex::decode("2010103F800000000000000000000000000000").unwrap());
    let v = run(&frame(0xFF, 0x36, &p)).unwrap();
    let items = &v["frames"][0]["payload"]["MtData2"]["items"];
    assert_eq!(items[0]["name"], "PacketCounter");
    assert_eq!(items[0]["value"]["PacketCounter"], 7);
    assert_eq!(items[1]["xdi"], "0x2010");
    assert_eq!(items[1]["precision"], "Float32");
    assert_eq!(items[1]["values"], serde_json::json!([1.0, 0.0, 0.0, 0.0]));
}

#[test]
fn awinda_snapshot_with_reconstructed_quaternion() {
    let mut p = hex::decode("C8102E").unwrap();
    p.extend(hex::decode(SNAPSHOT.replace(' ', "")).unwrap());
    p.extend(hex::decode("E04001C4").unwrap());
    let v = run(&frame(3, 0x36, &p)).unwrap();
    let f = &v["frames"][0];
    assert_eq!(f["bus_id"], 3);
    let items = &f["payload"]["MtData2"]["items"];
    let s = &items[0]["snapshot"];
    assert_eq!(items[0]["retransmitted"], false);
    assert_eq!(s["device"]["id"], "00B40001");
    assert_eq!(s["device"]["family"], "Mtw2");
    assert_eq!(s["rotation_index"], 3);
    assert_eq!(
        s["quaternion_wxyz"],
        serde_json::json!([0.5, 0.5, 0.5, 0.5])
    );
    assert_eq!(s["velocity_integral_m_s"][0], 1.0);
    assert_eq!(s["baro_pa"], 101_000);
    assert_eq!(items[1]["value"]["Rssi"], -60);
}

#[test]
fn clear_errors() {
    let e = run("FA FF 30 00 D0").unwrap_err().to_string();
    assert!(e.contains("offset 0") && e.contains("bad checksum"), "{e}");
    let e = run("FA FF 30 00 D1 FA FF 36 04 10 20")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("#2") && e.contains("offset 5") && e.contains("truncated"),
        "{e}"
    );
    let e = run("00 11 FA FF 30 00 D1").unwrap_err().to_string();
    assert!(
        e.contains("preamble") && e.contains("2 bytes further"),
        "{e}"
    );
    assert!(run("").is_err());
    // A valid frame with a malformed payload still decodes, with the payload error shown.
    let v = run(&frame(0xFF, 0x36, &[0x10, 0x20, 0x04, 0x00, 0x01])).unwrap();
    let err = v["frames"][0]["payload_error"].as_str().unwrap();
    assert!(err.contains("MtData2") && err.contains("0x1020"), "{err}");
}

/// A 15 410-byte 0x98 log block (as in XDA recordings) holding a valid frame.
fn log_block_hex() -> String {
    let mut payload = vec![0x11u8; 15_410];
    let inner = protocol::xbus::Frame::master(0x30u8, vec![])
        .to_bytes()
        .unwrap();
    payload[100..100 + inner.len()].copy_from_slice(&inner);
    frame(0xFF, 0x98, &payload)
}

#[test]
fn log_block_needs_the_file_source() {
    let hex = log_block_hex();
    let err = run(&hex).unwrap_err().to_string();
    assert!(
        err.contains("payload of 15410 bytes exceeds the limit of 2048")
            && err.contains("--xbus-source file"),
        "{err}"
    );
    let opts = Options {
        xbus_source: bridge::decode::XbusSource::File,
        ..Options::default()
    };
    let v = decode(Wire::Xbus, &parse_hex(&hex).unwrap(), opts).unwrap();
    assert_eq!(v["frame_count"], 1, "the block is one frame, not re-framed");
    assert_eq!(v["frames"][0]["message_id"], "0x98");
    assert_eq!(v["frames"][0]["payload_length"], 15_410);
    // Ordinary messages keep the 2048-byte bound in a file as well.
    let big = frame(0xFF, 0x36, &[0u8; 3000]);
    let err = decode(Wire::Xbus, &parse_hex(&big).unwrap(), opts).unwrap_err();
    assert!(
        err.to_string().contains("exceeds the limit of 2048"),
        "{err}"
    );
}
